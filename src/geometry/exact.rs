//! Exact collision geometry: solids built from URDF collision elements and meshes (parry3d,
//! f32), and the signed clearance between two of them. What certifies a trajectory
//! (`crate::planning::certify`) and a grasp (`stages::akr`), where the planner's spheres
//! ([`crate::geometry::collision`]) are only an approximation.
//!
//! A [`Solid`] is one convex piece or one concave closed shell, in a frame of its own (a link's,
//! or the world for an obstacle):
//! - URDF boxes, spheres, cylinders and capsules are parry's primitives, exactly;
//! - a mesh is split into its closed shells; a shell whose every triangle lies within
//!   [`HULL_TOLERANCE_M`] of its convex hull's boundary (checked at each triangle's corners, edge
//!   midpoints and centroid) *is* that hull, a convex polyhedron; any other stays concave, a
//!   parry trimesh with pseudo-normals, so a point in its notch is outside it (a hull would
//!   falsely reject it) and a point in its body inside.
//!
//! [`clearance`]: the distance between two solids when apart; when they touch or overlap, minus
//! the penetration depth (parry's contact); when a concave shell's surface is apart from the
//! other solid but holds it, minus that distance (the depth is at least that). Units: metres.
//! Precision: parry works in f32, so about a micrometre at the scale of a room; a clearance
//! within [`TOUCH_M`] of zero is contact, not penetration.

use crate::model::kinematics::{Geometry, Shape as UrdfShape};
use crate::model::mesh::{MeshError, TriMesh};
use nalgebra::{Isometry3, Point3, UnitQuaternion, Vector3};
use parry3d::math::{Pose, Rot3, Vec3};
use parry3d::shape::{
    Ball, Capsule, ConvexPolyhedron, Cuboid, Cylinder, Shape, SharedShape, TriMesh as ParryMesh, TriMeshFlags,
};
use std::sync::Arc;

/// Largest distance (m) of a mesh shell from its convex hull for the shell to be taken as
/// convex.
pub const HULL_TOLERANCE_M: f64 = 1e-3;
/// Clearances within this of zero (m, above f32's precision over a room) are contact: a
/// resting object touching its support, a hand at a handle.
pub const TOUCH_M: f64 = 1e-5;

/// One convex piece or one closed concave shell (see the module doc).
#[derive(Clone)]
pub struct Solid {
    shape: SharedShape,
    /// The shape's pose in the solid's frame.
    local: Isometry3<f64>,
    /// A point on the shape's surface, in the shape's frame: when two surfaces are apart, one
    /// solid holds the other exactly when it holds this point of it.
    surface: Vec3,
    /// A closed shell kept concave: parry's distance sees only its surface, so what it holds is
    /// found by a containment test. (An open concave shell is only a surface.)
    concave: bool,
    /// Largest distance of the solid from its frame's origin, m (a bound on how far its points
    /// move when the frame turns).
    pub(crate) reach_m: f64,
    /// For a concave shell, its hull (the floor test); for a convex solid, none.
    hull: Option<Arc<ConvexPolyhedron>>,
}

impl std::fmt::Debug for Solid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Solid")
            .field("shape", &self.shape.shape_type())
            .field("concave", &self.concave)
            .field("reach_m", &self.reach_m)
            .finish()
    }
}

fn v32(v: &Vector3<f64>) -> Vec3 {
    Vec3::new(v.x as f32, v.y as f32, v.z as f32)
}

fn pose32(p: &Isometry3<f64>) -> Pose {
    let q = p.rotation.quaternion();
    Pose::from_parts(v32(&p.translation.vector), Rot3::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32))
}

impl Solid {
    fn primitive(shape: SharedShape, local: Isometry3<f64>, surface: Vec3) -> Solid {
        let aabb = shape.compute_local_aabb();
        let corners = (0..8).map(|i| {
            let c = |bit: usize, lo: f32, hi: f32| f64::from(if i >> bit & 1 == 0 { lo } else { hi });
            Point3::new(c(0, aabb.mins.x, aabb.maxs.x), c(1, aabb.mins.y, aabb.maxs.y), c(2, aabb.mins.z, aabb.maxs.z))
        });
        let reach_m = corners.map(|p| (local * p).coords.norm()).fold(0.0, f64::max);
        Solid { shape, local, surface, concave: false, reach_m, hull: None }
    }

    /// A convex shape holding the solid, in the shape's frame: its hull, or the shape itself.
    fn convex_bound(&self) -> &dyn Shape {
        match &self.hull {
            Some(h) => &**h,
            None => &*self.shape,
        }
    }

    /// Whether this is a closed shell kept concave (holding what is inside it).
    pub fn is_concave(&self) -> bool {
        self.concave
    }

    /// The solid's axis-aligned bounds when its frame is at `at` (world), as `(lo, hi)`.
    pub fn bounds(&self, at: &Isometry3<f64>) -> ([f32; 3], [f32; 3]) {
        let a = self.shape.compute_aabb(&pose32(&(at * self.local)));
        (a.mins.to_array(), a.maxs.to_array())
    }

    /// Height of the solid's lowest point above the plane z = 0 with its frame at `at` (m).
    pub(crate) fn floor_clearance(&self, at: &Isometry3<f64>) -> f64 {
        let p = pose32(&(at * self.local));
        let down = Vec3::new(0.0, 0.0, -1.0);
        let lowest = match (&self.hull, self.shape.as_support_map()) {
            (Some(h), _) => parry3d::shape::SupportMap::support_point_toward(&**h, &p, down),
            (None, Some(s)) => s.support_point_toward(&p, down),
            (None, None) => return f64::from(self.shape.compute_aabb(&p).mins.z),
        };
        f64::from(lowest.z)
    }
}

/// Signed clearance (m) between solid `a` with its frame at `pa` and `b` at `pb` (see the
/// module doc): positive apart, negative overlapping.
pub fn clearance(a: &Solid, pa: &Isometry3<f64>, b: &Solid, pb: &Isometry3<f64>) -> f64 {
    clearance_placed(a, &pose32(&(pa * a.local)), b, &pose32(&(pb * b.local)))
}

/// [`clearance`] of the shapes placed at world poses `wa` and `wb`.
fn clearance_placed(a: &Solid, wa: &Pose, b: &Solid, wb: &Pose) -> f64 {
    let d = parry3d::query::distance(wa, &*a.shape, wb, &*b.shape).map(|d| d.distance).unwrap_or(0.0);
    if d > 0.0 {
        // Apart surfaces; a concave shell may still hold the other solid whole.
        let inside = (b.concave && b.shape.contains_point(wb, *wa * a.surface))
            || (a.concave && a.shape.contains_point(wa, *wb * b.surface));
        return if inside { -f64::from(d) } else { f64::from(d) };
    }
    match parry3d::query::contact(wa, &*a.shape, wb, &*b.shape, 0.0) {
        Ok(Some(c)) => f64::from(c.dist.min(0.0)),
        _ => 0.0,
    }
}

/// [`clearance`] where it is under `floor`; otherwise some lower bound on it that is at least
/// `floor`. A concave shell's hull bounds it from below (a solid outside the hull is outside
/// the shell, and at least as far from it), so a pair whose hulls are `floor` apart is not
/// measured against the shell's triangles.
pub fn clearance_under(a: &Solid, pa: &Isometry3<f64>, b: &Solid, pb: &Isometry3<f64>, floor: f64) -> f64 {
    let (wa, wb) = (pose32(&(pa * a.local)), pose32(&(pb * b.local)));
    if a.hull.is_some() || b.hull.is_some() {
        let (ha, hb): (&dyn Shape, &dyn Shape) = (a.convex_bound(), b.convex_bound());
        if let Ok(d) = parry3d::query::distance(&wa, ha, &wb, hb).map(|d| f64::from(d.distance))
            && d >= floor
        {
            return d;
        }
    }
    clearance_placed(a, &wa, b, &wb)
}

/// Errors building solids.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExactError {
    #[error(transparent)]
    Mesh(#[from] MeshError),
    #[error("{what}: parry refuses the mesh: {message}")]
    Mesh3d { what: String, message: String },
    #[error("{0}")]
    Kinematics(#[from] crate::model::kinematics::KinematicsError),
}

/// The solids of a link's collision elements, in the link's frame. `what` names the link in
/// errors.
pub fn link_solids(what: &str, geoms: &[Geometry]) -> Result<Vec<Solid>, ExactError> {
    let mut out = Vec::new();
    for g in geoms {
        let o = g.origin;
        match &g.shape {
            UrdfShape::Box { size } => {
                let h = v32(&(size / 2.0));
                out.push(Solid::primitive(SharedShape::new(Cuboid::new(h)), o, h));
            }
            UrdfShape::Sphere { radius } => {
                let r = *radius as f32;
                out.push(Solid::primitive(SharedShape::new(Ball::new(r)), o, Vec3::new(r, 0.0, 0.0)));
            }
            UrdfShape::Cylinder { radius, length } => {
                // parry's cylinder stands on y, URDF's on z.
                let (r, h) = (*radius as f32, (*length / 2.0) as f32);
                let up = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
                let local = o * Isometry3::from_parts(Default::default(), up);
                out.push(Solid::primitive(SharedShape::new(Cylinder::new(h, r)), local, Vec3::new(r, h, 0.0)));
            }
            UrdfShape::Capsule { radius, length } => {
                let (r, h) = (*radius as f32, (*length / 2.0) as f32);
                let s = SharedShape::new(Capsule::new_z(h, r));
                out.push(Solid::primitive(s, o, Vec3::new(0.0, 0.0, h + r)));
            }
            UrdfShape::Mesh { .. } => {
                let m = crate::model::object::geometry_mesh(g)?;
                out.extend(mesh_solids(what, &m)?);
            }
        }
    }
    Ok(out)
}

/// The solids of a mesh (its frame's), one per closed shell (see the module doc).
pub fn mesh_solids(what: &str, mesh: &TriMesh) -> Result<Vec<Solid>, ExactError> {
    mesh.shells().iter().filter(|s| !s.triangles.is_empty()).map(|s| shell_solid(what, s)).collect()
}

fn shell_solid(what: &str, shell: &TriMesh) -> Result<Solid, ExactError> {
    let closed = is_closed(shell);
    let mut triangles = shell.triangles.clone();
    // A closed shell wound inside out (negative volume) is turned the right way out, so that
    // its pseudo-normals point outwards.
    let volume: f64 = triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| shell.vertices[i as usize].coords);
            a.dot(&b.cross(&c)) / 6.0
        })
        .sum();
    if closed && volume < 0.0 {
        triangles.iter_mut().for_each(|t| t.swap(1, 2));
    }
    let points: Vec<Vec3> = shell.vertices.iter().map(|p| v32(&p.coords)).collect();
    let hull = ConvexPolyhedron::from_convex_hull(&points);
    let reach_m = shell.vertices.iter().map(|p| p.coords.norm()).fold(0.0, f64::max);
    let surface = points[triangles[0][0] as usize];
    if let Some(h) = &hull
        && within_hull(shell, h)
    {
        let shape = SharedShape::new(h.clone());
        return Ok(Solid { shape, local: Isometry3::identity(), surface, concave: false, reach_m, hull: None });
    }
    // Concave: a closed shell holds what is inside it (pseudo-normals); an open one (a flat
    // patch, a surface with holes) is only its surface.
    let mut flags = TriMeshFlags::MERGE_DUPLICATE_VERTICES
        | TriMeshFlags::DELETE_DEGENERATE_TRIANGLES
        | TriMeshFlags::DELETE_DUPLICATE_TRIANGLES;
    if closed {
        flags |= TriMeshFlags::ORIENTED;
    }
    let mesh = ParryMesh::with_flags(points, triangles, flags)
        .map_err(|e| ExactError::Mesh3d { what: what.to_string(), message: e.to_string() })?;
    Ok(Solid {
        shape: SharedShape::new(mesh),
        local: Isometry3::identity(),
        surface,
        concave: closed,
        reach_m,
        hull: hull.map(Arc::new),
    })
}

/// Whether every edge of `shell` (vertices merged at a micrometre) has exactly two triangles.
fn is_closed(shell: &TriMesh) -> bool {
    let key = |i: u32| {
        let p = shell.vertices[i as usize];
        [p.x, p.y, p.z].map(|x| (x * 1e6).round() as i64)
    };
    let mut edges: std::collections::HashMap<([i64; 3], [i64; 3]), u32> = std::collections::HashMap::new();
    for t in &shell.triangles {
        for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            let (ka, kb) = (key(a), key(b));
            *edges.entry(if ka < kb { (ka, kb) } else { (kb, ka) }).or_default() += 1;
        }
    }
    edges.values().all(|&n| n == 2)
}

/// Whether every triangle of `shell` lies on the boundary of its hull `h` within
/// [`HULL_TOLERANCE_M`] (corners, edge midpoints and centroid), so that the hull and the shell
/// are the same solid within it.
fn within_hull(shell: &TriMesh, h: &ConvexPolyhedron) -> bool {
    let (hv, ht) = h.to_trimesh();
    // The hull's face planes, outward: a point inside is `min(offset - n . p)` from the boundary.
    let planes: Vec<(Vector3<f64>, f64)> = ht
        .iter()
        .filter_map(|t| {
            let p = |i: u32| Vector3::new(hv[i as usize].x, hv[i as usize].y, hv[i as usize].z).cast::<f64>();
            let (a, b, c) = (p(t[0]), p(t[1]), p(t[2]));
            let n = (b - a).cross(&(c - a));
            (n.norm() > 1e-12).then(|| {
                let n = n.normalize();
                (n, n.dot(&a))
            })
        })
        .collect();
    let depth = |q: &Vector3<f64>| planes.iter().map(|(n, o)| o - n.dot(q)).fold(f64::INFINITY, f64::min);
    shell.triangles.iter().all(|t| {
        let [a, b, c] = t.map(|i| shell.vertices[i as usize].coords);
        [a, b, c, (a + b) / 2.0, (b + c) / 2.0, (c + a) / 2.0, (a + b + c) / 3.0]
            .iter()
            .all(|q| depth(q).abs() <= HULL_TOLERANCE_M)
    })
}

/// A parallel gripper's exact geometry: the solids of every link rigid with its TCP (the hand
/// and the fingers at their fixed opening), in the TCP's frame, by link name.
pub(crate) struct Gripper {
    solids: Vec<(String, Solid, Isometry3<f64>)>,
}

/// Where a gripper enters an object: its link, the object's link, how deep (m).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct GripperContact {
    pub(crate) gripper_link: String,
    pub(crate) object_link: String,
    pub(crate) depth_m: f64,
}

impl Gripper {
    /// The gripper of `robot` (every joint but the planned ones fixed) with TCP link `tcp`,
    /// leaving out the links in `skip`.
    pub(crate) fn of(
        robot: &crate::model::kinematics::Model,
        tcp: &str,
        skip: &[String],
    ) -> Result<Gripper, ExactError> {
        let t = robot.link(tcp)?;
        let poses = robot.fk_unchecked(&robot.neutral());
        let rigid = robot.movable_above(t);
        let mut solids = Vec::new();
        for (l, link) in robot.links.iter().enumerate() {
            if skip.contains(&link.name) || robot.movable_above(l) != rigid {
                continue;
            }
            let in_tcp = poses[t].inverse() * poses[l];
            for s in link_solids(&link.name, &link.collisions)? {
                solids.push((link.name.clone(), s, in_tcp));
            }
        }
        Ok(Gripper { solids })
    }

    /// How far the gripper reaches ahead of its TCP along the approach axis (+z), metres: its
    /// fingertips (0 when nothing is ahead).
    pub(crate) fn reach_ahead_m(&self) -> f64 {
        self.solids.iter().map(|(_, s, in_tcp)| f64::from(s.bounds(in_tcp).1[2])).fold(0.0, f64::max)
    }

    /// The height of the gripper's lowest point with its TCP at `tcp` (in a frame whose z is
    /// up), and the link it belongs to.
    pub(crate) fn lowest(&self, tcp: &Isometry3<f64>) -> Option<(f64, &str)> {
        self.solids
            .iter()
            .map(|(name, s, in_tcp)| (s.floor_clearance(&(tcp * in_tcp)), name.as_str()))
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }

    /// The deepest penetration of the gripper with its TCP at `tcp` into `links` (name, solids
    /// in the link's frame, the link's pose; the frame `tcp` is in), or none when every pair
    /// clears by at least `-TOUCH_M`.
    pub(crate) fn deepest(
        &self,
        tcp: &Isometry3<f64>,
        links: &[(String, Vec<Solid>, Isometry3<f64>)],
    ) -> Option<GripperContact> {
        let mut worst: Option<GripperContact> = None;
        for (gname, gs, in_tcp) in &self.solids {
            let at = tcp * in_tcp;
            for (oname, os, pose) in links {
                for o in os {
                    let c = clearance(gs, &at, o, pose);
                    if c < -TOUCH_M && worst.as_ref().is_none_or(|w| -c > w.depth_m) {
                        worst = Some(GripperContact {
                            gripper_link: gname.clone(),
                            object_link: oname.clone(),
                            depth_m: -c,
                        });
                    }
                }
            }
        }
        worst
    }
}

/// The gap (m) between two axis-aligned boxes, 0 when they overlap: a lower bound on the
/// clearance of what they bound.
pub(crate) fn bounds_gap(a: &([f32; 3], [f32; 3]), b: &([f32; 3], [f32; 3])) -> f64 {
    let mut s = 0.0f64;
    for k in 0..3 {
        let g = f64::from((a.0[k] - b.1[k]).max(b.0[k] - a.1[k]).max(0.0));
        s += g * g;
    }
    s.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::mesh::DEFAULT_RGBA;

    fn cuboid(size: [f64; 3], at: [f64; 3]) -> TriMesh {
        let mut m = TriMesh::cuboid(Vector3::from(size), DEFAULT_RGBA);
        m.transform(&Isometry3::translation(at[0], at[1], at[2]));
        m
    }

    /// An L-shaped counter as one closed shell: a 1 x 1 x 1 m block with the quarter x > 0.5,
    /// y > 0.5 cut away (the notch), outward-wound.
    fn l_shape() -> TriMesh {
        // The L's outline in (x, y), counter-clockwise seen from +z, extruded from z = 0 to 1.
        let outline = [[0.0, 0.0], [1.0, 0.0], [1.0, 0.5], [0.5, 0.5], [0.5, 1.0], [0.0, 1.0]];
        let mut m = TriMesh { materials: vec![DEFAULT_RGBA], ..TriMesh::default() };
        for z in [0.0, 1.0] {
            for p in outline {
                m.vertices.push(Point3::new(p[0], p[1], z));
            }
        }
        // Caps: fans from vertex 0, which sees the whole L.
        for t in [[0u32, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 5]] {
            m.triangles.push([t[0], t[2], t[1]]);
            m.triangles.push([t[0] + 6, t[1] + 6, t[2] + 6]);
        }
        for i in 0..6u32 {
            let j = (i + 1) % 6;
            m.triangles.push([i, j, j + 6]);
            m.triangles.push([i, j + 6, i + 6]);
        }
        m.material = vec![0; m.triangles.len()];
        m
    }

    fn ball(r: f64) -> Solid {
        link_solids(
            "ball",
            &[Geometry { origin: Isometry3::identity(), shape: UrdfShape::Sphere { radius: r }, rgba: None }],
        )
        .unwrap()
        .remove(0)
    }

    #[test]
    fn boxes_are_convex_and_their_clearance_is_the_gap_or_the_depth() {
        let a = mesh_solids("a", &cuboid([1.0, 1.0, 1.0], [0.0; 3])).unwrap().remove(0);
        assert!(!a.is_concave());
        let b = ball(0.1);
        let at = |x: f64| Isometry3::translation(x, 0.0, 0.0);
        let id = Isometry3::identity();
        assert!((clearance(&a, &id, &b, &at(0.8)) - 0.2).abs() < 1e-5);
        assert!((clearance(&a, &id, &b, &at(0.55)) + 0.05).abs() < 1e-5, "{}", clearance(&a, &id, &b, &at(0.55)));
        // Deep inside a convex solid: still negative.
        assert!(clearance(&a, &id, &b, &at(0.0)) < -0.3);
    }

    #[test]
    fn a_concave_counter_keeps_its_notch_free_and_its_body_solid() {
        let l = mesh_solids("counter", &l_shape()).unwrap();
        assert_eq!(l.len(), 1);
        assert!(l[0].is_concave(), "the L is not its hull");
        let b = ball(0.1);
        let id = Isometry3::identity();
        // In the notch, 0.15 m from both inner faces: clear (its hull would hold it).
        let notch = Isometry3::translation(0.75, 0.75, 0.5);
        let c = clearance(&l[0], &id, &b, &notch);
        assert!((c - 0.15).abs() < 1e-4, "{c}");
        // In the body, away from every face: inside the concave shell, negative.
        let body = Isometry3::translation(0.25, 0.25, 0.5);
        assert!(clearance(&l[0], &id, &b, &body) < 0.0);
        // Across the inner face: overlapping.
        assert!(clearance(&l[0], &id, &b, &Isometry3::translation(0.75, 0.55, 0.5)) < -0.04);
    }

    #[test]
    fn clearance_under_is_exact_below_its_floor_and_a_true_bound_above_it() {
        let l = mesh_solids("counter", &l_shape()).unwrap().remove(0);
        let (b, id) = (ball(0.1), Isometry3::identity());
        // Far outside the hull: a bound at least the floor, at most the exact clearance.
        let far = Isometry3::translation(2.5, 0.5, 0.5);
        let (exact, bound) = (clearance(&l, &id, &b, &far), clearance_under(&l, &id, &b, &far, 0.5));
        assert!(bound >= 0.5 && bound <= exact + 1e-6, "{bound} {exact}");
        // In the notch the hull holds the ball: measured exactly, whatever the floor.
        let notch = Isometry3::translation(0.75, 0.75, 0.5);
        assert_eq!(clearance_under(&l, &id, &b, &notch, 0.01), clearance(&l, &id, &b, &notch));
        // In the body: the negative clearance, exactly.
        let body = Isometry3::translation(0.25, 0.25, 0.5);
        assert_eq!(clearance_under(&l, &id, &b, &body, 0.01), clearance(&l, &id, &b, &body));
        // Under the floor: exact.
        assert_eq!(clearance_under(&l, &id, &b, &far, 10.0), exact);
    }

    #[test]
    fn a_cylinder_stands_on_the_urdf_z_axis_and_the_floor_sees_its_lowest_point() {
        let g = Geometry {
            origin: Isometry3::translation(0.0, 0.0, 0.5),
            shape: UrdfShape::Cylinder { radius: 0.1, length: 0.4 },
            rgba: None,
        };
        let s = link_solids("c", &[g]).unwrap().remove(0);
        assert!((s.floor_clearance(&Isometry3::identity()) - 0.3).abs() < 1e-6);
        let (lo, hi) = s.bounds(&Isometry3::identity());
        assert!((lo[2] - 0.3).abs() < 1e-6 && (hi[2] - 0.7).abs() < 1e-6 && (hi[0] - 0.1).abs() < 1e-6);
        let l = mesh_solids("counter", &l_shape()).unwrap().remove(0);
        assert!((l.floor_clearance(&Isometry3::translation(0.0, 0.0, 0.2)) - 0.2).abs() < 1e-6);
    }

    #[test]
    fn an_open_patch_is_a_surface_and_an_inside_out_shell_is_turned_right() {
        // A flat square (one open shell): nothing behind it is inside it.
        let mut patch = TriMesh { materials: vec![DEFAULT_RGBA], ..TriMesh::default() };
        patch.vertices =
            [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]].map(|p| Point3::new(p[0], p[1], 0.0)).to_vec();
        patch.triangles = vec![[0, 1, 2], [0, 2, 3]];
        patch.material = vec![0; 2];
        let s = mesh_solids("patch", &patch).unwrap().remove(0);
        let id = Isometry3::identity();
        for z in [-0.5, 0.5] {
            let c = clearance(&s, &id, &ball(0.1), &Isometry3::translation(0.5, 0.5, z));
            assert!((c - 0.4).abs() < 1e-5, "{z}: {c}");
        }
        // The L wound inside out still holds its body and not its notch.
        let mut l = l_shape();
        l.triangles.iter_mut().for_each(|t| t.swap(1, 2));
        let l = mesh_solids("l", &l).unwrap().remove(0);
        assert!(clearance(&l, &id, &ball(0.1), &Isometry3::translation(0.25, 0.25, 0.5)) < 0.0);
        assert!(clearance(&l, &id, &ball(0.1), &Isometry3::translation(0.75, 0.75, 0.5)) > 0.1);
    }

    #[test]
    fn bounds_gap_is_zero_on_overlap_and_the_corner_distance_apart() {
        let a = ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]);
        assert_eq!(bounds_gap(&a, &([0.5, 0.5, 0.5], [2.0, 2.0, 2.0])), 0.0);
        assert!((bounds_gap(&a, &([4.0, 5.0, 1.0], [5.0, 6.0, 2.0])) - 5.0).abs() < 1e-6);
    }
}
