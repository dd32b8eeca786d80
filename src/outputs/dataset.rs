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

use crate::outputs::episodes::{Collected, Group, TaskData, TaskParam};
use crate::outputs::parquet::{Column, DatasetError, FileEntry};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

pub(crate) const EPISODE_COLUMNS: &[Column] = &[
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
        "object root pose at the end: the placement a pick and place reached on its target surface (a can, bottle or bowl turned as its grasp needed), else object_placement",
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
    (
        "ik_clusters",
        "fixed_size_list<int64,2>",
        "",
        "start and goal IK cluster indices (-1: an end a walk along the constraint from the other end reached)",
    ),
    ("max_tip_translation_m", "float64", "m", "largest object-tip deviation from its reference"),
    ("max_tip_rotation_rad", "float64", "rad", "largest object-tip rotation from its reference"),
    (
        "min_clearance_m",
        "float64",
        "m",
        "smallest clearance of the planner's spheres to the world over samples and sub-steps",
    ),
    (
        "min_exact_clearance_m",
        "float64",
        "m",
        "smallest exact-geometry clearance over every checked pair, sample and sub-step (contact counts as 0)",
    ),
    ("min_exact_clearance_links", "list<string>", "", "the two links (or link and obstacle) where it is smallest"),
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

pub(crate) const STEP_COLUMNS: &[Column] = &[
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
pub(crate) const CHECKS: [&str; 7] = [
    "joint_limits",
    "tip_deviation",
    "collision",
    "outside_field",
    "velocity_acceleration",
    "collision_between_samples",
    "exact_geometry",
];

/// Dataset paths of a task's assets.
pub(crate) fn asset_paths(t: &TaskParam, grasp: usize) -> [String; 4] {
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
pub(crate) fn source_dest(label: &str) -> String {
    match label.strip_prefix("shared/") {
        Some(rest) => format!("assets/shared/{rest}"),
        None => format!("assets/project/{label}"),
    }
}

/// `dataset.json`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Card {
    pub(crate) format: String,
    pub(crate) version: u32,
    pub(crate) pipeline: String,
    pub(crate) seed: u64,
    pub(crate) fps: f64,
    pub episodes: u64,
    pub steps: u64,
    pub(crate) robots: Vec<String>,
    pub(crate) objects: Vec<String>,
    pub(crate) scenes: Vec<String>,
    /// Start/goal pairs the planner tried, those that gave valid trajectories, and the
    /// rejections by reason, over all tasks.
    pub(crate) validity: serde_json::Value,
    pub(crate) groups: Vec<Group>,
    /// How every episode was certified against exact geometry.
    pub(crate) certificate: serde_json::Value,
    pub(crate) pose_convention: String,
    pub(crate) columns: serde_json::Value,
    pub files: BTreeMap<String, Vec<FileEntry>>,
    pub(crate) tasks: Vec<serde_json::Value>,
}

pub(crate) const CARD_FILE: &str = "dataset.json";
pub(crate) const CARD_FORMAT: &str = "automoma-dataset";

/// The counts of one task's planning: pairs attempted, valid, rejected by reason.
pub(crate) fn validity_of(t: &TaskData) -> serde_json::Value {
    serde_json::json!({ "attempted": t.set.attempted, "valid": t.set.valid, "rejected": t.set.rejected })
}

/// What the card says of the tasks, gathered as they pass.
#[derive(Default)]
pub(crate) struct CardTally {
    tasks: Vec<serde_json::Value>,
    robots: std::collections::BTreeSet<String>,
    objects: std::collections::BTreeSet<String>,
    scenes: std::collections::BTreeSet<String>,
    episodes: u64,
    steps: u64,
    /// The first task's certificate settings, and every pair any task excused (with why).
    certificate: Option<crate::planning::trajectory::CertificateRecord>,
    excused: BTreeMap<String, String>,
}

impl CardTally {
    pub(crate) fn add(&mut self, c: &Collected) {
        for t in &c.tasks {
            let p = &t.param;
            self.tasks.push(
                serde_json::json!({ "id": p.id, "instruction": p.instruction(), "robot": p.robot, "object": p.object,
                "scene": p.scene, "joint": p.joint, "start": p.start, "goal": p.goal, "validity": validity_of(t) }),
            );
            self.robots.insert(p.robot.to_string());
            self.objects.insert(p.object.to_string());
            self.scenes.insert(p.scene.to_string());
            if let Some(r) = &t.set.certificate {
                if self.certificate.is_none() {
                    self.certificate = Some(r.clone());
                }
                for e in &r.excused {
                    self.excused.insert(e.links.join(" | "), e.why.clone());
                }
            }
        }
        self.episodes += c.episodes.len() as u64;
        self.steps += c.episodes.iter().map(|e| c.trajectory(e).positions.len() as u64).sum::<u64>();
    }

    /// Writes `dataset.json`, listing `files` (every file the dataset holds, by kind).
    pub(crate) fn write(
        self,
        head: &Collected,
        root: &Path,
        files: BTreeMap<String, Vec<FileEntry>>,
        validity: serde_json::Value,
    ) -> Result<Card, DatasetError> {
        let cols = |t: &[Column]| {
            serde_json::Value::Array(
                t.iter()
                    .map(|(n, ty, u, d)| serde_json::json!({ "name": n, "type": ty, "unit": u, "description": d }))
                    .collect(),
            )
        };
        let certificate = certificate_card(self.certificate.as_ref(), &self.excused);
        let card = Card {
            format: CARD_FORMAT.into(),
            version: 1,
            pipeline: head.pipeline.clone(),
            seed: head.seed,
            fps: head.fps,
            episodes: self.episodes,
            steps: self.steps,
            robots: self.robots.into_iter().collect(),
            objects: self.objects.into_iter().collect(),
            scenes: self.scenes.into_iter().collect(),
            validity,
            groups: head.groups.clone(),
            certificate,
            pose_convention: POSE_CONVENTION.into(),
            columns: serde_json::json!({ "episodes": cols(EPISODE_COLUMNS), "steps": cols(STEP_COLUMNS), "renders": cols(&render_columns()) }),
            files,
            tasks: self.tasks,
        };
        let text = serde_json::to_string_pretty(&card).expect("a card serialises");
        let path = root.join(CARD_FILE);
        std::fs::write(&path, text).map_err(|e| DatasetError::Io { path, source: e })?;
        Ok(card)
    }
}

/// The card's account of the exact-geometry certificate: what it checks, its tolerances
/// (`record`: the first task's), and the pairs it excused (over every task, with why).
fn certificate_card(
    record: Option<&crate::planning::trajectory::CertificateRecord>,
    excused: &BTreeMap<String, String>,
) -> serde_json::Value {
    serde_json::json!({
        "method": "every episode is checked against exact geometry (parry3d) after the planner's sphere checks: \
            the robot's URDF collision meshes and primitives against the scene's solids, the floor plane, every \
            link of the object and itself, and a carried object against the scene, at every sample and at points \
            interpolated wherever a link moves more than step_fraction of its smallest dimension; a mesh shell is \
            its convex hull only when within hull_tolerance_m of it, otherwise it stays concave; a trajectory that \
            penetrates anywhere is rejected (exact_penetration)",
        "touch_m": record.map(|r| r.touch_m),
        "step_fraction": record.map(|r| r.step_fraction),
        "hull_tolerance_m": record.map(|r| r.hull_tolerance_m),
        "precision": "f32 geometry (about 1e-6 m over a room); clearances within touch_m of zero count as contact (0)",
        "not_checked": "an articulated object's links against the scene or each other; the gripper against the handle it holds",
        "excused": excused,
    })
}

/// Dataset path of a task's `render.json`.
pub(crate) fn render_info_path(task_id: &str) -> String {
    let clean: String =
        task_id.chars().map(|c| if c.is_ascii_alphanumeric() || "-.".contains(c) { c } else { '_' }).collect();
    format!("renders/info/{clean}.json")
}

/// Columns of `renders/<group>/part-NNNNN.parquet`: the render stage's, with `episode_index`
/// in place of the task-local `trajectory`.
pub(crate) fn render_columns() -> Vec<Column> {
    let mut v = vec![("episode_index", "int64", "", "episode id (episodes.parquet)")];
    v.extend(crate::outputs::render::rig::RENDER_COLUMNS.iter().filter(|c| c.0 != "trajectory").copied());
    v
}

pub(crate) const POSE_CONVENTION: &str =
    "[x, y, z, qw, qx, qy, qz] in the world frame; metres; unit quaternion, scalar first";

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

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn sources_keep_their_relative_layout() {
        assert_eq!(source_dest("assets/robots/a.toml"), "assets/project/assets/robots/a.toml");
        assert_eq!(source_dest("shared/assets/franka/x.urdf"), "assets/shared/assets/franka/x.urdf");
        // The description's reference to its URDF, `../../../shared/...` from its folder, finds
        // the URDF in the project (the shared folder beside the repository) and in the dataset
        // alike: resolved by the file system, on files written where `source_dest` puts them.
        let (desc, urdf) = ("assets/robots/a.toml", "shared/assets/franka/x.urdf");
        let reference = "../../../shared/assets/franka/x.urdf";
        let tmp = tempfile::tempdir().unwrap();
        let (project, release) = (tmp.path().join("work/repo"), tmp.path().join("release"));
        let written = |root: &Path, rel: &str| {
            let p = root.join(rel);
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(&p, rel).unwrap();
            p.canonicalize().unwrap()
        };
        let resolve = |file: &Path| file.parent().unwrap().join(reference).canonicalize().unwrap();
        let (at_project, urdf_at_project) = (written(&project, desc), written(&tmp.path().join("work"), urdf));
        assert_eq!(resolve(&at_project), urdf_at_project);
        let (at_release, urdf_at_release) =
            (written(&release, &source_dest(desc)), written(&release, &source_dest(urdf)));
        assert_eq!(resolve(&at_release), urdf_at_release);
    }
}
