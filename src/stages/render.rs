//! `render/<task>` (and `render/<sequence>`): RGB, depth, segmentation and point clouds of a
//! task's trajectories from its cameras ([`RENDER_PARQUET`], one row per rendered sample and
//! camera, and [`RENDER_JSON`], a [`RenderRecord`]); with `video`, every sample's colour as
//! H.264 clips ([`VIDEO_PARQUET`]). Inputs role [`TRAJECTORIES`], [`AKR`] and
//! [`SCENE`] (sources whose first file is the scene file, or a `generate_scene` artefact);
//! parameters `seed`, `placement` (the task's object in the scene), settings `[render]`. A
//! sequence's render has `placements` (its steps' objects) instead of `placement`, and per step
//! an input of role [`STEP_AKR`] instead of [`AKR`].
//!
//! Device-bound; its key carries the adapter (rasterisers may differ in the last bit) and the
//! shader's digest.

use super::akr::AKR_JSON;
use super::generate_scene::scene_file;
use super::trajectories::read_set;
use super::{failed, input, pretty};
use crate::engine::stage::{Job, OutputDir, Stage, StageError, StageKind};
use crate::outputs::parquet::{columns_json, write_parquet};
use crate::outputs::render::SHADER;
use crate::outputs::render::clip::{VIDEO_COLUMNS, VideoShots};
use crate::outputs::render::rig::{Camera, RENDER_COLUMNS, Replay, Shots, render_sequence, render_trajectories};
use crate::planning::gpu::Gpu;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

pub use crate::outputs::render::rig::RenderRecord;

pub(crate) const KIND: StageKind = StageKind::new("render");

/// Input role: the task's trajectories.
pub(crate) const TRAJECTORIES: &str = "trajectories";
/// Input role: the task's AKR.
pub(crate) const AKR: &str = "akr";
/// Input role: each step's AKR, in order (a sequence).
pub(crate) const STEP_AKR: &str = "step_akr";
/// Input role: the scene.
pub(crate) const SCENE: &str = "scene";

/// The rendered rows.
pub(crate) const RENDER_PARQUET: &str = "render.parquet";
/// Cameras, segment ids and counts.
pub(crate) const RENDER_JSON: &str = "render.json";
/// With `video`: every frame's H.264 sample per camera.
pub(crate) const VIDEO_PARQUET: &str = "video.parquet";

/// `[render]`: cameras and images.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct RenderSettings {
    pub(crate) enabled: bool,
    /// Default image size of cameras that do not give their own, pixels.
    pub(crate) width: u32,
    pub(crate) height: u32,
    /// Points kept per cloud after farthest-point sampling.
    pub(crate) points: u32,
    /// Render every `stride`-th step of each trajectory (and always its last).
    pub(crate) stride: u32,
    /// Optional world-frame box `[[x, y, z], [x, y, z]]` (metres) that point clouds are cropped to.
    pub(crate) crop_m: Option<[[f64; 3]; 2]>,
    pub(crate) cameras: Vec<Camera>,
    /// Every step's colour as H.264 clips too (LeRobot's video features); PNGs, depth,
    /// segmentation and clouds stay at `stride`. Left out of the key when off, as are the two
    /// below at their defaults, so pipelines without video keep their renders.
    #[serde(skip_serializing_if = "is_false")]
    pub(crate) video: bool,
    /// H.264 quantiser of the clips, 0 (best) to 51. 26 keeps 320 x 240 renders above 35 dB PSNR
    /// (README, "The dataset"); smaller frames need a finer one.
    #[serde(skip_serializing_if = "is_default_qp")]
    pub(crate) video_qp: u32,
    /// Frames from one key frame to the next.
    #[serde(skip_serializing_if = "is_default_gop")]
    pub(crate) video_gop: u32,
}

const VIDEO_QP: u32 = 26;
const VIDEO_GOP: u32 = 20;

fn is_false(b: &bool) -> bool {
    !*b
}
fn is_default_qp(q: &u32) -> bool {
    *q == VIDEO_QP
}
fn is_default_gop(g: &u32) -> bool {
    *g == VIDEO_GOP
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            enabled: true,
            width: 320,
            height: 240,
            points: 4096,
            stride: 10,
            crop_m: None,
            video: false,
            video_qp: VIDEO_QP,
            video_gop: VIDEO_GOP,
            // A head camera 1.2 m above the base looking ahead and down, and a wrist camera
            // behind the TCP looking along its approach.
            cameras: vec![
                Camera::new("head", "base", [0.0, 0.0, 1.2], [0.0, 0.85, 0.0]),
                Camera::new("wrist", "tcp", [0.08, 0.0, -0.1], [0.0, -std::f64::consts::FRAC_PI_2, 0.0]),
            ],
        }
    }
}

impl RenderSettings {
    pub(crate) fn bounds(&self) -> Vec<super::Bound> {
        use super::Bound;
        vec![
            Bound::new("width", self.width, 1.0, 4096.0),
            Bound::new("height", self.height, 1.0, 4096.0),
            Bound::new("points", self.points, 1.0, 1_000_000.0),
            Bound::new("stride", self.stride, 1.0, 100_000.0),
            Bound::new("video_qp", self.video_qp, 0.0, 51.0),
            Bound::new("video_gop", self.video_gop, 1.0, 10_000.0),
        ]
    }

    /// The settings as render keys hold them: as serialized, and with video on, the quantiser and
    /// key-frame interval always, so a change of their defaults rebuilds the video renders (and
    /// only those: without video both are left out at their defaults).
    pub(crate) fn key_value(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(self).unwrap_or_default();
        if self.video {
            v["video_qp"] = self.video_qp.into();
            v["video_gop"] = self.video_gop.into();
        }
        v
    }

    /// The ranges of camera `c`'s keys (those it gives).
    pub(crate) fn camera_bounds(c: &Camera) -> Vec<super::Bound> {
        use super::Bound;
        let mut b = vec![Bound::new("fov_y_rad", c.fov_y_rad, 0.01, 3.1)];
        for (k, v) in [("width", c.width), ("height", c.height)] {
            b.extend(v.map(|v| Bound::new(k, v, 1.0, 4096.0)));
        }
        for (k, v) in [("fx", c.fx), ("fy", c.fy)] {
            b.extend(v.map(|v| Bound::new(k, v, 0.01, 1e6)));
        }
        for (k, v) in [("cx", c.cx), ("cy", c.cy)] {
            b.extend(v.map(|v| Bound::new(k, v, -1e6, 1e6)));
        }
        b.extend(c.xyz.iter().map(|v| Bound::new("xyz", *v, -100.0, 100.0)));
        b.extend(c.rpy.iter().map(|v| Bound::new("rpy", *v, -7.0, 7.0)));
        b
    }

    /// What each trajectory is rendered as.
    pub(crate) fn shots(&self) -> Shots<'_> {
        Shots {
            cameras: &self.cameras,
            width: self.width,
            height: self.height,
            points: self.points,
            stride: self.stride,
            crop_m: self.crop_m,
            video: self.video.then_some(VideoShots { qp: self.video_qp.min(51) as u8, gop: self.video_gop }),
        }
    }
}

/// Whether `fps` suits video: frames must start at exactly `k / fps` in the MP4 timescale.
pub(crate) fn video_frame_rate_ok(fps: f64) -> bool {
    crate::outputs::video::timescale(fps).is_some()
}

pub(crate) fn stage() -> Arc<dyn Stage> {
    Arc::new(Render::default())
}

#[derive(Default)]
struct Render {
    gpu: OnceLock<Result<Gpu, String>>,
}

impl Render {
    fn gpu(&self) -> Result<&Gpu, StageError> {
        self.gpu
            .get_or_init(|| Gpu::new(true).map_err(|e| e.to_string()))
            .as_ref()
            .map_err(|e| StageError::Failed(format!("render: {e}; to build everything but the renders, set `enabled = false` under [render] in the pipeline")))
    }
}

/// The folder of an `akr` input (its URDFs and record).
fn folder(akr: &crate::engine::stage::InputArtefact) -> Result<PathBuf, StageError> {
    Ok(akr.file(AKR_JSON)?.parent().unwrap_or(Path::new(".")).to_path_buf())
}

impl Stage for Render {
    fn kind(&self) -> StageKind {
        KIND
    }
    fn version(&self) -> u32 {
        // 2: other placed objects are drawn; scene boxes carry their colours.
        2
    }
    fn device_bound(&self) -> bool {
        true
    }
    /// The adapter and the shader's digest: another rasteriser or an edited shader re-renders.
    fn backend(&self) -> Option<String> {
        let adapter = match self.gpu() {
            Ok(g) => g.adapter.clone(),
            Err(_) => "no adapter".into(),
        };
        Some(format!("{adapter}; render.wgsl {}", &blake3::hash(SHADER.as_bytes()).to_hex()[..16]))
    }
    fn run(&self, job: &Job<'_>, out: &OutputDir) -> Result<(), StageError> {
        let gpu = self.gpu()?;
        let seed: u64 = job.param("seed")?;
        let st: RenderSettings = job.param("settings")?;
        let set = read_set(input(job, TRAJECTORIES)?)?;
        let scene_path = scene_file(input(job, SCENE)?)?.to_path_buf();
        let r = match job.param_opt::<Vec<String>>("placements")? {
            // A sequence: its steps' AKRs (in order) and objects.
            Some(objects) => {
                let dirs: Vec<PathBuf> = job.inputs_with_role(STEP_AKR).map(folder).collect::<Result<_, _>>()?;
                render_sequence(gpu, &st.shots(), seed, &dirs, &objects, &scene_path, &set)
            }
            None => {
                let akr_dir = folder(input(job, AKR)?)?;
                let placement: String = job.param("placement")?;
                let trajectories: Vec<Replay<'_>> =
                    set.trajectories.iter().map(|t| (t.grasp_per_sample(), t.positions.as_slice())).collect();
                render_trajectories(gpu, &st.shots(), seed, &akr_dir, &scene_path, &placement, &trajectories, set.dt_s)
            }
        }
        .map_err(failed)?;
        let meta = vec![("automoma.columns".to_string(), columns_json(RENDER_COLUMNS))];
        write_parquet(&out.path(RENDER_PARQUET)?, &r.rows, meta, 1)?;
        if let Some(v) = &r.video {
            let meta = vec![("automoma.columns".to_string(), columns_json(VIDEO_COLUMNS))];
            write_parquet(&out.path(VIDEO_PARQUET)?, v, meta, 1)?;
        }
        out.write(RENDER_JSON, &pretty(&r.record)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn video_keys_hold_the_quantiser_and_others_do_not() {
        let plain = RenderSettings::default();
        let k = plain.key_value();
        assert!(k.get("video").is_none() && k.get("video_qp").is_none() && k.get("video_gop").is_none(), "{k}");
        let video = RenderSettings { video: true, ..RenderSettings::default() };
        let k = video.key_value();
        // At the defaults too: a later default is a different key, never a stale hit.
        assert_eq!((k["video"].clone(), k["video_qp"].clone(), k["video_gop"].clone()), (true.into(), 26.into(), 20.into()));
        let finer = RenderSettings { video: true, video_qp: 22, ..RenderSettings::default() };
        assert_ne!(finer.key_value(), k);
    }
}
