//! LeRobot's codebase version "v2.1" (the layout GR00T N1 and BEHAVIOR read, and LeRobot 0.3
//! loads; LeRobot ships no v3.0-to-v2.1 converter), beside the v3.0 export and from the same
//! frames: one data file per episode, `data/chunk-CCC/episode_EEEEEE.parquet`, and JSON-lines
//! metadata: `meta/episodes.jsonl` (`episode_index`, `tasks`, `length`), `meta/tasks.jsonl`,
//! `meta/episodes_stats.jsonl` (each episode's statistics), with `meta/info.json`,
//! `meta/stats.json` and GR00T's `meta/modality.json` (which slices of `observation.state` and
//! `action` are the base, the arm and the gripper, and which column is the task).

use super::{CHUNKS_SIZE, write_json};
use crate::outputs::episodes::Group;
use crate::outputs::parquet::{DatasetError, FileEntry};
use crate::outputs::stats::Stats;
use serde_json::{Value, json};
use std::io::Write;
use std::path::{Path, PathBuf};

pub(crate) const CODEBASE_VERSION: &str = "v2.1";
const DATA_PATH: &str = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet";

/// Episode `k`'s data file.
pub(super) fn episode_path(k: usize) -> String {
    format!("data/chunk-{:03}/episode_{k:06}.parquet", k / CHUNKS_SIZE)
}

/// The JSON-lines metadata of a group as its episodes arrive.
pub(super) struct Meta {
    root: PathBuf,
    episodes: std::io::BufWriter<std::fs::File>,
    stats: std::io::BufWriter<std::fs::File>,
}

const EPISODES: &str = "meta/episodes.jsonl";
const EPISODES_STATS: &str = "meta/episodes_stats.jsonl";

fn io(path: &Path) -> impl Fn(std::io::Error) -> DatasetError + '_ {
    move |e| DatasetError::Io { path: path.into(), source: e }
}

impl Meta {
    pub(super) fn create(root: &Path) -> Result<Meta, DatasetError> {
        let open = |rel: &str| {
            let p = root.join(rel);
            std::fs::create_dir_all(root.join("meta")).map_err(io(&p))?;
            std::fs::File::create(&p).map(std::io::BufWriter::new).map_err(io(&p))
        };
        Ok(Meta { root: root.into(), episodes: open(EPISODES)?, stats: open(EPISODES_STATS)? })
    }

    /// Episode `k` (task `task`, `length` frames) and its statistics.
    pub(super) fn add(
        &mut self,
        k: usize,
        task: &str,
        length: usize,
        stats: &[(String, Stats)],
    ) -> Result<(), DatasetError> {
        let line = json!({ "episode_index": k, "tasks": [task], "length": length });
        writeln!(self.episodes, "{line}").map_err(io(&self.root.join(EPISODES)))?;
        let s: serde_json::Map<String, Value> =
            stats.iter().map(|(n, s)| (n.clone(), s.to_json(super::stats::is_image(n)))).collect();
        let line = json!({ "episode_index": k, "stats": s });
        writeln!(self.stats, "{line}").map_err(io(&self.root.join(EPISODES_STATS)))
    }

    /// Flushes the files; returns them (`rows`: episodes), relative to the group's folder.
    pub(super) fn finish(mut self, episodes: usize, group: &str) -> Result<Vec<FileEntry>, DatasetError> {
        let mut out = Vec::new();
        for (w, rel) in [(&mut self.episodes, EPISODES), (&mut self.stats, EPISODES_STATS)] {
            let p = self.root.join(rel);
            w.flush().map_err(io(&p))?;
            let bytes = std::fs::metadata(&p).map_err(io(&p))?.len();
            out.push(FileEntry { path: rel.into(), rows: episodes as u64, bytes, of: group.into() });
        }
        Ok(out)
    }
}

/// `meta/tasks.jsonl`.
pub(super) fn write_tasks(root: &Path, tasks: &[String], group: &str) -> Result<FileEntry, DatasetError> {
    let p = root.join("meta/tasks.jsonl");
    let text: String =
        tasks.iter().enumerate().map(|(i, t)| format!("{}\n", json!({ "task_index": i, "task": t }))).collect();
    std::fs::write(&p, &text).map_err(io(&p))?;
    Ok(FileEntry {
        path: "meta/tasks.jsonl".into(),
        rows: tasks.len() as u64,
        bytes: text.len() as u64,
        of: group.into(),
    })
}

/// v2.1's `info.json` from the v3.0 one (`v3`) of `episodes` episodes and `videos` video files.
pub(super) fn info(mut v3: Value, episodes: usize, videos: usize) -> Value {
    let m = v3.as_object_mut().expect("info is an object");
    m.remove("data_files_size_in_mb");
    m.remove("video_files_size_in_mb");
    m.insert("codebase_version".into(), json!(CODEBASE_VERSION));
    m.insert("data_path".into(), json!(DATA_PATH));
    m.insert("total_chunks".into(), json!(episodes.div_ceil(CHUNKS_SIZE)));
    m.insert("total_videos".into(), json!(videos));
    v3
}

/// GR00T's `meta/modality.json` for group `g` with image features of `cameras`.
pub(super) fn modality(g: &Group, cameras: &[(String, (u32, u32))]) -> Value {
    let (base, arm) = (g.base, g.base + g.arm);
    let parts = json!({
        "base": { "start": 0, "end": base },
        "arm": { "start": base, "end": arm },
        "gripper": { "start": arm, "end": arm + 1 },
    });
    let video: serde_json::Map<String, Value> = cameras
        .iter()
        .map(|(c, _)| (c.clone(), json!({ "original_key": format!("observation.images.{c}") })))
        .collect();
    json!({
        "state": parts,
        "action": parts,
        "video": video,
        "annotation": { "human.task_description": { "original_key": "task_index" } },
    })
}

/// Writes `modality.json`; its entry.
pub(super) fn write_modality(
    root: &Path,
    g: &Group,
    cameras: &[(String, (u32, u32))],
) -> Result<FileEntry, DatasetError> {
    let bytes = write_json(&root.join("meta/modality.json"), &modality(g, cameras))?;
    Ok(FileEntry { path: "meta/modality.json".into(), rows: 0, bytes, of: g.name.clone() })
}
