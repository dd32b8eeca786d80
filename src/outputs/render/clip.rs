//! Video clips of rendered trajectories: every frame of each trajectory from each camera as
//! H.264 samples (the rows of `video.parquet`, [`VIDEO_COLUMNS`]) and, per clip, LeRobot's
//! statistics of its colour images (in `render.json`'s [`VideoRecord`]), taken from the frames
//! as drawn, before encoding, as LeRobot's recorder takes them.
//!
//! A clip starts with an IDR frame and has one every `gop` frames; clips of one camera share
//! their parameter sets, so a dataset writer can concatenate them into one MP4 track.

use super::RenderError;
use crate::outputs::parquet::Column;
use crate::outputs::stats::{ImageStats, Stats};
use crate::outputs::video::{Encoder, ParameterSets, Settings};
use arrow_array::RecordBatch;
use serde::{Deserialize, Serialize};

/// `[render]`'s video settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct VideoShots {
    /// H.264 quantiser, 0 (best) to 51.
    pub(crate) qp: u8,
    /// Frames from one IDR frame to the next.
    pub(crate) gop: u32,
}

/// `render.json`'s `video`, when every frame was encoded.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct VideoRecord {
    /// `h264`, in the pixel format `pix_fmt` (`yuv420p`).
    pub(crate) codec: String,
    pub(crate) pix_fmt: String,
    /// Frames per second (1 / the trajectories' sample interval).
    pub(crate) fps: f64,
    pub(crate) qp: u8,
    pub(crate) gop: u32,
    /// Per camera, in `cameras` order, its clips' parameter sets (none when nothing was drawn).
    pub(crate) parameter_sets: Vec<Option<ParameterSets>>,
    /// Per trajectory, per camera: the statistics of the clip's colour images (none for an empty
    /// trajectory).
    pub(crate) stats: Vec<Vec<Stats>>,
    /// Encoded frames (all cameras) and their bytes.
    pub(crate) frames: u64,
    pub(crate) bytes: u64,
}

/// Columns of `video.parquet` (one row per frame and camera, in drawing order: trajectory,
/// then frame, then camera).
pub(crate) const VIDEO_COLUMNS: &[Column] = &[
    ("trajectory", "int32", "", "index of the trajectory in its task's trajectories.json"),
    ("frame_index", "int64", "", "step of the trajectory"),
    ("camera", "string", "", "camera name"),
    ("key_frame", "bool", "", "an IDR frame (decoding can start here)"),
    ("sample", "binary", "", "H.264 NAL units, each after its 4-byte big-endian length, parameter sets in render.json"),
];

/// Clips as the frames are drawn.
pub(crate) struct Clips {
    settings: Vec<Settings>,
    encoders: Vec<Encoder>,
    stats: Vec<ImageStats>,
    record: VideoRecord,
    trajectory: Vec<i32>,
    frame: Vec<i64>,
    camera: Vec<String>,
    key: Vec<bool>,
    sample: Vec<Vec<u8>>,
    names: Vec<String>,
}

impl Clips {
    /// Clips of `cameras` (name, width, height) at `fps`.
    pub(crate) fn new(cameras: &[(String, u32, u32)], fps: f64, v: VideoShots) -> Clips {
        let settings =
            cameras.iter().map(|&(_, width, height)| Settings { width, height, fps, qp: v.qp, gop: v.gop }).collect();
        Clips {
            settings,
            encoders: Vec::new(),
            stats: Vec::new(),
            record: VideoRecord {
                codec: "h264".into(),
                pix_fmt: "yuv420p".into(),
                fps,
                qp: v.qp,
                gop: v.gop,
                parameter_sets: vec![None; cameras.len()],
                stats: Vec::new(),
                frames: 0,
                bytes: 0,
            },
            trajectory: Vec::new(),
            frame: Vec::new(),
            camera: Vec::new(),
            key: Vec::new(),
            sample: Vec::new(),
            names: cameras.iter().map(|c| c.0.clone()).collect(),
        }
    }

    /// Starts the next trajectory's clips, `len` frames each (none when `len` is 0).
    pub(crate) fn start(&mut self, len: usize) -> Result<(), RenderError> {
        self.encoders.clear();
        self.stats.clear();
        if len > 0 {
            for s in &self.settings {
                self.encoders.push(Encoder::new(*s)?);
                self.stats.push(ImageStats::new(len));
            }
        }
        Ok(())
    }

    /// Frame `t` of trajectory `k` from camera `ci`, RGB.
    pub(crate) fn frame(&mut self, k: usize, t: usize, ci: usize, rgb: &[u8]) -> Result<(), RenderError> {
        let s = self.settings[ci];
        self.stats[ci].offer(t, s.width as usize, s.height as usize, rgb);
        let e = &mut self.encoders[ci];
        let out = e.encode(rgb)?;
        if self.record.parameter_sets[ci].is_none() {
            self.record.parameter_sets[ci] = e.parameter_sets().cloned();
        } else if e.parameter_sets() != self.record.parameter_sets[ci].as_ref() {
            return Err(RenderError::Input(format!(
                "camera `{}`: clips with different parameter sets",
                self.names[ci]
            )));
        }
        self.record.frames += 1;
        self.record.bytes += out.bytes.len() as u64;
        self.trajectory.push(k as i32);
        self.frame.push(t as i64);
        self.camera.push(self.names[ci].clone());
        self.key.push(out.key);
        self.sample.push(out.bytes);
        Ok(())
    }

    /// Ends the trajectory's clips.
    pub(crate) fn end(&mut self) {
        let stats = std::mem::take(&mut self.stats).into_iter().map(ImageStats::finish).collect();
        self.record.stats.push(stats);
        self.encoders.clear();
    }

    /// `video.parquet`'s rows and the record.
    pub(crate) fn finish(self) -> (RecordBatch, VideoRecord) {
        use arrow_array::{ArrayRef, BinaryArray, BooleanArray, Int32Array, Int64Array, StringArray};
        use std::sync::Arc;
        let b = crate::outputs::parquet::batch(vec![
            ("trajectory", Arc::new(Int32Array::from(self.trajectory)) as ArrayRef),
            ("frame_index", Arc::new(Int64Array::from(self.frame))),
            ("camera", Arc::new(StringArray::from(self.camera))),
            ("key_frame", Arc::new(BooleanArray::from(self.key))),
            ("sample", Arc::new(BinaryArray::from_iter_values(self.sample))),
        ]);
        (b, self.record)
    }
}
