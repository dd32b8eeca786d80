//! Expansion of a checked pipeline [`Spec`] into the artefact [`Graph`].
//!
//! Code map: `tasks` declares each task's artefacts (objects, scenes, AKRs, spheres, fields,
//! IK, trajectories, renders; a sequence's join), `dataset` the dataset over every task, and
//! `sources` the source files each artefact reads (found by scanning what sources reference) and
//! the licences that ship with them; `shard` picks a stable 1/N of the units for `--shard`.
//! Each stage's kind, input roles and settings come from its file in `crate::stages`.
//!
//! This module is the one place that knows which stage consumes what:
//!
//! ```text
//! object URDF + meshes ─> scale_object/<object> ─┬─> akr/<robot>/<object>/<handle> ─> spheres/akr/...
//! robot TOML + URDFs + meshes ─> spheres/robot/<robot>       │
//! scene file(s) + scale_object ─> esdf/<scene>/<object>/<joint>/<start>..<goal>
//! akr + spheres + esdf ─> ik/<task> ─> trajectories/<task> ─> render/<task> ─> dataset
//! trajectories + akr + esdf + scale_object + robot/scene sources + licences ─> dataset
//! per step of a sequence: trajectories + akr + spheres + esdf ─> trajectories/<sequence> ─> render/<sequence>
//! ```
//!
//! Invariants:
//! - Expansion is deterministic: the same spec gives the same node order, ids and parameters.
//! - Parameters hold only what changes a stage's bytes: names of robots, objects and scenes are
//!   *not* parameters (renaming does not rebuild), settings tables and seeds are. The
//!   exceptions are `esdf`'s `placement` and `others` and `render`'s `placement(s)`: an object's
//!   name is how a scene file says where it stands.
//! - Source files are found by scanning what a source references (URDF `filename=` attributes,
//!   string values of TOML files that name existing files), so editing a mesh rebuilds what
//!   uses it. A strict reference (a URDF mesh, a TOML `file`, `urdf`, `mesh`, `grasps` or
//!   `description`) must exist and stay inside the project or the shared assets root.
//! - Once the graph is built, the spec's asset files are read and checked
//!   (`Spec::check_assets`): bad assets are input errors before any stage runs.

use crate::engine::graph::{Graph, GraphBuilder, GraphError, InputRef, Origin};
use crate::engine::key::Params;
use crate::engine::stage::StageKind;
use crate::pipeline::Spec;
use serde_json::Value;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

mod dataset;
mod shard;
mod sources;
mod tasks;

pub use shard::{MAX_SHARDS, Shard, shard, shard_of, units};

/// Why a spec could not be expanded.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    #[error("{}: {source}", file.display())]
    Graph { file: PathBuf, source: GraphError },
    #[error("{}: {message}", file.display())]
    Source { file: PathBuf, message: String },
    /// An asset file, or a task checked against one (`Spec::check_assets`).
    #[error(transparent)]
    Assets(#[from] crate::pipeline::PipelineError),
}

/// Expands a spec into its graph.
pub fn expand(spec: &Spec) -> Result<Graph, PlanError> {
    let st = &spec.settings;
    let values = SettingsValues {
        spheres: to_value(&st.spheres),
        esdf: to_value(&st.esdf),
        ik: to_value(&st.ik),
        trajopt: to_value(&st.trajopt),
        render: Arc::new(st.render.key_value()),
        dataset: to_value(&st.dataset),
    };
    let mut ex =
        Expander { spec, b: GraphBuilder::new(), scanned: HashMap::new(), licence_memo: HashMap::new(), values };
    ex.all()?;
    let graph = ex.b.build().map_err(|source| PlanError::Graph { file: spec.file.clone(), source })?;
    // The sources are confined now (`sources`); the asset files they are may be read.
    spec.check_assets()?;
    Ok(graph)
}

struct Expander<'a> {
    spec: &'a Spec,
    b: GraphBuilder,
    scanned: HashMap<PathBuf, Vec<(&'static str, InputRef)>>,
    /// Licence files found for a source file's folder, by folder.
    licence_memo: HashMap<PathBuf, Vec<InputRef>>,
    values: SettingsValues,
}

/// Settings tables as JSON values, converted once per expansion.
struct SettingsValues {
    spheres: Arc<Value>,
    esdf: Arc<Value>,
    ik: Arc<Value>,
    trajopt: Arc<Value>,
    render: Arc<Value>,
    dataset: Arc<Value>,
}

fn to_value<T: serde::Serialize>(t: &T) -> Arc<Value> {
    Arc::new(serde_json::to_value(t).expect("settings serialise"))
}

/// A per-task seed: the pipeline seed mixed with the task id, so tasks differ and a new pipeline
/// seed changes every stochastic stage.
pub(crate) fn task_seed(pipeline_seed: u64, task_id: &str) -> u64 {
    let mut h = blake3::Hasher::new();
    h.update(b"automoma-task-seed");
    h.update(&pipeline_seed.to_le_bytes());
    h.update(task_id.as_bytes());
    u64::from_le_bytes(h.finalize().as_bytes()[..8].try_into().expect("8 bytes"))
}

impl Expander<'_> {
    pub(super) fn add(
        &mut self,
        id: String,
        kind: StageKind,
        params: Params,
        inputs: Vec<(&'static str, InputRef)>,
        export: bool,
        origin: Origin,
    ) -> Result<String, PlanError> {
        self.b
            .artefact(id.clone(), kind, params, inputs, export, Some(origin))
            .map_err(|source| PlanError::Graph { file: self.spec.file.clone(), source })?;
        Ok(id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    pub(super) fn task_seeds_differ_by_task_and_pipeline_seed() {
        assert_ne!(task_seed(1, "a"), task_seed(1, "b"));
        assert_ne!(task_seed(1, "a"), task_seed(2, "a"));
        assert_eq!(task_seed(1, "a"), task_seed(1, "a"));
    }
}
