//! DP3-ready zarr export (`formats = ["zarr"]`): one zarr (v2) store per group,
//! `zarr/<group>.zarr/`, in the layout 3D Diffusion Policy's `ReplayBuffer` reads
//! (`ReplayBuffer.copy_from_path(path, keys=[...])`):
//!
//! - `data/point_cloud` float32 [T, N, 6]: every camera's cloud of the frame, one after another
//!   (N = points per cloud x cameras), `x, y, z` in the world frame (m) then `r, g, b` in [0, 1];
//! - `data/state` float32 [T, base + arm + 1]: the robot's joints and the gripper (1 closed);
//! - `data/action` float32 [T, base + arm + 1]: the next frame's state (LeRobot's action);
//! - `meta/episode_ends` int64 [E]: each episode's end, frames from the start.
//!
//! The root's `.zattrs` says what the columns are. Chunks run along T (whole frames), each
//! compressed with zstd (numcodecs' `zstd` codec reads them), so the writer holds one chunk per
//! array. Clouds come from the renders, so every frame must have been rendered (`[render]
//! stride = 1`); the pipeline is refused otherwise.

use crate::outputs::episodes::{Collected, Renders};
use crate::outputs::lerobot::Frames;
use crate::outputs::parquet::{DatasetError, FileEntry};
use arrow_array::{Array, FixedSizeListArray, Float32Array, UInt8Array};
use serde_json::json;
use std::path::{Path, PathBuf};

/// Bytes of one chunk of a frame-indexed array, about.
const CHUNK_BYTES: usize = if cfg!(test) { 4096 } else { 16 * 1024 * 1024 };
const ZSTD_LEVEL: i32 = 3;

/// One array being written, a chunk at a time.
struct Array1 {
    dir: PathBuf,
    /// Elements per row (the product of the shape past the first axis), their shape, and the
    /// dtype (`<f4`, `<i8`) and its size.
    row: usize,
    inner: Vec<usize>,
    dtype: &'static str,
    size: usize,
    rows_per_chunk: usize,
    buf: Vec<u8>,
    rows: usize,
    chunks: usize,
}

impl Array1 {
    fn new(dir: PathBuf, inner: Vec<usize>, dtype: &'static str, size: usize) -> Array1 {
        let row = inner.iter().product::<usize>().max(1);
        let rows_per_chunk = (CHUNK_BYTES / (row * size)).max(1);
        Array1 { dir, row, inner, dtype, size, rows_per_chunk, buf: Vec::new(), rows: 0, chunks: 0 }
    }

    fn io(&self) -> impl Fn(std::io::Error) -> DatasetError + '_ {
        move |e| DatasetError::Io { path: self.dir.clone(), source: e }
    }

    /// Appends whole rows (little-endian bytes).
    fn push(&mut self, bytes: &[u8]) -> Result<(), DatasetError> {
        self.rows += bytes.len() / (self.row * self.size);
        self.buf.extend_from_slice(bytes);
        let chunk = self.rows_per_chunk * self.row * self.size;
        while self.buf.len() >= chunk {
            let rest = self.buf.split_off(chunk);
            let full = std::mem::replace(&mut self.buf, rest);
            self.write_chunk(full)?;
        }
        Ok(())
    }

    fn write_chunk(&mut self, mut raw: Vec<u8>) -> Result<(), DatasetError> {
        // zarr v2 stores edge chunks at full size; the rows past the end are fill.
        raw.resize(self.rows_per_chunk * self.row * self.size, 0);
        let z = zstd::bulk::compress(&raw, ZSTD_LEVEL).map_err(self.io())?;
        std::fs::create_dir_all(&self.dir).map_err(self.io())?;
        let name =
            std::iter::once(self.chunks.to_string()).chain(self.inner.iter().map(|_| "0".into())).collect::<Vec<_>>();
        let path = self.dir.join(name.join("."));
        std::fs::write(&path, &z).map_err(|e| DatasetError::Io { path: path.clone(), source: e })?;
        self.chunks += 1;
        Ok(())
    }

    /// Writes the last chunk and `.zarray`.
    fn finish(mut self) -> Result<(), DatasetError> {
        if !self.buf.is_empty() {
            let last = std::mem::take(&mut self.buf);
            self.write_chunk(last)?;
        }
        std::fs::create_dir_all(&self.dir).map_err(self.io())?;
        let shape: Vec<usize> = std::iter::once(self.rows).chain(self.inner.iter().copied()).collect();
        let chunks: Vec<usize> = std::iter::once(self.rows_per_chunk).chain(self.inner.iter().copied()).collect();
        let meta = json!({
            "zarr_format": 2,
            "shape": shape,
            "chunks": chunks,
            "dtype": self.dtype,
            "compressor": { "id": "zstd", "level": ZSTD_LEVEL },
            "fill_value": 0,
            "order": "C",
            "filters": null,
        });
        let text = serde_json::to_string_pretty(&meta).expect("json");
        std::fs::write(self.dir.join(".zarray"), &text).map_err(self.io())
    }
}

/// One group's store.
struct Store {
    root: PathBuf,
    cams: Vec<String>,
    points: usize,
    cloud: Option<Array1>,
    state: Array1,
    action: Array1,
    ends: Vec<i64>,
    frames: usize,
}

/// The export being written, a window at a time.
pub(crate) struct Writer {
    dir: PathBuf,
    stores: Vec<Option<Store>>,
}

fn le_f32(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

impl Writer {
    pub(crate) fn new(dir: &Path) -> Writer {
        Writer { dir: dir.into(), stores: Vec::new() }
    }

    pub(crate) fn add(&mut self, c: &Collected) -> Result<(), DatasetError> {
        for e in &c.episodes {
            let g = &c.groups[e.group];
            let tr = c.trajectory(e);
            let len = tr.positions.len();
            let what = c.tasks[e.task].param.id.to_string();
            let bad = |m: String| DatasetError::Input { what: what.clone(), message: m };
            let Some(r) = c.tasks[e.task].render.as_ref() else {
                return Err(bad(
                    "zarr needs point clouds at every frame: no renders (set [render] enabled and stride = 1)".into(),
                ));
            };
            if self.stores.len() <= e.group {
                self.stores.resize_with(e.group + 1, || None);
            }
            let n = g.base + g.arm + 1;
            let store = self.stores[e.group].get_or_insert_with(|| {
                let root = self.dir.join(format!("{}.zarr", g.name));
                Store {
                    cams: r.record.cameras.iter().map(|k| k.name.clone()).collect(),
                    points: r.record.points as usize,
                    cloud: None,
                    state: Array1::new(root.join("data/state"), vec![n], "<f4", 4),
                    action: Array1::new(root.join("data/action"), vec![n], "<f4", 4),
                    root,
                    ends: Vec::new(),
                    frames: 0,
                }
            });
            let npts = store.points * store.cams.len();
            let cloud = store
                .cloud
                .get_or_insert_with(|| Array1::new(store.root.join("data/point_cloud"), vec![npts, 6], "<f4", 4));
            let mut frame = Vec::with_capacity(npts * 6);
            for t in 0..len {
                frame.clear();
                for cam in &store.cams {
                    let Some(&(b, row)) = r.shots.get(&(e.trajectory as i32, t as i64, cam.clone())) else {
                        return Err(bad(format!(
                            "zarr needs point clouds at every frame: camera `{cam}` has none at frame {t} of trajectory {} (set [render] stride = 1)",
                            e.trajectory
                        )));
                    };
                    cloud_of(r, b, row, store.points, &mut frame).map_err(&bad)?;
                }
                cloud.push(&le_f32(&frame))?;
            }
            let f = Frames::of(g, e, tr);
            store.state.push(&le_f32(&f.state))?;
            store.action.push(&le_f32(&f.action))?;
            store.frames += len;
            store.ends.push(store.frames as i64);
        }
        Ok(())
    }

    /// Closes every store; its files, relative to the dataset root.
    pub(crate) fn finish(self, head: &Collected) -> Result<Vec<FileEntry>, DatasetError> {
        let mut out = Vec::new();
        for (s, g) in self.stores.into_iter().zip(&head.groups) {
            let Some(s) = s else { continue };
            let io = |p: &Path| {
                let p = p.to_path_buf();
                move |e| DatasetError::Io { path: p.clone(), source: e }
            };
            for a in [Some(s.state), Some(s.action), s.cloud].into_iter().flatten() {
                a.finish()?;
            }
            let mut ends = Array1::new(s.root.join("meta/episode_ends"), Vec::new(), "<i8", 8);
            ends.push(&s.ends.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<_>>())?;
            ends.finish()?;
            let group = json!({ "zarr_format": 2 });
            for d in ["", "data", "meta"] {
                let p = s.root.join(d).join(".zgroup");
                std::fs::write(&p, group.to_string()).map_err(io(&p))?;
            }
            let attrs = json!({
                "automoma_group": g.name,
                "robot": g.robot,
                "state_names": g.joints[..g.base + g.arm].iter().map(String::as_str).chain(["gripper"]).collect::<Vec<_>>(),
                "action": crate::outputs::lerobot::ACTION_MEANING,
                "point_cloud": "per frame, each camera's cloud in turn: x, y, z in the world frame (m), then r, g, b in [0, 1]",
                "cameras": s.cams,
                "points_per_camera": s.points,
                "fps": head.fps,
            });
            let p = s.root.join(".zattrs");
            let text = serde_json::to_string_pretty(&attrs).expect("json");
            std::fs::write(&p, &text).map_err(io(&p))?;
            let listed = crate::outputs::release::list_files(&s.root)
                .map_err(|e| DatasetError::Input { what: s.root.display().to_string(), message: e.to_string() })?;
            for rel in listed {
                let p = s.root.join(&rel);
                let size = std::fs::metadata(&p).map_err(io(&p))?.len();
                let rows = if rel == "data/point_cloud/.zarray" { s.frames as u64 } else { 0 };
                out.push(FileEntry {
                    path: format!("zarr/{}.zarr/{rel}", g.name),
                    rows,
                    bytes: size,
                    of: g.name.clone(),
                });
            }
        }
        Ok(out)
    }
}

/// Appends render row `row` of batch `b`'s cloud (`points` points, each `x, y, z, r, g, b`).
fn cloud_of(r: &Renders, b: usize, row: usize, points: usize, out: &mut Vec<f32>) -> Result<(), String> {
    let batch = &r.rows[b];
    let inner = |name: &str| -> Result<arrow_array::ArrayRef, String> {
        let outer = batch
            .column_by_name(name)
            .and_then(|c| c.as_any().downcast_ref::<FixedSizeListArray>())
            .ok_or_else(|| format!("render rows have no `{name}`"))?;
        let triples = outer.value(row);
        let t =
            triples.as_any().downcast_ref::<FixedSizeListArray>().ok_or_else(|| format!("`{name}` is not triples"))?;
        Ok(t.values().clone())
    };
    let xyz = inner("points")?;
    let rgb = inner("points_rgb")?;
    let (Some(xyz), Some(rgb)) =
        (xyz.as_any().downcast_ref::<Float32Array>(), rgb.as_any().downcast_ref::<UInt8Array>())
    else {
        return Err("render clouds of an unexpected type".into());
    };
    if xyz.len() != points * 3 || rgb.len() != points * 3 {
        return Err(format!("a cloud of {} points where the record says {points}", xyz.len() / 3));
    }
    for i in 0..points {
        out.extend_from_slice(&xyz.values()[3 * i..3 * i + 3]);
        out.extend(rgb.values()[3 * i..3 * i + 3].iter().map(|&v| v as f32 / 255.0));
    }
    Ok(())
}

/// What a check of one DP3 store found.
pub(crate) struct Report {
    pub(crate) episodes: usize,
    pub(crate) frames: usize,
    pub(crate) problems: Vec<String>,
}

/// A zarr (v2) store checked against what DP3's `ReplayBuffer` reads, whoever wrote it: groups
/// at the root, `data` and `meta`; `data/point_cloud` [T, N, 3 or 6], `data/state` and
/// `data/action` [T, d], `meta/episode_ends` [E] rising to T; every chunk file there, and (for
/// uncompressed or zstd chunks) each of the right size.
pub(crate) fn verify(root: &Path) -> Report {
    let mut r = Report { episodes: 0, frames: 0, problems: Vec::new() };
    for g in ["", "data", "meta"] {
        if !root.join(g).join(".zgroup").is_file() {
            r.problems.push(format!("{g}/.zgroup: missing"));
        }
    }
    let arrays: Vec<(&str, Option<serde_json::Value>)> =
        ["data/point_cloud", "data/state", "data/action", "meta/episode_ends"]
            .into_iter()
            .map(|a| (a, check_array(root, a, &mut r.problems)))
            .collect();
    let shape = |k: usize| -> Vec<u64> {
        arrays[k]
            .1
            .as_ref()
            .and_then(|m| m["shape"].as_array().map(|s| s.iter().filter_map(|v| v.as_u64()).collect()))
            .unwrap_or_default()
    };
    let (pc, st, ac) = (shape(0), shape(1), shape(2));
    let t = pc.first().copied().unwrap_or(0);
    if pc.len() != 3 || !(pc[2] == 3 || pc[2] == 6) {
        r.problems.push(format!("data/point_cloud: shape {pc:?}; expected [T, N, 6] (or 3)"));
    }
    for (name, s) in [("data/state", &st), ("data/action", &ac)] {
        if s.len() != 2 || s[0] != t {
            r.problems.push(format!("{name}: shape {s:?}; expected [{t}, d]"));
        }
    }
    if let Some(ends) = read_i64(root, "meta/episode_ends", arrays[3].1.as_ref(), &mut r.problems) {
        if ends.windows(2).any(|w| w[1] <= w[0])
            || ends.first().is_some_and(|&e| e <= 0)
            || ends.last() != Some(&(t as i64))
        {
            r.problems.push(format!(
                "meta/episode_ends: expected rising to {t}, found {} ends ending at {:?}",
                ends.len(),
                ends.last()
            ));
        }
        r.episodes = ends.len();
    }
    r.frames = t as usize;
    r
}

/// `.zarray` of array `rel`, with its chunk files checked.
fn check_array(root: &Path, rel: &str, problems: &mut Vec<String>) -> Option<serde_json::Value> {
    let meta: serde_json::Value =
        match std::fs::read(root.join(rel).join(".zarray")).map(|b| serde_json::from_slice(&b)) {
            Ok(Ok(v)) => v,
            Ok(Err(e)) => {
                problems.push(format!("{rel}/.zarray: {e}"));
                return None;
            }
            Err(e) => {
                problems.push(format!("{rel}/.zarray: {e}"));
                return None;
            }
        };
    let dims = |k: &str| -> Vec<u64> {
        meta[k].as_array().map(|a| a.iter().filter_map(|v| v.as_u64()).collect()).unwrap_or_default()
    };
    let (shape, chunks) = (dims("shape"), dims("chunks"));
    let size = match meta["dtype"].as_str().and_then(|d| d.get(2..)).and_then(|s| s.parse::<u64>().ok()) {
        Some(s)
            if meta["zarr_format"] == 2
                && shape.len() == chunks.len()
                && !shape.is_empty()
                && chunks.iter().all(|&c| c > 0) =>
        {
            s
        }
        _ => {
            problems.push(format!(
                "{rel}/.zarray: expected zarr_format 2, dtype, shape and chunks of one rank, found {meta}"
            ));
            return None;
        }
    };
    let along = shape[0].div_ceil(chunks[0]);
    if shape[1..] != chunks[1..] {
        problems.push(format!("{rel}: chunks {chunks:?} split more than the first axis of {shape:?} (not checked)"));
        return Some(meta);
    }
    let nbytes = chunks.iter().product::<u64>() * size;
    for k in 0..along {
        let name: Vec<String> = std::iter::once(k.to_string()).chain(chunks[1..].iter().map(|_| "0".into())).collect();
        let p = root.join(rel).join(name.join("."));
        let Ok(bytes) = std::fs::read(&p) else {
            problems.push(format!("{rel}/{}: missing chunk", name.join(".")));
            return Some(meta);
        };
        let raw = match meta["compressor"]["id"].as_str() {
            None if meta["compressor"].is_null() => Some(bytes.len() as u64),
            Some("zstd") => zstd::bulk::decompress(&bytes, nbytes as usize + 1).ok().map(|v| v.len() as u64),
            _ => return Some(meta),
        };
        if raw != Some(nbytes) {
            problems.push(format!("{rel}/{}: decodes to {raw:?} bytes, expected {nbytes}", name.join(".")));
        }
    }
    Some(meta)
}

/// A 1-D int64 array's values (uncompressed or zstd chunks).
fn read_i64(root: &Path, rel: &str, meta: Option<&serde_json::Value>, problems: &mut Vec<String>) -> Option<Vec<i64>> {
    let meta = meta?;
    let n = meta["shape"][0].as_u64()? as usize;
    let c = meta["chunks"][0].as_u64()?.max(1) as usize;
    if meta["dtype"] != "<i8" {
        problems.push(format!("{rel}: dtype {}; expected <i8", meta["dtype"]));
        return None;
    }
    let mut out = Vec::with_capacity(n);
    for k in 0..n.div_ceil(c) {
        let bytes = std::fs::read(root.join(rel).join(k.to_string())).ok()?;
        let raw = if meta["compressor"].is_null() { bytes } else { zstd::bulk::decompress(&bytes, c * 8 + 1).ok()? };
        out.extend(raw.chunks_exact(8).map(|b| i64::from_le_bytes(b.try_into().expect("8 bytes"))));
    }
    out.truncate(n);
    Some(out)
}
