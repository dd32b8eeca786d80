//! LeRobot v3.0 export of a dataset: one LeRobot dataset per group (robot and state size),
//! under `lerobot/<group>/`, loadable with `LeRobotDataset(repo_id, root=...)` or as plain
//! Parquet with HF `datasets`.
//!
//! Layout (LeRobot's codebase version "v3.0"): `meta/info.json`, `meta/stats.json`,
//! `meta/tasks.parquet` (the task string is the pandas index, so pandas and LeRobot restore
//! it), `meta/episodes/chunk-000/file-000.parquet`, `data/chunk-CCC/file-FFF.parquet` with
//! float32 `observation.state` (the robot's joints, base x, y, yaw then the arm, and the
//! gripper: 1 closed, 0 open), `observation.environment_state` (the object's joints, then the
//! grasped link's world pose `[x, y, z, qw, qx, qy, qz]`), `observation.ee_pose` (the TCP's),
//! `action` (the next frame's `observation.state`: position targets, never the passive object
//! joints), `timestamp` (float32, s), and int64 `frame_index`, `episode_index`, `index`,
//! `task_index`. Statistics as LeRobot computes
//! them (`crate::outputs::stats`): per episode in `meta/episodes` (`stats/<feature>/<stat>`), and
//! over the group in `meta/stats.json`.
//!
//! With video (`[render] video = true`), each camera adds the video feature
//! `observation.images.<camera>`: H.264 MP4 files under `videos/` (`videos`), the render's
//! clips copied, not re-encoded, with the colour statistics of the frames as drawn. Else, when
//! every frame was rendered (`[render] stride = 1`), each camera adds that name as an image
//! feature (RGB PNG) in an HF `Image` struct `{bytes, path}`. Depth and segmentation stay in
//! `renders/` (LeRobot 0.4.4 reads image and video features as 8-bit colour), as do all stills
//! at a coarser stride, since LeRobot wants an image per frame.
//!
//! Invariants: episode indices restart at 0 in each group, in dataset order; the dataset-wide
//! index is kept as `automoma_episode_index` in the episodes table. Values are the dataset's,
//! cast to float32; units as in `dataset.json`. Written as episodes arrive ([`Writer`]): data
//! rows go to the open data file in batches of whole episodes closed at [`BATCH_BYTES`],
//! `meta/episodes` rows in batches of [`META_BATCH`] episodes; the rest once every episode is in.

mod stats;
mod v21;
pub(crate) mod verify;
mod videos;

use crate::outputs::episodes::{Collected, Episode, Group};
use crate::outputs::parquet::{DatasetError, FileEntry, ParquetFile, batch, fixed_f32, write_parquet};
use crate::outputs::render::rig::RenderRecord;
use crate::outputs::stats::Stats;
use arrow_array::builder::{ListBuilder, StringBuilder};
use arrow_array::{ArrayRef, Float32Array, Int64Array, RecordBatch};
use arrow_schema::{DataType, Field};
use serde_json::{Value, json};
use stats::GroupStats;
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub(crate) const CODEBASE_VERSION: &str = "v3.0";
/// LeRobot's defaults: files per chunk folder, target data file size.
pub(crate) const CHUNKS_SIZE: usize = 1000;
pub(crate) const DATA_FILES_SIZE_MB: usize = 100;
/// A data file's rows go to its writer in batches of whole episodes once this many bytes wait
/// (small in tests, so that they cross batches).
pub(crate) const BATCH_BYTES: usize = if cfg!(test) { 16 * 1024 } else { 16 * 1024 * 1024 };
/// `meta/episodes` rows go to its writer in batches of this many episodes.
pub(crate) const META_BATCH: usize = if cfg!(test) { 16 } else { 1024 };

const POSE_NAMES: [&str; 7] = ["x", "y", "z", "qw", "qx", "qy", "qz"];

/// Which of LeRobot's dataset layouts an export has.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Layout {
    /// v3.0, under `lerobot/`.
    V30,
    /// v2.1 (`v21`), under `lerobot_v21/`.
    V21,
}

impl Layout {
    /// The export's folder in the dataset.
    pub(crate) fn folder(self) -> &'static str {
        match self {
            Layout::V30 => "lerobot",
            Layout::V21 => "lerobot_v21",
        }
    }
}

/// The LeRobot export being written, a window of episodes at a time: one dataset per group.
pub(crate) struct Writer {
    layout: Layout,
    groups: Vec<GroupWriter>,
}

impl Writer {
    /// The export of `head`'s groups into `dir` in `layout`, with `images` per group (its
    /// image or video features, [`per_frame_cameras`]).
    pub(crate) fn new(dir: &Path, head: &Collected, images: Vec<Images>, level: i32, layout: Layout) -> Writer {
        let mut images = images.into_iter();
        let groups = head
            .groups
            .iter()
            .map(|g| {
                let im = images.next().unwrap_or_default();
                GroupWriter::new(dir.join(&g.name), g, im, head.fps, level, layout)
            })
            .collect();
        Writer { layout, groups }
    }

    pub(crate) fn add(&mut self, c: &Collected) -> Result<(), DatasetError> {
        for e in &c.episodes {
            self.groups[e.group].add(c, e)?;
        }
        Ok(())
    }

    /// Closes every group's files and writes their metadata; returns the files written,
    /// relative to the dataset root.
    pub(crate) fn finish(mut self, head: &Collected) -> Result<Vec<FileEntry>, DatasetError> {
        let mut files = Vec::new();
        let groups = std::mem::take(&mut self.groups);
        for (w, g) in groups.into_iter().zip(&head.groups) {
            for f in w.finish(g, head.fps)? {
                files.push(FileEntry { path: format!("{}/{}/{}", self.layout.folder(), g.name, f.path), ..f });
            }
        }
        Ok(files)
    }
}

/// One group's dataset as its episodes arrive.
struct GroupWriter {
    root: PathBuf,
    name: String,
    level: i32,
    /// Cameras of the PNG image features (without video).
    cams: Vec<(String, (u32, u32))>,
    /// The video features' files and cameras (with video).
    videos: Option<videos::Videos>,
    video_cams: Vec<(String, (u32, u32))>,
    /// Distinct instructions in first-seen order (`meta/tasks.parquet`).
    tasks: Vec<String>,
    /// Rows waiting for the open data file, which is `file_no`, holding `in_file` rows.
    data: Data,
    file: Option<ParquetFile>,
    file_no: usize,
    in_file: usize,
    /// An estimate of a data row's size, bytes (grows with the images seen).
    row_bytes: usize,
    /// Frames and episodes so far.
    frames: usize,
    episodes: usize,
    meta: EpisodeMeta,
    meta_file: Option<ParquetFile>,
    /// v2.1's JSON-lines metadata, in that layout.
    v21: Option<v21::Meta>,
    layout: Layout,
    stats: GroupStats,
    files: Vec<FileEntry>,
}

impl GroupWriter {
    fn new(root: PathBuf, g: &Group, im: Images, fps: f64, level: i32, layout: Layout) -> GroupWriter {
        let (n, n_env) = (g.base + g.arm + 1, g.object + 7);
        let (cams, video_cams) = if im.video { (Vec::new(), im.cameras) } else { (im.cameras, Vec::new()) };
        let videos =
            (!video_cams.is_empty()).then(|| videos::Videos::new(root.clone(), &g.name, layout, &video_cams, fps));
        let images = cams.iter().map(|(c, _)| (format!("observation.images.{c}"), Vec::new())).collect();
        GroupWriter {
            root,
            name: g.name.clone(),
            level,
            cams,
            videos,
            video_cams,
            tasks: Vec::new(),
            data: Data { n, n_env, images, ..Data::default() },
            file: None,
            file_no: 0,
            in_file: 0,
            row_bytes: 4 * (2 * n + n_env + 7 + 1) + 8 * 4,
            frames: 0,
            episodes: 0,
            meta: EpisodeMeta::default(),
            meta_file: None,
            v21: None,
            layout,
            stats: GroupStats::default(),
            files: Vec::new(),
        }
    }

    /// Adds episode `e` (of this group): its frames, its `meta/episodes` row, its statistics.
    fn add(&mut self, c: &Collected, e: &Episode) -> Result<(), DatasetError> {
        let tr = c.trajectory(e);
        let len = tr.positions.len();
        // Data files: whole episodes, rolled over near LeRobot's file size.
        let v30 = self.layout == Layout::V30;
        if v30 && self.in_file > 0 && (self.in_file + len) * self.row_bytes > DATA_FILES_SIZE_MB * 1024 * 1024 {
            self.close_data()?;
        }
        let instruction = c.tasks[e.task].param.instruction();
        let task = self.tasks.iter().position(|t| *t == instruction).unwrap_or_else(|| {
            self.tasks.push(instruction.clone());
            self.tasks.len() - 1
        });
        let (k, from) = (self.episodes, self.frames);
        let f = Frames::of(&c.groups[e.group], e, tr);
        let d = &mut self.data;
        d.s.extend_from_slice(&f.state);
        d.env.extend_from_slice(&f.env);
        d.ee.extend_from_slice(&f.ee);
        d.a.extend_from_slice(&f.action);
        let render = c.tasks[e.task].render.as_ref();
        for t in 0..len {
            d.ts.push((t as f64 / c.fps) as f32);
            d.fi.push(t as i64);
            d.ei.push(k as i64);
            d.ix.push((from + t) as i64);
            d.ti.push(task as i64);
            for (ci, (cam, _)) in self.cams.iter().enumerate() {
                let shot =
                    render.and_then(|r| r.shots.get(&(e.trajectory as i32, t as i64, cam.clone())).map(|s| (r, s)));
                let Some((r, &(b, row))) = shot else {
                    return Err(DatasetError::Input {
                        what: c.tasks[e.task].param.id.to_string(),
                        message: format!("no render of camera `{cam}` at frame {t} of trajectory {}", e.trajectory),
                    });
                };
                let bin = |col: &str| {
                    r.rows[b]
                        .column_by_name(col)
                        .and_then(|a| {
                            a.as_any().downcast_ref::<arrow_array::BinaryArray>().map(|a| a.value(row).to_vec())
                        })
                        .unwrap_or_default()
                };
                let rgb = bin("rgb_png");
                self.row_bytes = self.row_bytes.max(4 * (2 * d.n + d.n_env + 8) + 32 + rgb.len());
                d.images[ci].1.push(rgb);
            }
        }
        let mut images: Vec<(String, Stats)> =
            d.images.iter().map(|(name, pngs)| (name.clone(), stats::image_stats(&pngs[pngs.len() - len..]))).collect();
        let mut placed = Vec::new();
        if let Some(v) = self.videos.as_mut() {
            let what = c.tasks[e.task].param.id.to_string();
            let Some(r) = render else {
                return Err(DatasetError::Input { what, message: "no renders for the video features".into() });
            };
            placed = v.add(&what, r, e.trajectory, k, len)?;
            for (cam, _) in &self.video_cams {
                let at = r.record.cameras.iter().position(|x| x.name == *cam);
                let s =
                    r.record.video.as_ref().and_then(|v| v.stats.get(e.trajectory)).zip(at).and_then(|(s, i)| s.get(i));
                let Some(s) = s else {
                    return Err(DatasetError::Input {
                        what,
                        message: format!("no image statistics of camera `{cam}`"),
                    });
                };
                images.push((format!("observation.images.{cam}"), s.clone()));
            }
        }
        let numeric = f.features(len, c.fps, k, from, task);
        let stats = self.stats.add(numeric, images);
        self.frames += len;
        self.episodes += 1;
        self.in_file += len;
        if !v30 {
            // v2.1: the episode is its own data file, and a line of each JSON-lines file.
            let rel = v21::episode_path(k);
            let b = self.data.take();
            let bytes = write_parquet(&self.root.join(&rel), &b, Vec::new(), self.level)?;
            self.files.push(FileEntry { path: rel, rows: len as u64, bytes, of: self.name.clone() });
            if self.v21.is_none() {
                self.v21 = Some(v21::Meta::create(&self.root)?);
            }
            return self.v21.as_mut().expect("created above").add(k, &instruction, len, &stats);
        }
        let at = Span { chunk: self.file_no / CHUNKS_SIZE, file: self.file_no % CHUNKS_SIZE, from, to: self.frames };
        self.meta.rows.push(EpisodeRow { task: instruction, at, index: e.index, stats, videos: placed });
        if self.meta.len() >= META_BATCH {
            self.flush_meta()?;
        }
        if self.data.rows() * self.row_bytes >= BATCH_BYTES {
            self.flush_data()?;
        }
        Ok(())
    }

    /// Hands the waiting rows to the open data file (opening it).
    fn flush_data(&mut self) -> Result<(), DatasetError> {
        let b = self.data.take();
        if self.file.is_none() {
            let path = self.root.join(data_path(self.file_no));
            self.file = Some(ParquetFile::create(&path, &b.schema(), Vec::new(), self.level)?);
        }
        self.file.as_mut().expect("opened above").write(&b)
    }

    fn close_data(&mut self) -> Result<(), DatasetError> {
        self.flush_data()?;
        let (rows, bytes) = self.file.take().expect("flushed above").close()?;
        self.files.push(FileEntry { path: data_path(self.file_no), rows, bytes, of: self.name.clone() });
        self.file_no += 1;
        self.in_file = 0;
        Ok(())
    }

    fn flush_meta(&mut self) -> Result<(), DatasetError> {
        let first = self.episodes - self.meta.len();
        let keys: Vec<String> = self.video_cams.iter().map(|(c, _)| format!("observation.images.{c}")).collect();
        let b = std::mem::take(&mut self.meta).finish(first, &keys);
        if self.meta_file.is_none() {
            let path = self.root.join(META_PATH);
            self.meta_file =
                Some(ParquetFile::with_row_groups(&path, &b.schema(), Vec::new(), self.level, META_BATCH)?);
        }
        self.meta_file.as_mut().expect("opened above").write(&b)
    }

    /// Closes the files and writes `meta/tasks.parquet`, `meta/stats.json` and `meta/info.json`;
    /// returns the group's files, relative to its folder.
    fn finish(mut self, g: &Group, fps: f64) -> Result<Vec<FileEntry>, DatasetError> {
        if self.layout == Layout::V21 {
            return self.finish_v21(g, fps);
        }
        self.close_data()?;
        let mut files = std::mem::take(&mut self.files);
        if let Some(v) = self.videos.take() {
            files.extend(v.finish()?);
        }
        files.push(write_tasks(&self.root, &self.tasks, self.level, &g.name)?);
        self.flush_meta()?;
        let (rows, bytes) = self.meta_file.take().expect("flushed above").close()?;
        files.push(FileEntry { path: META_PATH.into(), rows, bytes, of: g.name.clone() });
        let bytes = write_json(&self.root.join("meta/stats.json"), &self.stats.to_json())?;
        files.push(FileEntry { path: "meta/stats.json".into(), rows: 0, bytes, of: g.name.clone() });
        let bytes = write_json(&self.root.join("meta/info.json"), &self.info(g, fps))?;
        files.push(FileEntry { path: "meta/info.json".into(), rows: 0, bytes, of: g.name.clone() });
        Ok(files)
    }

    /// v2.1: the data files (written), the JSON-lines files, `meta/stats.json`, `meta/info.json`
    /// and GR00T's `meta/modality.json`.
    fn finish_v21(mut self, g: &Group, fps: f64) -> Result<Vec<FileEntry>, DatasetError> {
        let mut files = std::mem::take(&mut self.files);
        if let Some(v) = self.videos.take() {
            files.extend(v.finish()?);
        }
        files.push(v21::write_tasks(&self.root, &self.tasks, &g.name)?);
        if let Some(m) = self.v21.take() {
            files.extend(m.finish(self.episodes, &g.name)?);
        }
        let bytes = write_json(&self.root.join("meta/stats.json"), &self.stats.to_json())?;
        files.push(FileEntry { path: "meta/stats.json".into(), rows: 0, bytes, of: g.name.clone() });
        let videos = self.episodes * self.video_cams.len();
        let bytes =
            write_json(&self.root.join("meta/info.json"), &v21::info(self.info(g, fps), self.episodes, videos))?;
        files.push(FileEntry { path: "meta/info.json".into(), rows: 0, bytes, of: g.name.clone() });
        let cams: Vec<(String, (u32, u32))> = self.cams.iter().chain(&self.video_cams).cloned().collect();
        files.push(v21::write_modality(&self.root, g, &cams)?);
        Ok(files)
    }

    /// `meta/info.json`.
    fn info(&self, g: &Group, fps: f64) -> Value {
        let r = g.base + g.arm;
        let state: Vec<&str> = g.joints[..r].iter().map(String::as_str).chain(["gripper"]).collect();
        let state_units: Vec<&str> = g.units[..r].iter().map(String::as_str).chain(["1 closed, 0 open"]).collect();
        let handle = POSE_NAMES.map(|p| format!("handle.{p}"));
        let env: Vec<&str> =
            g.joints[r..].iter().map(String::as_str).chain(handle.iter().map(String::as_str)).collect();
        let env_units: Vec<&str> =
            g.units[r..].iter().map(String::as_str).chain(["m", "m", "m", "", "", "", ""]).collect();
        let scalar = |dtype: &str| json!({ "dtype": dtype, "shape": [1], "names": null });
        let mut info = json!({
            "codebase_version": CODEBASE_VERSION,
            "robot_type": g.robot,
            "total_episodes": self.episodes,
            "total_frames": self.frames,
            "total_tasks": self.tasks.len(),
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILES_SIZE_MB,
            "video_files_size_in_mb": videos::VIDEO_FILES_SIZE_MB,
            "fps": fps,
            "splits": { "train": format!("0:{}", self.episodes) },
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "video_path": null,
            "features": {
                "observation.state": { "dtype": "float32", "shape": [state.len()], "names": state, "info": { "units": state_units } },
                "observation.environment_state": { "dtype": "float32", "shape": [env.len()], "names": env, "info": { "units": env_units } },
                "observation.ee_pose": { "dtype": "float32", "shape": [7], "names": POSE_NAMES },
                "action": { "dtype": "float32", "shape": [state.len()], "names": state, "info": { "units": state_units, "meaning": ACTION_MEANING } },
                "timestamp": scalar("float32"),
                "frame_index": scalar("int64"),
                "episode_index": scalar("int64"),
                "index": scalar("int64"),
                "task_index": scalar("int64"),
            },
        });
        for (cam, (w, h)) in &self.cams {
            info["features"][format!("observation.images.{cam}")] =
                json!({ "dtype": "image", "shape": [h, w, 3], "names": ["height", "width", "channels"] });
        }
        for (cam, (w, h)) in &self.video_cams {
            info["features"][format!("observation.images.{cam}")] = videos::feature(*w, *h, fps);
        }
        if !self.video_cams.is_empty() {
            info["video_path"] = json!(match self.layout {
                Layout::V30 => videos::V30_PATH,
                Layout::V21 => videos::V21_PATH,
            });
        }
        info
    }
}

const META_PATH: &str = "meta/episodes/chunk-000/file-000.parquet";

fn io(path: &Path) -> impl Fn(std::io::Error) -> DatasetError + '_ {
    move |e| DatasetError::Io { path: path.into(), source: e }
}

fn write_json(path: &Path, v: &Value) -> Result<u64, DatasetError> {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).map_err(io(d))?;
    }
    let text = serde_json::to_string_pretty(v).expect("json serialises");
    std::fs::write(path, &text).map_err(io(path))?;
    Ok(text.len() as u64)
}

/// `meta/tasks.parquet`, with pandas metadata naming `task` the index.
fn write_tasks(root: &Path, tasks: &[String], level: i32, group: &str) -> Result<FileEntry, DatasetError> {
    let tb = batch(vec![
        ("task_index", Arc::new(Int64Array::from((0..tasks.len() as i64).collect::<Vec<_>>())) as ArrayRef),
        ("task", Arc::new(arrow_array::StringArray::from(tasks.to_vec())) as ArrayRef),
    ]);
    let pandas = json!({
        "index_columns": ["task"],
        "column_indexes": [{ "name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": { "encoding": "UTF-8" } }],
        "columns": [
            { "name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null },
            { "name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object", "metadata": null }
        ],
        "attributes": {},
        "creator": { "library": "automoma", "version": "1" },
        "pandas_version": "2.3.3"
    });
    // pyarrow restores pandas metadata from the Arrow schema stored in the file.
    let schema = Arc::new(
        tb.schema()
            .as_ref()
            .clone()
            .with_metadata(std::collections::HashMap::from([("pandas".to_string(), pandas.to_string())])),
    );
    let tb = arrow_array::RecordBatch::try_new(schema, tb.columns().to_vec()).expect("same columns");
    let bytes = write_parquet(&root.join("meta/tasks.parquet"), &tb, Vec::new(), level)?;
    Ok(FileEntry { path: "meta/tasks.parquet".into(), rows: tasks.len() as u64, bytes, of: group.into() })
}

/// What `action` is, as `info.json` says.
pub(crate) const ACTION_MEANING: &str = "the next frame's observation.state: the robot's joint position targets (base x, y, yaw, \
    then the arm) and the gripper command (1 closed, 0 open); the last frame holds its own";

/// One episode's features, float32, row-major: `state` the robot's joints and the gripper,
/// `env` the object's joints and the grasped link's pose, `ee` the TCP's pose, `action` the
/// next frame's state.
pub(crate) struct Frames {
    pub(crate) state: Vec<f32>,
    pub(crate) env: Vec<f32>,
    pub(crate) ee: Vec<f32>,
    pub(crate) action: Vec<f32>,
}

impl Frames {
    pub(crate) fn of(g: &Group, e: &Episode, tr: &crate::planning::trajectory::Trajectory) -> Frames {
        let r = g.base + g.arm;
        let held = tr.grasp_per_sample();
        let len = tr.positions.len();
        let f32s = |v: &[f64]| v.iter().map(|x| *x as f32).collect::<Vec<_>>();
        let mut f = Frames { state: Vec::new(), env: Vec::new(), ee: Vec::new(), action: Vec::new() };
        for (t, x) in tr.positions.iter().enumerate() {
            f.state.extend(f32s(&x[..r]));
            f.state.push(if held[t].is_some() { 1.0 } else { 0.0 });
            f.env.extend(f32s(&x[r..]));
            f.env.extend(f32s(&e.handle[t]));
            f.ee.extend(f32s(&e.ee[t]));
        }
        let n = r + 1;
        for t in 0..len {
            let next = (t + 1).min(len - 1);
            let row = f.state[next * n..(next + 1) * n].to_vec();
            f.action.extend(row);
        }
        f
    }

    /// The numeric features with their values (as f64) and widths, in `info.json`'s order, of an
    /// episode of `len` frames at `fps`, the `k`th of its group, from row `from`, task `task`.
    fn features(
        &self,
        len: usize,
        fps: f64,
        k: usize,
        from: usize,
        task: usize,
    ) -> Vec<(&'static str, Vec<f64>, usize)> {
        let wide = |v: &[f32]| v.iter().map(|x| *x as f64).collect::<Vec<_>>();
        let scalar = |f: &dyn Fn(usize) -> f64| (0..len).map(f).collect::<Vec<_>>();
        let width = |v: &[f32]| v.len().checked_div(len).unwrap_or(0);
        vec![
            ("observation.state", wide(&self.state), width(&self.state)),
            ("observation.environment_state", wide(&self.env), width(&self.env)),
            ("observation.ee_pose", wide(&self.ee), 7),
            ("action", wide(&self.action), width(&self.action)),
            ("timestamp", scalar(&|t| (t as f64 / fps) as f32 as f64), 1),
            ("frame_index", scalar(&|t| t as f64), 1),
            ("episode_index", scalar(&|_| k as f64), 1),
            ("index", scalar(&|t| (from + t) as f64), 1),
            ("task_index", scalar(&|_| task as f64), 1),
        ]
    }
}

/// Where an episode's frames are: data file `chunk`/`file`, dataset rows `from..to`.
#[derive(Clone, Copy)]
struct Span {
    chunk: usize,
    file: usize,
    from: usize,
    to: usize,
}

/// A `meta/episodes` row: the episode's task, where its frames are, its dataset-wide index and
/// its statistics.
struct EpisodeRow {
    task: String,
    at: Span,
    index: usize,
    stats: Vec<(String, Stats)>,
    /// Per video feature, where the episode's frames are.
    videos: Vec<videos::Placed>,
}

/// `meta/episodes` rows as they fill.
#[derive(Default)]
struct EpisodeMeta {
    rows: Vec<EpisodeRow>,
}

impl EpisodeMeta {
    fn len(&self) -> usize {
        self.rows.len()
    }

    /// The rows as a batch, the first being the group's episode `first`; `keys` the video
    /// features.
    fn finish(self, first: usize, keys: &[String]) -> RecordBatch {
        let mut task_lists =
            ListBuilder::new(StringBuilder::new()).with_field(Arc::new(Field::new("item", DataType::Utf8, false)));
        for r in &self.rows {
            task_lists.values().append_value(&r.task);
            task_lists.append(true);
        }
        let col = |f: &dyn Fn(Span) -> usize| -> ArrayRef {
            Arc::new(Int64Array::from(self.rows.iter().map(|r| f(r.at) as i64).collect::<Vec<_>>()))
        };
        let n = self.rows.len();
        let mut cols: Vec<(String, ArrayRef)> = vec![
            (
                "episode_index".into(),
                Arc::new(Int64Array::from((first..first + n).map(|k| k as i64).collect::<Vec<_>>())),
            ),
            ("tasks".into(), Arc::new(task_lists.finish())),
            ("length".into(), col(&|r| r.to - r.from)),
            ("data/chunk_index".into(), col(&|r| r.chunk)),
            ("data/file_index".into(), col(&|r| r.file)),
            ("dataset_from_index".into(), col(&|r| r.from)),
            ("dataset_to_index".into(), col(&|r| r.to)),
        ];
        for (ki, key) in keys.iter().enumerate() {
            let at = |f: &dyn Fn(&videos::Placed) -> usize| -> ArrayRef {
                Arc::new(Int64Array::from(self.rows.iter().map(|r| f(&r.videos[ki]) as i64).collect::<Vec<_>>()))
            };
            let ts = |f: &dyn Fn(&videos::Placed) -> f64| -> ArrayRef {
                Arc::new(arrow_array::Float64Array::from(
                    self.rows.iter().map(|r| f(&r.videos[ki])).collect::<Vec<_>>(),
                ))
            };
            cols.push((format!("videos/{key}/chunk_index"), at(&|p| p.chunk)));
            cols.push((format!("videos/{key}/file_index"), at(&|p| p.file)));
            cols.push((format!("videos/{key}/from_timestamp"), ts(&|p| p.from_s)));
            cols.push((format!("videos/{key}/to_timestamp"), ts(&|p| p.to_s)));
        }
        cols.extend([
            ("meta/episodes/chunk_index".into(), col(&|_| 0)),
            ("meta/episodes/file_index".into(), col(&|_| 0)),
            (
                "automoma_episode_index".into(),
                Arc::new(Int64Array::from(self.rows.iter().map(|r| r.index as i64).collect::<Vec<_>>())),
            ),
        ]);
        let stats: Vec<Vec<(String, Stats)>> = self.rows.into_iter().map(|r| r.stats).collect();
        cols.extend(stats::stats_columns(&stats));
        batch(cols.iter().map(|(n, a)| (n.as_str(), a.clone())).collect())
    }
}

/// Columns of a data file as they fill.
#[derive(Default)]
struct Data {
    /// Sizes of the state (and action) and of the environment state.
    n: usize,
    n_env: usize,
    s: Vec<f32>,
    env: Vec<f32>,
    ee: Vec<f32>,
    a: Vec<f32>,
    ts: Vec<f32>,
    fi: Vec<i64>,
    ei: Vec<i64>,
    ix: Vec<i64>,
    ti: Vec<i64>,
    /// Image features: name and PNG bytes per frame.
    images: Vec<(String, Vec<Vec<u8>>)>,
}

impl Data {
    fn rows(&self) -> usize {
        self.ts.len()
    }

    /// What has filled as a batch; empties the columns.
    fn take(&mut self) -> RecordBatch {
        use arrow_array::{BinaryArray, StringArray, StructArray};
        let n = self.n;
        let mut cols: Vec<(&str, ArrayRef)> = vec![
            ("observation.state", fixed_f32(std::mem::take(&mut self.s), n)),
            ("observation.environment_state", fixed_f32(std::mem::take(&mut self.env), self.n_env)),
            ("observation.ee_pose", fixed_f32(std::mem::take(&mut self.ee), 7)),
            ("action", fixed_f32(std::mem::take(&mut self.a), n)),
            ("timestamp", Arc::new(Float32Array::from(std::mem::take(&mut self.ts)))),
            ("frame_index", Arc::new(Int64Array::from(std::mem::take(&mut self.fi)))),
            ("episode_index", Arc::new(Int64Array::from(std::mem::take(&mut self.ei)))),
            ("index", Arc::new(Int64Array::from(std::mem::take(&mut self.ix)))),
            ("task_index", Arc::new(Int64Array::from(std::mem::take(&mut self.ti)))),
        ];
        let images: Vec<(String, Vec<Vec<u8>>)> =
            self.images.iter_mut().map(|(k, v)| (k.clone(), std::mem::take(v))).collect();
        for (name, pngs) in &images {
            // HF datasets' Image feature: struct {bytes, path}.
            let rows = pngs.len();
            let bytes: ArrayRef = Arc::new(BinaryArray::from_iter_values(pngs.iter()));
            let path: ArrayRef = Arc::new(StringArray::from(vec![None::<&str>; rows]));
            let s = StructArray::from(vec![
                (Arc::new(Field::new("bytes", DataType::Binary, true)), bytes),
                (Arc::new(Field::new("path", DataType::Utf8, true)), path),
            ]);
            cols.push((name.as_str(), Arc::new(s)));
        }
        batch(cols)
    }
}

/// A group's image features: the cameras (name, (width, height)) that rendered every frame of
/// its episodes, as H.264 clips (`video`, LeRobot's video features) or as PNGs (image features).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Images {
    pub cameras: Vec<(String, (u32, u32))>,
    pub video: bool,
}

/// A group's [`Images`] from the render records of its tasks (with episodes, in order): every
/// task with video by the first's cameras gives video features; else every task rendered at
/// stride 1 by them gives image features; else none.
pub(crate) fn per_frame_cameras<'r>(records: impl IntoIterator<Item = Option<&'r RenderRecord>>) -> Images {
    let records: Vec<Option<&RenderRecord>> = records.into_iter().collect();
    let cams_of = |r: &RenderRecord| {
        r.cameras.iter().map(|k| (k.name.clone(), (k.intrinsics.width, k.intrinsics.height))).collect::<Vec<_>>()
    };
    let Some(Some(first)) = records.first() else { return Images::default() };
    let cameras = cams_of(first);
    let all =
        |ok: &dyn Fn(&RenderRecord) -> bool| records.iter().all(|r| r.is_some_and(|r| ok(r) && cams_of(r) == cameras));
    if all(&|r| r.video.is_some()) {
        Images { cameras, video: true }
    } else if all(&|r| r.stride == 1) {
        Images { cameras, video: false }
    } else {
        Images::default()
    }
}

fn data_path(file_no: usize) -> String {
    format!("data/chunk-{:03}/file-{:03}.parquet", file_no / CHUNKS_SIZE, file_no % CHUNKS_SIZE)
}
