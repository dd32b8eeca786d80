//! Scenes: solids (boxes and meshes) in the world frame plus the placements of the pipeline's
//! articulated objects, read from a scene TOML.
//!
//! Format 2 (format 1 is the same without `rgba`, `urdf` and `[[surface]]`; paths relative to
//! the file; metres, radians; z up):
//!
//! ```toml
//! format = 2
//! name = "kitchen"
//! [[box]]                      # a solid box
//! name = "counter"
//! centre = [0.0, 2.7, 0.45]
//! size = [1.2, 0.6, 0.9]
//! rpy = [0.0, 0.0, 0.0]        # optional
//! rgba = [0.8, 0.8, 0.8, 1.0]  # optional colour for rendering
//! [[mesh]]                     # a closed mesh (OBJ, STL, DAE) used as a solid
//! name = "fridge_body"
//! file = "meshes/fridge.obj"
//! xyz = [1.0, 0.0, 0.0]
//! rpy = [0.0, 0.0, 0.0]
//! scale = 1.0
//! [[object]]                   # where an articulated object stands (its root link's pose)
//! name = "sektion"
//! xyz = [0.0, 2.70, 0.386]
//! rpy = [0.0, 0.0, -1.5708]
//! urdf = "objects/sektion/object.urdf"   # optional: its geometry, for tasks on other objects
//! [[surface]]                  # optional: a horizontal support surface (pick and place)
//! name = "counter_top"
//! centre = [0.0, 2.7, 0.9]     # the surface's centre, on top
//! size = [1.2, 0.6]            # extent along x and y
//! ```
//!
//! Each box or mesh is one solid (solids may overlap). An `[[object]]` names a pipeline object:
//! a task on that object supplies its own (scaled) model and sees the object's moving links
//! through the planner. When a task is about *another* object, a placed object that gives a
//! `urdf` is an obstacle at its zero state ([`Scene::solids_except`]). Procedural kitchens
//! (`crate::world::kitchen`) write this format, with each embedded object's files beside the scene.

use crate::model::kinematics::pose_from_xyz_rpy;
use crate::model::mesh::{DEFAULT_RGBA, TriMesh};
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
    Mesh { file: PathBuf, source: crate::model::mesh::MeshError },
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
    #[serde(default, rename = "surface")]
    surfaces: Vec<crate::world::placement::Surface>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBox {
    name: String,
    centre: [f64; 3],
    size: [f64; 3],
    #[serde(default)]
    rpy: [f64; 3],
    rgba: Option<[f32; 4]>,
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
    urdf: Option<String>,
}

/// A solid of the scene, in the world frame.
#[derive(Clone, Debug)]
pub struct Solid {
    pub name: String,
    pub mesh: TriMesh,
}

/// An articulated object placed in a scene.
#[derive(Clone, Debug)]
pub struct Placed {
    pub name: String,
    /// The pose of the object's root link in the world.
    pub pose: Isometry3<f64>,
    /// Its links' collision meshes at the zero state, in the world (empty without `urdf`).
    pub solids: Vec<Solid>,
}

/// A loaded scene.
#[derive(Clone, Debug)]
pub struct Scene {
    pub(crate) name: String,
    pub solids: Vec<Solid>,
    /// Placements of pipeline objects, in file order.
    pub objects: Vec<Placed>,
    pub surfaces: Vec<crate::world::placement::Surface>,
}

impl Scene {
    pub fn load(file: &Path) -> Result<Scene, SceneError> {
        let text = std::fs::read_to_string(file).map_err(|e| SceneError::Read { file: file.into(), source: e })?;
        let schema = |message: String| SceneError::Schema { file: file.into(), message };
        let raw: Raw = toml::from_str(&text).map_err(|e| schema(e.to_string().trim().to_string()))?;
        if raw.format != 1 && raw.format != 2 {
            return Err(schema(format!("format: expected 1 or 2, found {}", raw.format)));
        }
        let dir = file.parent().unwrap_or(Path::new("."));
        let finite = |what: &str, v: &[f64]| {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(schema(format!("{what}: expected finite numbers")))
            }
        };
        let mut solids = Vec::new();
        for b in &raw.boxes {
            finite(&format!("box `{}`", b.name), &[b.centre, b.size, b.rpy].concat())?;
            if b.size.iter().any(|s| *s <= 0.0) {
                return Err(schema(format!("box `{}`: size must be positive", b.name)));
            }
            let mut m = TriMesh::cuboid(Vector3::from(b.size), b.rgba.unwrap_or(DEFAULT_RGBA));
            m.transform(&pose_from_xyz_rpy(b.centre, b.rpy));
            solids.push(Solid { name: b.name.clone(), mesh: m });
        }
        for r in &raw.meshes {
            finite(&format!("mesh `{}`", r.name), &[r.xyz, r.rpy, [r.scale; 3]].concat())?;
            let path = dir.join(&r.file);
            let mut m = TriMesh::load(&path, Vector3::repeat(r.scale))
                .map_err(|e| SceneError::Mesh { file: file.into(), source: e })?;
            m.transform(&pose_from_xyz_rpy(r.xyz, r.rpy));
            solids.push(Solid { name: r.name.clone(), mesh: m });
        }
        let mut objects: Vec<Placed> = Vec::new();
        for o in &raw.objects {
            finite(&format!("object `{}`", o.name), &[o.xyz, o.rpy].concat())?;
            if objects.iter().any(|p| p.name == o.name) {
                return Err(schema(format!("object `{}` is placed twice", o.name)));
            }
            let pose = pose_from_xyz_rpy(o.xyz, o.rpy);
            let mut placed = Placed { name: o.name.clone(), pose, solids: Vec::new() };
            if let Some(u) = &o.urdf {
                let model = crate::model::kinematics::Model::from_urdf_file(&dir.join(u))
                    .map_err(|e| schema(format!("object `{}`: {e}", o.name)))?;
                let poses =
                    model.fk(&vec![0.0; model.dof()]).map_err(|e| schema(format!("object `{}`: {e}", o.name)))?;
                for (li, l) in model.links.iter().enumerate() {
                    if let Some(mut m) = crate::model::object::merge(&l.name, &l.collisions)
                        .map_err(|e| schema(format!("object `{}`: {e}", o.name)))?
                    {
                        m.transform(&(pose * poses[li]));
                        placed.solids.push(Solid { name: format!("{}/{}", o.name, l.name), mesh: m });
                    }
                }
            }
            objects.push(placed);
        }
        for s in &raw.surfaces {
            finite(&format!("surface `{}`", s.name), &[s.centre.as_slice(), s.size.as_slice()].concat())?;
            if s.size.iter().any(|v| *v <= 0.0) {
                return Err(schema(format!("surface `{}`: size must be positive", s.name)));
            }
        }
        Ok(Scene { name: raw.name, solids, objects, surfaces: raw.surfaces })
    }

    /// The placement of pipeline object `name`.
    pub fn placement(&self, name: &str) -> Option<&Isometry3<f64>> {
        self.objects.iter().find(|p| p.name == name).map(|p| &p.pose)
    }

    /// The obstacles of a task on object `object`: the scene's solids, then every *other*
    /// placed object's links (at their zero state).
    pub fn solids_except<'a>(&'a self, object: &'a str) -> impl Iterator<Item = &'a Solid> + 'a {
        self.solids.iter().chain(self.objects.iter().filter(move |p| p.name != object).flat_map(|p| p.solids.iter()))
    }

    /// As [`Scene::solids_except`], leaving out every object named in `except`.
    pub(crate) fn solids_except_all<'a>(&'a self, except: &'a [String]) -> impl Iterator<Item = &'a Solid> + 'a {
        self.solids
            .iter()
            .chain(self.objects.iter().filter(move |p| !except.contains(&p.name)).flat_map(|p| p.solids.iter()))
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
        std::fs::write(&f, "format = 1\nname = \"s\"\n[[box]]\nname = \"b\"\ncentre = [0, 0, 0]\nsize = [1, -1, 1]\n")
            .unwrap();
        assert!(Scene::load(&f).unwrap_err().to_string().contains("size must be positive"));
        std::fs::write(&f, "format = 1\nname = \"s\"\n[[boxx]]\n").unwrap();
        assert!(Scene::load(&f).unwrap_err().to_string().contains("unknown field"));
    }
}
