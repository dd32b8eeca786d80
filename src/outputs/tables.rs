//! The dataset's Parquet tables written as windows of episodes arrive ([`Tables`]):
//! `episodes.parquet` (EPISODE_COLUMNS), `steps/<group>/part-NNNNN.parquet` (STEP_COLUMNS) and
//! `renders/<group>/part-NNNNN.parquet` with `renders/info/<task>.json`.
//!
//! Invariants: what a file holds and where its batches begin depend only on the episodes, never
//! on how they were windowed: rows are buffered per table and handed to the Parquet writer in
//! batches closed by row count ([`EPISODE_BATCH`], [`ROWS_PER_BATCH`] whole episodes), and each
//! task's renders as the render stage wrote them. Memory holds at most one batch per table and
//! group, plus the Parquet writers' row groups in progress.

use crate::outputs::dataset::render_info_path;
use crate::outputs::dataset::{CHECKS, EPISODE_COLUMNS, POSE_CONVENTION, STEP_COLUMNS, asset_paths, render_columns};
use crate::outputs::episodes::{Collected, Episode, Group};
use crate::outputs::parquet::{
    Column, DatasetError, FileEntry, ParquetFile, PartWriter, batch, columns_json, fixed_f32, fixed_f32_rows, fixed_f64,
};
use arrow_array::builder::{
    BooleanBuilder, FixedSizeListBuilder, Float64Builder, Int32Builder, ListBuilder, StringBuilder,
};
use arrow_array::{ArrayRef, FixedSizeListArray, Float32Array, Float64Array, RecordBatch};
use arrow_schema::{DataType, Field};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

/// Episodes per batch of `episodes.parquet` (small in tests, so that they cross batches).
pub(crate) const EPISODE_BATCH: usize = if cfg!(test) { 64 } else { 4096 };
/// Rows per batch handed to a steps writer: whole episodes until this many rows or more.
pub(crate) const ROWS_PER_BATCH: usize = if cfg!(test) { 256 } else { 8 * 1024 };

/// The Parquet tables of a dataset being written into `root`.
pub(crate) struct Tables<'a> {
    root: &'a Path,
    level: i32,
    pipeline: String,
    episodes: EpisodeRows,
    episodes_file: Option<ParquetFile>,
    /// Per group: its steps' rows waiting for a batch, its steps parts, its renders parts.
    steps: Vec<(StepRows, PartWriter<'a>)>,
    renders: Vec<PartWriter<'a>>,
}

impl<'a> Tables<'a> {
    /// Tables of `head`'s groups (parts closed once past `target` bytes, zstd `level`).
    pub(crate) fn new(root: &'a Path, head: &Collected, target: u64, level: i32) -> Tables<'a> {
        let common = common_meta(&head.pipeline, STEP_COLUMNS);
        let steps = head
            .groups
            .iter()
            .map(|g| {
                let mut meta = common.clone();
                meta.push(("automoma.joints".into(), serde_json::to_string(&g.joints).expect("strings")));
                meta.push(("automoma.group".into(), serde_json::to_string(g).expect("group")));
                let w = PartWriter::new(root, format!("steps/{}", g.name), meta, level, target, &g.name);
                (StepRows::default(), w)
            })
            .collect();
        let render_meta = vec![
            ("automoma.columns".to_string(), columns_json(&render_columns())),
            ("automoma.pipeline".to_string(), head.pipeline.clone()),
        ];
        let renders = head
            .groups
            .iter()
            .map(|g| PartWriter::new(root, format!("renders/{}", g.name), render_meta.clone(), level, target, &g.name))
            .collect();
        Tables {
            root,
            level,
            pipeline: head.pipeline.clone(),
            episodes: EpisodeRows::default(),
            episodes_file: None,
            steps,
            renders,
        }
    }

    /// Adds the window's episodes and renders.
    pub(crate) fn add(&mut self, c: &Collected) -> Result<(), DatasetError> {
        for e in &c.episodes {
            self.episodes.push(c, e);
            if self.episodes.len() >= EPISODE_BATCH {
                self.flush_episodes()?;
            }
            let (rows, w) = &mut self.steps[e.group];
            rows.push(c, e);
            if rows.len() >= ROWS_PER_BATCH {
                w.write(&rows.take(&c.groups[e.group]))?;
            }
        }
        self.add_renders(c)
    }

    fn flush_episodes(&mut self) -> Result<(), DatasetError> {
        let b = std::mem::take(&mut self.episodes).finish();
        if self.episodes_file.is_none() {
            let meta = common_meta(&self.pipeline, EPISODE_COLUMNS);
            let path = self.root.join("episodes.parquet");
            self.episodes_file =
                Some(ParquetFile::with_row_groups(&path, &b.schema(), meta, self.level, EPISODE_BATCH)?);
        }
        self.episodes_file.as_mut().expect("created above").write(&b)
    }

    /// Each task's renders (of a task with episodes) into its group's parts, with `episode_index`
    /// for the task-local `trajectory`, and its `render.json` under `renders/info/`.
    fn add_renders(&mut self, c: &Collected) -> Result<(), DatasetError> {
        let cols = render_columns();
        let missing =
            |name: &str| DatasetError::Input { what: "render.parquet".into(), message: format!("no column `{name}`") };
        for (ti, t) in c.tasks.iter().enumerate() {
            let Some(r) = &t.render else { continue };
            let Some(group) = c.episodes.iter().find(|e| e.task == ti).map(|e| e.group) else { continue };
            let info = self.root.join(render_info_path(&t.param.id));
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
                self.renders[group].write(&batch(out))?;
            }
        }
        Ok(())
    }

    /// Writes what is buffered and closes every file; returns the files by kind (`episodes`,
    /// `steps`, `renders`).
    pub(crate) fn finish(mut self, groups: &[Group]) -> Result<BTreeMap<String, Vec<FileEntry>>, DatasetError> {
        if !self.episodes.is_empty() || self.episodes_file.is_none() {
            self.flush_episodes()?;
        }
        let (rows, bytes) = self.episodes_file.take().expect("flushed above").close()?;
        let mut files: BTreeMap<String, Vec<FileEntry>> = BTreeMap::new();
        files.entry("episodes".into()).or_default().push(FileEntry {
            path: "episodes.parquet".into(),
            rows,
            bytes,
            of: String::new(),
        });
        for ((mut rows, mut w), g) in self.steps.into_iter().zip(groups) {
            if !rows.is_empty() {
                w.write(&rows.take(g))?;
            }
            files.entry("steps".into()).or_default().extend(w.finish()?);
        }
        for w in self.renders {
            let done = w.finish()?;
            if !done.is_empty() {
                files.entry("renders".into()).or_default().extend(done);
            }
        }
        Ok(files)
    }
}

/// Key-value metadata of a table with columns `cols`.
fn common_meta(pipeline: &str, cols: &[Column]) -> Vec<(String, String)> {
    vec![
        ("automoma.columns".to_string(), columns_json(cols)),
        ("automoma.pipeline".to_string(), pipeline.to_string()),
        ("automoma.pose_convention".to_string(), POSE_CONVENTION.to_string()),
    ]
}

/// A builder of `list<string>` cells.
fn string_list() -> ListBuilder<StringBuilder> {
    ListBuilder::new(StringBuilder::new()).with_field(Arc::new(Field::new("item", DataType::Utf8, false)))
}

/// Rows of `episodes.parquet` as they fill.
struct EpisodeRows {
    strings: Vec<StringBuilder>,
    paths: Vec<StringBuilder>,
    grasp_ids: ListBuilder<Int32Builder>,
    grasp_poses: ListBuilder<FixedSizeListBuilder<Float64Builder>>,
    checks: ListBuilder<StringBuilder>,
    step_akrs: ListBuilder<StringBuilder>,
    exact_links: ListBuilder<StringBuilder>,
    /// placement, goal_placement, start, goal, dt, duration, base effort, arm effort, max tip
    /// translation, max tip rotation, min clearance, min exact clearance.
    f64s: [Vec<f64>; 12],
    /// index, length, iterations, seed.
    i64s: [Vec<i64>; 4],
    clusters: Vec<i64>,
    valid: BooleanBuilder,
    rows: usize,
}

impl Default for EpisodeRows {
    fn default() -> Self {
        let pose_item = Arc::new(Field::new("item", DataType::Float64, false));
        EpisodeRows {
            strings: (0..10).map(|_| StringBuilder::new()).collect(),
            paths: (0..7).map(|_| StringBuilder::new()).collect(),
            grasp_ids: ListBuilder::new(Int32Builder::new()).with_field(Arc::new(Field::new(
                "item",
                DataType::Int32,
                false,
            ))),
            grasp_poses: ListBuilder::new(
                FixedSizeListBuilder::new(Float64Builder::new(), 7).with_field(pose_item.clone()),
            )
            .with_field(Arc::new(Field::new("item", DataType::FixedSizeList(pose_item, 7), false))),
            checks: string_list(),
            step_akrs: string_list(),
            exact_links: string_list(),
            f64s: Default::default(),
            i64s: Default::default(),
            clusters: Vec::new(),
            valid: BooleanBuilder::new(),
            rows: 0,
        }
    }
}

impl EpisodeRows {
    fn len(&self) -> usize {
        self.rows
    }

    fn is_empty(&self) -> bool {
        self.rows == 0
    }

    fn push(&mut self, c: &Collected, e: &Episode) {
        let t = &c.tasks[e.task];
        let p = &t.param;
        let tr = c.trajectory(e);
        let instruction = p.instruction();
        for (b, v) in self.strings.iter_mut().zip([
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
            self.paths.iter_mut().zip([&*robot, &*akr, &*object, &*scene, &*info, &*p.trajectories, &*t.lineage_digest])
        {
            b.append_value(v);
        }
        let uses = tr.grasp_uses();
        for &(step, g) in &uses {
            self.grasp_ids.values().append_value(g as i32);
            let record = t.steps.get(step).map(|s| &s.record).unwrap_or(&t.record);
            let gp = record.grasps.get(g).copied().unwrap_or([f64::NAN; 7]);
            self.grasp_poses.values().values().append_slice(&gp);
            self.grasp_poses.values().append(true);
        }
        self.grasp_ids.append(true);
        self.grasp_poses.append(true);
        if p.steps.is_empty() {
            self.step_akrs.values().append_value(&akr);
        }
        for (k, sp) in p.steps.iter().enumerate() {
            let g = uses.iter().find(|u| u.0 == k).map(|u| u.1).unwrap_or(0);
            self.step_akrs.values().append_value(format!("assets/{}/akr_{g}.urdf", sp.akr));
        }
        self.step_akrs.append(true);
        for ch in CHECKS {
            self.checks.values().append_value(ch);
        }
        self.checks.append(true);
        // Every episode is certified (`Collected::add` refuses one that is not).
        let exact = tr.exact.as_ref();
        let m = &tr.metrics;
        let [placement, goal_placement, rest @ ..] = &mut self.f64s;
        placement.extend_from_slice(&t.placement);
        goal_placement.extend_from_slice(&t.reached_placement(e));
        let scalars = [
            p.start,
            p.goal,
            t.set.dt_s,
            m.duration_s,
            m.base_effort_m,
            m.arm_effort_rad,
            m.max_tip_translation_m,
            m.max_tip_rotation_rad,
            m.min_clearance_m,
            exact.map_or(f64::NAN, |e| e.min_exact_clearance_m),
        ];
        for (col, v) in rest.iter_mut().zip(scalars) {
            col.push(v);
        }
        for (col, v) in
            self.i64s.iter_mut().zip([e.index as i64, tr.positions.len() as i64, m.iterations as i64, m.seed as i64])
        {
            col.push(v);
        }
        // An end a walk from the other end reached has no IK cluster (`planning::task::WALKED`): -1.
        self.clusters.extend(tr.pair.map(|c| i64::try_from(c).unwrap_or(-1)));
        for l in exact.map(|e| e.links.clone()).unwrap_or_default() {
            self.exact_links.values().append_value(l);
        }
        self.exact_links.append(true);
        self.valid.append_value(true);
        self.rows += 1;
    }

    fn finish(mut self) -> RecordBatch {
        let mut s = self.strings.into_iter().map(|mut b| Arc::new(b.finish()) as ArrayRef);
        let mut pth = self.paths.into_iter().map(|mut b| Arc::new(b.finish()) as ArrayRef);
        let [placement, goal_placement, start, goal, dt, dur, be, ae, mtt, mtr, mc, mec] = self.f64s;
        let [index, length, iters, seed] = self.i64s;
        let f64a = |v: Vec<f64>| Arc::new(Float64Array::from(v)) as ArrayRef;
        let i64a = |v: Vec<i64>| Arc::new(arrow_array::Int64Array::from(v)) as ArrayRef;
        let item_i64 = Arc::new(Field::new("item", DataType::Int64, false));
        let clusters: ArrayRef = Arc::new(FixedSizeListArray::new(
            item_i64,
            2,
            Arc::new(arrow_array::Int64Array::from(self.clusters)),
            None,
        ));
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
            ("grasp_ids", Arc::new(self.grasp_ids.finish())),
            ("grasp_poses", Arc::new(self.grasp_poses.finish())),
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
            ("min_exact_clearance_links", Arc::new(self.exact_links.finish())),
            ("valid", Arc::new(self.valid.finish())),
            ("checks_passed", Arc::new(self.checks.finish())),
            ("robot_description", pth.next().expect("path")),
            ("akr_urdf", pth.next().expect("path")),
            ("step_akr_urdfs", Arc::new(self.step_akrs.finish())),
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
}

/// The steps of `episodes` (all of one group) as one batch.
pub fn steps_batch(c: &Collected, g: &Group, episodes: &[&Episode]) -> RecordBatch {
    let mut rows = StepRows::default();
    for e in episodes {
        rows.push(c, e);
    }
    rows.take(g)
}

/// Rows of a group's steps as they fill.
#[derive(Default)]
pub(crate) struct StepRows {
    ep: Vec<i64>,
    frame: Vec<i64>,
    ts: Vec<f64>,
    grasp: Vec<i32>,
    step: Vec<i32>,
    /// base x, base y, base yaw, gripper, arm, object, state, action, ee pose, tip pose.
    f32s: [Vec<f32>; 10],
}

impl StepRows {
    pub(crate) fn len(&self) -> usize {
        self.ep.len()
    }

    fn is_empty(&self) -> bool {
        self.ep.is_empty()
    }

    /// Adds episode `e`'s samples (of group `c.groups[e.group]`).
    pub(crate) fn push(&mut self, c: &Collected, e: &Episode) {
        let g = &c.groups[e.group];
        let tr = c.trajectory(e);
        let dt = c.tasks[e.task].set.dt_s;
        let held = tr.grasp_per_sample();
        let steps = tr.step_per_sample();
        let f32s = |out: &mut Vec<f32>, x: &[f64]| out.extend(x.iter().map(|v| *v as f32));
        let [bx, by, byaw, gripper, arm, obj, state, action, ee, tip] = &mut self.f32s;
        for (k, x) in tr.positions.iter().enumerate() {
            self.ep.push(e.index as i64);
            self.frame.push(k as i64);
            self.ts.push(k as f64 * dt);
            bx.push(x[0] as f32);
            by.push(x[1] as f32);
            byaw.push(x[2] as f32);
            f32s(arm, &x[g.base..g.base + g.arm]);
            // Closed on the handle, or open while a grasp switch has let go.
            gripper.push(if held[k].is_some() { 1.0 } else { 0.0 });
            f32s(obj, &x[g.base + g.arm..]);
            f32s(state, x);
            f32s(action, tr.positions.get(k + 1).unwrap_or(x));
            f32s(ee, &e.ee[k]);
            f32s(tip, &e.tip[k]);
            self.grasp.push(held[k].map(|g| g as i32).unwrap_or(-1));
            self.step.push(steps[k] as i32);
        }
    }

    /// The rows so far as one batch of group `g`'s columns; leaves the builder empty.
    pub(crate) fn take(&mut self, g: &Group) -> RecordBatch {
        let StepRows { ep, frame, ts, grasp, step, f32s } = std::mem::take(self);
        let [bx, by, byaw, gripper, arm, obj, state, action, ee, tip] = f32s;
        let n = g.joints.len();
        let rows = grasp.len();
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
            ("object_joints", fixed_f32_rows(obj, g.object, rows)),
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
}
