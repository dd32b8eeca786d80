//! LeRobot's video features: each camera's clips (the render stage's H.264 samples) joined into
//! MP4 files under `videos/`. v3.0 puts a camera's episodes one after another in
//! `videos/<key>/chunk-CCC/file-FFF.mp4`, a new file past [`VIDEO_FILES_SIZE_MB`] (or when the
//! parameter sets change), and `meta/episodes` says where each episode starts and ends
//! (`videos/<key>/from_timestamp`, seconds); v2.1 writes one file per episode,
//! `videos/chunk-CCC/<key>/episode_EEEEEE.mp4`.
//!
//! Samples are copied, never re-encoded: each clip starts with an IDR frame, so an episode
//! decodes on its own.

use super::{CHUNKS_SIZE, Layout};
use crate::outputs::episodes::Renders;
use crate::outputs::parquet::{DatasetError, FileEntry};
use crate::outputs::video::{Mp4File, ParameterSets, Settings};
use std::path::PathBuf;

/// LeRobot's target video file size.
pub(crate) const VIDEO_FILES_SIZE_MB: u64 = 200;

pub(super) const V30_PATH: &str = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";
pub(super) const V21_PATH: &str = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4";

/// Where an episode's frames of one camera are.
#[derive(Clone, Copy, Debug)]
pub(super) struct Placed {
    pub(super) chunk: usize,
    pub(super) file: usize,
    pub(super) from_s: f64,
    pub(super) to_s: f64,
}

/// One camera's open file.
struct Camera {
    name: String,
    key: String,
    settings: Settings,
    open: Option<(Mp4File, ParameterSets)>,
    file_no: usize,
}

/// A group's video files as its episodes arrive.
pub(super) struct Videos {
    root: PathBuf,
    group: String,
    layout: Layout,
    fps: f64,
    cams: Vec<Camera>,
    files: Vec<FileEntry>,
}

fn bad(what: &str, message: String) -> DatasetError {
    DatasetError::Input { what: what.into(), message }
}

fn video(path: &std::path::Path) -> impl Fn(crate::outputs::video::VideoError) -> DatasetError + '_ {
    move |e| DatasetError::Input { what: path.display().to_string(), message: e.to_string() }
}

impl Videos {
    pub(super) fn new(root: PathBuf, group: &str, layout: Layout, cams: &[(String, (u32, u32))], fps: f64) -> Videos {
        let cams = cams
            .iter()
            .map(|(c, (w, h))| Camera {
                name: c.clone(),
                key: format!("observation.images.{c}"),
                settings: Settings { width: *w, height: *h, fps, qp: 0, gop: 0 },
                open: None,
                file_no: 0,
            })
            .collect();
        Videos { root, group: group.into(), layout, fps, cams, files: Vec::new() }
    }

    /// Episode `k` of the group, `len` frames: trajectory `trajectory` of the task `what` with
    /// renders `r`; where each camera's frames went.
    pub(super) fn add(
        &mut self,
        what: &str,
        r: &Renders,
        trajectory: usize,
        k: usize,
        len: usize,
    ) -> Result<Vec<Placed>, DatasetError> {
        let Some(rec) = r.record.video.as_ref() else {
            return Err(bad(what, "renders have no video (set `[render] video = true`)".into()));
        };
        let mut placed = Vec::with_capacity(self.cams.len());
        for ci in 0..self.cams.len() {
            let name = self.cams[ci].name.clone();
            let at = r.record.cameras.iter().position(|c| c.name == name);
            let sets = at.and_then(|i| rec.parameter_sets.get(i).cloned().flatten());
            let (Some(sets), Some(samples)) = (sets, r.clips.get(&(trajectory as i32, name.clone()))) else {
                return Err(bad(what, format!("no clip of camera `{name}` for trajectory {trajectory}")));
            };
            if samples.len() != len {
                return Err(bad(
                    what,
                    format!("camera `{name}`, trajectory {trajectory}: {} video frames for {len} steps", samples.len()),
                ));
            }
            self.roll(ci, k, &sets)?;
            let fps = self.fps;
            let cam = &mut self.cams[ci];
            let (file, _) = cam.open.as_mut().expect("opened by roll");
            let from = file.frames();
            let path = self.root.join(path_of(self.layout, &cam.key, cam.file_no, k));
            for (t, &(b, row)) in samples.iter().enumerate() {
                let (bytes, key) = r.clip_sample(b, row);
                if t == 0 && !key {
                    return Err(bad(
                        what,
                        format!("camera `{name}`, trajectory {trajectory}: the clip starts without a key frame"),
                    ));
                }
                file.push(bytes, key).map_err(video(&path))?;
            }
            let n = match self.layout {
                Layout::V30 => cam.file_no,
                Layout::V21 => k,
            };
            placed.push(Placed {
                chunk: n / CHUNKS_SIZE,
                file: n % CHUNKS_SIZE,
                from_s: from as f64 / fps,
                to_s: file.frames() as f64 / fps,
            });
            if self.layout == Layout::V21 {
                self.close(ci, k)?;
            }
        }
        Ok(placed)
    }

    /// Makes camera `ci`'s file for episode `k` open: a new one for each v2.1 episode, and for
    /// v3.0 past the size target or for other parameter sets.
    fn roll(&mut self, ci: usize, k: usize, sets: &ParameterSets) -> Result<(), DatasetError> {
        let cam = &self.cams[ci];
        let stale = match &cam.open {
            Some((f, s)) => s != sets || f.bytes() > VIDEO_FILES_SIZE_MB * 1024 * 1024,
            None => false,
        };
        if stale {
            self.close(ci, k)?;
        }
        let cam = &mut self.cams[ci];
        if cam.open.is_none() {
            let path = self.root.join(path_of(self.layout, &cam.key, cam.file_no, k));
            let f = Mp4File::create(&path, &cam.settings, sets).map_err(video(&path))?;
            cam.open = Some((f, sets.clone()));
        }
        Ok(())
    }

    /// Closes camera `ci`'s open file (the one episode `k` is in, for v2.1).
    fn close(&mut self, ci: usize, k: usize) -> Result<(), DatasetError> {
        let cam = &mut self.cams[ci];
        let Some((f, _)) = cam.open.take() else { return Ok(()) };
        let rel = path_of(self.layout, &cam.key, cam.file_no, k);
        let (frames, bytes) = f.finish().map_err(video(&self.root.join(&rel)))?;
        self.files.push(FileEntry { path: rel, rows: frames, bytes, of: self.group.clone() });
        if self.layout == Layout::V30 {
            cam.file_no += 1;
        }
        Ok(())
    }

    /// Closes the open files; every file written, relative to the group's folder.
    pub(super) fn finish(mut self) -> Result<Vec<FileEntry>, DatasetError> {
        for ci in 0..self.cams.len() {
            self.close(ci, 0)?;
        }
        Ok(self.files)
    }
}

/// A video file's path in the group's folder: v3.0's file `file_no`, v2.1's episode `k`.
fn path_of(layout: Layout, key: &str, file_no: usize, k: usize) -> String {
    match layout {
        Layout::V30 => format!("videos/{key}/chunk-{:03}/file-{:03}.mp4", file_no / CHUNKS_SIZE, file_no % CHUNKS_SIZE),
        Layout::V21 => format!("videos/chunk-{:03}/{key}/episode_{k:06}.mp4", k / CHUNKS_SIZE),
    }
}

/// `info.json`'s entry for a video feature of `w` x `h` at `fps`.
pub(super) fn feature(w: u32, h: u32, fps: f64) -> serde_json::Value {
    serde_json::json!({
        "dtype": "video",
        "shape": [h, w, 3],
        "names": ["height", "width", "channels"],
        "info": {
            "video.height": h,
            "video.width": w,
            "video.codec": "h264",
            "video.pix_fmt": "yuv420p",
            "video.is_depth_map": false,
            "video.fps": fps,
            "video.channels": 3,
            "has_audio": false,
        },
    })
}
