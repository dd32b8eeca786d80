//! A LeRobot v3.0 dataset checked against the format's rules, whoever wrote it (LeRobot has no
//! validator of its own): `automoma verify DIR --format lerobot`.
//!
//! Checked: the required files (`meta/info.json`, `meta/stats.json`, `meta/tasks.parquet`,
//! `meta/episodes/*/*.parquet`, every data file an episode names); `info.json`'s fields; every
//! non-visual feature present in the data with its dtype and shape; `index` counting every frame
//! in order, and each frame's `episode_index`, `frame_index` and `timestamp` (`frame_index /
//! fps`) matching the episode whose row range holds it; the episodes' ranges contiguous from 0
//! to `total_frames`, their lengths, tasks and file indices; the tasks' indices and count;
//! `stats.json` holding min, max, mean, std and count for every feature, finite, shaped as the
//! feature (`(channels, 1, 1)` for images and videos), numeric counts equal to `total_frames`.
//! Video features: every file an episode names exists and holds the episode's frames (v3.0: its
//! `length` frames from `from_timestamp`; v2.1: exactly them) at `info.json`'s size and frame
//! rate, read from the MP4 index (frames are not decoded). A v2.1 dataset
//! (one data file per episode, JSON-lines metadata) gets the same checks of its data and
//! statistics, its episodes and tasks read from `meta/episodes.jsonl` and `meta/tasks.jsonl`, and
//! one `meta/episodes_stats.jsonl` line per episode.

use crate::outputs::parquet::{DatasetError, read_parquet};
use arrow_array::{Array, FixedSizeListArray, Float32Array, Int64Array, RecordBatch};
use serde_json::Value;
use std::path::Path;

/// Problems listed at most, of one dataset.
const MAX_PROBLEMS: usize = 50;

/// What a check of one LeRobot dataset found.
pub(crate) struct Report {
    /// The codebase version `info.json` states.
    pub(crate) version: String,
    pub(crate) episodes: usize,
    pub(crate) frames: usize,
    pub(crate) problems: Vec<String>,
}

/// Every problem of the LeRobot dataset at `root`.
pub(crate) fn verify(root: &Path) -> Result<Report, DatasetError> {
    let mut r = Report { version: String::new(), episodes: 0, frames: 0, problems: Vec::new() };
    let info_path = root.join("meta/info.json");
    let Some(info) = read_json(&info_path, &mut r.problems) else { return Ok(r) };
    r.version = info["codebase_version"].as_str().unwrap_or("(no codebase_version)").to_string();
    let num = |k: &str| info[k].as_u64().map(|v| v as usize);
    let (Some(total_frames), Some(total_episodes), Some(total_tasks)) =
        (num("total_frames"), num("total_episodes"), num("total_tasks"))
    else {
        r.problems.push("meta/info.json: total_frames, total_episodes, total_tasks: expected integers".into());
        return Ok(r);
    };
    let v21 = info["codebase_version"] == "v2.1";
    if info["codebase_version"] != "v3.0" && !v21 {
        r.problems.push(format!(
            "meta/info.json: codebase_version: expected \"v3.0\" or \"v2.1\", found {}",
            info["codebase_version"]
        ));
    }
    let fps = info["fps"].as_f64().filter(|f| *f > 0.0).unwrap_or_else(|| {
        r.problems.push("meta/info.json: fps: expected a positive number".into());
        1.0
    });
    let Some(features) = info["features"].as_object().cloned() else {
        r.problems.push("meta/info.json: features: expected an object".into());
        return Ok(r);
    };
    let data_path = info["data_path"].as_str().unwrap_or(if v21 {
        "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
    } else {
        "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    });
    let (episodes, eps, files) = if v21 {
        let eps = v21::episodes(root, total_tasks, total_frames, total_episodes, &mut r.problems);
        let chunks = info["chunks_size"].as_u64().filter(|c| *c > 0).unwrap_or(1000) as usize;
        let files = eps
            .iter()
            .enumerate()
            .map(|(k, e)| {
                let rel = data_path
                    .replace("{episode_chunk:03d}", &format!("{:03}", k / chunks))
                    .replace("{episode_index:06d}", &format!("{k:06}"));
                (rel, e.to)
            })
            .collect();
        (Vec::new(), eps, files)
    } else {
        check_tasks(root, total_tasks, &mut r.problems)?;
        let episodes = read_all(root, "meta/episodes", &mut r.problems)?;
        let eps = episode_ranges(&episodes, total_frames, total_episodes, &mut r.problems);
        // Data files: those the episodes name, in order, each with the row its episodes end at.
        let mut files: Vec<(String, usize)> = Vec::new();
        for e in &eps {
            let rel = data_path
                .replace("{chunk_index:03d}", &format!("{:03}", e.chunk))
                .replace("{file_index:03d}", &format!("{:03}", e.file));
            match files.last_mut() {
                Some(last) if last.0 == rel => last.1 = e.to,
                _ => files.push((rel, e.to)),
            }
        }
        (episodes, eps, files)
    };
    r.episodes = eps.len();
    let mut row = 0usize;
    for (rel, end) in files {
        let p = root.join(&rel);
        if !p.is_file() {
            r.problems.push(format!("{rel}: missing (named by meta/episodes)"));
            // The next file's frames start where this one's episodes end.
            row = end;
            continue;
        }
        for b in read_parquet(&p)? {
            check_frames(&rel, &b, &features, &eps, fps, &mut row, &mut r.problems);
        }
    }
    r.frames = row;
    if row != total_frames {
        r.problems.push(format!("data: {row} frames, but info.json's total_frames is {total_frames}"));
    }
    let rows: usize = r.problems.len();
    if rows > MAX_PROBLEMS {
        r.problems.truncate(MAX_PROBLEMS);
        r.problems.push(format!("... and {} more", rows - MAX_PROBLEMS));
    }
    check_videos(root, &info, &features, &episodes, &eps, v21, &mut r.problems);
    check_stats(root, &features, total_frames, &mut r.problems);
    Ok(r)
}

fn read_json(path: &Path, problems: &mut Vec<String>) -> Option<Value> {
    let name = path.display();
    match std::fs::read(path) {
        Err(e) => problems.push(format!("{name}: {e}")),
        Ok(bytes) => match serde_json::from_slice(&bytes) {
            Ok(v) => return Some(v),
            Err(e) => problems.push(format!("{name}: {e}")),
        },
    }
    None
}

/// Every Parquet file under `root/dir`, in path order, as batches.
fn read_all(root: &Path, dir: &str, problems: &mut Vec<String>) -> Result<Vec<RecordBatch>, DatasetError> {
    let mut paths = Vec::new();
    for chunk in std::fs::read_dir(root.join(dir)).into_iter().flatten().flatten() {
        for f in std::fs::read_dir(chunk.path()).into_iter().flatten().flatten() {
            if f.path().extension().is_some_and(|e| e == "parquet") {
                paths.push(f.path());
            }
        }
    }
    paths.sort();
    if paths.is_empty() {
        problems.push(format!("{dir}/: no Parquet files"));
    }
    let mut out = Vec::new();
    for p in paths {
        out.extend(read_parquet(&p)?);
    }
    Ok(out)
}

fn ints(b: &RecordBatch, name: &str) -> Option<Vec<i64>> {
    let a = b.column_by_name(name)?.as_any().downcast_ref::<Int64Array>()?;
    Some(a.values().to_vec())
}

/// An episode's rows: `from..to` in data file `chunk`/`file`.
struct Range {
    from: usize,
    to: usize,
    chunk: usize,
    file: usize,
}

/// The episodes' row ranges, checked: indices 0.., contiguous from 0 to `total_frames`,
/// `length` their size, each with a task.
fn episode_ranges(
    batches: &[RecordBatch],
    total_frames: usize,
    total_episodes: usize,
    problems: &mut Vec<String>,
) -> Vec<Range> {
    let mut out = Vec::new();
    let mut next = 0usize;
    for b in batches {
        let cols: Vec<Option<Vec<i64>>> = [
            "episode_index",
            "dataset_from_index",
            "dataset_to_index",
            "length",
            "data/chunk_index",
            "data/file_index",
        ]
        .iter()
        .map(|c| ints(b, c))
        .collect();
        let Some(cols) = cols.into_iter().collect::<Option<Vec<_>>>() else {
            problems.push("meta/episodes: expected int64 columns episode_index, dataset_from_index, dataset_to_index, length, data/chunk_index, data/file_index".into());
            return out;
        };
        let tasks =
            b.column_by_name("tasks").and_then(|a| a.as_any().downcast_ref::<arrow_array::ListArray>().cloned());
        let rows: Vec<[i64; 6]> = (0..b.num_rows()).map(|i| std::array::from_fn(|k| cols[k][i])).collect();
        for (i, [ei, from, to, len, chunk, file]) in rows.into_iter().enumerate() {
            let k = out.len();
            if ei != k as i64 {
                problems.push(format!("meta/episodes: row {k}: episode_index {ei}, expected {k}"));
            }
            if from != next as i64 || to < from || len != to - from {
                problems.push(format!(
                    "meta/episodes: episode {ei}: rows {from}..{to}, length {len}; expected to start at {next}"
                ));
            }
            if tasks.as_ref().is_none_or(|t| t.value_length(i) == 0) {
                problems.push(format!("meta/episodes: episode {ei}: no task"));
            }
            next = to.max(0) as usize;
            out.push(Range {
                from: from.max(0) as usize,
                to: next,
                chunk: chunk.max(0) as usize,
                file: file.max(0) as usize,
            });
        }
    }
    if next != total_frames || out.len() != total_episodes {
        problems.push(format!(
            "meta/episodes: {} episodes over {next} frames; info.json says {total_episodes} over {total_frames}",
            out.len()
        ));
    }
    out
}

fn check_tasks(root: &Path, total_tasks: usize, problems: &mut Vec<String>) -> Result<(), DatasetError> {
    let p = root.join("meta/tasks.parquet");
    if !p.is_file() {
        problems.push("meta/tasks.parquet: missing".into());
        return Ok(());
    }
    let idx: Vec<i64> = read_parquet(&p)?.iter().filter_map(|b| ints(b, "task_index")).flatten().collect();
    if idx != (0..total_tasks as i64).collect::<Vec<_>>() {
        problems.push(format!("meta/tasks.parquet: task_index {idx:?}; expected 0..{total_tasks}"));
    }
    Ok(())
}

/// The frames of one data batch, from dataset row `*row` on: every feature's column and shape,
/// and the frame's place in its episode.
fn check_frames(
    rel: &str,
    b: &RecordBatch,
    features: &serde_json::Map<String, Value>,
    eps: &[Range],
    fps: f64,
    row: &mut usize,
    problems: &mut Vec<String>,
) {
    let before = problems.len();
    for (name, f) in features {
        let dtype = f["dtype"].as_str().unwrap_or("");
        if dtype == "video" {
            continue;
        }
        let Some(col) = b.column_by_name(name) else {
            problems.push(format!("{rel}: no column `{name}` for its feature"));
            continue;
        };
        let width: usize =
            f["shape"].as_array().map_or(0, |s| s.iter().filter_map(Value::as_u64).product::<u64>() as usize);
        let ok = match dtype {
            "float32" if width > 1 || col.as_any().is::<FixedSizeListArray>() => col
                .as_any()
                .downcast_ref::<FixedSizeListArray>()
                .is_some_and(|l| l.value_length() as usize == width && l.values().as_any().is::<Float32Array>()),
            "float32" => col.as_any().is::<Float32Array>(),
            "int64" => col.as_any().is::<Int64Array>(),
            "image" => matches!(col.data_type(), arrow_schema::DataType::Struct(_)),
            _ => true,
        };
        if !ok {
            problems.push(format!(
                "{rel}: `{name}` is {}, but the feature is {dtype} {:?}",
                col.data_type(),
                f["shape"]
            ));
        }
    }
    let (Some(index), Some(ep), Some(frame)) = (ints(b, "index"), ints(b, "episode_index"), ints(b, "frame_index"))
    else {
        *row += b.num_rows();
        return;
    };
    let ts = b.column_by_name("timestamp").and_then(|a| a.as_any().downcast_ref::<Float32Array>().cloned());
    let mut e = eps.partition_point(|r| r.to <= *row);
    for i in 0..b.num_rows() {
        let at = *row + i;
        while e < eps.len() && eps[e].to <= at {
            e += 1;
        }
        let Some(r) = eps.get(e) else { break };
        let want_frame = at - r.from;
        let t_ok = ts
            .as_ref()
            .is_none_or(|t| (t.value(i) as f64 - want_frame as f64 / fps).abs() < 1e-4 + 1e-6 * want_frame as f64);
        if index[i] != at as i64 || ep[i] != e as i64 || frame[i] != want_frame as i64 || !t_ok {
            problems.push(format!(
                "{rel}: row {i}: index {}, episode_index {}, frame_index {}; expected {at}, {e}, {want_frame} (timestamp frame_index / fps)",
                index[i], ep[i], frame[i]
            ));
            break;
        }
    }
    *row += b.num_rows();
    if problems.len() - before > 20 {
        problems.truncate(before + 20);
    }
}

/// Every video feature's files: each episode's frames within its file (v3.0: from
/// `videos/<key>/from_timestamp` for `length` frames; v2.1: the whole per-episode file), the
/// file's size and frame rate as `info.json` says.
fn check_videos(
    root: &Path,
    info: &Value,
    features: &serde_json::Map<String, Value>,
    episodes: &[RecordBatch],
    eps: &[Range],
    v21: bool,
    problems: &mut Vec<String>,
) {
    let videos: Vec<(&String, &Value)> = features.iter().filter(|(_, f)| f["dtype"] == "video").collect();
    if videos.is_empty() {
        return;
    }
    let Some(path) = info["video_path"].as_str() else {
        problems.push("meta/info.json: video_path: expected a path template (there are video features)".into());
        return;
    };
    let fps = info["fps"].as_f64().unwrap_or(0.0);
    let chunks = info["chunks_size"].as_u64().filter(|c| *c > 0).unwrap_or(1000) as usize;
    for (name, f) in videos {
        // Per episode: its file, first frame and length.
        let mut spans: Vec<(String, f64, usize)> = Vec::new();
        if v21 {
            for (k, e) in eps.iter().enumerate() {
                let rel = path
                    .replace("{video_key}", name)
                    .replace("{episode_chunk:03d}", &format!("{:03}", k / chunks))
                    .replace("{episode_index:06d}", &format!("{k:06}"));
                spans.push((rel, 0.0, e.to - e.from));
            }
        } else {
            for b in episodes {
                let col = |s: &str| format!("videos/{name}/{s}");
                let from = b
                    .column_by_name(&col("from_timestamp"))
                    .and_then(|c| c.as_any().downcast_ref::<arrow_array::Float64Array>().map(|a| a.values().to_vec()));
                let (Some(c), Some(fi), Some(from), Some(len)) =
                    (ints(b, &col("chunk_index")), ints(b, &col("file_index")), from, ints(b, "length"))
                else {
                    problems.push(format!("meta/episodes: no videos/{name}/chunk_index, file_index, from_timestamp"));
                    return;
                };
                for (((c, fi), from), len) in c.into_iter().zip(fi).zip(from).zip(len) {
                    let rel = path
                        .replace("{video_key}", name)
                        .replace("{chunk_index:03d}", &format!("{c:03}"))
                        .replace("{file_index:03d}", &format!("{fi:03}"));
                    spans.push((rel, from, len.max(0) as usize));
                }
            }
        }
        let shape: Vec<u64> =
            f["shape"].as_array().map(|a| a.iter().filter_map(Value::as_u64).collect()).unwrap_or_default();
        let mut seen: std::collections::HashMap<String, Option<crate::outputs::video::Summary>> = Default::default();
        let before = problems.len();
        for (k, (rel, from_s, len)) in spans.iter().enumerate() {
            let summary = seen.entry(rel.clone()).or_insert_with(|| {
                let p = root.join(rel);
                if !p.is_file() {
                    problems.push(format!("{rel}: missing (video of {name})"));
                    return None;
                }
                match crate::outputs::video::summary(&p) {
                    Err(e) => {
                        problems.push(format!("{rel}: {e}"));
                        None
                    }
                    Ok(s) => {
                        if shape.len() == 3 && (shape[0], shape[1]) != (s.height as u64, s.width as u64) {
                            problems
                                .push(format!("{rel}: {} x {} pixels; {name}'s shape is {shape:?}", s.width, s.height));
                        }
                        if s.fps.is_some_and(|v| (v - fps).abs() > 1e-6) {
                            problems.push(format!("{rel}: {:?} frames per second; info.json says {fps}", s.fps));
                        }
                        Some(s)
                    }
                }
            });
            let Some(s) = summary else { continue };
            let first = from_s * fps;
            if (first - first.round()).abs() > 1e-3 || first < 0.0 || first.round() as u64 + *len as u64 > s.frames {
                problems.push(format!(
                    "{rel}: episode {k} ({len} frames from {from_s} s) is not within its {} frames",
                    s.frames
                ));
            }
            if v21 && s.frames != *len as u64 {
                problems.push(format!("{rel}: {} frames; episode {k} has {len}", s.frames));
            }
            if problems.len() - before > 20 {
                return;
            }
        }
    }
}

fn check_stats(
    root: &Path,
    features: &serde_json::Map<String, Value>,
    total_frames: usize,
    problems: &mut Vec<String>,
) {
    let Some(stats) = read_json(&root.join("meta/stats.json"), problems) else { return };
    for (name, f) in features {
        let dtype = f["dtype"].as_str().unwrap_or("");
        if dtype == "string" {
            continue;
        }
        let visual = dtype == "image" || dtype == "video";
        let Some(s) = stats.get(name) else {
            problems.push(format!("meta/stats.json: no statistics for `{name}`"));
            continue;
        };
        let width: usize =
            f["shape"].as_array().map_or(0, |s| s.iter().filter_map(Value::as_u64).product::<u64>() as usize);
        let channels = f["shape"].as_array().and_then(|s| s.last()).and_then(Value::as_u64).unwrap_or(1) as usize;
        for k in ["min", "max", "mean", "std"] {
            let flat: Option<Vec<f64>> = s.get(k).map(flatten);
            let want = if visual { channels } else { width };
            match flat {
                None => problems.push(format!("meta/stats.json: `{name}` has no {k}")),
                Some(v) if v.len() != want || v.iter().any(|x| !x.is_finite()) => problems.push(format!(
                    "meta/stats.json: `{name}` {k}: {} values (finite?), expected {want} finite",
                    v.len()
                )),
                _ => {}
            }
        }
        let count = s.get("count").map(flatten).unwrap_or_default();
        if !visual && count != [total_frames as f64] {
            problems.push(format!("meta/stats.json: `{name}` count {count:?}, expected [{total_frames}]"));
        }
    }
}

/// Every number in a (nested) JSON array.
fn flatten(v: &Value) -> Vec<f64> {
    match v {
        Value::Array(a) => a.iter().flat_map(flatten).collect(),
        Value::Number(n) => vec![n.as_f64().unwrap_or(f64::NAN)],
        _ => vec![f64::NAN],
    }
}

/// v2.1's JSON-lines metadata.
mod v21 {
    use super::Range;
    use std::path::Path;

    fn lines(root: &Path, rel: &str, problems: &mut Vec<String>) -> Vec<serde_json::Value> {
        match std::fs::read_to_string(root.join(rel)) {
            Err(e) => {
                problems.push(format!("{rel}: {e}"));
                Vec::new()
            }
            Ok(text) => text
                .lines()
                .enumerate()
                .filter(|(_, l)| !l.trim().is_empty())
                .filter_map(|(i, l)| {
                    serde_json::from_str(l).map_err(|e| problems.push(format!("{rel}:{}: {e}", i + 1))).ok()
                })
                .collect(),
        }
    }

    /// The episodes' row ranges from `meta/episodes.jsonl` (checked as v3.0's are), with the
    /// tasks and per-episode statistics files.
    pub(super) fn episodes(
        root: &Path,
        total_tasks: usize,
        total_frames: usize,
        total_episodes: usize,
        problems: &mut Vec<String>,
    ) -> Vec<Range> {
        let tasks = lines(root, "meta/tasks.jsonl", problems);
        let idx: Vec<Option<u64>> = tasks.iter().map(|t| t["task_index"].as_u64()).collect();
        if idx != (0..total_tasks as u64).map(Some).collect::<Vec<_>>() || tasks.iter().any(|t| !t["task"].is_string())
        {
            problems.push(format!("meta/tasks.jsonl: task_index {idx:?} with a task each; expected 0..{total_tasks}"));
        }
        let mut out = Vec::new();
        let mut next = 0usize;
        for (k, e) in lines(root, "meta/episodes.jsonl", problems).iter().enumerate() {
            let len = e["length"].as_u64().unwrap_or(0) as usize;
            if e["episode_index"].as_u64() != Some(k as u64) || e["length"].as_u64().is_none() {
                problems.push(format!(
                    "meta/episodes.jsonl: line {}: episode_index {}, length {}",
                    k + 1,
                    e["episode_index"],
                    e["length"]
                ));
            }
            if e["tasks"].as_array().is_none_or(|t| t.is_empty()) {
                problems.push(format!("meta/episodes.jsonl: episode {k}: no task"));
            }
            out.push(Range { from: next, to: next + len, chunk: 0, file: k });
            next += len;
        }
        if next != total_frames || out.len() != total_episodes {
            problems.push(format!(
                "meta/episodes.jsonl: {} episodes over {next} frames; info.json says {total_episodes} over {total_frames}",
                out.len()
            ));
        }
        let stats = lines(root, "meta/episodes_stats.jsonl", problems);
        if stats.len() != out.len()
            || stats
                .iter()
                .enumerate()
                .any(|(k, s)| s["episode_index"].as_u64() != Some(k as u64) || !s["stats"].is_object())
        {
            problems.push(format!(
                "meta/episodes_stats.jsonl: {} lines; expected one per episode, in order, each with stats",
                stats.len()
            ));
        }
        out
    }
}
