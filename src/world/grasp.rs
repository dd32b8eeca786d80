//! Grasp poses for a parallel gripper, generated from a handle's geometry.
//!
//! The handle's bar axis is the principal axis of its mesh. Candidate approach directions are
//! sampled around that axis; a direction is kept when the gripper's approach corridor (a
//! segment from just outside the handle to `APPROACH_CLEARANCE_M` away, checked as a few
//! parallel rays) hits no other part of the object at the given object state. Each kept
//! direction gives two grasps (the hand rolled by 0 and pi about its approach axis). A knob
//! (shorter than [`KNOB_MAX_LENGTH_M`] along its main axis) is also approached end-on, along
//! that axis, with the fingers closing across either of its short axes.
//!
//! A grasp file replaces the generated grasps of an object (`[objects.<name>] grasps = "..."`).
//! Format 1 (metres, radians):
//!
//! ```toml
//! format = 1
//! [[grasp]]
//! link = "door_handle_link"      # the link the gripper holds
//! xyz = [0.05, 0.0, 0.0]         # the TCP in that link's frame
//! rpy = [0.0, -1.5708, 0.0]
//! [grasp.states]                 # optional: the grasp holds only while each joint is in range
//! door_joint = [0.0, 0.8]
//! ```
//!
//! Gripper convention (the TCP frame): +z is the approach direction (pointing from the hand
//! into the handle), +y is the fingers' closing direction, x = y cross z. The TCP sits at the
//! handle's centroid. Poses are expressed in the *handle link's* frame, so a grasp moves with
//! the handle whatever the object's state.

use crate::model::kinematics::Model;
use crate::model::mesh::TriMesh;
use crate::model::object::merge;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, SymmetricEigen, UnitQuaternion, Vector3};

/// How far the approach corridor reaches out from the handle, metres.
pub(crate) const APPROACH_CLEARANCE_M: f64 = 0.12;
/// Half width of the approach corridor, metres (about a parallel gripper's half width).
pub(crate) const CORRIDOR_HALF_WIDTH_M: f64 = 0.03;
/// Approach directions sampled around the bar axis.
pub(crate) const DIRECTIONS: usize = 16;
/// A handle no longer than this along its main axis (metres) is a knob: besides the approaches
/// around its axis, it is grasped end-on.
pub(crate) const KNOB_MAX_LENGTH_M: f64 = 0.06;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub(crate) enum GraspError {
    #[error("link `{0}` has no geometry to grasp")]
    NoGeometry(String),
    #[error("no collision-free approach to `{0}` at this object state")]
    NoApproach(String),
    #[error(transparent)]
    Object(#[from] crate::model::object::ObjectError),
    #[error(transparent)]
    Kinematics(#[from] crate::model::kinematics::KinematicsError),
    #[error("{}: {message}", file.display())]
    File { file: std::path::PathBuf, message: String },
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGraspFile {
    format: u32,
    #[serde(default)]
    grasp: Vec<RawGrasp>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGrasp {
    link: String,
    xyz: [f64; 3],
    #[serde(default)]
    rpy: [f64; 3],
    #[serde(default)]
    states: std::collections::BTreeMap<String, [f64; 2]>,
}

/// One grasp of a grasp file, with the joint ranges it holds in.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct FileGrasp {
    pub(crate) grasp: Grasp,
    pub(crate) states: std::collections::BTreeMap<String, [f64; 2]>,
}

/// A loaded grasp file (see the module doc).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct GraspFile {
    pub(crate) file: std::path::PathBuf,
    pub(crate) grasps: Vec<FileGrasp>,
}

impl GraspFile {
    pub(crate) fn load(file: &std::path::Path) -> Result<GraspFile, GraspError> {
        let bad = |message: String| GraspError::File { file: file.to_path_buf(), message };
        let text = std::fs::read_to_string(file).map_err(|e| bad(format!("cannot read: {e}")))?;
        let raw: RawGraspFile = toml::from_str(&text).map_err(|e| bad(e.to_string().trim().to_string()))?;
        if raw.format != 1 {
            return Err(bad(format!("format: expected 1, found {}", raw.format)));
        }
        let mut grasps = Vec::new();
        for (i, g) in raw.grasp.into_iter().enumerate() {
            if !g.xyz.iter().chain(&g.rpy).all(|v| v.is_finite()) {
                return Err(bad(format!("grasp[{i}]: xyz and rpy must be finite")));
            }
            if let Some((j, r)) = g.states.iter().find(|(_, r)| !r.iter().all(|v| v.is_finite()) || r[0] > r[1]) {
                return Err(bad(format!(
                    "grasp[{i}].states.{j}: expected [lower, upper] with lower <= upper, found {r:?}"
                )));
            }
            grasps.push(FileGrasp {
                grasp: Grasp { link: g.link, tcp_in_handle: crate::model::kinematics::pose_from_xyz_rpy(g.xyz, g.rpy) },
                states: g.states,
            });
        }
        Ok(GraspFile { file: file.to_path_buf(), grasps })
    }

    /// The grasps of link `handle` that hold at configuration `q` of `object`, as indices into
    /// `grasps`; an error when the file names a link or joint the object lacks, or leaves no
    /// grasp.
    pub(crate) fn holding(&self, object: &Model, handle: &str, q: &[f64]) -> Result<Vec<usize>, GraspError> {
        let bad = |message: String| GraspError::File { file: self.file.clone(), message };
        let mut out = Vec::new();
        for (i, g) in self.grasps.iter().enumerate() {
            object
                .link(&g.grasp.link)
                .map_err(|_| bad(format!("grasp[{i}]: the object has no link `{}`", g.grasp.link)))?;
            if g.grasp.link != handle {
                continue;
            }
            let mut holds = true;
            for (j, r) in &g.states {
                let ji =
                    object.joint(j).map_err(|_| bad(format!("grasp[{i}].states: the object has no joint `{j}`")))?;
                let v = object.joint_value(ji, q);
                holds &= v >= r[0] - 1e-12 && v <= r[1] + 1e-12;
            }
            if holds {
                out.push(i);
            }
        }
        if out.is_empty() {
            return Err(bad(format!("no grasp of `{handle}` holds at this object state")));
        }
        Ok(out)
    }

    /// The grasps of [`GraspFile::holding`] themselves.
    #[cfg(test)]
    pub(crate) fn at(&self, object: &Model, handle: &str, q: &[f64]) -> Result<Vec<Grasp>, GraspError> {
        Ok(self.holding(object, handle, q)?.into_iter().map(|i| self.grasps[i].grasp.clone()).collect())
    }
}

/// One grasp: the TCP pose in the handle link's frame.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Grasp {
    pub(crate) link: String,
    pub(crate) tcp_in_handle: Isometry3<f64>,
}

/// Möller-Trumbore: distance along `dir` (unit) at which the ray hits the triangle, if it does.
fn ray_triangle(
    orig: &Point3<f64>,
    dir: &Vector3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
    c: &Point3<f64>,
) -> Option<f64> {
    let (e1, e2) = (b - a, c - a);
    let p = dir.cross(&e2);
    let det = e1.dot(&p);
    if det.abs() < 1e-12 {
        return None;
    }
    let t = orig - a;
    let u = t.dot(&p) / det;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = t.cross(&e1);
    let v = dir.dot(&q) / det;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let d = e2.dot(&q) / det;
    (d > 0.0).then_some(d)
}

fn segment_hits(mesh: &TriMesh, from: &Point3<f64>, dir: &Vector3<f64>, len: f64) -> bool {
    mesh.triangles.iter().any(|t| {
        let v = |i: u32| mesh.vertices[i as usize];
        ray_triangle(from, dir, &v(t[0]), &v(t[1]), &v(t[2])).is_some_and(|d| d <= len)
    })
}

/// The principal axes (largest variance first) and centroid of a mesh's vertices.
fn principal_axes(m: &TriMesh) -> (Point3<f64>, [Vector3<f64>; 3]) {
    let n = m.vertices.len() as f64;
    let c = m.vertices.iter().fold(Vector3::zeros(), |s, v| s + v.coords) / n;
    let mut cov = Matrix3::zeros();
    for v in &m.vertices {
        let d = v.coords - c;
        cov += d * d.transpose();
    }
    let eig = SymmetricEigen::new(cov / n);
    let mut idx = [0, 1, 2];
    idx.sort_by(|&i, &j| eig.eigenvalues[j].total_cmp(&eig.eigenvalues[i]));
    let axes = idx.map(|i| eig.eigenvectors.column(i).into_owned().normalize());
    (Point3::from(c), axes)
}

/// Grasps of link `handle` of `object` at configuration `q` (the object's active joints).
pub(crate) fn handle_grasps(object: &Model, handle: &str, q: &[f64]) -> Result<Vec<Grasp>, GraspError> {
    let h = object.link(handle)?;
    let poses = object.fk(q)?;
    let link = &object.links[h];
    let geoms = if link.collisions.is_empty() { &link.visuals } else { &link.collisions };
    let handle_mesh = merge(handle, geoms)?.ok_or_else(|| GraspError::NoGeometry(handle.into()))?;
    // Everything else of the object, in the handle's frame.
    let to_handle = poses[h].inverse();
    let mut rest = TriMesh::default();
    for (li, l) in object.links.iter().enumerate() {
        if li == h {
            continue;
        }
        if let Some(mut m) = merge(&l.name, &l.collisions)? {
            m.transform(&(to_handle * poses[li]));
            rest.append(&m);
        }
    }
    let (c, [bar, e2, e3]) = principal_axes(&handle_mesh);
    let extent = |axis: &Vector3<f64>| {
        let (lo, hi) = handle_mesh
            .vertices
            .iter()
            .map(|v| (v - c).dot(axis))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), d| (a.min(d), b.max(d)));
        hi - lo
    };
    // Approach directions (outward from the handle) with the axis the fingers close across.
    let mut candidates: Vec<(Vector3<f64>, Vector3<f64>)> = (0..DIRECTIONS)
        .map(|k| {
            let ang = std::f64::consts::TAU * k as f64 / DIRECTIONS as f64;
            (Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(bar), ang) * e2, bar)
        })
        .collect();
    // A knob (short along its main axis) is also taken end-on, fingers across either short axis.
    if extent(&bar) <= KNOB_MAX_LENGTH_M {
        for out in [bar, -bar] {
            candidates.push((out, e2));
            candidates.push((out, e3));
        }
    }
    let mut grasps = Vec::new();
    for (out, across) in candidates {
        let side = across.cross(&out).normalize();
        let bar = across;
        // Corridor: rays from just beyond the handle's surface on this side, outward.
        let reach = handle_mesh.vertices.iter().map(|v| (v - c).dot(&out)).fold(0.0, f64::max) + 0.002;
        let blocked = [-1.0, 0.0, 1.0].iter().flat_map(|&a| [-1.0, 0.0, 1.0].map(|b| (a, b))).any(|(a, b)| {
            let start = c + out * reach + side * (a * CORRIDOR_HALF_WIDTH_M) + bar * (b * CORRIDOR_HALF_WIDTH_M);
            segment_hits(&rest, &start, &out, APPROACH_CLEARANCE_M)
        });
        if blocked {
            continue;
        }
        let z = -out; // approach into the handle
        let y = z.cross(&bar).normalize(); // close across the bar
        let x = y.cross(&z);
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_basis_unchecked(&[x, y, z]));
        for roll in [0.0, std::f64::consts::PI] {
            let r = rot * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), roll);
            grasps.push(Grasp { link: handle.to_string(), tcp_in_handle: Isometry3::from_parts(c.coords.into(), r) });
        }
    }
    if grasps.is_empty() {
        return Err(GraspError::NoApproach(handle.into()));
    }
    Ok(grasps)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kinematics::testing::shared;

    #[test]
    fn ray_triangle_hits_inside_only() {
        let (a, b, c) = (Point3::new(0.0, 0.0, 1.0), Point3::new(1.0, 0.0, 1.0), Point3::new(0.0, 1.0, 1.0));
        assert!((ray_triangle(&Point3::new(0.2, 0.2, 0.0), &Vector3::z(), &a, &b, &c).unwrap() - 1.0).abs() < 1e-12);
        assert!(ray_triangle(&Point3::new(0.8, 0.8, 0.0), &Vector3::z(), &a, &b, &c).is_none());
        assert!(ray_triangle(&Point3::new(0.2, 0.2, 2.0), &Vector3::z(), &a, &b, &c).is_none());
    }

    #[test]
    fn grasp_files_filter_by_link_and_state() {
        let m = Model::from_urdf_file(&shared("objects/sektion_cabinet/sektion_cabinet.urdf")).unwrap();
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("g.toml");
        std::fs::write(&f, "format = 1\n[[grasp]]\nlink = \"door_right_nob_link\"\nxyz = [0.0, 0.0, 0.0]\n[grasp.states]\ndoor_right_joint = [0.0, 0.5]\n[[grasp]]\nlink = \"door_right_nob_link\"\nxyz = [0.01, 0.0, 0.0]\n").unwrap();
        let gf = GraspFile::load(&f).unwrap();
        let mut q = vec![0.0; m.dof()];
        assert_eq!(gf.at(&m, "door_right_nob_link", &q).unwrap().len(), 2);
        let ji = m.joint("door_right_joint").unwrap();
        let crate::model::kinematics::Source::Active(qi) = m.joints[ji].source else { panic!() };
        q[qi] = 1.0;
        assert_eq!(gf.at(&m, "door_right_nob_link", &q).unwrap().len(), 1, "the first grasp holds only up to 0.5 rad");
        assert!(
            gf.at(&m, "drawer_handle_top", &q).unwrap_err().to_string().contains("no grasp of `drawer_handle_top`")
        );
        std::fs::write(&f, "format = 1\n[[grasp]]\nlink = \"nope\"\nxyz = [0.0, 0.0, 0.0]\n").unwrap();
        let e = GraspFile::load(&f).unwrap().at(&m, "door_right_nob_link", &q).unwrap_err().to_string();
        assert!(e.contains("g.toml") && e.contains("no link `nope`"), "{e}");
    }

    #[test]
    fn grasps_depend_on_the_object_state() {
        // In a stack of six shallow drawers, a closed drawer's handle has its neighbours'
        // handles about 12 cm above and below, in the approach corridors; pulled out, it is
        // free of them.
        let r = crate::world::procgen::Params {
            drawers: Some(6),
            height_m: Some(0.8),
            handle: Some(crate::world::procgen::HandleKind::Bar),
            ..Default::default()
        }
        .resolve(crate::world::procgen::Family::DrawerUnit, 1)
        .unwrap();
        let d = tempfile::tempdir().unwrap();
        crate::world::procgen::generate("drawers", &r).files().write_to(d.path()).unwrap();
        let m = Model::from_urdf_file(&d.path().join("object.urdf")).unwrap();
        let mut q = vec![0.0; m.dof()];
        let closed = handle_grasps(&m, "drawer_2_handle_link", &q).unwrap();
        let ji = m.joint("drawer_2_joint").unwrap();
        let crate::model::kinematics::Source::Active(qi) = m.joints[ji].source else { panic!() };
        q[qi] = m.joints[ji].upper;
        let open = handle_grasps(&m, "drawer_2_handle_link", &q).unwrap();
        assert!(
            open.len() > closed.len(),
            "an open drawer affords more grasps: {} open vs {} closed",
            open.len(),
            closed.len()
        );
    }

    #[test]
    fn cabinet_handles_get_outward_grasps() {
        let m = Model::from_urdf_file(&shared("objects/sektion_cabinet/sektion_cabinet.urdf")).unwrap();
        let q = vec![0.0; m.dof()];
        let poses = m.fk(&q).unwrap();
        let carcass = poses[m.link("sektion").unwrap()].translation.vector;
        for handle in ["door_right_nob_link", "door_left_nob_link", "drawer_handle_top", "drawer_handle_bottom"] {
            let gs = handle_grasps(&m, handle, &q).unwrap();
            assert!(
                !gs.is_empty() && gs.len() < 2 * DIRECTIONS,
                "{handle}: {} grasps (some directions must be blocked by the cabinet)",
                gs.len()
            );
            let hp = poses[m.link(handle).unwrap()];
            for g in &gs {
                let tcp = hp * g.tcp_in_handle;
                let approach = tcp.rotation * Vector3::z();
                // The hand comes from outside: its approach points back towards the carcass.
                let to_body = (carcass - tcp.translation.vector).normalize();
                assert!(approach.dot(&to_body) > -0.2, "{handle}: approach {approach} vs body {to_body}");
            }
        }
    }
}
