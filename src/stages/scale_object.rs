//! `scale_object/<object>`: an object's URDF with one merged visual and one merged collision mesh
//! per link, scaled uniformly (`crate::model::object::scale`). Input role [`URDF`] (a source URDF;
//! its meshes are further inputs) or [`OBJECT`] (an upstream `scale_object` or `generate_object`
//! artefact); parameter `scale`. A rigid object's grasps and resting poses scale with it.

use super::{failed, write_files};
use crate::engine::stage::{Job, OutputDir, Stage, StageError, StageKind};
use crate::model::kinematics::Model;
use crate::model::object;
use std::sync::Arc;

pub(crate) const KIND: StageKind = StageKind::new("scale_object");

/// Input role: a source URDF.
pub(crate) const URDF: &str = "urdf";
/// Input role: an upstream object artefact.
pub(crate) const OBJECT: &str = "object";

/// The files of every object artefact (this stage's and `generate_object`'s).
pub(crate) use crate::model::object::files::{GRASPS, STABLE, URDF as OBJECT_URDF};

pub(crate) fn stage() -> Arc<dyn Stage> {
    Arc::new(ScaleObject)
}

struct ScaleObject;

impl Stage for ScaleObject {
    fn kind(&self) -> StageKind {
        KIND
    }
    fn version(&self) -> u32 {
        // 2: a rigid object's grasps.json and stable.json are scaled along.
        2
    }
    fn run(&self, job: &Job<'_>, out: &OutputDir) -> Result<(), StageError> {
        let s: f64 = job.param("scale")?;
        let upstream = job.inputs_with_role(OBJECT).next();
        let urdf = match (job.inputs_with_role(URDF).next(), upstream) {
            (Some(src), _) => src.files[0].1.clone(),
            (None, Some(up)) => up.file(OBJECT_URDF)?.to_path_buf(),
            (None, None) => {
                return Err(StageError::MissingInput { input: job.id.into(), file: format!("a `{URDF}` or `{OBJECT}` input") });
            }
        };
        let model = Model::from_urdf_file(&urdf).map_err(failed)?;
        let scaled = object::scale(&model, s).map_err(|e| failed(format!("{}: {e}", urdf.display())))?;
        write_files(out, &scaled.files())?;
        if let Some(up) = upstream {
            let bad = |f: &str, e: serde_json::Error| failed(format!("{}/{f}: {e}", up.label));
            if up.has(GRASPS) {
                out.write(GRASPS, &crate::world::rigid::scaled_grasps(&up.read(GRASPS)?, s).map_err(|e| bad(GRASPS, e))?)?;
            }
            if up.has(STABLE) {
                out.write(STABLE, &crate::world::rigid::scaled_stable(&up.read(STABLE)?, s).map_err(|e| bad(STABLE, e))?)?;
            }
        }
        Ok(())
    }
}
