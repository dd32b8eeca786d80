//! robomimic HDF5 export (`formats = ["hdf5"]`): one file per group, `hdf5/<group>.hdf5`, the
//! layout robomimic's `SequenceDataset` and the MimicGen, RoboCasa and Isaac Lab tools read.
//!
//! `data` (attributes `total`, the frames, and `env_args`, JSON naming the robot, objects and
//! scenes, the joints and their units, the frame rate) holds `demo_0`, `demo_1`, ... in dataset
//! order, each with attributes `num_samples`, `automoma_episode_index` and `task` and the
//! datasets `obs/<key>` and `next_obs/<key>` (float32 `robot_joints` [T, base + arm], `gripper`
//! [T, 1] (1 closed, 0 open), `object_joints` [T, object], `handle_pose` and `ee_pose` [T, 7]
//! `[x, y, z, qw, qx, qy, qz]`; `next_obs` is the next frame's, the last frame holding its own),
//! `actions` [T, base + arm + 1] (LeRobot's: the next frame's robot joints and gripper),
//! `states` float64 [T, base + arm + 1 + object] (joints, gripper, object joints), `rewards`
//! float64 [T] (1 at the last frame, where the task is done) and `dones` int64 [T] (likewise).
//!
//! Invariants: the same episodes give the same bytes (no times are stored); values and units are
//! the dataset's. A group's file is built in memory and written when the dataset closes: about
//! `frames * 4 * (2 * obs + actions) + 8 * states` bytes, unlike the streaming formats.

use crate::outputs::episodes::{Collected, Group};
use crate::outputs::lerobot::Frames;
use crate::outputs::parquet::{DatasetError, FileEntry};
use hdf5_pure::{AttrValue, FileBuilder, GroupBuilder};
use serde_json::json;
use std::path::{Path, PathBuf};

/// The export being written, a window at a time.
pub(crate) struct Writer {
    dir: PathBuf,
    groups: Vec<GroupFile>,
}

/// One group's file as its episodes arrive.
struct GroupFile {
    data: GroupBuilder,
    demos: usize,
    frames: usize,
    robots: std::collections::BTreeSet<String>,
    objects: std::collections::BTreeSet<String>,
    scenes: std::collections::BTreeSet<String>,
}

impl Writer {
    pub(crate) fn new(dir: &Path, head: &Collected) -> Writer {
        let groups = head
            .groups
            .iter()
            .map(|_| GroupFile {
                data: FileBuilder::new().create_group("data"),
                demos: 0,
                frames: 0,
                robots: Default::default(),
                objects: Default::default(),
                scenes: Default::default(),
            })
            .collect();
        Writer { dir: dir.into(), groups }
    }

    pub(crate) fn add(&mut self, c: &Collected) -> Result<(), DatasetError> {
        for e in &c.episodes {
            let g = &c.groups[e.group];
            let tr = c.trajectory(e);
            let f = Frames::of(g, e, tr);
            let t = &c.tasks[e.task];
            let w = &mut self.groups[e.group];
            w.robots.insert(t.param.robot.to_string());
            w.objects.insert(t.param.object.to_string());
            w.scenes.insert(t.param.scene.to_string());
            let len = tr.positions.len();
            let (r, o) = (g.base + g.arm, g.object);
            let mut demo = w.data.create_group(&format!("demo_{}", w.demos));
            demo.set_attr("num_samples", AttrValue::I64(len as i64));
            demo.set_attr("automoma_episode_index", AttrValue::I64(e.index as i64));
            demo.set_attr("task", AttrValue::VarLenString(t.param.instruction()));
            // The observations: columns of the LeRobot state and environment state.
            let n = r + 1;
            let cols = |v: &[f32], width: usize, from: usize, to: usize| -> Vec<f32> {
                v.chunks_exact(width).flat_map(|row| row[from..to].iter().copied()).collect()
            };
            let obs: Vec<(&str, Vec<f32>, usize)> = vec![
                ("robot_joints", cols(&f.state, n, 0, r), r),
                ("gripper", cols(&f.state, n, r, n), 1),
                ("object_joints", cols(&f.env, o + 7, 0, o), o),
                ("handle_pose", cols(&f.env, o + 7, o, o + 7), 7),
                ("ee_pose", f.ee.clone(), 7),
            ];
            for (folder, shift) in [("obs", 0), ("next_obs", 1)] {
                let mut grp = demo.create_group(folder);
                for (key, v, d) in &obs {
                    let next: Vec<f32> =
                        (0..len).flat_map(|k| v[(k + shift).min(len - 1) * d..][..*d].iter().copied()).collect();
                    grp.create_dataset(key).with_f32_data(&next).with_shape(&[len as u64, *d as u64]);
                }
                demo.add_group(grp.finish());
            }
            demo.create_dataset("actions").with_f32_data(&f.action).with_shape(&[len as u64, n as u64]);
            let held = tr.grasp_per_sample();
            let states: Vec<f64> = tr
                .positions
                .iter()
                .enumerate()
                .flat_map(|(k, x)| {
                    let grip = if held[k].is_some() { 1.0 } else { 0.0 };
                    x[..r].iter().copied().chain([grip]).chain(x[r..].iter().copied()).collect::<Vec<_>>()
                })
                .collect();
            demo.create_dataset("states").with_f64_data(&states).with_shape(&[len as u64, (n + o) as u64]);
            let done: Vec<f64> = (0..len).map(|k| if k + 1 == len { 1.0 } else { 0.0 }).collect();
            demo.create_dataset("rewards").with_f64_data(&done);
            let dones: Vec<i64> = done.iter().map(|&d| d as i64).collect();
            demo.create_dataset("dones").with_i64_data(&dones);
            w.data.add_group(demo.finish());
            w.demos += 1;
            w.frames += len;
        }
        Ok(())
    }

    /// Writes every group's file; returns them, relative to the dataset root.
    pub(crate) fn finish(self, head: &Collected) -> Result<Vec<FileEntry>, DatasetError> {
        let mut out = Vec::new();
        std::fs::create_dir_all(&self.dir).map_err(|e| DatasetError::Io { path: self.dir.clone(), source: e })?;
        for (mut w, g) in self.groups.into_iter().zip(&head.groups) {
            w.data.set_attr("total", AttrValue::I64(w.frames as i64));
            w.data.set_attr("env_args", AttrValue::VarLenString(env_args(g, &w, head).to_string()));
            let mut f = FileBuilder::new();
            f.add_group(w.data.finish());
            let bytes =
                f.finish().map_err(|e| DatasetError::Input { what: g.name.clone(), message: format!("HDF5: {e}") })?;
            let rel = format!("hdf5/{}.hdf5", g.name);
            let path = self.dir.join(format!("{}.hdf5", g.name));
            std::fs::write(&path, &bytes).map_err(|e| DatasetError::Io { path: path.clone(), source: e })?;
            out.push(FileEntry { path: rel, rows: w.demos as u64, bytes: bytes.len() as u64, of: g.name.clone() });
        }
        Ok(out)
    }
}

/// robomimic's `env_args`: what the episodes come from (no simulator environment: `type` 0).
fn env_args(g: &Group, w: &GroupFile, head: &Collected) -> serde_json::Value {
    json!({
        "env_name": format!("automoma/{}", g.name),
        "type": 0,
        "env_kwargs": {
            "robot": g.robot,
            "robots": w.robots,
            "objects": w.objects,
            "scenes": w.scenes,
            "joints": g.joints,
            "units": g.units,
            "fps": head.fps,
            "pipeline": head.pipeline,
            "seed": head.seed,
            "action": crate::outputs::lerobot::ACTION_MEANING,
        },
    })
}

/// What a check of one robomimic file found.
pub(crate) struct Report {
    pub(crate) demos: usize,
    pub(crate) frames: usize,
    pub(crate) problems: Vec<String>,
}

/// A robomimic HDF5 file checked against what robomimic's `SequenceDataset` reads, whoever wrote
/// it: `data` with `total` (the demos' samples) and `env_args` (JSON with `env_name`, `type`,
/// `env_kwargs`); each `data/demo_N` with `num_samples`, `actions` [n, A], `rewards` and `dones`
/// [n], `obs/*` (and `next_obs/*`, `states` where present) with n rows; every float finite.
pub(crate) fn verify(path: &Path) -> Report {
    let mut r = Report { demos: 0, frames: 0, problems: Vec::new() };
    let f = match hdf5_pure::File::open(path) {
        Ok(f) => f,
        Err(e) => {
            r.problems.push(format!("cannot be read as HDF5: {e}"));
            return r;
        }
    };
    let data = match f.group("data") {
        Ok(g) => g,
        Err(e) => {
            r.problems.push(format!("no `data` group: {e}"));
            return r;
        }
    };
    let attrs = data.attrs().unwrap_or_default();
    let int = |a: Option<&AttrValue>| a.and_then(|v| v.as_i64());
    match attrs.get("env_args").and_then(|v| v.as_str()).map(serde_json::from_str::<serde_json::Value>) {
        Some(Ok(v)) if v["env_name"].is_string() && v["env_kwargs"].is_object() && v["type"].is_number() => {}
        other => {
            r.problems.push(format!("data.env_args: expected JSON with env_name, type, env_kwargs, found {other:?}"))
        }
    }
    let mut demos: Vec<(u64, String)> = match data.groups() {
        Ok(g) => {
            g.into_iter().filter_map(|n| n.strip_prefix("demo_").and_then(|k| k.parse().ok()).map(|k| (k, n))).collect()
        }
        Err(e) => {
            r.problems.push(format!("data: {e}"));
            Vec::new()
        }
    };
    demos.sort();
    if demos.is_empty() {
        r.problems.push("data: no demo_N groups".into());
    }
    for (_, name) in &demos {
        let before = r.problems.len();
        check_demo(&f, name, &mut r);
        if r.problems.len() - before > 0 && r.problems.len() > 50 {
            r.problems.push("... (more not listed)".into());
            return r;
        }
    }
    r.demos = demos.len();
    if int(attrs.get("total")) != Some(r.frames as i64) {
        r.problems.push(format!("data.total: {:?}; the demos have {} samples", attrs.get("total"), r.frames));
    }
    r
}

fn check_demo(f: &hdf5_pure::File, name: &str, r: &mut Report) {
    let at = format!("data/{name}");
    let Ok(g) = f.group(&at) else { return r.problems.push(format!("{at}: unreadable")) };
    let Some(n) = g.attrs().ok().and_then(|a| a.get("num_samples").and_then(|v| v.as_i64())) else {
        return r.problems.push(format!("{at}: no num_samples"));
    };
    let n = n.max(0) as u64;
    r.frames += n as usize;
    let mut rows = |rel: &str, want_rank: Option<usize>, required: bool| {
        let path = format!("{at}/{rel}");
        match f.dataset(&path) {
            Err(_) if !required => {}
            Err(e) => r.problems.push(format!("{path}: missing ({e})")),
            Ok(d) => {
                let shape = d.shape().unwrap_or_default();
                if shape.first() != Some(&n) || want_rank.is_some_and(|k| shape.len() != k) {
                    r.problems.push(format!("{path}: shape {shape:?}; num_samples is {n}"));
                } else if d.read_f64().is_ok_and(|v| v.iter().any(|x| !x.is_finite())) {
                    r.problems.push(format!("{path}: values that are not finite"));
                }
            }
        }
    };
    rows("actions", Some(2), true);
    rows("rewards", Some(1), true);
    rows("dones", Some(1), true);
    rows("states", None, false);
    let mut none = false;
    for folder in ["obs", "next_obs"] {
        match f.group(&format!("{at}/{folder}")).and_then(|o| o.datasets()) {
            Ok(keys) if !keys.is_empty() => keys.iter().for_each(|k| rows(&format!("{folder}/{k}"), None, true)),
            _ => none |= folder == "obs",
        }
    }
    if none {
        r.problems.push(format!("{at}/obs: no observations"));
    }
}
