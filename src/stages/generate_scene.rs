//! `generate_scene/<scene>`: a procedural kitchen (`crate::world::kitchen`) with copies of its
//! embedded objects. Inputs of role [`OBJECT`] (`scale_object` artefacts, in the order of the
//! `objects` parameter); parameters `name` (the scene's), `seed`, `confinement`, `wall_mount_m`
//! and `objects` ([`EmbedParam`] each). Writes the kitchen's files and each embedded object's
//! files under `objects/<name>/`.

use super::scale_object::{OBJECT_URDF, STABLE};
use super::{failed, write_files};
use crate::engine::stage::{InputArtefact, Job, OutputDir, Stage, StageError, StageKind};
use crate::model::kinematics::Model;
use crate::world::kitchen::{self, Embed, KitchenSpec, Mount};
use crate::world::rigid::StablePose;
use crate::world::scene::Scene;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

pub(crate) const KIND: StageKind = StageKind::new("generate_scene");

/// Input role: an embedded object (a `scale_object` artefact).
pub(crate) const OBJECT: &str = "object";

pub(crate) use crate::world::kitchen::files::SCENE;

/// One object a generated scene embeds, as the plan passes it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct EmbedParam {
    pub(crate) name: String,
    pub(crate) mount: Mount,
}

pub(crate) fn stage() -> Arc<dyn Stage> {
    Arc::new(GenerateScene)
}

/// The scene file of a `scene` input: a source file itself, or [`SCENE`] of a generated scene.
pub(crate) fn scene_file(input: &InputArtefact) -> Result<&Path, StageError> {
    match input.stage {
        Some(_) => input.file(SCENE),
        None => input
            .files
            .first()
            .map(|f| f.1.as_path())
            .ok_or_else(|| StageError::MissingInput { input: input.label.clone(), file: "scene".into() }),
    }
}

/// The scene of a `scene` input, loaded.
pub(crate) fn load_scene(input: &InputArtefact) -> Result<Scene, StageError> {
    Scene::load(scene_file(input)?).map_err(failed)
}

struct GenerateScene;

impl Stage for GenerateScene {
    fn kind(&self) -> StageKind {
        KIND
    }
    fn version(&self) -> u32 {
        kitchen::GENERATOR_VERSION
    }
    fn run(&self, job: &Job<'_>, out: &OutputDir) -> Result<(), StageError> {
        let seed: u64 = job.param("seed")?;
        let confinement: f64 = job.param("confinement")?;
        let wall_mount_m: f64 = job.param("wall_mount_m")?;
        let objects: Vec<EmbedParam> = job.param("objects")?;
        let inputs: Vec<_> = job.inputs_with_role(OBJECT).collect();
        if inputs.len() != objects.len() {
            return Err(failed(format!("{} objects to embed but {} object inputs", objects.len(), inputs.len())));
        }
        let mut embed = Vec::new();
        for (o, i) in objects.iter().zip(&inputs) {
            let model = Model::from_urdf_file(i.file(OBJECT_URDF)?).map_err(failed)?;
            let mut e = Embed::of_model(&o.name, o.mount, &model).map_err(StageError::Failed)?;
            if o.mount == Mount::Surface {
                if !i.has(STABLE) {
                    return Err(failed(format!(
                        "object `{}` has no {STABLE}: only rigid objects (generator box, can, bottle, mug, bowl or mesh) rest on surfaces",
                        o.name
                    )));
                }
                let stable: Vec<StablePose> =
                    serde_json::from_slice(&i.read(STABLE)?).map_err(|e| failed(format!("{}: {STABLE}: {e}", o.name)))?;
                let mesh = crate::model::object::merge("body", &model.links[model.root].collisions)
                    .map_err(failed)?
                    .ok_or_else(|| failed(format!("object `{}` has no collision mesh", o.name)))?;
                e.rigid = Some((mesh, stable));
            }
            embed.push(e);
            for (n, p) in &i.files {
                let bytes = std::fs::read(p).map_err(|e| StageError::io(p, e))?;
                out.write(&format!("{}/{n}", kitchen::files::object_dir(&o.name)), &bytes)?;
            }
        }
        let name: String = job.param("name")?;
        let k = kitchen::generate(&KitchenSpec { name, seed, confinement, wall_mount_m, embed });
        for o in objects.iter().filter(|o| o.mount == Mount::Surface) {
            if !k.objects.iter().any(|(n, _, _)| n == &o.name) {
                return Err(failed(format!("no support surface of this kitchen has room for `{}`", o.name)));
            }
        }
        write_files(out, &k.files())
    }
}
