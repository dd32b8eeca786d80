//! Scenes: solids (boxes and meshes) in the world frame plus the placements of the pipeline's
//! articulated objects, read from a scene TOML.
//!
//! Format 1 (paths relative to the file; metres, radians; z up):
//!
//! ```toml
//! format = 1
//! name = "kitchen"
//! [[box]]                      # a solid box
//! name = "counter"
//! centre = [0.0, 2.7, 0.45]
//! size = [1.2, 0.6, 0.9]
//! rpy = [0.0, 0.0, 0.0]        # optional
//! [[mesh]]                     # a closed mesh used as a solid
//! name = "fridge_body"
//! file = "meshes/fridge.obj"
//! xyz = [1.0, 0.0, 0.0]
//! rpy = [0.0, 0.0, 0.0]
//! scale = 1.0
//! [[object]]                   # where a pipeline object stands (its root link's pose)
//! name = "sektion"
//! xyz = [0.0, 2.70, 0.386]
//! rpy = [0.0, 0.0, -1.5708]
//! ```
//!
//! Each box or mesh is one solid (solids may overlap). Procedural kitchens write this format.

use crate::kinematics::pose_from_xyz_rpy;
use crate::mesh::{DEFAULT_RGBA, TriMesh};
use nalgebra::{Isometry3, Vector3};
use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SceneError {
    #[error("{}: cannot read: {source}", file.display())]
    Read { file: PathBuf, source: std::io::Error },
    #[error("{}: {message}", file.display())]
    Schema { file: PathBuf, message: String },
    #[error("{}: {source}", file.display())]
    Mesh { file: PathBuf, source: crate::mesh::MeshError },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    format: u32,
    name: String,
    #[serde(default, rename = "box")]
    boxes: Vec<RawBox>,
    #[serde(default, rename = "mesh")]
    meshes: Vec<RawMesh>,
    #[serde(default, rename = "object")]
    objects: Vec<RawObject>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBox {
    name: String,
    centre: [f64; 3],
    size: [f64; 3],
    #[serde(default)]
    rpy: [f64; 3],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMesh {
    name: String,
    file: String,
    #[serde(default)]
    xyz: [f64; 3],
    #[serde(default)]
    rpy: [f64; 3],
    #[serde(default = "one")]
    scale: f64,
}

fn one() -> f64 {
    1.0
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObject {
    name: String,
    xyz: [f64; 3],
    #[serde(default)]
    rpy: [f64; 3],
}

/// A solid of the scene, in the world frame.
#[derive(Clone, Debug)]
pub struct Solid {
    pub name: String,
    pub mesh: TriMesh,
}

/// A loaded scene.
#[derive(Clone, Debug)]
pub struct Scene {
    pub name: String,
    pub solids: Vec<Solid>,
    /// Placements of pipeline objects by name: the pose of the object's root link in the world.
    pub objects: Vec<(String, Isometry3<f64>)>,
}

impl Scene {
    pub fn load(file: &Path) -> Result<Scene, SceneError> {
        let text = std::fs::read_to_string(file).map_err(|e| SceneError::Read { file: file.into(), source: e })?;
        let schema = |message: String| SceneError::Schema { file: file.into(), message };
        let raw: Raw = toml::from_str(&text).map_err(|e| schema(e.to_string().trim().to_string()))?;
        if raw.format != 1 {
            return Err(schema(format!("format: expected 1, found {}", raw.format)));
        }
        let dir = file.parent().unwrap_or(Path::new("."));
        let finite = |what: &str, v: &[f64]| if v.iter().all(|x| x.is_finite()) { Ok(()) } else { Err(schema(format!("{what}: expected finite numbers"))) };
        let mut solids = Vec::new();
        for b in &raw.boxes {
            finite(&format!("box `{}`", b.name), &[b.centre, b.size, b.rpy].concat())?;
            if b.size.iter().any(|s| *s <= 0.0) {
                return Err(schema(format!("box `{}`: size must be positive", b.name)));
            }
            let mut m = TriMesh::cuboid(Vector3::from(b.size), DEFAULT_RGBA);
            m.transform(&pose_from_xyz_rpy(b.centre, b.rpy));
            solids.push(Solid { name: b.name.clone(), mesh: m });
        }
        for r in &raw.meshes {
            finite(&format!("mesh `{}`", r.name), &[r.xyz, r.rpy, [r.scale; 3]].concat())?;
            let path = dir.join(&r.file);
            let mut m = TriMesh::load(&path, Vector3::repeat(r.scale)).map_err(|e| SceneError::Mesh { file: file.into(), source: e })?;
            m.transform(&pose_from_xyz_rpy(r.xyz, r.rpy));
            solids.push(Solid { name: r.name.clone(), mesh: m });
        }
        let mut objects = Vec::new();
        for o in &raw.objects {
            finite(&format!("object `{}`", o.name), &[o.xyz, o.rpy].concat())?;
            objects.push((o.name.clone(), pose_from_xyz_rpy(o.xyz, o.rpy)));
        }
        Ok(Scene { name: raw.name, solids, objects })
    }

    /// The placement of pipeline object `name`.
    pub fn placement(&self, name: &str) -> Option<&Isometry3<f64>> {
        self.objects.iter().find(|(n, _)| n == name).map(|(_, p)| p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_demo_kitchens_load() {
        for f in ["demo_kitchen_open.toml", "demo_kitchen_tight.toml"] {
            let s = Scene::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenes").join(f)).unwrap();
            assert!(s.solids.len() >= 3);
            assert!(s.placement("sektion").is_some());
        }
    }

    #[test]
    fn bad_scenes_are_refused() {
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("s.toml");
        std::fs::write(&f, "format = 1\nname = \"s\"\n[[box]]\nname = \"b\"\ncentre = [0, 0, 0]\nsize = [1, -1, 1]\n").unwrap();
        assert!(Scene::load(&f).unwrap_err().to_string().contains("size must be positive"));
        std::fs::write(&f, "format = 1\nname = \"s\"\n[[boxx]]\n").unwrap();
        assert!(Scene::load(&f).unwrap_err().to_string().contains("unknown field"));
    }
}
