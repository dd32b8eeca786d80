//! The dataset: every valid trajectory of a pipeline as columnar files that DuckDB, polars and
//! pyarrow read as they are, with the assets needed to replay them.
//!
//! Layout of the `dataset` artefact (exported to the pipeline's output folder):
//!
//! ```text
//! dataset.json                 the card: counts, groups and joint orders, columns with units, files
//! episodes.parquet             one row per trajectory (EPISODE_COLUMNS)
//! steps/<group>/part-NNNNN.parquet   one row per sample (STEP_COLUMNS), whole episodes per file,
//!                              files closed once past `[dataset] file_target_mb`
//! assets/                      robot, scene and licence sources; scaled objects; AKR URDFs
//! renders/<group>/part-NNNNN.parquet  rendered images and point clouds (crate::outputs::render), if rendered
//! renders/info/<task>.json     cameras and segment ids of a task's renders
//! lerobot/<group>/             LeRobot v3 export (crate::outputs::lerobot), when asked for
//! mcap/<robot>_<object>_<scene>.mcap   Foxglove-schema visual logs (crate::outputs::mcap_log), when asked for
//! ```
//!
//! A *group* is one robot with one AKR state size: every file of a group has the same
//! fixed-size list columns, so its state and action are plain `FLOAT[n]`/`DOUBLE[n]` arrays.
//!
//! Invariants:
//! - Bytes depend only on the stage's inputs and parameters: episodes are ordered by task (in
//!   pipeline order) then by trajectory; nothing reads the clock, the thread count or the tool
//!   version. Wall-clock planning time is therefore *not* a column (it is in the run report);
//!   solver iterations are its reproducible measure.
//! - `action[t]` is `state[t + 1]`; the last step's action is its own state (hold).
//! - Step values are float32, what policy learners consume (a 5 m coordinate keeps 0.5 um);
//!   timestamps and the episodes table are float64. The planner's float64 samples stay in the
//!   `trajectories` artefacts.
//! - Units are SI and named in each column's metadata: metres, radians, seconds. Poses are
//!   `[x, y, z, qw, qx, qy, qz]` in the world frame (unit quaternion, scalar first).

use crate::engine::stage::{InputArtefact, Job, OutputDir, Stage, StageError, StageKind};
use crate::model::akr::AkrRecord;
use crate::model::kinematics::Model;
use crate::planning::trajopt::{Trajectory, TrajectorySet};
use arrow_array::builder::{BooleanBuilder, Float64Builder, Int32Builder, ListBuilder, StringBuilder};
use arrow_array::{ArrayRef, FixedSizeListArray, Float32Array, Float64Array, RecordBatch};
use arrow_schema::{DataType, Field, Schema};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Why the dataset could not be written or read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: {message}", path.display())]
    Parquet { path: PathBuf, message: String },
    #[error("{what}: {message}")]
    Input { what: String, message: String },
}

impl From<DatasetError> for StageError {
    fn from(e: DatasetError) -> StageError {
        match e {
            DatasetError::Io { path, source } => StageError::Io { path, source },
            e => StageError::Failed(e.to_string()),
        }
    }
}

/// A column: name, Parquet/Arrow type in words, unit, meaning. The one table behind the
/// Parquet metadata, `dataset.json` and the README's schema section.
pub type Column = (&'static str, &'static str, &'static str, &'static str);

pub const EPISODE_COLUMNS: &[Column] = &[
    ("episode_index", "int64", "", "episode id, 0-based, dataset order"),
    ("task", "string", "", "task name in the pipeline"),
    ("task_id", "string", "", "full task id: <name>/<robot>/<object>/<scene>/<goal>"),
    ("task_kind", "string", "", "open | close | pick_place | sequence"),
    ("instruction", "string", "", "the task as a sentence (LeRobot's task string)"),
    ("robot", "string", "", "robot name in the pipeline"),
    ("object", "string", "", "object name in the pipeline (a sequence: its steps' objects joined by +)"),
    ("scene", "string", "", "scene name in the pipeline"),
    ("group", "string", "", "steps group (robot and state size): steps/<group>/"),
    ("joint", "string", "", "the object joint the task moves (a sequence: per step, joined by +)"),
    ("handle", "string", "", "the grasped link (a sequence: per step, joined by +)"),
    ("grasp_ids", "list<int32>", "", "AKR grasps used, in order (a sequence: each of its step's AKR)"),
    (
        "grasp_poses",
        "list<fixed_size_list<float64,7>>",
        "m, unit quaternion",
        "TCP pose in the handle frame per grasp [x,y,z,qw,qx,qy,qz]",
    ),
    (
        "object_placement",
        "fixed_size_list<float64,7>",
        "m, unit quaternion",
        "object root pose in the world (a sequence: its last step's object)",
    ),
    (
        "object_goal_placement",
        "fixed_size_list<float64,7>",
        "m, unit quaternion",
        "object root pose at the end: a pick and place's placement on its target surface, else object_placement",
    ),
    ("object_start", "float64", "rad or m", "object joint at the start state (a sequence: its first step's)"),
    ("object_goal", "float64", "rad or m", "object joint at the goal state (a sequence: its first step's)"),
    ("length", "int64", "steps", "number of samples"),
    ("dt_s", "float64", "s", "time between samples"),
    ("duration_s", "float64", "s", "(length - 1) * dt_s"),
    ("base_effort_m", "float64", "m", "distance the base travelled"),
    ("arm_effort_rad", "float64", "rad", "summed absolute arm joint motion"),
    ("solver_iterations", "int64", "", "optimiser iterations over the seeds tried"),
    ("seed_index", "int64", "", "index of the seed that gave this trajectory"),
    ("ik_clusters", "fixed_size_list<int64,2>", "", "start and goal IK cluster indices"),
    ("max_tip_translation_m", "float64", "m", "largest object-tip deviation from its reference"),
    ("max_tip_rotation_rad", "float64", "rad", "largest object-tip rotation from its reference"),
    ("min_clearance_m", "float64", "m", "smallest robot-to-world clearance over samples and sub-steps"),
    ("valid", "bool", "", "passed every post-processing check"),
    ("checks_passed", "list<string>", "", "the post-processing checks it passed"),
    ("robot_description", "string", "", "dataset path of the robot description"),
    ("akr_urdf", "string", "", "dataset path of the AKR URDF of the first grasp"),
    (
        "step_akr_urdfs",
        "list<string>",
        "",
        "per step (one for a task that is not a sequence), the dataset path of the AKR URDF of its first grasp",
    ),
    ("object_urdf", "string", "", "dataset path of the scaled object URDF"),
    ("scene_file", "string", "", "dataset path of the scene file"),
    (
        "render_info",
        "string",
        "",
        "dataset path of the task's render.json (cameras, segment ids); empty if not rendered",
    ),
    ("lineage_artefact", "string", "", "id of the trajectories artefact the episode came from"),
    ("lineage_digest", "string", "", "blake3 content digest of that artefact"),
];

pub const STEP_COLUMNS: &[Column] = &[
    ("episode_index", "int64", "", "episode id (episodes.parquet)"),
    ("frame_index", "int64", "", "sample index within the episode, from 0"),
    ("timestamp_s", "float64", "s", "frame_index * dt_s"),
    ("base_x_m", "float32", "m", "virtual base x in the world"),
    ("base_y_m", "float32", "m", "virtual base y in the world"),
    ("base_yaw_rad", "float32", "rad", "virtual base yaw in the world"),
    ("arm", "fixed_size_list<float32,arm>", "rad or m", "arm joints, in the group's joint order"),
    ("gripper", "float32", "", "1 closed on the handle, 0 open"),
    ("object_joints", "fixed_size_list<float32,object>", "rad or m", "object joints, in the group's joint order"),
    ("state", "fixed_size_list<float32,n>", "m, rad", "full AKR state [base, arm, object]"),
    ("action", "fixed_size_list<float32,n>", "m, rad", "next state (the last step repeats its state)"),
    ("ee_pose", "fixed_size_list<float32,7>", "m, unit quaternion", "TCP pose in the world [x,y,z,qw,qx,qy,qz]"),
    (
        "object_tip_pose",
        "fixed_size_list<float32,7>",
        "m, unit quaternion",
        "pose of the AKR tip (the object's ground link) in the world",
    ),
    ("grasp", "int32", "", "AKR grasp in use (of the step's AKR); -1 while released (the object stands still)"),
    (
        "step",
        "int32",
        "",
        "step of a sequence the sample belongs to (letting go ends a step, the move to the next object starts the next); 0 for other tasks",
    ),
];

/// Names of the post-processing checks a valid trajectory passed (crate::planning::trajopt::check).
pub const CHECKS: [&str; 6] = [
    "joint_limits",
    "tip_deviation",
    "collision",
    "outside_field",
    "velocity_acceleration",
    "collision_between_samples",
];

/// One task as the plan describes it to the dataset stage.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TaskParam {
    pub id: String,
    pub name: String,
    pub kind: String,
    pub robot: String,
    pub object: String,
    pub scene: String,
    pub joint: String,
    pub handle: String,
    pub start: f64,
    pub goal: f64,
    /// `pick_place`: the target surface (name or prefix) as the pipeline gives it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub to: Option<String>,
    pub trajectories: String,
    pub render: Option<String>,
    pub akr: String,
    pub esdf: String,
    pub scaled_object: String,
    pub robot_file: String,
    /// A source label, or the id of a `generate_scene` artefact when `scene_generated`.
    pub scene_file: String,
    #[serde(default)]
    pub scene_generated: bool,
    /// A sequence's steps, in order (empty for other tasks).
    #[serde(default)]
    pub steps: Vec<StepParam>,
}

/// One step of a sequence as the plan describes it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StepParam {
    pub kind: String,
    pub object: String,
    pub joint: String,
    pub handle: String,
    pub start: f64,
    pub goal: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub to: Option<String>,
    pub akr: String,
    pub esdf: String,
    pub scaled_object: String,
}

/// A task of one object as a sentence.
fn sentence(kind: &str, object: &str, joint: &str, handle: &str, start: f64, goal: f64, to: Option<&str>) -> String {
    match to {
        Some(to) => format!("pick up the {object} and place it on the {to}"),
        None => format!("{kind} the {handle} of the {object} ({joint} from {start} to {goal})"),
    }
}

impl TaskParam {
    /// The task as a sentence, which is what LeRobot calls a task; a sequence's steps joined by
    /// ", then ".
    pub fn instruction(&self) -> String {
        if !self.steps.is_empty() {
            return self
                .steps
                .iter()
                .map(|s| sentence(&s.kind, &s.object, &s.joint, &s.handle, s.start, s.goal, s.to.as_deref()))
                .collect::<Vec<_>>()
                .join(", then ");
        }
        sentence(&self.kind, &self.object, &self.joint, &self.handle, self.start, self.goal, self.to.as_deref())
    }
}

/// One step of a sequence task, read.
pub struct StepData {
    pub record: AkrRecord,
    pub akr_dir: PathBuf,
    /// Per grasp the step uses, its AKR model.
    pub models: BTreeMap<usize, Model>,
    pub placement: [f64; 7],
    pub goal_placement: [f64; 7],
}

/// What one task contributes: its description, its AKR and its trajectories.
pub struct TaskData {
    pub param: TaskParam,
    pub record: AkrRecord,
    /// The AKR's folder (its URDFs and meshes) and per grasp its model, where used.
    pub akr_dir: PathBuf,
    pub models: BTreeMap<usize, Model>,
    /// The object's root pose in the world, `[x, y, z, qw, qx, qy, qz]`.
    pub placement: [f64; 7],
    /// Where the root ends: a pick and place's goal placement, else `placement`.
    pub goal_placement: [f64; 7],
    pub set: TrajectorySet,
    pub lineage_digest: String,
    pub scene_path: PathBuf,
    /// The task's renders (`render.parquet` rows and `render.json`), when rendered.
    pub render: Option<Renders>,
    /// A sequence's steps (empty for other tasks); `record`, `akr_dir` and `models` are then
    /// its first step's, `placement` and `goal_placement` its last step's.
    pub steps: Vec<StepData>,
}

/// A task's `render` artefact, read.
pub struct Renders {
    pub rows: Vec<RecordBatch>,
    pub record: crate::outputs::render::RenderRecord,
    pub record_bytes: Vec<u8>,
    /// `(trajectory, frame_index, camera)` to `(batch, row)` in `rows`, built once on reading.
    pub shots: std::collections::HashMap<(i32, i64, String), (usize, usize)>,
}

impl Renders {
    /// `(trajectory, frame_index, camera, batch, row)` of every rendered image, in file order.
    pub fn index(&self) -> Vec<(i32, i64, String, usize, usize)> {
        let mut out = Vec::new();
        for (bi, b) in self.rows.iter().enumerate() {
            let tr = b
                .column_by_name("trajectory")
                .and_then(|c| c.as_any().downcast_ref::<arrow_array::Int32Array>().cloned());
            let fr = b
                .column_by_name("frame_index")
                .and_then(|c| c.as_any().downcast_ref::<arrow_array::Int64Array>().cloned());
            let cam =
                b.column_by_name("camera").and_then(|c| c.as_any().downcast_ref::<arrow_array::StringArray>().cloned());
            if let (Some(tr), Some(fr), Some(cam)) = (tr, fr, cam) {
                for r in 0..b.num_rows() {
                    out.push((tr.value(r), fr.value(r), cam.value(r).to_string(), bi, r));
                }
            }
        }
        out
    }
}

/// One robot with one AKR state size.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Group {
    pub name: String,
    pub robot: String,
    pub joints: Vec<String>,
    pub base: usize,
    pub arm: usize,
    pub object: usize,
}

/// One episode: a valid trajectory with its derived poses.
pub struct Episode {
    pub index: usize,
    pub task: usize,
    pub group: usize,
    /// Index into the task's `set.trajectories`.
    pub trajectory: usize,
    pub ee: Vec<[f64; 7]>,
    pub tip: Vec<[f64; 7]>,
}

/// Everything the writers need.
pub struct Collected {
    pub pipeline: String,
    pub seed: u64,
    pub fps: f64,
    pub tasks: Vec<TaskData>,
    pub groups: Vec<Group>,
    pub episodes: Vec<Episode>,
}

impl Collected {
    pub fn trajectory(&self, e: &Episode) -> &Trajectory {
        &self.tasks[e.task].set.trajectories[e.trajectory]
    }

    /// The group of `robot` with `joints.len()` state DoFs (base `base`, arm `arm`, the rest the
    /// object's), added with these joint names if there is none yet.
    fn group(&mut self, robot: &str, joints: &[String], base: usize, arm: usize) -> usize {
        if let Some(g) = self.groups.iter().position(|g| g.robot == robot && g.joints.len() == joints.len()) {
            return g;
        }
        self.groups.push(Group {
            name: String::new(),
            robot: robot.to_string(),
            joints: joints.to_vec(),
            base,
            arm,
            object: joints.len() - base - arm,
        });
        self.groups.len() - 1
    }

    /// The dataset's `fps` must be 1 / the trajectories' `dt_s` (`id`'s set).
    fn check_fps(&self, id: &str, set: &TrajectorySet) -> Result<(), StageError> {
        if (set.dt_s * self.fps - 1.0).abs() > 1e-9 {
            return Err(StageError::Param {
                name: "settings.fps".into(),
                message: format!("{} fps, but {id} has dt {} s", self.fps, set.dt_s),
            });
        }
        Ok(())
    }
}

/// A pose as `[x, y, z, qw, qx, qy, qz]`.
pub fn pose7(p: &Isometry3<f64>) -> [f64; 7] {
    let t = p.translation.vector;
    let q = p.rotation.quaternion();
    [t.x, t.y, t.z, q.w, q.i, q.j, q.k]
}

fn input<'a>(job: &'a Job<'_>, label: &str) -> Result<&'a InputArtefact, StageError> {
    job.inputs
        .iter()
        .find(|i| i.label == label)
        .ok_or_else(|| StageError::MissingInput { input: job.id.into(), file: label.into() })
}

/// Reads the tasks' artefacts and derives every episode's poses.
pub fn collect(job: &Job<'_>) -> Result<Collected, StageError> {
    let failed = |what: &str, e: &dyn std::fmt::Display| StageError::Failed(format!("{what}: {e}"));
    let text: String = job.param("tasks")?;
    let tasks: Vec<TaskParam> =
        serde_json::from_str(&text).map_err(|e| StageError::Param { name: "tasks".into(), message: e.to_string() })?;
    let settings: crate::pipeline::DatasetSettings = job.param("settings")?;
    let mut out = Collected {
        pipeline: job.param("pipeline")?,
        seed: job.param("seed")?,
        fps: settings.fps,
        tasks: Vec::new(),
        groups: Vec::new(),
        episodes: Vec::new(),
    };
    for param in tasks {
        if !param.steps.is_empty() {
            collect_sequence(job, param, &mut out)?;
            continue;
        }
        let traj = input(job, &param.trajectories)?;
        let set: TrajectorySet =
            serde_json::from_slice(&traj.read("trajectories.json")?).map_err(|e| failed(&param.trajectories, &e))?;
        let akr = input(job, &param.akr)?;
        let record: AkrRecord = serde_json::from_slice(&akr.read("akr.json")?).map_err(|e| failed(&param.akr, &e))?;
        let akr_dir = akr.file("akr.json")?.parent().unwrap_or(Path::new(".")).to_path_buf();
        let esdf = input(job, &param.esdf)?;
        let header: crate::geometry::esdf::EsdfHeader =
            serde_json::from_slice(&esdf.read("esdf.json")?).map_err(|e| failed(&param.esdf, &e))?;
        let scene = input(job, &param.scene_file)?;
        let scene_path = crate::world::scene::Scene::input_file(scene)?.to_path_buf();
        out.check_fps(&param.trajectories, &set)?;
        let group = out.group(&param.robot, &record.joints, record.base, record.arm);
        let models = crate::model::akr::load_models(&akr_dir, set.trajectories.iter().flat_map(|t| t.grasps_used()))
            .map_err(|e| failed(&param.akr, &e))?;
        let task = out.tasks.len();
        let tcp_tip = |m: &Model| -> Result<(usize, usize), StageError> {
            Ok((
                m.link(&record.tcp_link).map_err(|e| failed(&param.akr, &e))?,
                m.link(&record.tip_link).map_err(|e| failed(&param.akr, &e))?,
            ))
        };
        for (k, t) in set.trajectories.iter().enumerate() {
            let m = &models[&t.grasp];
            let (tcp, tip) = tcp_tip(m)?;
            let (mut ee, mut tp) = (Vec::with_capacity(t.positions.len()), Vec::with_capacity(t.positions.len()));
            // Through a grasp switch the object stands still while released.
            for poses in crate::model::akr::trajectory_poses(&models, &t.grasp_per_sample(), &t.positions)
                .map_err(|e| failed(&param.trajectories, &e))?
            {
                ee.push(pose7(&poses[tcp]));
                tp.push(pose7(&poses[tip]));
            }
            out.episodes.push(Episode { index: out.episodes.len(), task, group, trajectory: k, ee, tip: tp });
        }
        let render = read_renders(job, &param)?;
        out.tasks.push(TaskData {
            param,
            record,
            akr_dir,
            models,
            placement: header.placement,
            goal_placement: header.goal_placement.unwrap_or(header.placement),
            set,
            lineage_digest: traj.digest.to_string(),
            scene_path,
            render,
            steps: Vec::new(),
        });
    }
    // A robot that appears with several state sizes gets one group per size.
    for i in 0..out.groups.len() {
        let shared = out.groups.iter().filter(|g| g.robot == out.groups[i].robot).count() > 1;
        out.groups[i].name = if shared {
            format!("{}-{}dof", out.groups[i].robot, out.groups[i].joints.len())
        } else {
            out.groups[i].robot.clone()
        };
    }
    Ok(out)
}

/// A task's `render` artefact, when it was rendered.
fn read_renders(job: &Job<'_>, param: &TaskParam) -> Result<Option<Renders>, StageError> {
    let Some(id) = &param.render else { return Ok(None) };
    let r = input(job, id)?;
    let rows = read_parquet(r.file("render.parquet")?).map_err(StageError::from)?;
    let record_bytes = r.read("render.json")?;
    let record = serde_json::from_slice(&record_bytes).map_err(|e| StageError::Failed(format!("{id}: {e}")))?;
    let mut r = Renders { rows, record, record_bytes, shots: Default::default() };
    r.shots = r.index().into_iter().map(|(t, f, cam, b, row)| ((t, f, cam), (b, row))).collect();
    Ok(Some(r))
}

/// Reads a sequence task (`param.steps`): its joined trajectories, every step's AKR and field,
/// and derives each episode's poses, each sample through its own step's AKR.
fn collect_sequence(job: &Job<'_>, param: TaskParam, out: &mut Collected) -> Result<(), StageError> {
    let failed = |what: &str, e: &dyn std::fmt::Display| StageError::Failed(format!("{what}: {e}"));
    let traj = input(job, &param.trajectories)?;
    let set: TrajectorySet =
        serde_json::from_slice(&traj.read("trajectories.json")?).map_err(|e| failed(&param.trajectories, &e))?;
    out.check_fps(&param.trajectories, &set)?;
    if set.steps.len() != param.steps.len() {
        return Err(failed(
            &param.trajectories,
            &format!("{} step layouts for {} steps", set.steps.len(), param.steps.len()),
        ));
    }
    let scene_path = crate::world::scene::Scene::input_file(input(job, &param.scene_file)?)?.to_path_buf();
    let mut steps = Vec::new();
    for (k, sp) in param.steps.iter().enumerate() {
        let akr = input(job, &sp.akr)?;
        let record: AkrRecord = serde_json::from_slice(&akr.read("akr.json")?).map_err(|e| failed(&sp.akr, &e))?;
        let akr_dir = akr.file("akr.json")?.parent().unwrap_or(Path::new(".")).to_path_buf();
        let header: crate::geometry::esdf::EsdfHeader =
            serde_json::from_slice(&input(job, &sp.esdf)?.read("esdf.json")?).map_err(|e| failed(&sp.esdf, &e))?;
        let models = crate::model::akr::load_models(&akr_dir, crate::planning::sequence::grasps_of_step(&set, k))
            .map_err(|e| failed(&sp.akr, &e))?;
        steps.push(StepData {
            record,
            akr_dir,
            models,
            placement: header.placement,
            goal_placement: header.goal_placement.unwrap_or(header.placement),
        });
    }
    // The robot's joints, then each step's object joints under the object's name.
    let joints: Vec<String> = set
        .joints
        .iter()
        .map(|j| {
            let named = j
                .strip_prefix("step")
                .and_then(|r| r.split_once('/'))
                .and_then(|(k, rest)| Some((param.steps.get(k.parse::<usize>().ok()?)?, rest)));
            match named {
                Some((sp, rest)) => crate::model::akr::sequence_name(&sp.object, rest),
                None => j.clone(),
            }
        })
        .collect();
    let group = out.group(&param.robot, &joints, steps[0].record.base, steps[0].record.arm);
    let task = out.tasks.len();
    // The TCP (a robot link) and each step's tip (its object's ground link) among the
    // episode's links.
    let tcp_name = steps[0].record.tcp_link.clone();
    let tips: Vec<String> = steps
        .iter()
        .zip(&param.steps)
        .map(|(sd, sp)| crate::model::akr::sequence_name(&sp.object, &sd.record.tip_link))
        .collect();
    for (ti, t) in set.trajectories.iter().enumerate() {
        let (links, poses) =
            sequence_poses(&steps, &param.steps, &set.steps, t).map_err(|e| failed(&param.trajectories, &e))?;
        let tcp = links
            .iter()
            .position(|l| l.name == tcp_name)
            .ok_or_else(|| failed(&param.trajectories, &format!("no link `{tcp_name}`")))?;
        let tip_at: Vec<usize> = tips
            .iter()
            .map(|n| {
                links
                    .iter()
                    .position(|l| &l.name == n)
                    .ok_or_else(|| failed(&param.trajectories, &format!("no link `{n}`")))
            })
            .collect::<Result<_, _>>()?;
        let step_of = t.step_per_sample();
        let ee = poses.iter().map(|p| pose7(&p[tcp])).collect();
        let tip = poses.iter().zip(&step_of).map(|(p, &k)| pose7(&p[tip_at[k]])).collect();
        out.episodes.push(Episode { index: out.episodes.len(), task, group, trajectory: ti, ee, tip });
    }
    let (first, last) = (&steps[0], steps.last().expect("steps"));
    let (record, akr_dir, models, placement, goal_placement) =
        (first.record.clone(), first.akr_dir.clone(), first.models.clone(), last.placement, last.goal_placement);
    let render = read_renders(job, &param)?;
    out.tasks.push(TaskData {
        param,
        record,
        akr_dir,
        models,
        placement,
        goal_placement,
        set,
        lineage_digest: traj.digest.to_string(),
        scene_path,
        render,
        steps,
    });
    Ok(())
}

/// Every link of a sequence's episode posed per sample ([`crate::model::akr::sequence_poses`]).
pub fn sequence_poses(
    steps: &[StepData],
    params: &[StepParam],
    layouts: &[crate::planning::trajopt::StepLayout],
    t: &Trajectory,
) -> Result<crate::model::akr::SequencePoses, String> {
    crate::planning::sequence::episode_poses(&by_step(steps, params), layouts, t)
}

/// Each step's AKR models and object name, as [`crate::model::akr::sequence_poses`] takes them.
pub fn by_step<'a>(steps: &'a [StepData], params: &'a [StepParam]) -> Vec<(&'a BTreeMap<usize, Model>, &'a str)> {
    steps.iter().zip(params).map(|(s, p)| (&s.models, p.object.as_str())).collect()
}

// ---------------------------------------------------------------------------------------------
// Arrow and Parquet helpers.

/// A non-null float64 fixed-size list column from row-major values.
pub fn fixed_f64(values: Vec<f64>, size: usize) -> ArrayRef {
    let item = Arc::new(Field::new("item", DataType::Float64, false));
    Arc::new(FixedSizeListArray::new(item, size as i32, Arc::new(Float64Array::from(values)), None))
}

/// A non-null float32 fixed-size list column from row-major values.
pub fn fixed_f32(values: Vec<f32>, size: usize) -> ArrayRef {
    let rows = values.len() / size.max(1);
    fixed_f32_rows(values, size, rows)
}

/// [`fixed_f32`] with the row count given, so that lists of size 0 (a rigid object's joints)
/// have as many rows as the other columns.
pub fn fixed_f32_rows(values: Vec<f32>, size: usize, rows: usize) -> ArrayRef {
    let item = Arc::new(Field::new("item", DataType::Float32, false));
    Arc::new(
        FixedSizeListArray::try_new_with_length(item, size as i32, Arc::new(Float32Array::from(values)), None, rows)
            .expect("values fill the rows"),
    )
}

/// The field of a column array (non-null).
pub fn field_of(name: &str, a: &ArrayRef) -> Field {
    Field::new(name, a.data_type().clone(), false)
}

/// A record batch from named columns.
pub fn batch(cols: Vec<(&str, ArrayRef)>) -> RecordBatch {
    let schema = Arc::new(Schema::new(cols.iter().map(|(n, a)| field_of(n, a)).collect::<Vec<_>>()));
    RecordBatch::try_new(schema, cols.into_iter().map(|(_, a)| a).collect())
        .expect("columns of one length and their own types")
}

/// Rows per row group: large enough for scans, small enough that a reader can skip by
/// statistics.
pub const ROW_GROUP_ROWS: usize = 128 * 1024;

/// A Parquet file being written: zstd at `level`, page statistics, byte-stream-split floats,
/// `meta` as key-value metadata.
pub struct ParquetFile {
    path: PathBuf,
    w: parquet::arrow::ArrowWriter<std::io::BufWriter<std::fs::File>>,
    rows: u64,
}

impl ParquetFile {
    pub fn create(
        path: &Path,
        schema: &arrow_schema::SchemaRef,
        meta: Vec<(String, String)>,
        level: i32,
    ) -> Result<ParquetFile, DatasetError> {
        use parquet::basic::{Compression, ZstdLevel};
        use parquet::file::metadata::KeyValue;
        use parquet::file::properties::{EnabledStatistics, WriterProperties};
        let pq = |e: &dyn std::fmt::Display| DatasetError::Parquet { path: path.into(), message: e.to_string() };
        if let Some(d) = path.parent() {
            std::fs::create_dir_all(d).map_err(|e| DatasetError::Io { path: d.into(), source: e })?;
        }
        let mut props = WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::try_new(level).map_err(|e| pq(&e))?))
            .set_statistics_enabled(EnabledStatistics::Page)
            .set_max_row_group_row_count(Some(ROW_GROUP_ROWS))
            .set_key_value_metadata(Some(meta.into_iter().map(|(k, v)| KeyValue::new(k, v)).collect()));
        // Floats of smooth trajectories compress far better split into byte planes than as they are.
        let descr = parquet::arrow::ArrowSchemaConverter::new().convert(schema).map_err(|e| pq(&e))?;
        for c in descr.columns() {
            if matches!(c.physical_type(), parquet::basic::Type::DOUBLE | parquet::basic::Type::FLOAT) {
                props = props
                    .set_column_encoding(c.path().clone(), parquet::basic::Encoding::BYTE_STREAM_SPLIT)
                    .set_column_dictionary_enabled(c.path().clone(), false);
            }
        }
        let file = std::fs::File::create(path).map_err(|e| DatasetError::Io { path: path.into(), source: e })?;
        let w =
            parquet::arrow::ArrowWriter::try_new(std::io::BufWriter::new(file), schema.clone(), Some(props.build()))
                .map_err(|e| pq(&e))?;
        Ok(ParquetFile { path: path.into(), w, rows: 0 })
    }

    pub fn write(&mut self, b: &RecordBatch) -> Result<(), DatasetError> {
        self.rows += b.num_rows() as u64;
        self.w.write(b).map_err(|e| DatasetError::Parquet { path: self.path.clone(), message: e.to_string() })
    }

    /// Bytes written so far plus the row group in progress (an estimate of the final size).
    pub fn size(&self) -> u64 {
        (self.w.bytes_written() + self.w.in_progress_size()) as u64
    }

    /// Finishes the file; returns its rows and size in bytes.
    pub fn close(self) -> Result<(u64, u64), DatasetError> {
        let path = self.path;
        self.w.close().map_err(|e| DatasetError::Parquet { path: path.clone(), message: e.to_string() })?;
        Ok((self.rows, std::fs::metadata(&path).map_err(|e| DatasetError::Io { path: path.clone(), source: e })?.len()))
    }
}

/// Writes `b` as one Parquet file (see [`ParquetFile`]). Returns the file size in bytes.
pub fn write_parquet(
    path: &Path,
    b: &RecordBatch,
    meta: Vec<(String, String)>,
    level: i32,
) -> Result<u64, DatasetError> {
    let mut f = ParquetFile::create(path, &b.schema(), meta, level)?;
    f.write(b)?;
    Ok(f.close()?.1)
}

/// The `automoma.columns` metadata value: the column table as JSON.
pub fn columns_json(cols: &[Column]) -> String {
    serde_json::to_string(
        &cols
            .iter()
            .map(|(n, t, u, d)| serde_json::json!({ "name": n, "type": t, "unit": u, "description": d }))
            .collect::<Vec<_>>(),
    )
    .expect("strings serialise")
}

// ---------------------------------------------------------------------------------------------
// The Parquet layout.

/// Dataset paths of a task's assets.
fn asset_paths(t: &TaskParam, grasp: usize) -> [String; 4] {
    let scene =
        if t.scene_generated { format!("assets/{}/scene.toml", t.scene_file) } else { source_dest(&t.scene_file) };
    [
        source_dest(&t.robot_file),
        format!("assets/{}/akr_{grasp}.urdf", t.akr),
        format!("assets/{}/object.urdf", t.scaled_object),
        scene,
    ]
}

/// Where a source file goes in the dataset: project files under `assets/project/`, shared
/// ones under `assets/shared/`, so relative references between them (`../../shared/...`) hold.
pub fn source_dest(label: &str) -> String {
    match label.strip_prefix("shared/") {
        Some(rest) => format!("assets/shared/{rest}"),
        None => format!("assets/project/{label}"),
    }
}

fn episodes_batch(c: &Collected) -> RecordBatch {
    let n = c.episodes.len();
    let mut strings: Vec<StringBuilder> = (0..10).map(|_| StringBuilder::new()).collect();
    let mut paths: Vec<StringBuilder> = (0..7).map(|_| StringBuilder::new()).collect();
    let mut grasp_ids =
        ListBuilder::new(Int32Builder::new()).with_field(Arc::new(Field::new("item", DataType::Int32, false)));
    let pose_item = Arc::new(Field::new("item", DataType::Float64, false));
    let mut grasp_poses = ListBuilder::new(
        arrow_array::builder::FixedSizeListBuilder::new(Float64Builder::new(), 7).with_field(pose_item.clone()),
    )
    .with_field(Arc::new(Field::new("item", DataType::FixedSizeList(pose_item, 7), false)));
    let mut checks =
        ListBuilder::new(StringBuilder::new()).with_field(Arc::new(Field::new("item", DataType::Utf8, false)));
    let mut step_akrs =
        ListBuilder::new(StringBuilder::new()).with_field(Arc::new(Field::new("item", DataType::Utf8, false)));
    let f = |k: usize| -> Vec<f64> { Vec::with_capacity(n * k) };
    let (mut placement, mut goal_placement, mut start, mut goal, mut dt, mut dur, mut be, mut ae) =
        (f(7), f(7), f(1), f(1), f(1), f(1), f(1), f(1));
    let (mut mtt, mut mtr, mut mc) = (f(1), f(1), f(1));
    let (mut index, mut length, mut iters, mut seed, mut clusters) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut valid = BooleanBuilder::new();
    for e in &c.episodes {
        let t = &c.tasks[e.task];
        let p = &t.param;
        let tr = c.trajectory(e);
        for (b, v) in strings.iter_mut().zip([
            &p.name,
            &p.id,
            &p.kind,
            &p.instruction(),
            &p.robot,
            &p.object,
            &p.scene,
            &c.groups[e.group].name,
            &p.joint,
            &p.handle,
        ]) {
            b.append_value(v);
        }
        let [robot, akr, object, scene] = asset_paths(p, tr.grasp);
        let info = if t.render.is_some() { render_info_path(&p.id) } else { String::new() };
        for (b, v) in paths.iter_mut().zip([&robot, &akr, &object, &scene, &info, &p.trajectories, &t.lineage_digest]) {
            b.append_value(v);
        }
        let uses = tr.grasp_uses();
        for &(step, g) in &uses {
            grasp_ids.values().append_value(g as i32);
            let record = t.steps.get(step).map(|s| &s.record).unwrap_or(&t.record);
            let gp = record.grasps.get(g).copied().unwrap_or([f64::NAN; 7]);
            grasp_poses.values().values().append_slice(&gp);
            grasp_poses.values().append(true);
        }
        grasp_ids.append(true);
        grasp_poses.append(true);
        if p.steps.is_empty() {
            step_akrs.values().append_value(&akr);
        }
        for (k, sp) in p.steps.iter().enumerate() {
            let g = uses.iter().find(|u| u.0 == k).map(|u| u.1).unwrap_or(0);
            step_akrs.values().append_value(format!("assets/{}/akr_{g}.urdf", sp.akr));
        }
        step_akrs.append(true);
        for ch in CHECKS {
            checks.values().append_value(ch);
        }
        checks.append(true);
        index.push(e.index as i64);
        placement.extend_from_slice(&t.placement);
        goal_placement.extend_from_slice(&t.goal_placement);
        start.push(p.start);
        goal.push(p.goal);
        length.push(tr.positions.len() as i64);
        dt.push(t.set.dt_s);
        dur.push(tr.metrics.duration_s);
        be.push(tr.metrics.base_effort_m);
        ae.push(tr.metrics.arm_effort_rad);
        iters.push(tr.metrics.iterations as i64);
        seed.push(tr.metrics.seed as i64);
        clusters.extend([tr.pair[0] as i64, tr.pair[1] as i64]);
        mtt.push(tr.metrics.max_tip_translation_m);
        mtr.push(tr.metrics.max_tip_rotation_rad);
        mc.push(tr.metrics.min_clearance_m);
        valid.append_value(true);
    }
    let mut s = strings.into_iter().map(|mut b| Arc::new(b.finish()) as ArrayRef);
    let mut pth = paths.into_iter().map(|mut b| Arc::new(b.finish()) as ArrayRef);
    let f64a = |v: Vec<f64>| Arc::new(Float64Array::from(v)) as ArrayRef;
    let i64a = |v: Vec<i64>| Arc::new(arrow_array::Int64Array::from(v)) as ArrayRef;
    let item_i64 = Arc::new(Field::new("item", DataType::Int64, false));
    let clusters: ArrayRef =
        Arc::new(FixedSizeListArray::new(item_i64, 2, Arc::new(arrow_array::Int64Array::from(clusters)), None));
    let mut next = || s.next().expect("ten string columns");
    let cols: Vec<(&str, ArrayRef)> = vec![
        ("episode_index", i64a(index)),
        ("task", next()),
        ("task_id", next()),
        ("task_kind", next()),
        ("instruction", next()),
        ("robot", next()),
        ("object", next()),
        ("scene", next()),
        ("group", next()),
        ("joint", next()),
        ("handle", next()),
        ("grasp_ids", Arc::new(grasp_ids.finish())),
        ("grasp_poses", Arc::new(grasp_poses.finish())),
        ("object_placement", fixed_f64(placement, 7)),
        ("object_goal_placement", fixed_f64(goal_placement, 7)),
        ("object_start", f64a(start)),
        ("object_goal", f64a(goal)),
        ("length", i64a(length)),
        ("dt_s", f64a(dt)),
        ("duration_s", f64a(dur)),
        ("base_effort_m", f64a(be)),
        ("arm_effort_rad", f64a(ae)),
        ("solver_iterations", i64a(iters)),
        ("seed_index", i64a(seed)),
        ("ik_clusters", clusters),
        ("max_tip_translation_m", f64a(mtt)),
        ("max_tip_rotation_rad", f64a(mtr)),
        ("min_clearance_m", f64a(mc)),
        ("valid", Arc::new(valid.finish())),
        ("checks_passed", Arc::new(checks.finish())),
        ("robot_description", pth.next().expect("path")),
        ("akr_urdf", pth.next().expect("path")),
        ("step_akr_urdfs", Arc::new(step_akrs.finish())),
        ("object_urdf", pth.next().expect("path")),
        ("scene_file", pth.next().expect("path")),
        ("render_info", pth.next().expect("path")),
        ("lineage_artefact", pth.next().expect("path")),
        ("lineage_digest", pth.next().expect("path")),
    ];
    debug_assert_eq!(
        cols.iter().map(|c| c.0).collect::<Vec<_>>(),
        EPISODE_COLUMNS.iter().map(|c| c.0).collect::<Vec<_>>()
    );
    batch(cols)
}

/// The steps of `episodes` (all of one group) as one batch.
pub fn steps_batch(c: &Collected, g: &Group, episodes: &[&Episode]) -> RecordBatch {
    let rows: usize = episodes.iter().map(|e| c.trajectory(e).positions.len()).sum();
    let n = g.joints.len();
    let (mut ep, mut frame, mut grasp, mut ts) =
        (Vec::with_capacity(rows), Vec::with_capacity(rows), Vec::with_capacity(rows), Vec::with_capacity(rows));
    let mut step = Vec::with_capacity(rows);
    let v = |k: usize| -> Vec<f32> { Vec::with_capacity(rows * k) };
    let (mut bx, mut by, mut byaw, mut gripper) = (v(1), v(1), v(1), v(1));
    let (mut arm, mut obj, mut state, mut action, mut ee, mut tip) = (v(g.arm), v(g.object), v(n), v(n), v(7), v(7));
    let f32s = |out: &mut Vec<f32>, x: &[f64]| out.extend(x.iter().map(|v| *v as f32));
    for e in episodes {
        let tr = c.trajectory(e);
        let dt = c.tasks[e.task].set.dt_s;
        let held = tr.grasp_per_sample();
        let steps = tr.step_per_sample();
        for (k, x) in tr.positions.iter().enumerate() {
            ep.push(e.index as i64);
            frame.push(k as i64);
            ts.push(k as f64 * dt);
            bx.push(x[0] as f32);
            by.push(x[1] as f32);
            byaw.push(x[2] as f32);
            f32s(&mut arm, &x[g.base..g.base + g.arm]);
            // Closed on the handle, or open while a grasp switch has let go.
            gripper.push(if held[k].is_some() { 1.0 } else { 0.0 });
            f32s(&mut obj, &x[g.base + g.arm..]);
            f32s(&mut state, x);
            f32s(&mut action, tr.positions.get(k + 1).unwrap_or(x));
            f32s(&mut ee, &e.ee[k]);
            f32s(&mut tip, &e.tip[k]);
            grasp.push(held[k].map(|g| g as i32).unwrap_or(-1));
            step.push(steps[k] as i32);
        }
    }
    let f32a = |v: Vec<f32>| Arc::new(Float32Array::from(v)) as ArrayRef;
    let cols: Vec<(&str, ArrayRef)> = vec![
        ("episode_index", Arc::new(arrow_array::Int64Array::from(ep))),
        ("frame_index", Arc::new(arrow_array::Int64Array::from(frame))),
        ("timestamp_s", Arc::new(Float64Array::from(ts))),
        ("base_x_m", f32a(bx)),
        ("base_y_m", f32a(by)),
        ("base_yaw_rad", f32a(byaw)),
        ("arm", fixed_f32(arm, g.arm)),
        ("gripper", f32a(gripper)),
        ("object_joints", fixed_f32_rows(obj, g.object, grasp.len())),
        ("state", fixed_f32(state, n)),
        ("action", fixed_f32(action, n)),
        ("ee_pose", fixed_f32(ee, 7)),
        ("object_tip_pose", fixed_f32(tip, 7)),
        ("grasp", Arc::new(arrow_array::Int32Array::from(grasp))),
        ("step", Arc::new(arrow_array::Int32Array::from(step))),
    ];
    debug_assert_eq!(
        cols.iter().map(|c| c.0).collect::<Vec<_>>(),
        STEP_COLUMNS.iter().map(|c| c.0).collect::<Vec<_>>()
    );
    batch(cols)
}

/// Rows per batch handed to the steps writer (whole episodes, so a little more).
const ROWS_PER_BATCH: usize = 8 * 1024;

/// A file the dataset wrote, as `dataset.json` lists it.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct FileEntry {
    pub path: String,
    pub rows: u64,
    pub bytes: u64,
    /// The group (steps, lerobot) or task (mcap) the file belongs to.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub of: String,
}

/// `dataset.json`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Card {
    pub format: String,
    pub version: u32,
    pub pipeline: String,
    pub seed: u64,
    pub fps: f64,
    pub episodes: u64,
    pub steps: u64,
    pub robots: Vec<String>,
    pub objects: Vec<String>,
    pub scenes: Vec<String>,
    /// Start/goal pairs the planner tried, those that gave valid trajectories, and the
    /// rejections by reason, over all tasks.
    pub validity: serde_json::Value,
    pub groups: Vec<Group>,
    pub pose_convention: String,
    pub columns: serde_json::Value,
    pub files: BTreeMap<String, Vec<FileEntry>>,
    pub tasks: Vec<serde_json::Value>,
}

pub const CARD_FILE: &str = "dataset.json";
pub const CARD_FORMAT: &str = "automoma-dataset";

/// Writes the Parquet layout, the assets and the card (plus the exports in `formats`) into
/// `root`.
pub fn write(
    c: &Collected,
    job: &Job<'_>,
    root: &Path,
    settings: &crate::pipeline::DatasetSettings,
) -> Result<Card, StageError> {
    let (formats, level) = (&settings.formats, settings.zstd_level);
    let mut files: BTreeMap<String, Vec<FileEntry>> = BTreeMap::new();
    let common = |cols: &[Column]| {
        vec![
            ("automoma.columns".to_string(), columns_json(cols)),
            ("automoma.pipeline".to_string(), c.pipeline.clone()),
            ("automoma.pose_convention".to_string(), POSE_CONVENTION.to_string()),
        ]
    };
    let eb = episodes_batch(c);
    let bytes = write_parquet(&root.join("episodes.parquet"), &eb, common(EPISODE_COLUMNS), level)?;
    files.entry("episodes".into()).or_default().push(FileEntry {
        path: "episodes.parquet".into(),
        rows: eb.num_rows() as u64,
        bytes,
        of: String::new(),
    });
    // Steps: whole episodes, written in batches of about ROWS_PER_BATCH rows; a file is closed
    // once its size passes the target, so files stay near it.
    let target = settings.file_target_mb as u64 * 1024 * 1024;
    for (gi, g) in c.groups.iter().enumerate() {
        let eps: Vec<&Episode> = c.episodes.iter().filter(|e| e.group == gi).collect();
        let mut meta = common(STEP_COLUMNS);
        meta.push(("automoma.joints".into(), serde_json::to_string(&g.joints).expect("strings")));
        meta.push(("automoma.group".into(), serde_json::to_string(g).expect("group")));
        let mut w = PartWriter::new(root, format!("steps/{}", g.name), meta, level, target, &g.name);
        let mut start = 0;
        while start < eps.len() {
            let mut end = start;
            let mut rows = 0;
            while end < eps.len() && (end == start || rows < ROWS_PER_BATCH) {
                rows += c.trajectory(eps[end]).positions.len();
                end += 1;
            }
            w.write(&steps_batch(c, g, &eps[start..end]))?;
            start = end;
        }
        files.entry("steps".into()).or_default().extend(w.finish()?);
    }
    write_renders(c, root, target, level, &mut files)?;
    copy_assets(job, root)?;
    if formats.contains(&crate::pipeline::Format::Lerobot) {
        files.insert("lerobot".into(), crate::outputs::lerobot::write(c, &root.join("lerobot"), level)?);
    }
    if formats.contains(&crate::pipeline::Format::Mcap) {
        files.insert("mcap".into(), crate::outputs::mcap_log::write(c, &root.join("mcap"))?);
    }
    let mut validity = serde_json::json!({});
    let mut tasks = Vec::new();
    for t in &c.tasks {
        let v = serde_json::json!({ "attempted": t.set.attempted, "valid": t.set.valid, "rejected": t.set.rejected });
        crate::engine::stage::add_counts(&mut validity, &v);
        tasks.push(serde_json::json!({ "id": t.param.id, "instruction": t.param.instruction(), "robot": t.param.robot, "object": t.param.object,
            "scene": t.param.scene, "joint": t.param.joint, "start": t.param.start, "goal": t.param.goal, "validity": v }));
    }
    let uniq = |f: &dyn Fn(&TaskParam) -> &String| -> Vec<String> {
        c.tasks.iter().map(|t| f(&t.param).clone()).collect::<std::collections::BTreeSet<_>>().into_iter().collect()
    };
    let cols = |t: &[Column]| {
        serde_json::Value::Array(
            t.iter()
                .map(|(n, ty, u, d)| serde_json::json!({ "name": n, "type": ty, "unit": u, "description": d }))
                .collect(),
        )
    };
    let card = Card {
        format: CARD_FORMAT.into(),
        version: 1,
        pipeline: c.pipeline.clone(),
        seed: c.seed,
        fps: c.fps,
        episodes: c.episodes.len() as u64,
        steps: c.episodes.iter().map(|e| c.trajectory(e).positions.len() as u64).sum(),
        robots: uniq(&|p| &p.robot),
        objects: uniq(&|p| &p.object),
        scenes: uniq(&|p| &p.scene),
        validity,
        groups: c.groups.clone(),
        pose_convention: POSE_CONVENTION.into(),
        columns: serde_json::json!({ "episodes": cols(EPISODE_COLUMNS), "steps": cols(STEP_COLUMNS), "renders": cols(&render_columns()) }),
        files,
        tasks,
    };
    let text = serde_json::to_string_pretty(&card).map_err(|e| StageError::Failed(e.to_string()))?;
    std::fs::write(root.join(CARD_FILE), text).map_err(|e| StageError::io(root.join(CARD_FILE), e))?;
    Ok(card)
}

/// Dataset path of a task's `render.json`.
pub fn render_info_path(task_id: &str) -> String {
    let clean: String =
        task_id.chars().map(|c| if c.is_ascii_alphanumeric() || "-.".contains(c) { c } else { '_' }).collect();
    format!("renders/info/{clean}.json")
}

/// Columns of `renders/<group>/part-NNNNN.parquet`: the render stage's, with `episode_index`
/// in place of the task-local `trajectory`.
pub fn render_columns() -> Vec<Column> {
    let mut v = vec![("episode_index", "int64", "", "episode id (episodes.parquet)")];
    v.extend(crate::outputs::render::RENDER_COLUMNS.iter().filter(|c| c.0 != "trajectory").copied());
    v
}

/// Every task's renders, by group, as `renders/<group>/part-NNNNN.parquet` (files closed once
/// past `target` bytes), and each task's `render.json` under `renders/info/`.
fn write_renders(
    c: &Collected,
    root: &Path,
    target: u64,
    level: i32,
    files: &mut BTreeMap<String, Vec<FileEntry>>,
) -> Result<(), StageError> {
    let cols = render_columns();
    for (gi, g) in c.groups.iter().enumerate() {
        let meta = vec![
            ("automoma.columns".to_string(), columns_json(&cols)),
            ("automoma.pipeline".to_string(), c.pipeline.clone()),
        ];
        let mut w = PartWriter::new(root, format!("renders/{}", g.name), meta, level, target, &g.name);
        for (ti, t) in c.tasks.iter().enumerate() {
            let Some(r) = &t.render else { continue };
            if !c.episodes.iter().any(|e| e.task == ti && e.group == gi) {
                continue;
            }
            let info = root.join(render_info_path(&t.param.id));
            std::fs::create_dir_all(info.parent().expect("has a parent")).map_err(|e| StageError::io(&info, e))?;
            std::fs::write(&info, &r.record_bytes).map_err(|e| StageError::io(&info, e))?;
            let episode_of: BTreeMap<usize, i64> =
                c.episodes.iter().filter(|e| e.task == ti).map(|e| (e.trajectory, e.index as i64)).collect();
            for b in &r.rows {
                let tr = b
                    .column_by_name("trajectory")
                    .and_then(|a| a.as_any().downcast_ref::<arrow_array::Int32Array>().cloned())
                    .ok_or_else(|| StageError::Failed("render.parquet: no int32 column `trajectory`".into()))?;
                let ep: Vec<i64> =
                    tr.iter().map(|k| episode_of.get(&(k.unwrap_or(-1) as usize)).copied().unwrap_or(-1)).collect();
                let mut out: Vec<(&str, ArrayRef)> =
                    vec![("episode_index", Arc::new(arrow_array::Int64Array::from(ep)))];
                for (name, ..) in cols.iter().skip(1) {
                    out.push((
                        name,
                        b.column_by_name(name)
                            .cloned()
                            .ok_or_else(|| StageError::Failed(format!("render.parquet: no column `{name}`")))?,
                    ));
                }
                w.write(&batch(out))?;
            }
        }
        let done = w.finish()?;
        if !done.is_empty() {
            files.entry("renders".into()).or_default().extend(done);
        }
    }
    Ok(())
}

/// Parquet files `<prefix>/part-NNNNN.parquet` of one table: a part is closed once its size
/// passes `target` bytes, so parts stay near it; batches are never split.
struct PartWriter<'a> {
    root: &'a Path,
    prefix: String,
    meta: Vec<(String, String)>,
    level: i32,
    target: u64,
    of: String,
    open: Option<(String, ParquetFile)>,
    done: Vec<FileEntry>,
}

impl<'a> PartWriter<'a> {
    fn new(
        root: &'a Path,
        prefix: String,
        meta: Vec<(String, String)>,
        level: i32,
        target: u64,
        of: &str,
    ) -> PartWriter<'a> {
        PartWriter { root, prefix, meta, level, target, of: of.into(), open: None, done: Vec::new() }
    }

    fn write(&mut self, b: &RecordBatch) -> Result<(), DatasetError> {
        if self.open.is_none() {
            let rel = format!("{}/part-{:05}.parquet", self.prefix, self.done.len());
            let f = ParquetFile::create(&self.root.join(&rel), &b.schema(), self.meta.clone(), self.level)?;
            self.open = Some((rel, f));
        }
        let (_, f) = self.open.as_mut().expect("opened above");
        f.write(b)?;
        if f.size() >= self.target {
            self.close()?;
        }
        Ok(())
    }

    fn close(&mut self) -> Result<(), DatasetError> {
        if let Some((path, f)) = self.open.take() {
            let (rows, bytes) = f.close()?;
            self.done.push(FileEntry { path, rows, bytes, of: self.of.clone() });
        }
        Ok(())
    }

    fn finish(mut self) -> Result<Vec<FileEntry>, DatasetError> {
        self.close()?;
        Ok(self.done)
    }
}

pub const POSE_CONVENTION: &str = "[x, y, z, qw, qx, qy, qz] in the world frame; metres; unit quaternion, scalar first";

/// Copies every asset input into `root/assets/` (sources by label, artefacts by id).
fn copy_assets(job: &Job<'_>, root: &Path) -> Result<(), StageError> {
    for i in job.inputs {
        let dest = match (i.role.as_str(), i.stage) {
            ("asset" | "licence", None) => vec![(source_dest(&i.label), i.files.first().map(|f| f.1.clone()))],
            (
                _,
                Some(StageKind::Akr | StageKind::ScaleObject | StageKind::GenerateObject | StageKind::GenerateScene),
            ) => i.files.iter().map(|(n, p)| (format!("assets/{}/{n}", i.label), Some(p.clone()))).collect(),
            _ => continue,
        };
        for (rel, src) in dest {
            let Some(src) = src else { continue };
            crate::engine::stage::check_output_name(&rel)?;
            let to = root.join(&rel);
            if let Some(d) = to.parent() {
                std::fs::create_dir_all(d).map_err(|e| StageError::io(d, e))?;
            }
            std::fs::copy(&src, &to).map_err(|e| StageError::io(&src, e))?;
        }
    }
    Ok(())
}

/// The `dataset` stage: inputs are the tasks' `trajectories`, `akr`, `esdf` and `scale_object`
/// artefacts and their robot and scene sources (`asset`) with licences (`licence`); parameters
/// `pipeline`, `seed`, `tasks` (a JSON text of [`TaskParam`]s) and `settings`
/// ([`crate::pipeline::DatasetSettings`]).
pub struct DatasetStage;

impl Stage for DatasetStage {
    fn kind(&self) -> StageKind {
        StageKind::Dataset
    }
    fn version(&self) -> u32 {
        // 4: sequences; the steps' `step` and the episodes' `step_akr_urdfs` columns.
        4
    }
    fn run(&self, job: &Job<'_>, out: &OutputDir) -> Result<(), StageError> {
        let settings: crate::pipeline::DatasetSettings = job.param("settings")?;
        let c = collect(job)?;
        write(&c, job, out.root(), &settings)?;
        Ok(())
    }
}

/// Re-renders a finished dataset by replaying its trajectories: the states of `steps/` through
/// the dataset's own AKR URDFs and scene files, with the cameras of `settings`. Writes
/// `out/<group>/part-00000.parquet` (the columns of `renders/`) and `out/info/<k>.json` (one
/// per AKR and scene, named in the rows' `render_info`-like order). Returns the files written.
pub fn rerender(
    dir: &Path,
    settings: &crate::pipeline::RenderSettings,
    seed: u64,
    out: &Path,
    gpu: &crate::planning::gpu::Gpu,
) -> Result<Vec<FileEntry>, StageError> {
    use arrow_array::{Array, Float32Array, Int64Array, ListArray, StringArray};
    let card = read_card(dir)?;
    let bad = |m: String| StageError::Failed(format!("{}: {m}", dir.display()));
    let mut eps: Vec<(i64, String, String, String, usize, f64, String)> = Vec::new(); // index, group, akr, scene, grasp, dt, object
    for b in read_parquet(&dir.join("episodes.parquet"))? {
        let s = |n: &str| {
            b.column_by_name(n)
                .and_then(|c| c.as_any().downcast_ref::<StringArray>().cloned())
                .ok_or_else(|| bad(format!("episodes.parquet has no string column `{n}`")))
        };
        let (group, akr, scene, object, kind) =
            (s("group")?, s("akr_urdf")?, s("scene_file")?, s("object")?, s("task_kind")?);
        let idx = b
            .column_by_name("episode_index")
            .and_then(|c| c.as_any().downcast_ref::<Int64Array>().cloned())
            .ok_or_else(|| bad("no episode_index".into()))?;
        let dt = b
            .column_by_name("dt_s")
            .and_then(|c| c.as_any().downcast_ref::<Float64Array>().cloned())
            .ok_or_else(|| bad("no dt_s".into()))?;
        let grasps = b
            .column_by_name("grasp_ids")
            .and_then(|c| c.as_any().downcast_ref::<ListArray>().cloned())
            .ok_or_else(|| bad("no grasp_ids".into()))?;
        for r in 0..b.num_rows() {
            // A sequence's states are no one AKR's: not replayed yet.
            if kind.value(r) == "sequence" {
                continue;
            }
            let g = grasps.value(r);
            let g0 = g
                .as_any()
                .downcast_ref::<arrow_array::Int32Array>()
                .and_then(|a| a.iter().next().flatten())
                .unwrap_or(0) as usize;
            eps.push((
                idx.value(r),
                group.value(r).to_string(),
                akr.value(r).to_string(),
                scene.value(r).to_string(),
                g0,
                dt.value(r),
                object.value(r).to_string(),
            ));
        }
    }
    let mut states: BTreeMap<i64, Vec<Vec<f64>>> = BTreeMap::new();
    let mut held: BTreeMap<i64, Vec<Option<usize>>> = BTreeMap::new();
    for f in card.files.get("steps").into_iter().flatten() {
        for b in read_parquet(&dir.join(&f.path))? {
            let idx = b
                .column_by_name("episode_index")
                .and_then(|c| c.as_any().downcast_ref::<Int64Array>().cloned())
                .ok_or_else(|| bad(format!("{}: no episode_index", f.path)))?;
            let st = b
                .column_by_name("state")
                .and_then(|c| c.as_any().downcast_ref::<FixedSizeListArray>().cloned())
                .ok_or_else(|| bad(format!("{}: no state", f.path)))?;
            let gr = b
                .column_by_name("grasp")
                .and_then(|c| c.as_any().downcast_ref::<arrow_array::Int32Array>().cloned())
                .ok_or_else(|| bad(format!("{}: no grasp", f.path)))?;
            for r in 0..b.num_rows() {
                let v = st.value(r);
                let v = v.as_any().downcast_ref::<Float32Array>().ok_or_else(|| bad("state is not float32".into()))?;
                states.entry(idx.value(r)).or_default().push(v.values().iter().map(|x| *x as f64).collect());
                held.entry(idx.value(r)).or_default().push(usize::try_from(gr.value(r)).ok());
            }
        }
    }
    if out.exists() && std::fs::read_dir(out).map_err(|e| StageError::io(out, e))?.next().is_some() {
        return Err(StageError::Failed(format!("{}: already exists and is not empty", out.display())));
    }
    let mut files = Vec::new();
    let cols = render_columns();
    let groups: Vec<String> =
        eps.iter().map(|e| e.1.clone()).collect::<std::collections::BTreeSet<_>>().into_iter().collect();
    let mut info_no = 0;
    for g in groups {
        let mut combos: Vec<(String, String)> = Vec::new();
        for e in eps.iter().filter(|e| e.1 == g) {
            let k = (e.2.clone(), e.3.clone());
            if !combos.contains(&k) {
                combos.push(k);
            }
        }
        let rel = format!("{g}/part-00000.parquet");
        let mut file: Option<ParquetFile> = None;
        for (akr, scene) in combos {
            let members: Vec<&(i64, String, String, String, usize, f64, String)> =
                eps.iter().filter(|e| e.1 == g && e.2 == akr && e.3 == scene).collect();
            let trajs: Vec<crate::outputs::render::Replay<'_>> = members
                .iter()
                .map(|e| {
                    (held.get(&e.0).cloned().unwrap_or_default(), states.get(&e.0).map(|v| v.as_slice()).unwrap_or(&[]))
                })
                .collect();
            let akr_dir = dir.join(&akr).parent().map(Path::to_path_buf).unwrap_or_default();
            let (b, rec) = crate::outputs::render::render_trajectories(
                gpu,
                settings,
                seed,
                &akr_dir,
                &dir.join(&scene),
                &members[0].6,
                &trajs,
                members[0].5,
            )?;
            let info = out.join(format!("info/{info_no:03}.json"));
            info_no += 1;
            std::fs::create_dir_all(info.parent().expect("parent")).map_err(|e| StageError::io(&info, e))?;
            std::fs::write(
                &info,
                serde_json::to_vec_pretty(&serde_json::json!({ "akr_urdf": akr, "scene_file": scene, "render": rec }))
                    .expect("json"),
            )
            .map_err(|e| StageError::io(&info, e))?;
            let tr = b
                .column_by_name("trajectory")
                .and_then(|a| a.as_any().downcast_ref::<arrow_array::Int32Array>().cloned())
                .expect("render rows have trajectory");
            let ep: Vec<i64> = tr.iter().map(|k| members[k.unwrap_or(0) as usize].0).collect();
            let mut c2: Vec<(&str, ArrayRef)> = vec![("episode_index", Arc::new(Int64Array::from(ep)))];
            for (name, ..) in cols.iter().skip(1) {
                c2.push((name, b.column_by_name(name).cloned().expect("render columns")));
            }
            let nb = batch(c2);
            if file.is_none() {
                file = Some(ParquetFile::create(
                    &out.join(&rel),
                    &nb.schema(),
                    vec![("automoma.columns".into(), columns_json(&cols))],
                    1,
                )?);
            }
            file.as_mut().expect("open").write(&nb)?;
        }
        if let Some(f) = file {
            let (rows, bytes) = f.close()?;
            files.push(FileEntry { path: rel, rows, bytes, of: g.clone() });
        }
    }
    Ok(files)
}

/// Reads a dataset's card.
pub fn read_card(dir: &Path) -> Result<Card, DatasetError> {
    let p = dir.join(CARD_FILE);
    let bytes = std::fs::read(&p).map_err(|e| DatasetError::Io { path: p.clone(), source: e })?;
    let card: Card = serde_json::from_slice(&bytes)
        .map_err(|e| DatasetError::Input { what: p.display().to_string(), message: e.to_string() })?;
    if card.format != CARD_FORMAT {
        return Err(DatasetError::Input {
            what: p.display().to_string(),
            message: format!("format: expected `{CARD_FORMAT}`, found `{}`", card.format),
        });
    }
    Ok(card)
}

/// Reads a Parquet file back into record batches (for checks and `inspect`).
pub fn read_parquet(path: &Path) -> Result<Vec<RecordBatch>, DatasetError> {
    let pq = |e: &dyn std::fmt::Display| DatasetError::Parquet { path: path.into(), message: e.to_string() };
    let f = std::fs::File::open(path).map_err(|e| DatasetError::Io { path: path.into(), source: e })?;
    let r = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(f)
        .map_err(|e| pq(&e))?
        .build()
        .map_err(|e| pq(&e))?;
    r.map(|b| b.map_err(|e| pq(&e))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sources_keep_their_relative_layout() {
        assert_eq!(source_dest("assets/robots/a.toml"), "assets/project/assets/robots/a.toml");
        assert_eq!(source_dest("shared/assets/franka/x.urdf"), "assets/shared/assets/franka/x.urdf");
        // ../../../shared from assets/project/assets/robots lands in assets/shared.
        let from = Path::new("assets/project/assets/robots");
        let to: PathBuf =
            from.join("../../../shared/assets/franka/x.urdf").components().fold(PathBuf::new(), |mut p, c| {
                match c {
                    std::path::Component::ParentDir => {
                        p.pop();
                    }
                    c => p.push(c),
                }
                p
            });
        assert_eq!(to, Path::new("assets/shared/assets/franka/x.urdf"));
    }

    #[test]
    fn parquet_round_trips_with_metadata() {
        let d = tempfile::tempdir().unwrap();
        let b = batch(vec![
            ("a", Arc::new(arrow_array::Int64Array::from(vec![1, 2, 3])) as ArrayRef),
            ("p", fixed_f64(vec![0.0; 21], 7)),
        ]);
        let p = d.path().join("x.parquet");
        write_parquet(&p, &b, vec![("k".into(), "v".into())], 1).unwrap();
        let back = read_parquet(&p).unwrap();
        assert_eq!(back.len(), 1);
        assert_eq!(back[0].num_rows(), 3);
        assert_eq!(back[0].column(1).data_type(), b.column(1).data_type());
        let bytes = std::fs::read(&p).unwrap();
        write_parquet(&p, &b, vec![("k".into(), "v".into())], 1).unwrap();
        assert_eq!(bytes, std::fs::read(&p).unwrap(), "the writer is deterministic");
        let r = parquet::file::serialized_reader::SerializedFileReader::new(std::fs::File::open(&p).unwrap()).unwrap();
        use parquet::file::reader::FileReader;
        let kv = r.metadata().file_metadata().key_value_metadata().unwrap();
        assert!(kv.iter().any(|k| k.key == "k" && k.value.as_deref() == Some("v")));
    }
}
