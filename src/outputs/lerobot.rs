//! LeRobot v3.0 export of a dataset: one LeRobot dataset per group (robot and state size),
//! under `lerobot/<group>/`, loadable with `LeRobotDataset(repo_id, root=...)` or as plain
//! Parquet with HF `datasets`.
//!
//! Layout (LeRobot's codebase version "v3.0"): `meta/info.json`, `meta/stats.json`,
//! `meta/tasks.parquet` (the task string is the pandas index, so pandas and LeRobot restore
//! it), `meta/episodes/chunk-000/file-000.parquet`, `data/chunk-CCC/file-FFF.parquet` with
//! `observation.state`, `observation.ee_pose`, `action` (float32), `timestamp` (float32, s),
//! `frame_index`, `episode_index`, `index`, `task_index` (int64). Statistics as LeRobot computes
//! them (`crate::outputs::stats`): per episode in `meta/episodes` (`stats/<feature>/<stat>`), and
//! over the group in `meta/stats.json`.
//!
//! When every frame was rendered (`[render] stride = 1`), each camera adds the image features
//! `observation.images.<camera>` (RGB PNG) and `observation.images.<camera>_depth` (16-bit
//! millimetre PNG) as HF `Image` structs `{bytes, path}`; with a coarser stride the renders stay
//! in `renders/` only, since LeRobot wants an image per frame.
//!
//! Invariants: episode indices restart at 0 in each group, in dataset order; the dataset-wide
//! index is kept as `automoma_episode_index` in the episodes table. Values are the dataset's,
//! cast to float32; units as in `dataset.json`.

use crate::outputs::episodes::{Collected, Episode};
use crate::outputs::parquet::{DatasetError, FileEntry, batch, fixed_f32, write_parquet};
use crate::outputs::stats::{self, Aggregate, Running, Stats};
use arrow_array::builder::{ListBuilder, StringBuilder};
use arrow_array::{ArrayRef, Float32Array, Int64Array};
use arrow_schema::{DataType, Field};
use serde_json::{Value, json};
use std::path::Path;
use std::sync::Arc;

pub(crate) const CODEBASE_VERSION: &str = "v3.0";
/// LeRobot's defaults: files per chunk folder, target data file size.
pub(crate) const CHUNKS_SIZE: usize = 1000;
pub(crate) const DATA_FILES_SIZE_MB: usize = 100;

const POSE_NAMES: [&str; 7] = ["x", "y", "z", "qw", "qx", "qy", "qz"];

/// Writes every group's export; returns the files written, relative to the dataset root.
pub(crate) fn write(c: &Collected, dir: &Path, level: i32) -> Result<Vec<FileEntry>, DatasetError> {
    let mut files = Vec::new();
    for (gi, g) in c.groups.iter().enumerate() {
        let eps: Vec<&Episode> = c.episodes.iter().filter(|e| e.group == gi).collect();
        let root = dir.join(&g.name);
        for f in write_group(c, gi, &eps, &root, level)? {
            files.push(FileEntry { path: format!("lerobot/{}/{}", g.name, f.path), ..f });
        }
    }
    Ok(files)
}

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

fn write_group(
    c: &Collected,
    gi: usize,
    eps: &[&Episode],
    root: &Path,
    level: i32,
) -> Result<Vec<FileEntry>, DatasetError> {
    let g = &c.groups[gi];
    let n = g.joints.len();
    let mut files = Vec::new();
    // Tasks: distinct instructions in first-seen order.
    let mut tasks: Vec<String> = Vec::new();
    let task_of: Vec<usize> = eps
        .iter()
        .map(|e| {
            let s = c.tasks[e.task].param.instruction();
            tasks.iter().position(|t| *t == s).unwrap_or_else(|| {
                tasks.push(s);
                tasks.len() - 1
            })
        })
        .collect();

    // Image features: when every frame of every episode of the group was rendered by the same
    // cameras (`[render] stride = 1`), each camera's colour and depth PNGs join as images.
    let cams = per_frame_cameras(c, eps);
    // Data files: whole episodes, rolled over near LeRobot's file size.
    let mut row_bytes = 4 * (2 * n + 7 + 1) + 8 * 4;
    let target = DATA_FILES_SIZE_MB * 1024 * 1024;
    let mut d = Data {
        n,
        images: cams
            .iter()
            .flat_map(|(c, _)| {
                [(format!("observation.images.{c}"), Vec::new()), (format!("observation.images.{c}_depth"), Vec::new())]
            })
            .collect(),
        ..Data::default()
    };
    let mut ep_rows: Vec<(usize, usize, usize, usize)> = Vec::new(); // (chunk, file, from, to)
    let mut file_no = 0usize;
    let mut global = 0usize;
    let mut in_file = 0usize;
    let mut stats = GroupStats::default();
    for (k, e) in eps.iter().enumerate() {
        let tr = c.trajectory(e);
        if in_file > 0 && (in_file + tr.positions.len()) * row_bytes > target {
            files.push(d.flush(root, file_no, level, &g.name)?);
            file_no += 1;
            in_file = 0;
        }
        let from = global;
        let render = c.tasks[e.task].render.as_ref();
        for (t, x) in tr.positions.iter().enumerate() {
            d.s.extend(x.iter().map(|v| *v as f32));
            d.ee.extend(e.ee[t].iter().map(|v| *v as f32));
            d.a.extend(tr.positions.get(t + 1).unwrap_or(x).iter().map(|v| *v as f32));
            d.ts.push((t as f64 / c.fps) as f32);
            d.fi.push(t as i64);
            d.ei.push(k as i64);
            d.ix.push(global as i64);
            d.ti.push(task_of[k] as i64);
            if let Some(r) = render {
                for (ci, (cam, _)) in cams.iter().enumerate() {
                    let &(b, row) = r
                        .shots
                        .get(&(e.trajectory as i32, t as i64, cam.clone()))
                        .expect("checked by per_frame_cameras");
                    let bin = |col: &str| {
                        r.rows[b]
                            .column_by_name(col)
                            .and_then(|a| {
                                a.as_any().downcast_ref::<arrow_array::BinaryArray>().map(|a| a.value(row).to_vec())
                            })
                            .unwrap_or_default()
                    };
                    let (rgb, depth) = (bin("rgb_png"), bin("depth_png"));
                    row_bytes = row_bytes.max(4 * (2 * n + 8) + 32 + rgb.len() + depth.len());
                    d.images[2 * ci].1.push(rgb);
                    d.images[2 * ci + 1].1.push(depth);
                }
            }
            global += 1;
        }
        in_file += tr.positions.len();
        ep_rows.push((file_no / CHUNKS_SIZE, file_no % CHUNKS_SIZE, from, global));
        let images = &d.images;
        stats.add(c, e, k, from, task_of[k], &cams, |ci| {
            &images[2 * ci].1[images[2 * ci].1.len() - tr.positions.len()..]
        });
    }
    files.push(d.flush(root, file_no, level, &g.name)?);

    files.push(write_tasks(root, &tasks, level, &g.name)?);

    let task_strings: Vec<&str> = task_of.iter().map(|&t| tasks[t].as_str()).collect();
    files.push(write_episodes(root, eps, &task_strings, &ep_rows, &stats.episodes, level, &g.name)?);

    files.push(stats.write(root, &g.name)?);

    let scalar = |dtype: &str| json!({ "dtype": dtype, "shape": [1], "names": null });
    let info = json!({
        "codebase_version": CODEBASE_VERSION,
        "robot_type": g.robot,
        "total_episodes": eps.len(),
        "total_frames": global,
        "total_tasks": tasks.len(),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILES_SIZE_MB,
        "video_files_size_in_mb": 200,
        "fps": c.fps,
        "splits": { "train": format!("0:{}", eps.len()) },
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": null,
        "features": {
            "observation.state": { "dtype": "float32", "shape": [n], "names": g.joints, "info": { "units": g.units } },
            "observation.ee_pose": { "dtype": "float32", "shape": [7], "names": POSE_NAMES },
            "action": { "dtype": "float32", "shape": [n], "names": g.joints, "info": { "units": g.units } },
            "timestamp": scalar("float32"),
            "frame_index": scalar("int64"),
            "episode_index": scalar("int64"),
            "index": scalar("int64"),
            "task_index": scalar("int64"),
        },
    });
    let mut info = info;
    for (cam, (w, h)) in &cams {
        info["features"][format!("observation.images.{cam}")] =
            json!({ "dtype": "image", "shape": [h, w, 3], "names": ["height", "width", "channels"] });
        info["features"][format!("observation.images.{cam}_depth")] = json!({ "dtype": "image", "shape": [h, w, 1], "names": ["height", "width", "channels"], "info": { "unit": "mm", "bits": 16 } });
    }
    let bytes = write_json(&root.join("meta/info.json"), &info)?;
    files.push(FileEntry { path: "meta/info.json".into(), rows: 0, bytes, of: g.name.clone() });
    Ok(files)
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

/// `meta/episodes/`: each episode's tasks, length and where its rows are (`ep_rows`: chunk,
/// file, first and end row).
fn write_episodes(
    root: &Path,
    eps: &[&Episode],
    task_of: &[&str],
    ep_rows: &[(usize, usize, usize, usize)],
    ep_stats: &[Vec<(String, Stats)>],
    level: i32,
    group: &str,
) -> Result<FileEntry, DatasetError> {
    let mut task_lists =
        ListBuilder::new(StringBuilder::new()).with_field(Arc::new(Field::new("item", DataType::Utf8, false)));
    for t in task_of {
        task_lists.values().append_value(t);
        task_lists.append(true);
    }
    let col = |v: Vec<i64>| Arc::new(Int64Array::from(v)) as ArrayRef;
    let mut cols = vec![
        ("episode_index", col((0..eps.len() as i64).collect())),
        ("tasks", Arc::new(task_lists.finish()) as ArrayRef),
        ("length", col(ep_rows.iter().map(|r| (r.3 - r.2) as i64).collect())),
        ("data/chunk_index", col(ep_rows.iter().map(|r| r.0 as i64).collect())),
        ("data/file_index", col(ep_rows.iter().map(|r| r.1 as i64).collect())),
        ("dataset_from_index", col(ep_rows.iter().map(|r| r.2 as i64).collect())),
        ("dataset_to_index", col(ep_rows.iter().map(|r| r.3 as i64).collect())),
        ("meta/episodes/chunk_index", col(vec![0; eps.len()])),
        ("meta/episodes/file_index", col(vec![0; eps.len()])),
        ("automoma_episode_index", col(eps.iter().map(|e| e.index as i64).collect())),
    ];
    let stat_cols = stats_columns(ep_stats);
    cols.extend(stat_cols.iter().map(|(n, a)| (n.as_str(), a.clone())));
    let eb = batch(cols);
    let rel = "meta/episodes/chunk-000/file-000.parquet";
    let bytes = write_parquet(&root.join(rel), &eb, Vec::new(), level)?;
    Ok(FileEntry { path: rel.into(), rows: eps.len() as u64, bytes, of: group.into() })
}

/// A group's statistics as its episodes arrive: each episode's (`meta/episodes` `stats/*`) and
/// the group's (`meta/stats.json`): numeric features over every frame (LeRobot's running
/// histograms), colour images aggregated from the episodes' samples as LeRobot does.
#[derive(Default)]
struct GroupStats {
    episodes: Vec<Vec<(String, Stats)>>,
    running: Vec<(String, Running)>,
    images: Vec<(String, Aggregate)>,
}

impl GroupStats {
    /// Episode `e`'s features (the `k`th of its group, from dataset row `from`, task `task`),
    /// in `info.json`'s order: the numeric features over every frame, each camera's colour
    /// images over LeRobot's sample of them (`rgb(camera)`: the episode's PNGs).
    #[allow(clippy::too_many_arguments)]
    fn add<'a>(
        &mut self,
        c: &Collected,
        e: &Episode,
        k: usize,
        from: usize,
        task: usize,
        cams: &[(String, (u32, u32))],
        rgb: impl Fn(usize) -> &'a [Vec<u8>],
    ) {
        let p = &c.trajectory(e).positions;
        let len = p.len();
        let n = p.first().map_or(0, Vec::len);
        let f32s = |rows: &mut dyn Iterator<Item = &[f64]>| -> Vec<f64> {
            rows.flat_map(|r| r.iter().map(|v| *v as f32 as f64)).collect()
        };
        let scalar = |f: &dyn Fn(usize) -> f64| (0..len).map(f).collect::<Vec<_>>();
        let numeric: [(&str, Vec<f64>, usize); 8] = [
            ("observation.state", f32s(&mut p.iter().map(|x| &x[..])), n),
            ("observation.ee_pose", f32s(&mut e.ee.iter().map(|x| &x[..])), 7),
            ("action", f32s(&mut (0..len).map(|t| &p[(t + 1).min(len - 1)][..])), n),
            ("timestamp", scalar(&|t| (t as f64 / c.fps) as f32 as f64), 1),
            ("frame_index", scalar(&|t| t as f64), 1),
            ("episode_index", scalar(&|_| k as f64), 1),
            ("index", scalar(&|t| (from + t) as f64), 1),
            ("task_index", scalar(&|_| task as f64), 1),
        ];
        let mut out = Vec::with_capacity(numeric.len() + cams.len());
        for (i, (name, values, d)) in numeric.into_iter().enumerate() {
            if self.running.len() <= i {
                self.running.push((name.to_string(), Running::default()));
            }
            self.running[i].1.update(&values, d);
            out.push((name.to_string(), Stats::of(&values, d)));
        }
        for (ci, (cam, _)) in cams.iter().enumerate() {
            let name = format!("observation.images.{cam}");
            let s = image_stats(rgb(ci));
            if self.images.len() <= ci {
                self.images.push((name.clone(), Aggregate::default()));
            }
            self.images[ci].1.add(&s);
            out.push((name, s));
        }
        self.episodes.push(out);
    }

    /// `meta/stats.json`.
    fn write(&self, root: &Path, group: &str) -> Result<FileEntry, DatasetError> {
        let mut out = serde_json::Map::new();
        for (name, r) in &self.running {
            if let Some(s) = r.finish().or_else(|| self.episodes.first().map(|e| e[out.len()].1.clone())) {
                out.insert(name.clone(), s.to_json(false));
            }
        }
        for (name, a) in &self.images {
            if let Some(s) = a.finish() {
                out.insert(name.clone(), s.to_json(true));
            }
        }
        let bytes = write_json(&root.join("meta/stats.json"), &Value::Object(out))?;
        Ok(FileEntry { path: "meta/stats.json".into(), rows: 0, bytes, of: group.into() })
    }
}

fn is_image(feature: &str) -> bool {
    feature.starts_with("observation.images.")
}

/// LeRobot's statistics of an episode's colour images: about 100 frames evenly spaced (all of a
/// shorter episode; `len^0.75` of a longer one), each taken every `w / 150`th pixel when 300
/// pixels or more across, per channel over every pixel, then divided by 255.
fn image_stats(pngs: &[Vec<u8>]) -> Stats {
    let len = pngs.len();
    let want = if len < 100 { len } else { ((len as f64).powf(0.75) as usize).clamp(100, 10_000) };
    let mut channels: [Vec<u8>; 3] = Default::default();
    let mut count = 0;
    for i in 0..want {
        let at = if want < 2 { 0.0 } else { i as f64 * (len - 1) as f64 / (want - 1) as f64 };
        let Some((w, h, px)) = decode_rgb(&pngs[at.round_ties_even() as usize]) else { continue };
        let step = if w.max(h) < 300 {
            1
        } else if w > h {
            w / 150
        } else {
            h / 150
        }
        .max(1);
        for y in (0..h).step_by(step) {
            for x in (0..w).step_by(step) {
                for (ch, out) in channels.iter_mut().enumerate() {
                    out.push(px[(y * w + x) * 3 + ch]);
                }
            }
        }
        count += 1;
    }
    Stats::of_columns(channels.iter().map(|c| c.iter().map(|&v| v as f64)), count).scaled(1.0 / 255.0)
}

/// An RGB PNG's width, height and pixels.
fn decode_rgb(png_bytes: &[u8]) -> Option<(usize, usize, Vec<u8>)> {
    let mut d = png::Decoder::new(std::io::Cursor::new(png_bytes)).read_info().ok()?;
    let mut buf = vec![0; d.output_buffer_size()?];
    let info = d.next_frame(&mut buf).ok()?;
    if info.color_type != png::ColorType::Rgb || info.bit_depth != png::BitDepth::Eight {
        return None;
    }
    buf.truncate(info.buffer_size());
    Some((info.width as usize, info.height as usize, buf))
}

/// The `stats/<feature>/<stat>` columns of `meta/episodes`, one row per episode, as LeRobot
/// writes them: `list<double>` per dimension (`count`: `list<int64>`), images' values as
/// `(channels, 1, 1)` nested lists.
fn stats_columns(ep_stats: &[Vec<(String, Stats)>]) -> Vec<(String, ArrayRef)> {
    use arrow_array::builder::{Float64Builder, Int64Builder};
    let Some(first) = ep_stats.first() else { return Vec::new() };
    let mut cols = Vec::new();
    for (fi, (feature, _)) in first.iter().enumerate() {
        for name in stats::NAMES {
            let col: ArrayRef = if name == "count" {
                let mut b = ListBuilder::new(Int64Builder::new());
                for ep in ep_stats {
                    b.values().append_value(ep[fi].1.count as i64);
                    b.append(true);
                }
                Arc::new(b.finish())
            } else if is_image(feature) {
                let mut b = ListBuilder::new(ListBuilder::new(ListBuilder::new(Float64Builder::new())));
                for ep in ep_stats {
                    for v in ep[fi].1.get(name) {
                        b.values().values().values().append_value(*v);
                        b.values().values().append(true);
                        b.values().append(true);
                    }
                    b.append(true);
                }
                Arc::new(b.finish())
            } else {
                let mut b = ListBuilder::new(Float64Builder::new());
                for ep in ep_stats {
                    b.values().append_slice(ep[fi].1.get(name));
                    b.append(true);
                }
                Arc::new(b.finish())
            };
            cols.push((format!("stats/{feature}/{name}"), col));
        }
    }
    cols
}

/// Columns of a data file as they fill.
#[derive(Default)]
struct Data {
    n: usize,
    s: Vec<f32>,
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
    /// Writes what has filled as data file `file_no` and empties the columns.
    fn flush(&mut self, root: &Path, file_no: usize, level: i32, group: &str) -> Result<FileEntry, DatasetError> {
        use arrow_array::{BinaryArray, StringArray, StructArray};
        let n = self.n;
        let mut cols: Vec<(&str, ArrayRef)> = vec![
            ("observation.state", fixed_f32(std::mem::take(&mut self.s), n)),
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
        let b = batch(cols);
        let rel = data_path(file_no);
        let bytes = write_parquet(&root.join(&rel), &b, Vec::new(), level)?;
        Ok(FileEntry { path: rel, rows: b.num_rows() as u64, bytes, of: group.into() })
    }
}

/// The cameras (name, (width, height)) that rendered every frame of every episode in `eps`, in
/// the first render's camera order; empty unless all did.
fn per_frame_cameras(c: &Collected, eps: &[&Episode]) -> Vec<(String, (u32, u32))> {
    let Some(first) = eps.first().and_then(|e| c.tasks[e.task].render.as_ref()) else { return Vec::new() };
    let cams: Vec<(String, (u32, u32))> =
        first.record.cameras.iter().map(|k| (k.name.clone(), (k.intrinsics.width, k.intrinsics.height))).collect();
    for e in eps {
        let Some(r) = c.tasks[e.task].render.as_ref() else { return Vec::new() };
        let same = r
            .record
            .cameras
            .iter()
            .map(|k| (k.name.clone(), (k.intrinsics.width, k.intrinsics.height)))
            .collect::<Vec<_>>()
            == cams;
        let len = c.trajectory(e).positions.len() as i64;
        let all =
            (0..len).all(|t| cams.iter().all(|(cam, _)| r.shots.contains_key(&(e.trajectory as i32, t, cam.clone()))));
        if !same || r.record.stride != 1 || !all {
            return Vec::new();
        }
    }
    cams
}

fn data_path(file_no: usize) -> String {
    format!("data/chunk-{:03}/file-{:03}.parquet", file_no / CHUNKS_SIZE, file_no % CHUNKS_SIZE)
}
