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

use crate::outputs::episodes::{Collected, Episode, Group, TaskData, TaskParam};
use crate::outputs::parquet::{
    Column, DatasetError, FileEntry, PartWriter, batch, columns_json, fixed_f32, fixed_f32_rows, fixed_f64,
    write_parquet,
};
use arrow_array::builder::{BooleanBuilder, Float64Builder, Int32Builder, ListBuilder, StringBuilder};
use arrow_array::{ArrayRef, FixedSizeListArray, Float32Array, Float64Array, RecordBatch};
use arrow_schema::{DataType, Field};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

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
pub(crate) fn source_dest(label: &str) -> String {
    match label.strip_prefix("shared/") {
        Some(rest) => format!("assets/shared/{rest}"),
        None => format!("assets/project/{label}"),
    }
}

/// A builder of `list<string>` cells.
fn string_list() -> ListBuilder<StringBuilder> {
    ListBuilder::new(StringBuilder::new()).with_field(Arc::new(Field::new("item", DataType::Utf8, false)))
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
    let mut checks = string_list();
    let mut step_akrs = string_list();
    let mut exact_links = string_list();
    let f = |k: usize| -> Vec<f64> { Vec::with_capacity(n * k) };
    let (mut placement, mut goal_placement, mut start, mut goal, mut dt, mut dur, mut be, mut ae) =
        (f(7), f(7), f(1), f(1), f(1), f(1), f(1), f(1));
    let (mut mtt, mut mtr, mut mc, mut mec) = (f(1), f(1), f(1), f(1));
    let (mut index, mut length, mut iters, mut seed, mut clusters) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut valid = BooleanBuilder::new();
    for e in &c.episodes {
        let t = &c.tasks[e.task];
        let p = &t.param;
        let tr = c.trajectory(e);
        let instruction = p.instruction();
        for (b, v) in strings.iter_mut().zip([
            &*p.name,
            &*p.id,
            &*p.kind,
            &*instruction,
            &*p.robot,
            &*p.object,
            &*p.scene,
            &*c.groups[e.group].name,
            &*p.joint,
            &*p.handle,
        ]) {
            b.append_value(v);
        }
        let [robot, akr, object, scene] = asset_paths(p, tr.grasp);
        let info = if t.render.is_some() { render_info_path(&p.id) } else { String::new() };
        for (b, v) in
            paths.iter_mut().zip([&*robot, &*akr, &*object, &*scene, &*info, &*p.trajectories, &*t.lineage_digest])
        {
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
        // Every episode is certified (`Collected::add` refuses one that is not).
        let exact = tr.exact.as_ref();
        mec.push(exact.map_or(f64::NAN, |e| e.min_exact_clearance_m));
        for l in exact.map(|e| e.links.clone()).unwrap_or_default() {
            exact_links.values().append_value(l);
        }
        exact_links.append(true);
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
        ("min_exact_clearance_m", f64a(mec)),
        ("min_exact_clearance_links", Arc::new(exact_links.finish())),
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

/// Writes the Parquet tables into `root`: `episodes.parquet`, `steps/<group>/` (parts closed
/// once past `target_bytes`) and `renders/`. Returns the files written, by kind.
pub(crate) fn write_tables(
    c: &Collected,
    root: &Path,
    target_bytes: u64,
    level: i32,
) -> Result<BTreeMap<String, Vec<FileEntry>>, DatasetError> {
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
    for (gi, g) in c.groups.iter().enumerate() {
        let eps: Vec<&Episode> = c.episodes.iter().filter(|e| e.group == gi).collect();
        let mut meta = common(STEP_COLUMNS);
        meta.push(("automoma.joints".into(), serde_json::to_string(&g.joints).expect("strings")));
        meta.push(("automoma.group".into(), serde_json::to_string(g).expect("group")));
        let mut w = PartWriter::new(root, format!("steps/{}", g.name), meta, level, target_bytes, &g.name);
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
    write_renders(c, root, target_bytes, level, &mut files)?;
    Ok(files)
}

/// The counts of one task's planning: pairs attempted, valid, rejected by reason.
pub(crate) fn validity_of(t: &TaskData) -> serde_json::Value {
    serde_json::json!({ "attempted": t.set.attempted, "valid": t.set.valid, "rejected": t.set.rejected })
}

/// Writes the card, `dataset.json`, listing `files` (every file the dataset holds, by kind) and
/// `validity` (every task's [`validity_of`] summed).
pub(crate) fn write_card(
    c: &Collected,
    root: &Path,
    files: BTreeMap<String, Vec<FileEntry>>,
    validity: serde_json::Value,
) -> Result<Card, DatasetError> {
    let mut tasks = Vec::new();
    for t in &c.tasks {
        let v = validity_of(t);
        tasks.push(serde_json::json!({ "id": t.param.id, "instruction": t.param.instruction(), "robot": t.param.robot, "object": t.param.object,
            "scene": t.param.scene, "joint": t.param.joint, "start": t.param.start, "goal": t.param.goal, "validity": v }));
    }
    let uniq = |f: &dyn for<'a> Fn(&'a TaskParam<'static>) -> &'a str| -> Vec<String> {
        c.tasks.iter().map(|t| f(&t.param).to_string()).collect::<std::collections::BTreeSet<_>>().into_iter().collect()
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
        certificate: certificate_card(c),
        pose_convention: POSE_CONVENTION.into(),
        columns: serde_json::json!({ "episodes": cols(EPISODE_COLUMNS), "steps": cols(STEP_COLUMNS), "renders": cols(&render_columns()) }),
        files,
        tasks,
    };
    let text = serde_json::to_string_pretty(&card).expect("a card serialises");
    let path = root.join(CARD_FILE);
    std::fs::write(&path, text).map_err(|e| DatasetError::Io { path, source: e })?;
    Ok(card)
}

/// The card's account of the exact-geometry certificate: what it checks, its tolerances, and
/// the pairs it excused (over every task, with why).
fn certificate_card(c: &Collected) -> serde_json::Value {
    let record = c.tasks.iter().find_map(|t| t.set.certificate.as_ref());
    let mut excused: BTreeMap<String, String> = BTreeMap::new();
    for r in c.tasks.iter().filter_map(|t| t.set.certificate.as_ref()) {
        for e in &r.excused {
            excused.insert(e.links.join(" | "), e.why.clone());
        }
    }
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

/// Every task's renders, by group, as `renders/<group>/part-NNNNN.parquet` (files closed once
/// past `target` bytes), and each task's `render.json` under `renders/info/`.
fn write_renders(
    c: &Collected,
    root: &Path,
    target: u64,
    level: i32,
    files: &mut BTreeMap<String, Vec<FileEntry>>,
) -> Result<(), DatasetError> {
    let cols = render_columns();
    let missing =
        |name: &str| DatasetError::Input { what: "render.parquet".into(), message: format!("no column `{name}`") };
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
            let io = |e| DatasetError::Io { path: info.clone(), source: e };
            std::fs::create_dir_all(info.parent().expect("has a parent")).map_err(io)?;
            std::fs::write(&info, &r.record_bytes).map_err(io)?;
            let episode_of: BTreeMap<usize, i64> =
                c.episodes.iter().filter(|e| e.task == ti).map(|e| (e.trajectory, e.index as i64)).collect();
            for b in &r.rows {
                let tr = b
                    .column_by_name("trajectory")
                    .and_then(|a| a.as_any().downcast_ref::<arrow_array::Int32Array>().cloned())
                    .ok_or_else(|| missing("trajectory"))?;
                let ep: Vec<i64> =
                    tr.iter().map(|k| episode_of.get(&(k.unwrap_or(-1) as usize)).copied().unwrap_or(-1)).collect();
                let mut out: Vec<(&str, ArrayRef)> =
                    vec![("episode_index", Arc::new(arrow_array::Int64Array::from(ep)))];
                for (name, ..) in cols.iter().skip(1) {
                    out.push((name, b.column_by_name(name).cloned().ok_or_else(|| missing(name))?));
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
