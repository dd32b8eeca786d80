//! Articulated objects: uniform scaling with merged per-link meshes (paper Algorithm 1, lines
//! 3-14), written as a self-contained URDF.
//!
//! Scaling by `s` merges each link's visual geometries into one mesh and its collision
//! geometries into another (URDF primitives are tessellated), scales the vertices by `s`,
//! multiplies every joint origin's translation by `s` and every prismatic joint's limits and
//! velocity by `s`. Rotations, revolute limits and the tree are unchanged. Grasp poses given in
//! the object's frame scale the same way ([`scale_pose`]).
//!
//! Output files: `object.urdf`, `meshes/<nnn>_<link>.visual.obj|.mtl`,
//! `meshes/<nnn>_<link>.collision.obj|.mtl` (`nnn` = link index, so names never clash).

use crate::base::files::Files;
use crate::model::kinematics::{Geometry, JointKind, KinematicsError, Model, Shape};
use crate::model::mesh::{DEFAULT_RGBA, MeshError, TriMesh};
use nalgebra::{Isometry3, Vector3};
use std::path::{Path, PathBuf};

/// Segments used to tessellate cylinders and spheres.
pub(crate) const PRIMITIVE_SEGMENTS: u32 = 24;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ObjectError {
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    #[error("link `{link}`: {source}")]
    Mesh { link: String, source: MeshError },
    #[error("scale must be a finite number > 0, found {0}")]
    Scale(f64),
}

/// A scaled object: the model (meshes referenced by relative paths) and one merged mesh per link.
#[derive(Clone, Debug)]
pub struct Scaled {
    pub(crate) model: Model,
    /// Merged visual and collision meshes per link (`None` where the link has none).
    pub(crate) meshes: Vec<(Option<TriMesh>, Option<TriMesh>)>,
}

/// The mesh of one URDF geometry, in its link's frame.
pub fn geometry_mesh(g: &Geometry) -> Result<TriMesh, MeshError> {
    let rgba = g.rgba.map(|c| c.map(|x| x as f32));
    let mut m = match &g.shape {
        Shape::Box { size } => TriMesh::cuboid(*size, rgba.unwrap_or(DEFAULT_RGBA)),
        Shape::Cylinder { radius, length } => {
            TriMesh::cylinder(*radius, *length, PRIMITIVE_SEGMENTS, rgba.unwrap_or(DEFAULT_RGBA))
        }
        Shape::Sphere { radius } => TriMesh::sphere(*radius, PRIMITIVE_SEGMENTS, rgba.unwrap_or(DEFAULT_RGBA)),
        Shape::Capsule { radius, length } => {
            let mut c = TriMesh::cylinder(*radius, *length, PRIMITIVE_SEGMENTS, rgba.unwrap_or(DEFAULT_RGBA));
            for z in [-length / 2.0, length / 2.0] {
                let mut s = TriMesh::sphere(*radius, PRIMITIVE_SEGMENTS, rgba.unwrap_or(DEFAULT_RGBA));
                s.transform(&Isometry3::translation(0.0, 0.0, z));
                c.append(&s);
            }
            c
        }
        Shape::Mesh { path, scale } => {
            let mut m = TriMesh::load(path, *scale)?;
            if let Some(c) = rgba {
                // A URDF material overrides the mesh's own colours.
                m.materials = vec![c];
                m.material.iter_mut().for_each(|x| *x = 0);
            }
            m
        }
    };
    m.transform(&g.origin);
    Ok(m)
}

/// Merges a list of geometries into one mesh (`None` when the list is empty).
pub fn merge(link: &str, geoms: &[Geometry]) -> Result<Option<TriMesh>, ObjectError> {
    let mut out: Option<TriMesh> = None;
    for g in geoms {
        let m = geometry_mesh(g).map_err(|e| ObjectError::Mesh { link: link.to_string(), source: e })?;
        match &mut out {
            None => out = Some(m),
            Some(o) => o.append(&m),
        }
    }
    Ok(out)
}

fn file_stem(i: usize, link: &str) -> String {
    let clean: String =
        link.chars().map(|c| if c.is_ascii_alphanumeric() || "_-.".contains(c) { c } else { '_' }).collect();
    format!("{i:03}_{clean}")
}

/// Scales `m` by `s` (see the module doc).
pub fn scale(m: &Model, s: f64) -> Result<Scaled, ObjectError> {
    if !(s.is_finite() && s > 0.0) {
        return Err(ObjectError::Scale(s));
    }
    let mut model = m.clone();
    let mut meshes = Vec::with_capacity(m.links.len());
    for (i, l) in m.links.iter().enumerate() {
        let mut vis = merge(&l.name, &l.visuals)?;
        let mut col = merge(&l.name, &l.collisions)?;
        for x in [&mut vis, &mut col].into_iter().flatten() {
            x.scale(s);
        }
        let stem = file_stem(i, &l.name);
        let rgba = l.visuals.iter().find_map(|g| g.rgba);
        let geom = |kind: &str| Geometry {
            origin: Isometry3::identity(),
            shape: Shape::Mesh {
                path: PathBuf::from(format!("meshes/{stem}.{kind}.obj")),
                scale: Vector3::repeat(1.0),
            },
            rgba: None,
        };
        model.links[i].visuals = vis.as_ref().map(|_| Geometry { rgba, ..geom("visual") }).into_iter().collect();
        model.links[i].collisions = col.as_ref().map(|_| geom("collision")).into_iter().collect();
        meshes.push((vis, col));
    }
    for j in &mut model.joints {
        j.origin.translation.vector *= s;
        if j.kind == JointKind::Prismatic {
            j.lower *= s;
            j.upper *= s;
            j.velocity *= s;
        }
    }
    Ok(Scaled { model, meshes })
}

/// The files of an object folder: what `generate_object` and `scale_object` write and every
/// stage that reads an object finds.
pub(crate) mod files {
    /// The object's URDF; its meshes are under `meshes/`.
    pub(crate) const URDF: &str = "object.urdf";
    /// A generated object's record: generator, resolved parameters, handles and their joints.
    pub(crate) const RECORD: &str = "object.json";
    /// A rigid object's grasps: TCP poses `[x, y, z, qw, qx, qy, qz]` in its frame.
    pub(crate) const GRASPS: &str = "grasps.json";
    /// A rigid object's stable resting poses.
    pub(crate) const STABLE: &str = "stable.json";
    /// Provenance of generated content.
    pub(crate) const SOURCE: &str = "SOURCE.txt";
}

impl Scaled {
    /// `object.urdf` and its meshes.
    pub fn files(&self) -> Files {
        let mut out = Files::new();
        out.put(files::URDF, self.model.to_urdf(&|p: &Path| p.display().to_string()));
        for (i, (vis, col)) in self.meshes.iter().enumerate() {
            let stem = file_stem(i, &self.model.links[i].name);
            for (kind, mesh) in [("visual", vis), ("collision", col)] {
                if let Some(mesh) = mesh {
                    put_mesh(&mut out, &format!("{stem}.{kind}"), mesh);
                }
            }
        }
        out
    }
}

/// Adds `mesh` as `meshes/<stem>.obj` with its materials in `meshes/<stem>.mtl`: the one OBJ
/// writer of every object and kitchen.
pub(crate) fn put_mesh(out: &mut Files, stem: &str, mesh: &TriMesh) {
    let (obj, mtl) = mesh.write_obj(&format!("{stem}.mtl"));
    out.put(format!("meshes/{stem}.obj"), obj);
    out.put(format!("meshes/{stem}.mtl"), mtl);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kinematics::testing::{random_q, shared};

    #[test]
    fn scaling_scales_translations_and_keeps_rotations() {
        for f in ["objects/sektion_cabinet/sektion_cabinet.urdf", "objects/calvin_table_A/calvin_table_A.urdf"] {
            let m = Model::from_urdf_file(&shared(f)).unwrap();
            for s in [0.5, 0.8, 1.3] {
                let sc = scale(&m, s).unwrap();
                let mut seed = 4;
                for _ in 0..20 {
                    let q = random_q(&m, &mut seed);
                    // Prismatic states are lengths: they scale too.
                    let qs: Vec<f64> = m
                        .active
                        .iter()
                        .zip(&q)
                        .map(|(&j, v)| if m.joints[j].kind == JointKind::Prismatic { v * s } else { *v })
                        .collect();
                    let (a, b) = (m.fk(&q).unwrap(), sc.model.fk(&qs).unwrap());
                    for (x, y) in a.iter().zip(&b) {
                        assert!((x.translation.vector * s - y.translation.vector).norm() < 1e-12, "{f}");
                        assert!(x.rotation.angle_to(&y.rotation) < 1e-12, "{f}");
                    }
                }
                for (l, (_, scaled_collision)) in m.links.iter().zip(&sc.meshes) {
                    if let (Some(o), Some(sm)) = (merge(&l.name, &l.collisions).unwrap(), scaled_collision) {
                        let (lo, hi) = o.bounds().unwrap();
                        let (slo, shi) = sm.bounds().unwrap();
                        assert!(((hi - lo) * s - (shi - slo)).norm() < 1e-9, "{f} {}", l.name);
                    }
                }
            }
        }
    }

    #[test]
    fn a_scaled_object_writes_a_urdf_that_loads_with_its_meshes() {
        let m = Model::from_urdf_file(&shared("objects/sektion_cabinet/sektion_cabinet.urdf")).unwrap();
        let d = tempfile::tempdir().unwrap();
        let sc = scale(&m, 0.9).unwrap();
        sc.files().write_to(d.path()).unwrap();
        let back = Model::from_urdf_file(&d.path().join("object.urdf")).unwrap();
        assert_eq!(back.active_names(), m.active_names());
        assert!(back.links.iter().all(|l| l.collisions.len() <= 1 && l.visuals.len() <= 1));
        let door = back.link("door_right_link").unwrap();
        let Shape::Mesh { path, .. } = &back.links[door].collisions[0].shape else { panic!() };
        let mesh = TriMesh::load(path, Vector3::repeat(1.0)).unwrap();
        assert!(mesh.area() > 0.0);
        // Writing twice gives identical bytes.
        assert_eq!(sc.files(), sc.files());
        assert!(matches!(scale(&m, 0.0), Err(ObjectError::Scale(_))));
    }
}
