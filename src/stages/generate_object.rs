//! `generate_object/<object>`: a procedural object, the files `scale_object` reads. Parameters
//! `name` (written into the URDF), `generator` (a `crate::world::procgen::Family` name, a rigid
//! family of `crate::world::rigid`, or `mesh` with a [`MESH`] input: a user's mesh imported as a
//! rigid object), `params` and `seed`.

use super::{failed, input, write_files};
use crate::engine::stage::{Job, OutputDir, Stage, StageError, StageKind};
use crate::world::procgen::{self, Family};
use crate::world::rigid::{Rigid, RigidFamily, RigidParams};
use std::sync::Arc;

pub(crate) const KIND: StageKind = StageKind::new("generate_object");

/// Input role: the user's mesh of a `mesh` object.
pub(crate) const MESH: &str = "mesh";

pub(crate) fn stage() -> Arc<dyn Stage> {
    Arc::new(GenerateObject)
}

struct GenerateObject;

impl Stage for GenerateObject {
    fn kind(&self) -> StageKind {
        KIND
    }
    fn version(&self) -> u32 {
        procgen::GENERATOR_VERSION
    }
    fn run(&self, job: &Job<'_>, out: &OutputDir) -> Result<(), StageError> {
        let generator: String = job.param("generator")?;
        let seed: u64 = job.param("seed")?;
        let name: String = job.param("name")?;
        let files = if generator == "mesh" {
            Rigid::from_mesh(&name, &input(job, MESH)?.files[0].1, 1.0).map_err(failed)?.files()
        } else if let Ok(family) = RigidFamily::from_name(&generator) {
            let params: RigidParams = job.param("params")?;
            Rigid::generate(&name, family, &params, seed).map_err(failed)?.files()
        } else {
            let family = Family::from_name(&generator)
                .map_err(|e| StageError::Param { name: "generator".into(), message: e.to_string() })?;
            let params: procgen::Params = job.param("params")?;
            let r = params
                .resolve(family, seed)
                .map_err(|e| StageError::Param { name: "params".into(), message: e.to_string() })?;
            procgen::generate(&name, &r).files()
        };
        write_files(out, &files)
    }
}
