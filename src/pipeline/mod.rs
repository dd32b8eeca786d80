//! The pipeline file: a typed TOML schema, its validation and the expansion of task matrices.
//!
//! A pipeline names robots, objects, scenes and tasks, plus one settings table per stage. It is
//! parsed with serde (`deny_unknown_fields` everywhere), then checked: every name a task uses
//! exists, every path exists and stays inside the project or the shared assets folder, and the
//! task matrices expand into distinct task ids. Every error names the file, line and column and
//! says what was expected.
//!
//! Invariants:
//! - Paths in a pipeline are relative to the pipeline file. After loading, every path is absolute
//!   and canonical, and carries a *label*: the path relative to the project root (or
//!   `shared/...` under the shared assets root). Labels, never absolute paths, enter keys, so a
//!   clone in another folder reuses nothing it should not and rebuilds nothing it need not.
//! - Units are SI: metres, radians, seconds. Setting names carry their unit (`voxel_size_m`).
//! - Loading reads only the pipeline file and the file system's metadata; it runs no stage.
//!   [`Spec::check_assets`] then reads the asset files it names (`assets`: robots, object
//!   URDFs, scenes, grasp files) and checks the tasks against them; the plan calls it once every
//!   path those files reference is confined.
//!
//! Code map: [`schema`] is the file as written (serde types), `load` checks the file into a
//! [`Spec`] (names, paths, settings), `assets` checks the asset files and the tasks' joints,
//! handles and states against them, `tasks` expands the task matrices and sequences, `ctx`
//! places errors (file, line, column, snippet), `paths` labels and confines paths.

use crate::stages::dataset::DatasetSettings;
use crate::stages::esdf::EsdfSettings;
use crate::stages::ik::IkSettings;
use crate::stages::render::RenderSettings;
use crate::stages::spheres::SpheresSettings;
use crate::stages::trajectories::TrajoptSettings;
use crate::world::kitchen::Mount;
use crate::world::rigid::RigidFamily;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

mod assets;
mod ctx;
mod load;
mod paths;
pub(crate) mod schema;
mod tasks;
#[cfg(test)]
mod tests;

pub(crate) use paths::{label_of, project_root_of};

/// Errors in a pipeline file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PipelineError {
    #[error("{file}: cannot read: {source}")]
    Read { file: PathBuf, source: std::io::Error },
    /// A problem at a place in the file.
    #[error("{file}:{line}:{column}: {message}\n{snippet}")]
    At { file: PathBuf, line: usize, column: usize, message: String, snippet: String },
}

impl PipelineError {
    /// The 1-based (line, column) of an [`PipelineError::At`].
    #[cfg(test)]
    #[cfg(test)]
    pub(crate) fn location(&self) -> Option<(usize, usize)> {
        match self {
            PipelineError::At { line, column, .. } => Some((*line, *column)),
            PipelineError::Read { .. } => None,
        }
    }
}

/// What a task does to its object.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum TaskKind {
    /// Move an articulated joint from `start` to `goal` (open a door, pull a drawer).
    Open,
    /// The same motion back towards closed.
    Close,
    /// Relocate a rigid object: approach and grasp it where it rests, carry it (its AKR joint
    /// is free: the object rides on the grasp) to a placement on a support surface, release
    /// and retreat.
    PickPlace,
    /// Steps in order (open a cabinet, then pick from it): each step is planned as its own task
    /// in a world where the earlier steps' objects stand at their goal states, and the steps'
    /// trajectories are joined into one (`crate::planning::sequence`).
    Sequence,
}

impl TaskKind {
    pub(crate) fn name(self) -> &'static str {
        match self {
            TaskKind::Open => "open",
            TaskKind::Close => "close",
            TaskKind::PickPlace => "pick_place",
            TaskKind::Sequence => "sequence",
        }
    }
}

/// A checked path: canonical, inside an allowed root, with its key label.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SourcePath {
    pub(crate) label: String,
    pub(crate) path: PathBuf,
}

/// A place in the pipeline file.
pub(crate) type Place = crate::engine::graph::Origin;

#[derive(Clone, Debug)]
pub(crate) struct Robot {
    pub(crate) description: SourcePath,
    pub(crate) place: Place,
}

#[derive(Clone, Debug)]
pub enum ObjectSource {
    Urdf(SourcePath),
    /// Derived from another object of the pipeline (its scaled output is this one's input).
    From(String),
    /// A procedural family member: `generator`, its `params` (checked) and `seed`.
    Generated {
        generator: String,
        params: serde_json::Value,
        seed: u64,
    },
    /// A user's watertight mesh, as a rigid object.
    Mesh(SourcePath),
}

#[derive(Clone, Debug)]
pub struct Object {
    pub source: ObjectSource,
    /// Uniform scale factor (dimensionless).
    pub(crate) scale: f64,
    /// A grasp file replacing generated grasps.
    pub(crate) grasps: Option<SourcePath>,
    pub(crate) place: Place,
}

impl Object {
    /// Whether the object is rigid (a generated box, can, bottle, mug or bowl, or a mesh);
    /// `from` objects take their source's answer at plan time and count as not rigid here.
    pub(crate) fn is_rigid(&self) -> bool {
        match &self.source {
            ObjectSource::Mesh(_) => true,
            ObjectSource::Generated { generator, .. } => RigidFamily::from_name(generator).is_ok(),
            _ => false,
        }
    }

    /// Whether the object is revolved about its own z axis (a generated can, bottle or bowl),
    /// so a pick and place may turn it freely about that axis at its goal; a user's mesh counts
    /// as not, and a `from` object is asked through its chain's root (`plan`'s `base_object`).
    pub(crate) fn is_axially_symmetric(&self) -> bool {
        match &self.source {
            ObjectSource::Generated { generator, .. } => {
                RigidFamily::from_name(generator).is_ok_and(RigidFamily::is_axially_symmetric)
            }
            _ => false,
        }
    }
}

#[derive(Clone, Debug)]
pub enum SceneSource {
    File(SourcePath),
    /// A procedural kitchen embedding `objects` (concrete object names, with their mount).
    Kitchen {
        seed: u64,
        confinement: f64,
        wall_mount_m: f64,
        objects: Vec<(String, Mount)>,
    },
}

#[derive(Clone, Debug)]
pub struct Scene {
    pub source: SceneSource,
    pub(crate) place: Place,
}

impl Scene {
    /// Whether the scene is known to place object `name` (a file scene may place anything; its
    /// `esdf` stage reports a missing placement).
    pub(crate) fn may_place(&self, name: &str) -> bool {
        match &self.source {
            SceneSource::File(_) => true,
            SceneSource::Kitchen { objects, .. } => objects.iter().any(|(n, _)| n == name),
        }
    }
}

/// One task after matrix expansion.
#[derive(Clone, Debug)]
pub(crate) struct Task {
    /// Unique id: `<name>/<robot>/<object>/<scene>/<goal>`.
    pub(crate) id: String,
    pub(crate) kind: TaskKind,
    pub(crate) robot: String,
    pub(crate) object: String,
    pub(crate) scene: String,
    /// The actuated joint (empty for `pick_place`).
    pub(crate) joint: String,
    pub(crate) handle: String,
    /// Joint state at start and goal, radians (revolute) or metres (prismatic); 0 for
    /// `pick_place`.
    pub(crate) start: f64,
    pub(crate) goal: f64,
    /// `pick_place`: the support surface (name or name prefix) to place the object on.
    pub(crate) to: Option<String>,
    pub(crate) place: Place,
    /// A step of a sequence: the sequence's id (the step's own trajectories are not episodes).
    pub(crate) part_of: Option<String>,
    /// The other objects of the step's sequence, as this step finds them (earlier steps' at
    /// their goal states, later steps' at their start states); empty outside sequences.
    pub(crate) world: Vec<ObjectState>,
}

/// An object of a sequence as a step finds it: `joint` at `state` (radians or metres), the
/// object's other joints at zero; a rigid object (`joint` None) where the scene places it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub(crate) struct ObjectState {
    pub(crate) object: String,
    pub(crate) joint: Option<String>,
    pub(crate) state: f64,
}

/// A `sequence` task after matrix expansion: its steps are tasks of [`Spec::tasks`] (with
/// `part_of` set), in order.
#[derive(Clone, Debug)]
pub(crate) struct Sequence {
    /// `<name>/<robot>/<scene>`.
    pub(crate) id: String,
    pub(crate) robot: String,
    pub(crate) scene: String,
    /// Indices into [`Spec::tasks`], in step order.
    pub(crate) steps: Vec<usize>,
    pub(crate) place: Place,
}

impl Sequence {
    /// The sequence's name in the pipeline (the first part of its id).
    pub(crate) fn name(&self) -> &str {
        self.id.split('/').next().unwrap_or(&self.id)
    }
}

impl Task {
    /// The task's name in the pipeline (the first part of its id).
    pub(crate) fn name(&self) -> &str {
        self.id.split('/').next().unwrap_or(&self.id)
    }
}

/// All stage settings, one table per stage that has one (each owned by its stage's file).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub(crate) struct Settings {
    pub(crate) spheres: SpheresSettings,
    pub(crate) esdf: EsdfSettings,
    pub(crate) ik: IkSettings,
    pub(crate) trajopt: TrajoptSettings,
    pub(crate) render: RenderSettings,
    pub(crate) dataset: DatasetSettings,
}

/// A loaded, checked pipeline.
#[derive(Clone, Debug)]
pub struct Spec {
    pub(crate) file: PathBuf,
    pub(crate) project_root: PathBuf,
    pub(crate) shared_root: Option<PathBuf>,
    pub(crate) name: String,
    pub(crate) seed: u64,
    /// Where exported artefacts (the dataset) are written.
    pub output: PathBuf,
    pub(crate) robots: BTreeMap<String, Robot>,
    pub objects: BTreeMap<String, Object>,
    pub scenes: BTreeMap<String, Scene>,
    /// Generated families by name, with their members (`<name>-1`, ...), in order.
    pub scene_families: BTreeMap<String, Vec<String>>,
    pub(crate) tasks: Vec<Task>,
    /// Multi-step tasks; their steps are in `tasks`.
    pub(crate) sequences: Vec<Sequence>,
    pub(crate) settings: Settings,
}

/// A joint state as it appears in ids: shortest round-trip form, always with a decimal point
/// (`1.0`, `0.35`).
pub(crate) fn fmt_state(x: f64) -> String {
    // Beyond 1e16 the shortest form has more digits than meaning (no joint reaches so far).
    let s = if x.abs() >= 1e16 { format!("{x:e}") } else { format!("{x}") };
    if s.contains('.') || s.contains('e') { s } else { format!("{s}.0") }
}
