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

use serde::de::{self, IntoDeserializer, Visitor};
use serde::{Deserialize, Deserializer, Serialize};
use std::collections::{BTreeMap, HashSet};
use std::fmt;
use std::marker::PhantomData;
use std::ops::Range;
use std::path::{Path, PathBuf};
use toml::Spanned;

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
    pub fn location(&self) -> Option<(usize, usize)> {
        match self {
            PipelineError::At { line, column, .. } => Some((*line, *column)),
            PipelineError::Read { .. } => None,
        }
    }
}

/// A list written either as one value or as an array (`scene = "k1"` or `scene = ["k1", "k2"]`).
#[derive(Clone, Debug, PartialEq)]
pub struct OneOrMany<T>(pub Vec<T>);

impl<'de, T: Deserialize<'de>> Deserialize<'de> for OneOrMany<T> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<T>(PhantomData<T>);
        impl<'de, T: Deserialize<'de>> Visitor<'de> for V<T> {
            type Value = OneOrMany<T>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a value or an array of values")
            }
            fn visit_seq<A: de::SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut v = Vec::new();
                while let Some(x) = seq.next_element()? {
                    v.push(x);
                }
                if v.is_empty() {
                    return Err(de::Error::custom("the array is empty; give at least one value"));
                }
                Ok(OneOrMany(v))
            }
            fn visit_str<E: de::Error>(self, s: &str) -> Result<Self::Value, E> {
                T::deserialize(s.into_deserializer()).map(|x| OneOrMany(vec![x]))
            }
            fn visit_i64<E: de::Error>(self, x: i64) -> Result<Self::Value, E> {
                T::deserialize(x.into_deserializer()).map(|x| OneOrMany(vec![x]))
            }
            fn visit_u64<E: de::Error>(self, x: u64) -> Result<Self::Value, E> {
                T::deserialize(x.into_deserializer()).map(|x| OneOrMany(vec![x]))
            }
            fn visit_f64<E: de::Error>(self, x: f64) -> Result<Self::Value, E> {
                T::deserialize(x.into_deserializer()).map(|x| OneOrMany(vec![x]))
            }
        }
        d.deserialize_any(V(PhantomData))
    }
}

// ---------------------------------------------------------------------------------------------
// The file as written.

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPipeline {
    pipeline: RawHeader,
    #[serde(default)]
    robots: BTreeMap<String, Spanned<RawRobot>>,
    #[serde(default)]
    objects: BTreeMap<String, Spanned<RawObject>>,
    #[serde(default)]
    scenes: BTreeMap<String, Spanned<RawScene>>,
    #[serde(default)]
    tasks: Vec<Spanned<RawTask>>,
    #[serde(default)]
    spheres: SpheresSettings,
    #[serde(default)]
    esdf: EsdfSettings,
    #[serde(default)]
    ik: IkSettings,
    #[serde(default)]
    trajopt: TrajoptSettings,
    #[serde(default)]
    render: RenderSettings,
    #[serde(default)]
    dataset: DatasetSettings,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHeader {
    name: Spanned<String>,
    #[serde(default)]
    seed: u64,
    output: Option<Spanned<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRobot {
    /// The robot's description TOML (see `assets/robots/`).
    description: Spanned<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawObject {
    urdf: Option<Spanned<String>>,
    from: Option<Spanned<String>>,
    /// A procedural family (`crate::world::procgen::Family` or `crate::world::rigid::RigidFamily` name).
    generator: Option<Spanned<String>>,
    /// A user's watertight mesh, imported as a rigid object.
    mesh: Option<Spanned<String>>,
    /// The family's parameters.
    params: Option<Spanned<toml::Table>>,
    /// Seed of a generated object (member i of a family of `count` gets seed + i - 1).
    seed: Option<u64>,
    /// Members of a generated family: `<name>-1` ... `<name>-<count>`.
    count: Option<Spanned<u32>>,
    /// A grasp file that replaces the generated grasps (see `crate::world::grasp::GraspFile`).
    grasps: Option<Spanned<String>>,
    scale: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScene {
    file: Option<Spanned<String>>,
    /// `kitchen`: a procedural kitchen (`crate::world::kitchen`).
    generator: Option<Spanned<String>>,
    seed: Option<u64>,
    /// Members: `<name>-1` ... `<name>-<count>`, seeds seed, seed + 1, ...
    count: Option<Spanned<u32>>,
    /// A value, or `[first, last]` spread evenly over the members.
    confinement: Option<Spanned<OneOrMany<f64>>>,
    /// Height of wall-mounted objects' bottoms, metres.
    wall_mount_m: Option<f64>,
    /// Objects (or object families) to embed and how: `floor`, `wall` or `counter`.
    objects: Option<Spanned<BTreeMap<String, crate::world::kitchen::Mount>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTask {
    name: Option<Spanned<String>>,
    kind: TaskKind,
    robot: Spanned<OneOrMany<String>>,
    /// The task's object(s); a `sequence` names one per step instead.
    object: Option<Spanned<OneOrMany<String>>>,
    scene: Spanned<OneOrMany<String>>,
    /// `sequence`: the steps, in order (each an `open`, `close` or `pick_place` of one object).
    steps: Option<Spanned<Vec<Spanned<RawStep>>>>,
    /// The object joint the task actuates (`open`, `close`).
    joint: Option<String>,
    /// The object link the gripper holds (`pick_place`: `body`, the default).
    handle: Option<String>,
    /// Start state of `joint` (rad or m).
    start: Option<Spanned<f64>>,
    /// Goal state(s) of `joint` (rad or m); a list expands the matrix.
    goal: Option<Spanned<OneOrMany<f64>>>,
    /// `pick_place`: the support surface(s) to place the object on, by name or name prefix
    /// (`shelf` matches `shelf_0`, `shelf_1`); a list expands the matrix.
    to: Option<Spanned<OneOrMany<String>>>,
}

/// One step of a `sequence` task: a task of one object, without the matrix (single values).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStep {
    kind: TaskKind,
    object: Spanned<String>,
    joint: Option<String>,
    handle: Option<String>,
    start: Option<Spanned<f64>>,
    goal: Option<Spanned<f64>>,
    to: Option<Spanned<String>>,
}

/// What a task does to its object.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskKind {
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
    pub fn name(self) -> &'static str {
        match self {
            TaskKind::Open => "open",
            TaskKind::Close => "close",
            TaskKind::PickPlace => "pick_place",
            TaskKind::Sequence => "sequence",
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Per-stage settings. Each table becomes part of its stage's parameters, so editing `[ik]`
// rebuilds IK and what depends on it, nothing upstream.

/// `[spheres]`: collision-sphere fitting.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpheresSettings {
    /// Voxel edge used to fit spheres, metres.
    pub voxel_size_m: f64,
    /// Inward offset of the surface before fitting, metres (keeps the fit conservative).
    pub shrink_m: f64,
    /// How far a sphere may stick out of its link's mesh, metres.
    pub tolerance_m: f64,
    /// Upper bound on spheres per link.
    pub max_per_link: u32,
    /// Configurations sampled to select self-collision pairs.
    pub self_collision_samples: u32,
}

impl Default for SpheresSettings {
    fn default() -> Self {
        SpheresSettings {
            voxel_size_m: 0.02,
            shrink_m: 0.002,
            tolerance_m: 0.03,
            max_per_link: 256,
            self_collision_samples: 1000,
        }
    }
}

/// `[esdf]`: the scene's signed distance field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EsdfSettings {
    /// Voxel edge, metres (the paper's code: 0.02).
    pub voxel_size_m: f64,
    /// Margin around the box spanned by the object's start and goal states, metres.
    pub crop_margin_m: f64,
}

impl Default for EsdfSettings {
    fn default() -> Self {
        EsdfSettings { voxel_size_m: 0.02, crop_margin_m: 1.5 }
    }
}

/// `[ik]`: batched inverse kinematics and clustering.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IkSettings {
    /// Random seeds per state.
    pub seeds: u32,
    /// Clusters kept per state.
    pub clusters: u32,
    pub max_iterations: u32,
    pub position_tolerance_m: f64,
    pub rotation_tolerance_rad: f64,
    /// Clearance every accepted solution keeps from obstacles, metres.
    pub collision_margin_m: f64,
}

impl Default for IkSettings {
    fn default() -> Self {
        IkSettings {
            seeds: 2000,
            clusters: 16,
            max_iterations: 100,
            position_tolerance_m: 0.005,
            rotation_tolerance_rad: 0.05,
            collision_margin_m: 0.01,
        }
    }
}

/// Compute backend for the planner.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Backend {
    Auto,
    Cpu,
    Gpu,
}

/// `[trajopt]`: trajectory optimisation and post-processing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrajoptSettings {
    /// Waypoints per trajectory (the paper: 32).
    pub steps: u32,
    /// Noisy straight-line seeds per start/goal pair.
    pub seeds_per_pair: u32,
    /// Upper bound on start/goal pairs per task.
    pub max_pairs: u32,
    pub iterations: u32,
    /// Time step after time-parameterisation, seconds.
    pub dt_s: f64,
    /// Safety margin to obstacles, metres.
    pub collision_margin_m: f64,
    /// Post-processing: largest translational deviation of the object tip, metres.
    pub max_tip_translation_m: f64,
    /// Post-processing: largest rotational deviation of the object tip, radians.
    pub max_tip_rotation_rad: f64,
    /// The planner's backend when the command line names none. Not a parameter of any
    /// artefact: what ran enters the key as the stage's backend fingerprint instead.
    #[serde(skip_serializing)]
    pub backend: Backend,
    /// Switch grasps on the way when no single grasp reaches from start to goal (paper 4.3).
    pub grasp_switch: bool,
}

impl Default for TrajoptSettings {
    fn default() -> Self {
        TrajoptSettings {
            steps: 32,
            seeds_per_pair: 4,
            max_pairs: 64,
            iterations: 100,
            dt_s: 0.05,
            collision_margin_m: 0.01,
            max_tip_translation_m: 0.01,
            max_tip_rotation_rad: 0.05,
            backend: Backend::Cpu,
            grasp_switch: true,
        }
    }
}

/// `[render]`: cameras and images.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderSettings {
    pub enabled: bool,
    /// Default image size of cameras that do not give their own, pixels.
    pub width: u32,
    pub height: u32,
    /// Points kept per cloud after farthest-point sampling.
    pub points: u32,
    /// Render every `stride`-th step of each trajectory (and always its last).
    pub stride: u32,
    /// Optional world-frame box `[[x, y, z], [x, y, z]]` (metres) that point clouds are cropped to.
    pub crop_m: Option<[[f64; 3]; 2]>,
    pub cameras: Vec<CameraSettings>,
}

/// One camera (`[[render.cameras]]`): mounted on a link, posed like a ROS `camera_link` (x
/// forward, y left, z up) by `xyz` (m) and `rpy` (rad) in that link's frame. Images use the
/// OpenCV optical frame (x right, y down, z forward).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSettings {
    pub name: String,
    /// `world`, `base` (the robot's base link), `tcp` (the tool centre point) or any AKR link.
    pub link: String,
    #[serde(default)]
    pub xyz: [f64; 3],
    #[serde(default)]
    pub rpy: [f64; 3],
    /// Vertical field of view, radians (when fx/fy are not given).
    #[serde(default = "default_fov")]
    pub fov_y_rad: f64,
    pub width: Option<u32>,
    pub height: Option<u32>,
    pub fx: Option<f64>,
    pub fy: Option<f64>,
    pub cx: Option<f64>,
    pub cy: Option<f64>,
}

fn default_fov() -> f64 {
    1.0
}

impl CameraSettings {
    fn new(name: &str, link: &str, xyz: [f64; 3], rpy: [f64; 3]) -> CameraSettings {
        CameraSettings {
            name: name.into(),
            link: link.into(),
            xyz,
            rpy,
            fov_y_rad: default_fov(),
            width: None,
            height: None,
            fx: None,
            fy: None,
            cx: None,
            cy: None,
        }
    }
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            enabled: true,
            width: 320,
            height: 240,
            points: 4096,
            stride: 10,
            crop_m: None,
            // A head camera 1.2 m above the base looking ahead and down, and a wrist camera
            // behind the TCP looking along its approach.
            cameras: vec![
                CameraSettings::new("head", "base", [0.0, 0.0, 1.2], [0.0, 0.85, 0.0]),
                CameraSettings::new("wrist", "tcp", [0.08, 0.0, -0.1], [0.0, -std::f64::consts::FRAC_PI_2, 0.0]),
            ],
        }
    }
}

/// Output formats of the dataset.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Format {
    Parquet,
    Lerobot,
    Mcap,
}

/// `[dataset]`: what the dataset stage writes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DatasetSettings {
    pub formats: Vec<Format>,
    /// Frames per second of exported episodes; must be `1 / [trajopt] dt_s`.
    pub fps: f64,
    /// Steps files are closed once their size passes this, megabytes.
    pub file_target_mb: u32,
    /// zstd level of every Parquet file (1 fastest; higher levels give smaller files slower).
    pub zstd_level: i32,
}

impl Default for DatasetSettings {
    fn default() -> Self {
        DatasetSettings { formats: vec![Format::Parquet], fps: 20.0, file_target_mb: 128, zstd_level: 1 }
    }
}

// ---------------------------------------------------------------------------------------------
// The checked spec.

/// A checked path: canonical, inside an allowed root, with its key label.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SourcePath {
    pub label: String,
    pub path: PathBuf,
}

/// A place in the pipeline file.
pub type Place = crate::engine::graph::Origin;

#[derive(Clone, Debug)]
pub struct Robot {
    pub name: String,
    pub description: SourcePath,
    pub place: Place,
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
    pub name: String,
    pub source: ObjectSource,
    /// Uniform scale factor (dimensionless).
    pub scale: f64,
    /// A grasp file replacing generated grasps.
    pub grasps: Option<SourcePath>,
    pub place: Place,
}

impl Object {
    /// Whether the object is rigid (a generated box, can, bottle, mug or bowl, or a mesh);
    /// `from` objects take their source's answer at plan time and count as not rigid here.
    pub fn is_rigid(&self) -> bool {
        match &self.source {
            ObjectSource::Mesh(_) => true,
            ObjectSource::Generated { generator, .. } => crate::world::rigid::RigidFamily::from_name(generator).is_ok(),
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
        objects: Vec<(String, crate::world::kitchen::Mount)>,
    },
}

#[derive(Clone, Debug)]
pub struct Scene {
    pub name: String,
    pub source: SceneSource,
    pub place: Place,
}

impl Scene {
    /// Whether the scene is known to place object `name` (a file scene may place anything; its
    /// `esdf` stage reports a missing placement).
    pub fn may_place(&self, name: &str) -> bool {
        match &self.source {
            SceneSource::File(_) => true,
            SceneSource::Kitchen { objects, .. } => objects.iter().any(|(n, _)| n == name),
        }
    }
}

/// One task after matrix expansion.
#[derive(Clone, Debug)]
pub struct Task {
    /// Unique id: `<name>/<robot>/<object>/<scene>/<goal>`.
    pub id: String,
    pub kind: TaskKind,
    pub robot: String,
    pub object: String,
    pub scene: String,
    /// The actuated joint (empty for `pick_place`).
    pub joint: String,
    pub handle: String,
    /// Joint state at start and goal, radians (revolute) or metres (prismatic); 0 for
    /// `pick_place`.
    pub start: f64,
    pub goal: f64,
    /// `pick_place`: the support surface (name or name prefix) to place the object on.
    pub to: Option<String>,
    pub place: Place,
    /// A step of a sequence: the sequence's id (the step's own trajectories are not episodes).
    pub part_of: Option<String>,
    /// The other objects of the step's sequence, as this step finds them (earlier steps' at
    /// their goal states, later steps' at their start states); empty outside sequences.
    pub world: Vec<ObjectState>,
}

/// An object of a sequence as a step finds it: `joint` at `state` (radians or metres), the
/// object's other joints at zero; a rigid object (`joint` None) where the scene places it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ObjectState {
    pub object: String,
    pub joint: Option<String>,
    pub state: f64,
}

/// A `sequence` task after matrix expansion: its steps are tasks of [`Spec::tasks`] (with
/// `part_of` set), in order.
#[derive(Clone, Debug)]
pub struct Sequence {
    /// `<name>/<robot>/<scene>`.
    pub id: String,
    pub robot: String,
    pub scene: String,
    /// Indices into [`Spec::tasks`], in step order.
    pub steps: Vec<usize>,
    pub place: Place,
}

impl Sequence {
    /// The sequence's name in the pipeline (the first part of its id).
    pub fn name(&self) -> &str {
        self.id.split('/').next().unwrap_or(&self.id)
    }
}

impl Task {
    /// The task's name in the pipeline (the first part of its id).
    pub fn name(&self) -> &str {
        self.id.split('/').next().unwrap_or(&self.id)
    }
}

/// All stage settings.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Settings {
    pub spheres: SpheresSettings,
    pub esdf: EsdfSettings,
    pub ik: IkSettings,
    pub trajopt: TrajoptSettings,
    pub render: RenderSettings,
    pub dataset: DatasetSettings,
}

/// A loaded, checked pipeline.
#[derive(Clone, Debug)]
pub struct Spec {
    pub file: PathBuf,
    pub project_root: PathBuf,
    pub shared_root: Option<PathBuf>,
    pub name: String,
    pub seed: u64,
    /// Where exported artefacts (the dataset) are written.
    pub output: PathBuf,
    pub robots: BTreeMap<String, Robot>,
    pub objects: BTreeMap<String, Object>,
    pub scenes: BTreeMap<String, Scene>,
    /// Generated families by name, with their members (`<name>-1`, ...), in order.
    pub object_families: BTreeMap<String, Vec<String>>,
    pub scene_families: BTreeMap<String, Vec<String>>,
    pub tasks: Vec<Task>,
    /// Multi-step tasks; their steps are in `tasks`.
    pub sequences: Vec<Sequence>,
    pub settings: Settings,
}

/// The project root of a pipeline file: the nearest folder at or above the file's folder that
/// holds `automoma.project`, `.git` or `Cargo.toml`; failing that, the nearest that holds a
/// `pipelines/` folder; failing that, the file's folder.
pub fn project_root_of(file: &Path) -> PathBuf {
    let dir = file.parent().unwrap_or(Path::new("."));
    let find =
        |markers: &[&str]| dir.ancestors().find(|d| markers.iter().any(|m| d.join(m).exists())).map(Path::to_path_buf);
    find(&["automoma.project", ".git", "Cargo.toml"])
        .or_else(|| find(&["pipelines"]))
        .unwrap_or_else(|| dir.to_path_buf())
}

/// The shared assets root: `$AUTOMOMA_SHARED`, else `<project>/../shared`, else `<project>/shared`.
pub fn shared_root_of(project: &Path) -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("AUTOMOMA_SHARED") {
        return std::fs::canonicalize(p).ok();
    }
    [project.join("../shared"), project.join("shared")].into_iter().find_map(|p| std::fs::canonicalize(p).ok())
}

struct Ctx<'a> {
    file: &'a Path,
    text: &'a str,
    dir: PathBuf,
    project_root: PathBuf,
    shared_root: Option<PathBuf>,
}

impl Ctx<'_> {
    fn place(&self, span: &Range<usize>) -> Place {
        let (line, column) = line_col(self.text, span.start);
        Place { line, column }
    }

    fn err(&self, span: Range<usize>, message: impl Into<String>) -> PipelineError {
        let (line, column) = line_col(self.text, span.start);
        PipelineError::At {
            file: self.file.to_path_buf(),
            line,
            column,
            message: message.into(),
            snippet: snippet(self.text, line, column),
        }
    }

    fn path(&self, field: &str, p: &Spanned<String>) -> Result<SourcePath, PipelineError> {
        let raw = Path::new(p.get_ref());
        if raw.is_absolute() {
            return Err(self.err(
                p.span(),
                format!(
                    "{field}: expected a path relative to the pipeline file, found absolute path `{}`",
                    raw.display()
                ),
            ));
        }
        let joined = self.dir.join(raw);
        let canon = std::fs::canonicalize(&joined)
            .map_err(|e| self.err(p.span(), format!("{field}: file `{}` not found ({e})", joined.display())))?;
        if !canon.is_file() {
            return Err(self.err(p.span(), format!("{field}: `{}` is not a file", joined.display())));
        }
        label_of(&canon, &self.project_root, self.shared_root.as_deref())
            .map(|label| SourcePath { label, path: canon })
            .ok_or_else(|| {
                self.err(
                    p.span(),
                    format!(
                        "{field}: `{}` is outside the project ({}) and the shared assets folder ({}); refusing it",
                        p.get_ref(),
                        self.project_root.display(),
                        self.shared_root.as_deref().map(|s| s.display().to_string()).unwrap_or_else(|| "none".into())
                    ),
                )
            })
    }
}

/// The key label of a canonical path, if it lies under an allowed root.
pub fn label_of(canon: &Path, project_root: &Path, shared_root: Option<&Path>) -> Option<String> {
    let slash =
        |p: &Path| p.components().map(|c| c.as_os_str().to_string_lossy().into_owned()).collect::<Vec<_>>().join("/");
    if let Ok(rel) = canon.strip_prefix(project_root) {
        return Some(slash(rel));
    }
    if let Some(s) = shared_root
        && let Ok(rel) = canon.strip_prefix(s)
    {
        return Some(format!("shared/{}", slash(rel)));
    }
    None
}

/// Removes `.` and folds `..` without touching the file system.
fn normalise(p: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            std::path::Component::CurDir => {}
            std::path::Component::ParentDir => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    out
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map(|l| l.chars().count()).unwrap_or(0) + 1;
    (line, col)
}

fn snippet(text: &str, line: usize, column: usize) -> String {
    let l = text.lines().nth(line - 1).unwrap_or("");
    format!("  {line:>4} | {l}\n       | {}^", " ".repeat(column.saturating_sub(1)))
}

fn check_name(ctx: &Ctx<'_>, what: &str, name: &str, span: Range<usize>) -> Result<(), PipelineError> {
    let ok = !name.is_empty() && name.chars().all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c));
    if ok {
        Ok(())
    } else {
        Err(ctx.err(span, format!("{what} name `{name}`: expected letters, digits, `_`, `-` or `.`")))
    }
}

/// What a sequence's steps may name.
struct Known<'a> {
    robots: &'a BTreeMap<String, Robot>,
    objects: &'a BTreeMap<String, Object>,
    scenes: &'a BTreeMap<String, Scene>,
    object_families: &'a BTreeMap<String, Vec<String>>,
    scene_families: &'a BTreeMap<String, Vec<String>>,
}

/// One checked step of a sequence.
struct CheckedStep {
    kind: TaskKind,
    object: String,
    joint: String,
    handle: String,
    start: f64,
    goal: f64,
    to: Option<String>,
    place: Place,
}

/// Checks and expands a `sequence` task: one sequence per robot and per scene that may place
/// every step's object; step `k` becomes the task `<sequence id>/<k>-<kind>`.
#[allow(clippy::too_many_arguments)]
fn sequence(
    ctx: &Ctx<'_>,
    ti: usize,
    t: &RawTask,
    span: Range<usize>,
    known: &Known<'_>,
    tasks: &mut Vec<Task>,
    sequences: &mut Vec<Sequence>,
    ids: &mut HashSet<String>,
) -> Result<(), PipelineError> {
    let here = |m: String| ctx.err(span.clone(), m);
    if t.object.is_some()
        || t.joint.is_some()
        || t.handle.is_some()
        || t.start.is_some()
        || t.goal.is_some()
        || t.to.is_some()
    {
        return Err(here(format!(
            "tasks[{ti}]: a `sequence` names its objects, joints, goals and surfaces per step (`steps`), not at the top"
        )));
    }
    let steps = t.steps.as_ref().ok_or_else(|| {
        here(format!("tasks[{ti}]: `sequence` tasks need `steps` (an array of tables, one per step)"))
    })?;
    let n = steps.get_ref().len();
    if n < 2 {
        return Err(ctx.err(steps.span(), format!("tasks[{ti}].steps: a sequence has at least two steps, found {n}")));
    }
    let base = match &t.name {
        Some(name) => {
            check_name(ctx, "task", name.get_ref(), name.span())?;
            name.get_ref().clone()
        }
        None => "sequence".into(),
    };
    let mut checked: Vec<CheckedStep> = Vec::new();
    for (si, s) in steps.get_ref().iter().enumerate() {
        let (sspan, s) = (s.span(), s.get_ref());
        let at = format!("tasks[{ti}].steps[{si}]");
        let o = s.object.get_ref();
        if !known.objects.contains_key(o) {
            let m = match known.object_families.get(o) {
                Some(members) => format!(
                    "{at}.object: a step names one object; `{o}` is a family of {} (name a member, such as `{}`)",
                    members.len(),
                    members[0]
                ),
                None => format!(
                    "{at}.object: no object named `{o}` (defined: {})",
                    known.objects.keys().cloned().collect::<Vec<_>>().join(", ")
                ),
            };
            return Err(ctx.err(s.object.span(), m));
        }
        if checked.iter().any(|c| &c.object == o) {
            return Err(ctx.err(
                s.object.span(),
                format!("{at}.object: `{o}` is moved by an earlier step already (each step moves a different object)"),
            ));
        }
        let start = s.start.as_ref().map(|v| *v.get_ref()).unwrap_or(0.0);
        let step = match s.kind {
            TaskKind::Open | TaskKind::Close => {
                if let Some(to) = &s.to {
                    return Err(ctx.err(to.span(), format!("{at}.to: only `pick_place` steps have a target surface")));
                }
                let missing = |f: &str| ctx.err(sspan.clone(), format!("{at}: `{}` steps need `{f}`", s.kind.name()));
                let goal = s.goal.as_ref().ok_or_else(|| missing("goal"))?;
                for v in [Some(goal), s.start.as_ref()].into_iter().flatten() {
                    if !v.get_ref().is_finite() {
                        return Err(ctx.err(v.span(), format!("{at}: expected a finite number")));
                    }
                }
                CheckedStep {
                    kind: s.kind,
                    object: o.clone(),
                    joint: s.joint.clone().ok_or_else(|| missing("joint"))?,
                    handle: s.handle.clone().ok_or_else(|| missing("handle"))?,
                    start,
                    goal: *goal.get_ref(),
                    to: None,
                    place: ctx.place(&sspan),
                }
            }
            TaskKind::PickPlace => {
                let to = s.to.as_ref().ok_or_else(|| {
                    ctx.err(
                        sspan.clone(),
                        format!("{at}: `pick_place` steps need `to` (the surface to place the object on)"),
                    )
                })?;
                if s.joint.is_some() || s.goal.is_some() || s.start.is_some() {
                    return Err(
                        ctx.err(sspan.clone(), format!("{at}: `pick_place` steps have no `joint`, `start` or `goal`"))
                    );
                }
                check_name(ctx, "surface", to.get_ref(), to.span())?;
                if !known.objects[o].is_rigid() {
                    return Err(ctx.err(s.object.span(), format!("{at}.object: `{o}` is not a rigid object (pick_place takes a generator box, can, bottle, mug or bowl, or a `mesh`)")));
                }
                // Where the object ends is drawn when its field is built, so no later step could
                // know where it stands.
                if si + 1 != n {
                    return Err(
                        ctx.err(sspan.clone(), format!("{at}: a `pick_place` step must be the sequence's last"))
                    );
                }
                CheckedStep {
                    kind: s.kind,
                    object: o.clone(),
                    joint: String::new(),
                    handle: s.handle.clone().unwrap_or_else(|| "body".into()),
                    start: 0.0,
                    goal: 0.0,
                    to: Some(to.get_ref().clone()),
                    place: ctx.place(&sspan),
                }
            }
            TaskKind::Sequence => {
                return Err(
                    ctx.err(sspan, format!("{at}.kind: a step is `open`, `close` or `pick_place`, not a `sequence`"))
                );
            }
        };
        checked.push(step);
    }
    for r in &t.robot.get_ref().0 {
        if !known.robots.contains_key(r) {
            return Err(ctx.err(
                t.robot.span(),
                format!(
                    "tasks[{ti}].robot: no robot named `{r}` (defined: {})",
                    known.robots.keys().cloned().collect::<Vec<_>>().join(", ")
                ),
            ));
        }
    }
    let mut scenes = Vec::new();
    for s in &t.scene.get_ref().0 {
        match (known.scenes.contains_key(s), known.scene_families.get(s)) {
            (_, Some(members)) => scenes.extend(members.iter().cloned()),
            (true, None) => scenes.push(s.clone()),
            _ => {
                return Err(ctx.err(
                    t.scene.span(),
                    format!(
                        "tasks[{ti}].scene: no scene named `{s}` (defined: {})",
                        known.scenes.keys().cloned().collect::<Vec<_>>().join(", ")
                    ),
                ));
            }
        }
    }
    let place = ctx.place(&span);
    let before = sequences.len();
    for r in &t.robot.get_ref().0 {
        for sc in scenes.iter().filter(|sc| checked.iter().all(|c| known.scenes[*sc].may_place(&c.object))) {
            let id = format!("{base}/{r}/{sc}");
            if !ids.insert(id.clone()) {
                return Err(here(format!("tasks[{ti}]: task `{id}` is already defined by an earlier entry")));
            }
            let first = tasks.len();
            for (si, c) in checked.iter().enumerate() {
                let world = checked
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != si)
                    .map(|(j, o)| ObjectState {
                        object: o.object.clone(),
                        joint: (!o.joint.is_empty()).then(|| o.joint.clone()),
                        state: if j < si { o.goal } else { o.start },
                    })
                    .collect();
                tasks.push(Task {
                    id: format!("{id}/{si}-{}", c.kind.name()),
                    kind: c.kind,
                    robot: r.clone(),
                    object: c.object.clone(),
                    scene: sc.clone(),
                    joint: c.joint.clone(),
                    handle: c.handle.clone(),
                    start: c.start,
                    goal: c.goal,
                    to: c.to.clone(),
                    place: c.place,
                    part_of: Some(id.clone()),
                    world,
                });
            }
            sequences.push(Sequence {
                id,
                robot: r.clone(),
                scene: sc.clone(),
                steps: (first..tasks.len()).collect(),
                place,
            });
        }
    }
    if sequences.len() == before {
        return Err(here(format!(
            "tasks[{ti}]: no scene of the sequence places every step's object (a generated scene places the objects in its `objects` table)"
        )));
    }
    Ok(())
}

/// A joint state as it appears in ids: shortest round-trip form, always with a decimal point
/// (`1.0`, `0.35`).
pub fn fmt_state(x: f64) -> String {
    let s = format!("{x}");
    if s.contains('.') || s.contains('e') { s } else { format!("{s}.0") }
}

impl Spec {
    /// Loads and checks a pipeline file.
    pub fn load(file: &Path) -> Result<Spec, PipelineError> {
        let text =
            std::fs::read_to_string(file).map_err(|e| PipelineError::Read { file: file.to_path_buf(), source: e })?;
        Spec::parse(file, &text)
    }

    /// Checks pipeline `text` as if read from `file` (which locates relative paths).
    pub fn parse(file: &Path, text: &str) -> Result<Spec, PipelineError> {
        let abs_file = std::path::absolute(file).unwrap_or_else(|_| file.to_path_buf());
        let dir = abs_file.parent().map(Path::to_path_buf).unwrap_or_default();
        let dir = std::fs::canonicalize(&dir).unwrap_or(dir);
        let project_root = project_root_of(&dir.join("x"));
        let shared_root = shared_root_of(&project_root);
        let ctx =
            Ctx { file, text, dir: dir.clone(), project_root: project_root.clone(), shared_root: shared_root.clone() };

        let raw: RawPipeline = toml::from_str(text).map_err(|e| {
            let span = e.span().unwrap_or(0..0);
            ctx.err(span, e.message().trim().to_string())
        })?;

        let name = raw.pipeline.name.get_ref().clone();
        check_name(&ctx, "pipeline", &name, raw.pipeline.name.span())?;
        let output = match &raw.pipeline.output {
            Some(o) => {
                let p = Path::new(o.get_ref());
                let joined = normalise(&dir.join(p));
                if p.is_absolute() || !joined.starts_with(&project_root) || joined == project_root {
                    return Err(ctx.err(
                        o.span(),
                        format!(
                            "pipeline.output: expected a relative path to a folder inside the project ({}), found `{}`",
                            project_root.display(),
                            o.get_ref()
                        ),
                    ));
                }
                joined
            }
            None => project_root.join("out").join(&name),
        };

        let mut robots = BTreeMap::new();
        for (n, r) in &raw.robots {
            check_name(&ctx, "robot", n, r.span())?;
            let description = ctx.path(&format!("robots.{n}.description"), &r.get_ref().description)?;
            robots.insert(n.clone(), Robot { name: n.clone(), description, place: ctx.place(&r.span()) });
        }

        let mut objects = BTreeMap::new();
        let mut object_families: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for (n, o) in &raw.objects {
            check_name(&ctx, "object", n, o.span())?;
            let ro = o.get_ref();
            let given: Vec<&str> = [
                ("urdf", ro.urdf.is_some()),
                ("from", ro.from.is_some()),
                ("generator", ro.generator.is_some()),
                ("mesh", ro.mesh.is_some()),
            ]
            .into_iter()
            .filter(|x| x.1)
            .map(|x| x.0)
            .collect();
            if given.len() != 1 {
                return Err(ctx.err(
                    o.span(),
                    format!("objects.{n}: expected exactly one of `urdf = \"...\"`, `from = \"<object>\"`, `generator = \"<family>\"` or `mesh = \"...\"`, found {}", if given.is_empty() { "none".into() } else { given.join(" and ") }),
                ));
            }
            if let (Some(p), None) = (&ro.params, &ro.generator) {
                return Err(ctx.err(
                    p.span(),
                    format!("objects.{n}.params: only a generated object (`generator = ...`) takes parameters"),
                ));
            }
            if let (Some(c), None) = (&ro.count, &ro.generator) {
                return Err(ctx.err(
                    c.span(),
                    format!("objects.{n}.count: only a generated object (`generator = ...`) comes in families"),
                ));
            }
            let scale = match &ro.scale {
                Some(s) => {
                    let v = *s.get_ref();
                    if !(v.is_finite() && v > 0.0) {
                        return Err(
                            ctx.err(s.span(), format!("objects.{n}.scale: expected a finite number > 0, found {v}"))
                        );
                    }
                    v
                }
                None => 1.0,
            };
            let grasps = ro.grasps.as_ref().map(|g| ctx.path(&format!("objects.{n}.grasps"), g)).transpose()?;
            let place = ctx.place(&o.span());
            let mut push = |name: String, source: ObjectSource| {
                objects.insert(name.clone(), Object { name, source, scale, grasps: grasps.clone(), place });
            };
            if let Some(u) = &ro.urdf {
                push(n.clone(), ObjectSource::Urdf(ctx.path(&format!("objects.{n}.urdf"), u)?));
            } else if let Some(m) = &ro.mesh {
                push(n.clone(), ObjectSource::Mesh(ctx.path(&format!("objects.{n}.mesh"), m)?));
            } else if let Some(f) = &ro.from {
                if !raw.objects.contains_key(f.get_ref()) {
                    return Err(ctx.err(f.span(), format!("objects.{n}.from: no object named `{}`", f.get_ref())));
                }
                push(n.clone(), ObjectSource::From(f.get_ref().clone()));
            } else if let Some(g) = &ro.generator {
                let table = ro.params.as_ref().map(|p| p.get_ref().clone()).unwrap_or_default();
                let params_span = ro.params.as_ref().map(|p| p.span()).unwrap_or_else(|| g.span());
                let bad_params = |e: String| ctx.err(params_span.clone(), format!("objects.{n}.params: {e}"));
                let params = if let Ok(f) = crate::world::procgen::Family::from_name(g.get_ref()) {
                    let p: crate::world::procgen::Params = toml::Value::Table(table)
                        .try_into()
                        .map_err(|e: toml::de::Error| bad_params(e.message().to_string()))?;
                    p.resolve(f, ro.seed.unwrap_or(0)).map_err(|e| bad_params(e.to_string()))?;
                    serde_json::to_value(&p).expect("params serialise")
                } else if crate::world::rigid::RigidFamily::from_name(g.get_ref())
                    .is_ok_and(|f| f != crate::world::rigid::RigidFamily::Mesh)
                {
                    let p: crate::world::rigid::RigidParams = toml::Value::Table(table)
                        .try_into()
                        .map_err(|e: toml::de::Error| bad_params(e.message().to_string()))?;
                    serde_json::to_value(&p).expect("params serialise")
                } else {
                    let families: Vec<&str> = crate::world::procgen::Family::ALL
                        .iter()
                        .map(|f| f.name())
                        .chain(["box", "can", "bottle", "mug", "bowl"])
                        .collect();
                    return Err(ctx.err(
                        g.span(),
                        format!(
                            "objects.{n}.generator: unknown generator `{}` (expected one of: {})",
                            g.get_ref(),
                            families.join(", ")
                        ),
                    ));
                };
                let seed = ro.seed.unwrap_or(0);
                match &ro.count {
                    None => push(n.clone(), ObjectSource::Generated { generator: g.get_ref().clone(), params, seed }),
                    Some(c) => {
                        let count = *c.get_ref();
                        if count == 0 {
                            return Err(ctx.err(c.span(), format!("objects.{n}.count: expected at least 1")));
                        }
                        let mut members = Vec::new();
                        for i in 1..=count {
                            let m = format!("{n}-{i}");
                            if raw.objects.contains_key(&m) {
                                return Err(ctx.err(
                                    c.span(),
                                    format!("objects.{n}.count: member `{m}` clashes with an object of that name"),
                                ));
                            }
                            push(
                                m.clone(),
                                ObjectSource::Generated {
                                    generator: g.get_ref().clone(),
                                    params: params.clone(),
                                    seed: seed.wrapping_add(i as u64 - 1),
                                },
                            );
                            members.push(m);
                        }
                        object_families.insert(n.clone(), members);
                    }
                }
            }
        }

        let mut scenes = BTreeMap::new();
        let mut scene_families: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for (n, s) in &raw.scenes {
            check_name(&ctx, "scene", n, s.span())?;
            let rs = s.get_ref();
            let place = ctx.place(&s.span());
            match (&rs.file, &rs.generator) {
                (Some(f), None) => {
                    for (field, set) in [
                        ("seed", rs.seed.is_some()),
                        ("count", rs.count.is_some()),
                        ("confinement", rs.confinement.is_some()),
                        ("objects", rs.objects.is_some()),
                        ("wall_mount_m", rs.wall_mount_m.is_some()),
                    ] {
                        if set {
                            return Err(ctx.err(s.span(), format!("scenes.{n}.{field}: only a generated scene (`generator = \"kitchen\"`) takes `{field}`")));
                        }
                    }
                    let file = ctx.path(&format!("scenes.{n}.file"), f)?;
                    scenes.insert(n.clone(), Scene { name: n.clone(), source: SceneSource::File(file), place });
                }
                (None, Some(g)) => {
                    if g.get_ref() != "kitchen" {
                        return Err(ctx.err(
                            g.span(),
                            format!(
                                "scenes.{n}.generator: unknown scene generator `{}` (expected `kitchen`)",
                                g.get_ref()
                            ),
                        ));
                    }
                    let count = rs.count.as_ref().map(|c| *c.get_ref()).unwrap_or(1);
                    if count == 0 {
                        return Err(ctx.err(
                            rs.count.as_ref().map(|c| c.span()).unwrap_or(s.span()),
                            format!("scenes.{n}.count: expected at least 1"),
                        ));
                    }
                    let (c0, c1) = match &rs.confinement {
                        None => (0.5, 0.5),
                        Some(c) => match c.get_ref().0.as_slice() {
                            [v] => (*v, *v),
                            [a, b] => (*a, *b),
                            _ => {
                                return Err(ctx.err(
                                    c.span(),
                                    format!("scenes.{n}.confinement: expected a number or [first, last]"),
                                ));
                            }
                        },
                    };
                    if ![c0, c1].iter().all(|c| (0.0..=1.0).contains(c)) {
                        let span = rs.confinement.as_ref().map(|c| c.span()).unwrap_or(s.span());
                        return Err(ctx.err(
                            span,
                            format!(
                                "scenes.{n}.confinement: expected values in [0, 1] (0 open, 1 tight), found {c0}, {c1}"
                            ),
                        ));
                    }
                    let wall_mount_m = rs.wall_mount_m.unwrap_or(1.0);
                    if !(0.3..=2.0).contains(&wall_mount_m) {
                        return Err(ctx.err(
                            s.span(),
                            format!("scenes.{n}.wall_mount_m: expected 0.3 to 2.0 m, found {wall_mount_m}"),
                        ));
                    }
                    let embeds: Vec<(String, crate::world::kitchen::Mount)> = rs
                        .objects
                        .as_ref()
                        .map(|o| o.get_ref().iter().map(|(k, v)| (k.clone(), *v)).collect())
                        .unwrap_or_default();
                    for (o, _) in &embeds {
                        if !objects.contains_key(o) && !object_families.contains_key(o) {
                            let span = rs.objects.as_ref().map(|o| o.span()).unwrap_or(s.span());
                            return Err(
                                ctx.err(span, format!("scenes.{n}.objects: no object or object family named `{o}`"))
                            );
                        }
                    }
                    let seed = rs.seed.unwrap_or(0);
                    let mut members = Vec::new();
                    for i in 1..=count {
                        let m = if rs.count.is_some() { format!("{n}-{i}") } else { n.clone() };
                        let t = if count > 1 { (i - 1) as f64 / (count - 1) as f64 } else { 0.0 };
                        // Member i of a scene family embeds member i (cyclically) of an object family.
                        let objs = embeds
                            .iter()
                            .map(|(o, mount)| match object_families.get(o) {
                                Some(ms) => (ms[(i as usize - 1) % ms.len()].clone(), *mount),
                                None => (o.clone(), *mount),
                            })
                            .collect();
                        let source = SceneSource::Kitchen {
                            seed: seed.wrapping_add(i as u64 - 1),
                            confinement: c0 + (c1 - c0) * t,
                            wall_mount_m,
                            objects: objs,
                        };
                        if rs.count.is_some() && raw.scenes.contains_key(&m) {
                            return Err(ctx.err(
                                s.span(),
                                format!("scenes.{n}.count: member `{m}` clashes with a scene of that name"),
                            ));
                        }
                        scenes.insert(m.clone(), Scene { name: m.clone(), source, place });
                        members.push(m);
                    }
                    if rs.count.is_some() {
                        scene_families.insert(n.clone(), members);
                    }
                }
                _ => {
                    return Err(ctx.err(
                        s.span(),
                        format!("scenes.{n}: expected exactly one of `file = \"...\"` or `generator = \"kitchen\"`"),
                    ));
                }
            }
        }

        let settings = Settings {
            spheres: raw.spheres,
            esdf: raw.esdf,
            ik: raw.ik,
            trajopt: raw.trajopt,
            render: raw.render,
            dataset: raw.dataset,
        };
        check_settings(&ctx, &settings)?;

        let mut tasks = Vec::new();
        let mut sequences = Vec::new();
        let mut ids = HashSet::new();
        for (ti, t) in raw.tasks.iter().enumerate() {
            let span = t.span();
            let t = t.get_ref();
            if t.kind == TaskKind::Sequence {
                let known = Known {
                    robots: &robots,
                    objects: &objects,
                    scenes: &scenes,
                    object_families: &object_families,
                    scene_families: &scene_families,
                };
                sequence(&ctx, ti, t, span, &known, &mut tasks, &mut sequences, &mut ids)?;
                continue;
            }
            if let Some(s) = &t.steps {
                return Err(ctx.err(s.span(), format!("tasks[{ti}].steps: only `sequence` tasks have steps")));
            }
            let object = t.object.as_ref().ok_or_else(|| {
                ctx.err(span.clone(), format!("tasks[{ti}]: `{}` tasks need `object`", t.kind.name()))
            })?;
            let base = match &t.name {
                Some(n) => {
                    check_name(&ctx, "task", n.get_ref(), n.span())?;
                    n.get_ref().clone()
                }
                None => format!("{}-{}", t.kind.name(), t.joint.as_deref().unwrap_or("body")),
            };
            // What each kind needs, and what it may not have.
            let (joint, handle, goals, targets): (String, String, Vec<f64>, Vec<Option<String>>) = match t.kind {
                TaskKind::Open | TaskKind::Close => {
                    let missing =
                        |f: &str| ctx.err(span.clone(), format!("tasks[{ti}]: `{}` tasks need `{f}`", t.kind.name()));
                    if let Some(to) = &t.to {
                        return Err(ctx
                            .err(to.span(), format!("tasks[{ti}].to: only `pick_place` tasks have a target surface")));
                    }
                    let goal = t.goal.as_ref().ok_or_else(|| missing("goal"))?;
                    for g in &goal.get_ref().0 {
                        if !g.is_finite() {
                            return Err(ctx.err(goal.span(), format!("tasks[{ti}].goal: expected finite numbers")));
                        }
                    }
                    (
                        t.joint.clone().ok_or_else(|| missing("joint"))?,
                        t.handle.clone().ok_or_else(|| missing("handle"))?,
                        goal.get_ref().0.clone(),
                        vec![None],
                    )
                }
                TaskKind::PickPlace => {
                    let to = t.to.as_ref().ok_or_else(|| {
                        ctx.err(
                            span.clone(),
                            format!("tasks[{ti}]: `pick_place` tasks need `to` (the surface to place the object on)"),
                        )
                    })?;
                    if t.joint.is_some() || t.goal.is_some() || t.start.is_some() {
                        return Err(ctx.err(span.clone(), format!("tasks[{ti}]: `pick_place` tasks have no `joint`, `start` or `goal` (they move the whole object to `to`)")));
                    }
                    for n in &to.get_ref().0 {
                        check_name(&ctx, "surface", n, to.span())?;
                    }
                    (
                        "".into(),
                        t.handle.clone().unwrap_or_else(|| "body".into()),
                        vec![0.0],
                        to.get_ref().0.iter().cloned().map(Some).collect(),
                    )
                }
                TaskKind::Sequence => unreachable!("sequences are expanded above"),
            };
            let check_refs = |field: &str,
                              list: &Spanned<OneOrMany<String>>,
                              known: &dyn Fn(&str) -> bool,
                              defined: Vec<&String>| {
                for v in &list.get_ref().0 {
                    if !known(v) {
                        let defined: Vec<&str> = defined.iter().map(|s| s.as_str()).collect();
                        return Err(ctx.err(
                            list.span(),
                            format!(
                                "tasks[{ti}].{field}: no {field} named `{v}` (defined: {})",
                                if defined.is_empty() { "none".to_string() } else { defined.join(", ") }
                            ),
                        ));
                    }
                }
                Ok(())
            };
            check_refs("robot", &t.robot, &|v| robots.contains_key(v), robots.keys().collect())?;
            // Families count as names; the error lists families, not their members.
            let listed = |all: Vec<&String>, fams: &BTreeMap<String, Vec<String>>| -> Vec<String> {
                let members: HashSet<&String> = fams.values().flatten().collect();
                all.into_iter()
                    .filter(|n| !members.contains(n))
                    .cloned()
                    .chain(fams.keys().map(|k| format!("{k} (family of {})", fams[k].len())))
                    .collect()
            };
            let (obj_names, scene_names) =
                (listed(objects.keys().collect(), &object_families), listed(scenes.keys().collect(), &scene_families));
            check_refs(
                "object",
                object,
                &|v| objects.contains_key(v) || object_families.contains_key(v),
                obj_names.iter().collect(),
            )?;
            check_refs(
                "scene",
                &t.scene,
                &|v| scenes.contains_key(v) || scene_families.contains_key(v),
                scene_names.iter().collect(),
            )?;
            let members = |list: &OneOrMany<String>, fams: &BTreeMap<String, Vec<String>>| -> Vec<String> {
                list.0.iter().flat_map(|n| fams.get(n).cloned().unwrap_or_else(|| vec![n.clone()])).collect()
            };
            let (task_objects, task_scenes) =
                (members(object.get_ref(), &object_families), members(t.scene.get_ref(), &scene_families));
            let start = t.start.as_ref().map(|s| *s.get_ref()).unwrap_or(0.0);
            if let Some(s) = &t.start
                && !start.is_finite()
            {
                return Err(ctx.err(s.span(), format!("tasks[{ti}].start: expected a finite number")));
            }
            if t.kind == TaskKind::PickPlace {
                for o in &task_objects {
                    if !objects[o].is_rigid() {
                        return Err(ctx.err(object.span(), format!("tasks[{ti}].object: `{o}` is not a rigid object (pick_place takes a generator box, can, bottle, mug or bowl, or a `mesh`)")));
                    }
                }
            }
            let place = ctx.place(&span);
            let before = tasks.len();
            for r in &t.robot.get_ref().0 {
                for o in &task_objects {
                    // A generated scene pairs only with the objects it embeds.
                    for s in task_scenes.iter().filter(|s| scenes[*s].may_place(o)) {
                        for (&g, to) in goals.iter().flat_map(|g| targets.iter().map(move |to| (g, to))) {
                            let last = match to {
                                Some(to) => format!("to={to}"),
                                None => fmt_state(g),
                            };
                            let id = format!("{base}/{r}/{o}/{s}/{last}");
                            if !ids.insert(id.clone()) {
                                return Err(ctx.err(
                                    span.clone(),
                                    format!("tasks[{ti}]: task `{id}` is already defined by an earlier entry"),
                                ));
                            }
                            tasks.push(Task {
                                id,
                                kind: t.kind,
                                robot: r.clone(),
                                object: o.clone(),
                                scene: s.clone(),
                                joint: joint.clone(),
                                handle: handle.clone(),
                                start,
                                goal: g,
                                to: to.clone(),
                                place,
                                part_of: None,
                                world: Vec::new(),
                            });
                        }
                    }
                }
            }
            if tasks.len() == before {
                return Err(ctx.err(span, format!("tasks[{ti}]: no scene of the task places any of its objects (a generated scene places the objects in its `objects` table)")));
            }
        }

        Ok(Spec {
            file: abs_file,
            project_root,
            shared_root,
            name,
            seed: raw.pipeline.seed,
            output,
            robots,
            objects,
            scenes,
            object_families,
            scene_families,
            tasks,
            sequences,
            settings,
        })
    }
}

fn check_settings(ctx: &Ctx<'_>, s: &Settings) -> Result<(), PipelineError> {
    // Settings tables have no spans of their own (they deserialise with defaults); point at the
    // table header, found by text search, when a value is out of range.
    let at = |table: &str| {
        let needle = format!("[{table}]");
        let off = ctx.text.find(&needle).unwrap_or(0);
        off..off + needle.len()
    };
    let positive = |table: &str, field: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(ctx.err(at(table), format!("{table}.{field}: expected a finite number > 0, found {v}")))
        }
    };
    positive("spheres", "voxel_size_m", s.spheres.voxel_size_m)?;
    positive("spheres", "tolerance_m", s.spheres.tolerance_m)?;
    positive("esdf", "voxel_size_m", s.esdf.voxel_size_m)?;
    positive("ik", "position_tolerance_m", s.ik.position_tolerance_m)?;
    positive("ik", "rotation_tolerance_rad", s.ik.rotation_tolerance_rad)?;
    positive("trajopt", "dt_s", s.trajopt.dt_s)?;
    positive("trajopt", "max_tip_translation_m", s.trajopt.max_tip_translation_m)?;
    positive("trajopt", "max_tip_rotation_rad", s.trajopt.max_tip_rotation_rad)?;
    positive("dataset", "fps", s.dataset.fps)?;
    if (s.dataset.fps * s.trajopt.dt_s - 1.0).abs() > 1e-9 {
        return Err(ctx.err(
            at("dataset"),
            format!("dataset.fps: expected 1 / trajopt.dt_s = {} (the dataset stores the planner's samples as they are), found {}", 1.0 / s.trajopt.dt_s, s.dataset.fps),
        ));
    }
    if !(1..=22).contains(&s.dataset.zstd_level) {
        return Err(
            ctx.err(at("dataset"), format!("dataset.zstd_level: expected 1 to 22, found {}", s.dataset.zstd_level))
        );
    }
    if s.dataset.file_target_mb == 0 {
        return Err(ctx.err(at("dataset"), "dataset.file_target_mb: expected at least 1"));
    }
    for (t, f, v) in [
        ("spheres", "shrink_m", s.spheres.shrink_m),
        ("esdf", "crop_margin_m", s.esdf.crop_margin_m),
        ("trajopt", "collision_margin_m", s.trajopt.collision_margin_m),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(ctx.err(at(t), format!("{t}.{f}: expected a finite number >= 0, found {v}")));
        }
    }
    if s.trajopt.steps < 2 {
        return Err(ctx.err(at("trajopt"), "trajopt.steps: expected at least 2 waypoints"));
    }
    if s.render.width == 0 || s.render.height == 0 {
        return Err(ctx.err(at("render"), "render.width and render.height: expected at least 1 pixel"));
    }
    if s.render.stride == 0 || s.render.points == 0 {
        return Err(ctx.err(at("render"), "render.stride and render.points: expected at least 1"));
    }
    let mut names = std::collections::BTreeSet::new();
    for c in &s.render.cameras {
        let bad = |m: String| Err(ctx.err(at("render.cameras"), format!("render.cameras `{}`: {m}", c.name)));
        if !names.insert(&c.name) {
            return bad("a camera of that name is already defined".into());
        }
        if c.name.is_empty() || !c.name.chars().all(|ch| ch.is_ascii_alphanumeric() || "_-".contains(ch)) {
            return bad("names use letters, digits, _ and -".into());
        }
        if !(c.fov_y_rad > 0.0 && c.fov_y_rad < std::f64::consts::PI) {
            return bad(format!("fov_y_rad: expected (0, pi), found {}", c.fov_y_rad));
        }
        if c.width == Some(0)
            || c.height == Some(0)
            || [c.fx, c.fy].iter().flatten().any(|f| !(f.is_finite() && *f > 0.0))
        {
            return bad("width, height, fx and fy must be positive".into());
        }
        if !c.xyz.iter().chain(&c.rpy).all(|v| v.is_finite()) {
            return bad("xyz and rpy must be finite".into());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn project() -> tempfile::TempDir {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(d.path().join("pipelines")).unwrap();
        std::fs::create_dir_all(d.path().join("assets")).unwrap();
        std::fs::write(d.path().join("assets/door.urdf"), "<robot name=\"door\"/>").unwrap();
        std::fs::write(d.path().join("assets/robot.toml"), "").unwrap();
        std::fs::write(d.path().join("assets/scene.toml"), "").unwrap();
        d
    }

    const GOOD: &str = r#"
[pipeline]
name = "t"
seed = 3

[robots.r]
description = "../assets/robot.toml"

[objects.door]
urdf = "../assets/door.urdf"
scale = 0.8

[objects.small]
from = "door"
scale = 0.5

[scenes.k1]
file = "../assets/scene.toml"
[scenes.k2]
file = "../assets/scene.toml"

[[tasks]]
name = "open"
kind = "open"
robot = "r"
object = ["door", "small"]
scene = ["k1", "k2"]
joint = "hinge"
handle = "handle"
goal = [1.0, 1.5]

[ik]
seeds = 10
"#;

    fn parse(d: &tempfile::TempDir, text: &str) -> Result<Spec, PipelineError> {
        Spec::parse(&d.path().join("pipelines/t.toml"), text)
    }

    #[test]
    fn matrix_expands_to_the_cartesian_product() {
        let d = project();
        let s = parse(&d, GOOD).unwrap();
        assert_eq!(s.tasks.len(), 8);
        assert_eq!(s.tasks[0].id, "open/r/door/k1/1.0");
        assert_eq!(s.settings.ik.seeds, 10);
        assert_eq!(s.settings.ik.clusters, IkSettings::default().clusters);
        assert_eq!(s.objects["door"].scale, 0.8);
        let ObjectSource::Urdf(u) = &s.objects["door"].source else { panic!() };
        assert_eq!(u.label, "assets/door.urdf");
    }

    fn err_at(d: &tempfile::TempDir, text: &str) -> (usize, usize, String) {
        let e = parse(d, text).expect_err("an error");
        let (l, c) = e.location().expect("a place");
        (l, c, e.to_string())
    }

    const GENERATED: &str = r#"
[pipeline]
name = "g"

[robots.r]
description = "../assets/robot.toml"

[objects.door]
generator = "cabinet_door"
count = 3
seed = 10
params = { hinge = "left" }

[objects.dw]
generator = "dishwasher"

[scenes.kitchen]
generator = "kitchen"
count = 6
confinement = [0.0, 1.0]
objects = { door = "floor", dw = "floor" }

[scenes.plain]
file = "../assets/scene.toml"

[[tasks]]
name = "open"
kind = "open"
robot = "r"
object = "door"
scene = "kitchen"
joint = "door_joint"
handle = "door_handle_link"
goal = 1.0
"#;

    #[test]
    fn families_expand_and_pair_objects_with_the_scenes_that_embed_them() {
        let d = project();
        let s = parse(&d, GENERATED).unwrap();
        assert_eq!(s.object_families["door"], ["door-1", "door-2", "door-3"]);
        let ObjectSource::Generated { generator, seed, params } = &s.objects["door-2"].source else { panic!() };
        assert_eq!((generator.as_str(), *seed), ("cabinet_door", 11));
        assert_eq!(params["hinge"], "left");
        assert_eq!(s.scene_families["kitchen"].len(), 6);
        let SceneSource::Kitchen { confinement, objects, seed, .. } = &s.scenes["kitchen-6"].source else { panic!() };
        assert_eq!((*confinement, *seed), (1.0, 5));
        // Kitchen 6 embeds door member 3 (cyclically) and the one dishwasher.
        assert_eq!(
            objects,
            &vec![
                ("door-3".to_string(), crate::world::kitchen::Mount::Floor),
                ("dw".to_string(), crate::world::kitchen::Mount::Floor)
            ]
        );
        // Each kitchen pairs only with the door member it embeds: 6 tasks, not 18.
        assert_eq!(s.tasks.len(), 6);
        assert_eq!(s.tasks[0].id, "open/r/door-1/kitchen-1/1.0");
        assert_eq!(s.tasks[1].id, "open/r/door-1/kitchen-4/1.0");
        // The whole family can be planned in a file scene too (which may place anything).
        let both = GENERATED.replace("scene = \"kitchen\"", "scene = [\"kitchen\", \"plain\"]");
        assert_eq!(parse(&d, &both).unwrap().tasks.len(), 9);
    }

    #[test]
    fn bad_generated_assets_are_refused_with_a_place() {
        let d = project();
        let cases = [
            ("generator = \"cabinet_door\"", "generator = \"wardrobe\"", "unknown generator `wardrobe`"),
            ("params = { hinge = \"left\" }", "params = { hinge = \"up\" }", "objects.door.params"),
            ("params = { hinge = \"left\" }", "params = { width_m = 9.0 }", "width_m"),
            ("params = { hinge = \"left\" }", "params = { colour = 1 }", "unknown field `colour`"),
            ("count = 3\nseed = 10", "count = 0\nseed = 10", "count: expected at least 1"),
            ("confinement = [0.0, 1.0]", "confinement = [0.0, 1.5]", "expected values in [0, 1]"),
            (
                "objects = { door = \"floor\", dw = \"floor\" }",
                "objects = { door = \"floor\", fridge = \"floor\" }",
                "no object or object family named `fridge`",
            ),
            (
                "objects = { door = \"floor\", dw = \"floor\" }",
                "objects = { door = \"ceiling\" }",
                "unknown variant `ceiling`",
            ),
            (
                "objects = { door = \"floor\", dw = \"floor\" }",
                "objects = { dw = \"floor\" }",
                "no scene of the task places any of its objects",
            ),
            (
                "[objects.dw]\ngenerator = \"dishwasher\"",
                "[objects.dw]\ngenerator = \"dishwasher\"\nurdf = \"../assets/door.urdf\"",
                "expected exactly one of",
            ),
            (
                "[scenes.plain]\nfile = \"../assets/scene.toml\"",
                "[scenes.plain]\nfile = \"../assets/scene.toml\"\ncount = 2",
                "only a generated scene",
            ),
        ];
        for (from, to, want) in cases {
            assert!(GENERATED.contains(from), "{from}");
            let (line, _, msg) = err_at(&d, &GENERATED.replace(from, to));
            assert!(msg.contains(want), "{to}: {msg}");
            assert!(line > 1, "{to}: {msg}");
        }
    }

    #[test]
    fn unknown_keys_are_errors_with_a_place() {
        let d = project();
        let text = GOOD.replace("seeds = 10", "seeds = 10\nsede = 1");
        let (line, _, msg) = err_at(&d, &text);
        assert_eq!(text.lines().nth(line - 1).unwrap(), "sede = 1");
        assert!(msg.contains("unknown field `sede`"), "{msg}");
    }

    #[test]
    fn wrong_types_name_what_was_expected() {
        let d = project();
        let (_, _, msg) = err_at(&d, &GOOD.replace("scale = 0.8", "scale = \"big\""));
        assert!(msg.contains("t.toml:"), "{msg}");
        assert!(msg.contains("expected"), "{msg}");
    }

    #[test]
    fn dangling_names_and_missing_files_point_at_the_value() {
        let d = project();
        let text = GOOD.replace("scene = [\"k1\", \"k2\"]", "scene = [\"k1\", \"k9\"]");
        let (line, col, msg) = err_at(&d, &text);
        assert!(msg.contains("no scene named `k9` (defined: k1, k2)"), "{msg}");
        assert_eq!(text.lines().nth(line - 1).unwrap(), "scene = [\"k1\", \"k9\"]");
        assert_eq!(col, 9);
        let (_, _, msg) = err_at(&d, &GOOD.replace("assets/door.urdf", "assets/nope.urdf"));
        assert!(msg.contains("objects.door.urdf: file") && msg.contains("not found"), "{msg}");
        let (_, _, msg) = err_at(&d, &GOOD.replace("from = \"door\"", "from = \"ghost\""));
        assert!(msg.contains("no object named `ghost`"), "{msg}");
    }

    #[test]
    fn paths_may_not_escape_the_project() {
        let d = project();
        let outside = tempfile::tempdir().unwrap();
        std::fs::write(outside.path().join("x.urdf"), "").unwrap();
        let rel = format!("../../{}/x.urdf", outside.path().file_name().unwrap().to_string_lossy());
        let (_, _, msg) = err_at(&d, &GOOD.replace("../assets/door.urdf", &rel));
        assert!(msg.contains("outside the project"), "{msg}");
        let (_, _, msg) = err_at(&d, &GOOD.replace("seed = 3", "seed = 3\noutput = \"../../x\""));
        assert!(msg.contains("pipeline.output"), "{msg}");
        let s = parse(&d, &GOOD.replace("seed = 3", "seed = 3\noutput = \"../out/t\"")).unwrap();
        assert_eq!(s.output, s.project_root.join("out/t"));
    }

    #[test]
    fn bad_values_and_duplicates_are_refused() {
        let d = project();
        let (_, _, msg) = err_at(&d, &GOOD.replace("scale = 0.8", "scale = -1.0"));
        assert!(msg.contains("expected a finite number > 0"), "{msg}");
        let (_, _, msg) = err_at(&d, &GOOD.replace("goal = [1.0, 1.5]", "goal = [1.0, 1.0]"));
        assert!(msg.contains("already defined"), "{msg}");
        let (_, _, msg) = err_at(&d, &GOOD.replace("[ik]\nseeds = 10", "[esdf]\nvoxel_size_m = 0.0"));
        assert!(msg.contains("esdf.voxel_size_m"), "{msg}");
        let (_, _, msg) = err_at(&d, &GOOD.replace("[ik]\nseeds = 10", "[dataset]\nfps = 30.0\n[ik]\nseeds = 10"));
        assert!(msg.contains("dataset.fps: expected 1 / trajopt.dt_s = 20"), "{msg}");
        let (_, _, msg) = err_at(&d, "[pipeline\nname = 1");
        assert!(msg.contains("t.toml:1:"), "{msg}");
    }

    #[test]
    fn pick_place_tasks_need_a_rigid_object_and_a_surface() {
        let d = project();
        let pick = |task: &str| {
            GOOD.replace(
                "[ik]\nseeds = 10",
                &format!("[objects.can]\ngenerator = \"can\"\n\n[[tasks]]\n{task}\n\n[ik]\nseeds = 10"),
            )
        };
        let s = parse(&d, &pick("kind = \"pick_place\"\nrobot = \"r\"\nobject = \"can\"\nscene = \"k1\"\nto = [\"shelf\", \"table_top\"]")).unwrap();
        let picks: Vec<&Task> = s.tasks.iter().filter(|t| t.kind == TaskKind::PickPlace).collect();
        assert_eq!(
            picks.iter().map(|t| t.id.as_str()).collect::<Vec<_>>(),
            ["pick_place-body/r/can/k1/to=shelf", "pick_place-body/r/can/k1/to=table_top"]
        );
        assert_eq!(
            (picks[0].handle.as_str(), picks[0].joint.as_str(), picks[0].to.as_deref()),
            ("body", "", Some("shelf"))
        );
        let (line, _, msg) =
            err_at(&d, &pick("kind = \"pick_place\"\nrobot = \"r\"\nobject = \"can\"\nscene = \"k1\""));
        assert!(msg.contains("need `to`") && line > 30, "{line}: {msg}");
        let (_, _, msg) = err_at(
            &d,
            &pick("kind = \"pick_place\"\nrobot = \"r\"\nobject = \"door\"\nscene = \"k1\"\nto = \"shelf\""),
        );
        assert!(msg.contains("`door` is not a rigid object"), "{msg}");
        let (_, _, msg) = err_at(
            &d,
            &pick("kind = \"pick_place\"\nrobot = \"r\"\nobject = \"can\"\nscene = \"k1\"\nto = \"shelf\"\ngoal = 1.0"),
        );
        assert!(msg.contains("have no `joint`, `start` or `goal`"), "{msg}");
        let (_, _, msg) = err_at(&d, &GOOD.replace("goal = [1.0, 1.5]", "goal = [1.0, 1.5]\nto = \"shelf\""));
        assert!(msg.contains("only `pick_place` tasks have a target surface"), "{msg}");
        let (_, _, msg) = err_at(&d, &GOOD.replace("joint = \"hinge\"\n", ""));
        assert!(msg.contains("`open` tasks need `joint`"), "{msg}");
    }

    #[test]
    fn a_sequence_expands_into_steps_that_see_each_other() {
        let d = project();
        let seq = |steps: &str| {
            GOOD.replace("[ik]\nseeds = 10", &format!("[objects.can]\ngenerator = \"can\"\n\n[[tasks]]\nname = \"fetch\"\nkind = \"sequence\"\nrobot = \"r\"\nscene = [\"k1\", \"k2\"]\n{steps}\n\n[ik]\nseeds = 10"))
        };
        let open =
            "[[tasks.steps]]\nkind = \"open\"\nobject = \"door\"\njoint = \"hinge\"\nhandle = \"handle\"\ngoal = 1.4\n";
        let pick = "[[tasks.steps]]\nkind = \"pick_place\"\nobject = \"can\"\nto = \"shelf\"\n";
        let s = parse(&d, &seq(&format!("{open}{pick}"))).unwrap();
        assert_eq!(s.sequences.iter().map(|q| q.id.as_str()).collect::<Vec<_>>(), ["fetch/r/k1", "fetch/r/k2"]);
        let steps: Vec<&Task> = s.sequences[0].steps.iter().map(|&k| &s.tasks[k]).collect();
        assert_eq!(
            steps.iter().map(|t| t.id.as_str()).collect::<Vec<_>>(),
            ["fetch/r/k1/0-open", "fetch/r/k1/1-pick_place"]
        );
        assert!(steps.iter().all(|t| t.part_of.as_deref() == Some("fetch/r/k1")));
        // The door step finds the can where it rests; the pick finds the door open.
        assert_eq!(steps[0].world, [ObjectState { object: "can".into(), joint: None, state: 0.0 }]);
        assert_eq!(steps[1].world, [ObjectState { object: "door".into(), joint: Some("hinge".into()), state: 1.4 }]);
        assert_eq!(s.tasks.iter().filter(|t| t.part_of.is_none()).count(), 8, "the plain tasks stay as they are");
        let (line, _, msg) = err_at(&d, &seq(&format!("{pick}{open}")));
        assert!(
            msg.contains("steps[0]: a `pick_place` step must be the sequence's last") && line > 30,
            "{line}: {msg}"
        );
        let (_, _, msg) = err_at(&d, &seq(open));
        assert!(msg.contains("at least two steps, found 1"), "{msg}");
        let (_, _, msg) = err_at(&d, &seq(&format!("{open}{open}")));
        assert!(msg.contains("steps[1].object: `door` is moved by an earlier step already"), "{msg}");
        let (_, _, msg) = err_at(&d, &seq(&format!("{open}{}", pick.replace("can", "cup"))));
        assert!(msg.contains("steps[1].object: no object named `cup`"), "{msg}");
        let (_, _, msg) = err_at(&d, &seq(&format!("{}{pick}", open.replace("goal = 1.4\n", ""))));
        assert!(msg.contains("steps[0]: `open` steps need `goal`"), "{msg}");
        let (_, _, msg) = err_at(&d, &seq(&format!("object = \"door\"\n{open}{pick}")));
        assert!(msg.contains("names its objects, joints, goals and surfaces per step"), "{msg}");
        let (_, _, msg) = err_at(&d, &GOOD.replace("goal = [1.0, 1.5]", "goal = [1.0, 1.5]\nsteps = []"));
        assert!(msg.contains("only `sequence` tasks have steps"), "{msg}");
    }

    #[test]
    fn one_value_or_many() {
        let d = project();
        let s = parse(
            &d,
            &GOOD
                .replace("object = [\"door\", \"small\"]", "object = \"door\"")
                .replace("goal = [1.0, 1.5]", "goal = 2"),
        )
        .unwrap();
        assert_eq!(s.tasks.len(), 2);
        assert_eq!(s.tasks[0].goal, 2.0);
        let (_, _, msg) = err_at(&d, &GOOD.replace("goal = [1.0, 1.5]", "goal = []"));
        assert!(msg.contains("empty"), "{msg}");
    }
}
