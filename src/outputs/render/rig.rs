//! Rendering planned trajectories: a *rig* (named frames with meshes: an AKR's links, or every
//! link of a sequence's steps, plus the scene on the world frame) drawn from cameras mounted on
//! its frames, every `stride`-th sample and the last, into the rows of `render.parquet`
//! ([`RENDER_COLUMNS`]) and a [`RenderRecord`]. Used by the `render` stage and by
//! `automoma render` on a finished dataset.

use crate::base::rng::Rng;
use crate::model::akr::{AkrRecord, load_models, load_record, urdf_file};
use crate::model::kinematics::{KinematicsError, Model};
use crate::model::mesh::TriMesh;
use crate::model::object::merge;
use crate::model::poses::{sequence_links, trajectory_poses};
use crate::outputs::parquet::{Column, batch, fixed_f64};
use crate::outputs::render::clip::{Clips, VideoRecord, VideoShots};
use crate::outputs::render::image::{
    Point, back_project, body_to_optical, depth_png, farthest_points, rgb_png, segment_png,
};
use crate::outputs::render::{Frame, Geometry, Intrinsics, Part, RenderError, Renderer};
use crate::planning::gpu::Gpu;
use crate::planning::sequence::{episode_poses, grasps_of_step};
use crate::planning::trajectory::TrajectorySet;
use crate::world::scene::Scene;
use arrow_array::RecordBatch;
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

/// One camera: mounted on a link, posed like a ROS `camera_link` (x forward, y left, z up) by
/// `xyz` (m) and `rpy` (rad) in that link's frame. Images use the OpenCV optical frame (x right,
/// y down, z forward).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct Camera {
    pub(crate) name: String,
    /// `world`, `base` (the robot's base link), `tcp` (the tool centre point) or any AKR link.
    pub(crate) link: String,
    #[serde(default)]
    pub(crate) xyz: [f64; 3],
    #[serde(default)]
    pub(crate) rpy: [f64; 3],
    /// Vertical field of view, radians (when fx/fy are not given).
    #[serde(default = "default_fov")]
    pub(crate) fov_y_rad: f64,
    pub(crate) width: Option<u32>,
    pub(crate) height: Option<u32>,
    pub(crate) fx: Option<f64>,
    pub(crate) fy: Option<f64>,
    pub(crate) cx: Option<f64>,
    pub(crate) cy: Option<f64>,
}

fn default_fov() -> f64 {
    1.0
}

impl Camera {
    /// A camera at `xyz`, `rpy` on `link` with the default field of view and image size.
    pub(crate) fn new(name: &str, link: &str, xyz: [f64; 3], rpy: [f64; 3]) -> Camera {
        Camera {
            name: name.into(),
            link: link.into(),
            xyz,
            rpy,
            fov_y_rad: default_fov(),
            width: None,
            height: None,
            fx: None,
            fy: None,
            cx: None,
            cy: None,
        }
    }
}

/// What to render: the cameras (`width` x `height` pixels unless a camera gives its own), point
/// clouds of `points` points (cropped to the world box `crop_m` when given), every `stride`-th
/// sample of each trajectory and its last; with `video`, every sample's colour as H.264 clips.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Shots<'a> {
    pub(crate) cameras: &'a [Camera],
    pub(crate) width: u32,
    pub(crate) height: u32,
    pub(crate) points: u32,
    pub(crate) stride: u32,
    pub(crate) crop_m: Option<[[f64; 3]; 2]>,
    pub(crate) video: Option<VideoShots>,
}

/// What rendering gives: `render.parquet`'s rows, `video.parquet`'s (with video) and the record.
pub(crate) struct Rendered {
    pub(crate) rows: RecordBatch,
    pub(crate) video: Option<RecordBatch>,
    pub(crate) record: RenderRecord,
}

fn failed(what: &str, e: &dyn std::fmt::Display) -> RenderError {
    RenderError::Input(format!("{what}: {e}"))
}

/// A camera of a render: where it is mounted and what it sees.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
pub(crate) struct CameraRecord {
    pub(crate) name: String,
    /// The AKR link it rides on (`world` for a fixed camera).
    pub(crate) link: String,
    /// Optical frame in the link's frame, `[x, y, z, qw, qx, qy, qz]`.
    pub(crate) mount: [f64; 7],
    pub(crate) intrinsics: Intrinsics,
}

/// A segmentation id and what it shows.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct Segment {
    pub id: u32,
    pub name: String,
    /// `scene`, `robot` or `object`.
    pub(crate) kind: String,
}

/// `render.json` beside `render.parquet`.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct RenderRecord {
    pub(crate) adapter: String,
    pub(crate) stride: u32,
    pub(crate) points: u32,
    pub(crate) cameras: Vec<CameraRecord>,
    pub segments: Vec<Segment>,
    /// Rendered frames (images per camera).
    pub(crate) frames: u64,
    /// With `[render] video`: the clips of every frame (`video.parquet`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) video: Option<VideoRecord>,
}

/// Columns of `render.parquet` (one row per rendered step and camera).
pub(crate) const RENDER_COLUMNS: &[Column] = &[
    ("trajectory", "int32", "", "index of the trajectory in its task's trajectories.json"),
    ("frame_index", "int64", "", "step of the trajectory"),
    ("camera", "string", "", "camera name"),
    ("timestamp_s", "float64", "s", "frame_index * dt_s"),
    (
        "camera_pose",
        "fixed_size_list<float64,7>",
        "m, unit quaternion",
        "optical frame (x right, y down, z forward) in the world",
    ),
    ("rgb_png", "binary", "", "colour image, 8-bit RGB PNG"),
    ("depth_png", "binary", "mm", "depth along the optical axis, 16-bit grey PNG, 0 = no hit"),
    ("segmentation_png", "binary", "", "segment ids (render.json), 16-bit grey PNG, 0 = background"),
    ("points", "fixed_size_list<fixed_size_list<float32,3>,N>", "m", "farthest-point sample of the cloud, world frame"),
    ("points_camera", "fixed_size_list<fixed_size_list<float32,3>,N>", "m", "the same points in the optical frame"),
    ("points_rgb", "fixed_size_list<fixed_size_list<uint8,3>,N>", "", "their colours"),
    ("points_segment", "fixed_size_list<int32,N>", "", "their segment ids"),
    ("points_valid", "int32", "", "distinct points; rows with fewer than N repeat them cyclically"),
];

/// Vertex-clustering cell the renderer simplifies link meshes to, metres: a pixel of a 320 x 240
/// camera with a 1 rad field of view spans 2.3 mm at 0.5 m and 4.6 mm at 1 m. On the software
/// adapter this takes summit_franka's visuals from 206 k to about 130 k triangles.
pub const RENDER_CELL_M: f64 = 0.003;

/// The geometry of one AKR model of pipeline object `object` in one scene: scene solids (and
/// the other objects the scene places) on frame `links.len()` (the world),
/// link visuals (clustered to [`RENDER_CELL_M`]) on their links; segment ids in that order from 1.
pub(crate) fn akr_geometry(model: &Model, scene: &Scene, object: &str) -> Result<(Geometry, Vec<Segment>), String> {
    let links = model
        .links
        .iter()
        .map(|l| {
            let kind = if l.name.starts_with(crate::model::akr::OBJECT_PREFIX) { "object" } else { "robot" };
            Ok(RigLink { name: l.name.clone(), mesh: merge(&l.name, &l.visuals).map_err(|e| e.to_string())?, kind })
        })
        .collect::<Result<Vec<_>, String>>()?;
    Ok(rig_geometry(&links, scene, &[object.to_string()]))
}

/// A frame a render draws: its name, its merged visual mesh (if any) and its segment kind
/// (`robot` or `object`).
pub(crate) struct RigLink {
    pub(crate) name: String,
    pub(crate) mesh: Option<TriMesh>,
    pub(crate) kind: &'static str,
}

/// The scene's solids but the placed objects named in `except` (in the world frame, the last
/// frame), then every link with a mesh on its own frame (the link's index), a segment each.
pub(crate) fn rig_geometry(links: &[RigLink], scene: &Scene, except: &[String]) -> (Geometry, Vec<Segment>) {
    let world = links.len() as u32;
    let mut parts = Vec::new();
    let mut segments = Vec::new();
    for s in scene.solids_except_all(except) {
        let id = segments.len() as u32 + 1;
        segments.push(Segment { id, name: s.name.clone(), kind: "scene".into() });
        parts.push(Part { frame: world, segment: id, mesh: s.mesh.clone() });
    }
    for (li, l) in links.iter().enumerate() {
        if let Some(m) = l.mesh.as_ref().filter(|m| !m.is_empty()) {
            let id = segments.len() as u32 + 1;
            segments.push(Segment { id, name: l.name.clone(), kind: l.kind.into() });
            parts.push(Part { frame: li as u32, segment: id, mesh: m.clustered(RENDER_CELL_M) });
        }
    }
    (Geometry { frames: links.len() + 1, parts }, segments)
}

/// Candidates kept per requested point before farthest-point sampling.
pub(crate) const CANDIDATES_PER_POINT: usize = 4;

/// Renders `trajectories` (the grasp held at each sample, `None` while a grasp switch has let go;
/// samples at `dt_s`) of the AKR in `akr_dir` (its `akr.json` and
/// `akr_<grasp>.urdf`) of pipeline object `object` in the scene file `scene_path`, every `settings.stride`-th sample and the
/// last, from every camera: the rows of `render.parquet` (`trajectory` indexes `trajectories`)
/// and `render.json`. Used by the stage and by `automoma render` on a finished dataset.
/// A trajectory to render: the grasp held at each sample (`None` while released) and the
/// samples.
pub(crate) type Replay<'a> = (Vec<Option<usize>>, &'a [Vec<f64>]);

#[allow(clippy::too_many_arguments)]
pub(crate) fn render_trajectories(
    gpu: &Gpu,
    shots: &Shots<'_>,
    seed: u64,
    akr_dir: &std::path::Path,
    scene_path: &std::path::Path,
    object: &str,
    trajectories: &[Replay<'_>],
    dt_s: f64,
) -> Result<Rendered, RenderError> {
    let record = load_record(akr_dir).map_err(RenderError::Input)?;
    let scene = Scene::load(scene_path).map_err(|e| failed(&scene_path.display().to_string(), &e))?;
    let models = load_models(akr_dir, trajectories.iter().flat_map(|(held, _)| held.iter().flatten().copied()))
        .map_err(|e| failed("akr", &e))?;
    let first = match models.values().next() {
        Some(m) => m.clone(),
        None => Model::from_urdf_file(&akr_dir.join(urdf_file(0))).map_err(|e| failed("akr", &e))?,
    };
    let base_link = base_link(&first, &record).map_err(|e| failed("akr", &e))?;
    // The AKRs of one handle differ only in the grasp joint, so their link geometry is the same
    // and the per-frame poses carry the grasp.
    let (geometry, segments) = akr_geometry(&first, &scene, object).map_err(|e| failed("akr", &e))?;
    let names: Vec<String> = first.links.iter().map(|l| l.name.clone()).collect();
    let rig = Rig { names: &names, base_link: &base_link, tcp_link: &record.tcp_link, geometry, segments };
    let poses =
        |k: usize| trajectory_poses(&models, &trajectories[k].0, trajectories[k].1).map_err(|e| failed("akr", &e));
    let lengths: Vec<usize> = trajectories.iter().map(|t| t.1.len()).collect();
    render_rig(gpu, shots, seed, rig, &lengths, &poses, dt_s)
}

/// Renders a sequence's trajectories (`set`, the sequence's `trajectories.json`): `akr_dirs`
/// and `objects` per step (its AKR folder, its object's name in the scene), every link posed by
/// [`crate::model::akr::sequence_poses`]; the scene drawn without the sequence's objects.
pub(crate) fn render_sequence(
    gpu: &Gpu,
    shots: &Shots<'_>,
    seed: u64,
    akr_dirs: &[std::path::PathBuf],
    objects: &[String],
    scene_path: &std::path::Path,
    set: &TrajectorySet,
) -> Result<Rendered, RenderError> {
    if akr_dirs.len() != objects.len() || set.steps.len() != objects.len() {
        return Err(failed(
            "sequence",
            &format!("{} AKRs, {} objects and {} step layouts", akr_dirs.len(), objects.len(), set.steps.len()),
        ));
    }
    let scene = Scene::load(scene_path).map_err(|e| failed(&scene_path.display().to_string(), &e))?;
    let mut records = Vec::new();
    let mut models: Vec<std::collections::BTreeMap<usize, Model>> = Vec::new();
    for (k, dir) in akr_dirs.iter().enumerate() {
        records.push(load_record(dir).map_err(RenderError::Input)?);
        // The grasps the step holds, or its first AKR to draw with when nothing was planned.
        let mut used: Vec<usize> = grasps_of_step(&set.trajectories, k).collect();
        if used.is_empty() {
            used.push(0);
        }
        models.push(load_models(dir, used).map_err(|e| failed("akr", &e))?);
    }
    let steps: Vec<(&std::collections::BTreeMap<usize, Model>, &str)> =
        models.iter().zip(objects).map(|(m, o)| (m, o.as_str())).collect();
    let links = sequence_links(&steps).map_err(|e| failed("akr", &e))?;
    let rig_links = links
        .iter()
        .map(|l| {
            let m = steps[l.step].0.values().next().expect("a model per step");
            let link = &m.links[l.link];
            let kind = if l.name.contains('/') { "object" } else { "robot" };
            Ok(RigLink {
                name: l.name.clone(),
                mesh: merge(&link.name, &link.visuals).map_err(|e| failed("akr", &e))?,
                kind,
            })
        })
        .collect::<Result<Vec<_>, RenderError>>()?;
    let (geometry, segments) = rig_geometry(&rig_links, &scene, objects);
    let first = steps[0].0.values().next().expect("a model per step");
    let base_link = base_link(first, &records[0]).map_err(|e| failed("akr", &e))?;
    let names: Vec<String> = links.iter().map(|l| l.name.clone()).collect();
    let rig = Rig { names: &names, base_link: &base_link, tcp_link: &records[0].tcp_link, geometry, segments };
    let poses = |k: usize| {
        episode_poses(&steps, &set.steps, &set.trajectories[k]).map(|(_, p)| p).map_err(|e| failed("akr", &e))
    };
    let lengths: Vec<usize> = set.trajectories.iter().map(|t| t.positions.len()).collect();
    render_rig(gpu, shots, seed, rig, &lengths, &poses, set.dt_s)
}

/// The link the virtual base's last joint moves (where `base` cameras mount).
fn base_link(model: &Model, record: &AkrRecord) -> Result<String, KinematicsError> {
    let j = model.joint(&record.joints[record.base.saturating_sub(1)])?;
    Ok(model.links[model.joints[j].child].name.clone())
}

/// What [`render_rig`] draws: the frames' names (cameras mount on them by name), the links that
/// `base` and `tcp` cameras use, and the geometry with its segments.
pub(crate) struct Rig<'a> {
    pub(crate) names: &'a [String],
    pub(crate) base_link: &'a str,
    pub(crate) tcp_link: &'a str,
    pub(crate) geometry: Geometry,
    pub(crate) segments: Vec<Segment>,
}

/// Renders trajectories of `rig` (`lengths[k]` samples each; `poses(k)`: per sample every
/// frame's world pose) every `shots.stride`-th sample and the last, from every camera.
pub(crate) fn render_rig(
    gpu: &Gpu,
    shots: &Shots<'_>,
    seed: u64,
    rig: Rig<'_>,
    lengths: &[usize],
    poses: &dyn Fn(usize) -> Result<Vec<Vec<Isometry3<f64>>>, RenderError>,
    dt_s: f64,
) -> Result<Rendered, RenderError> {
    let link = |l: &str| rig.names.iter().position(|n| n == l);
    let mut cameras = Vec::new();
    for c in shots.cameras {
        let w = c.width.unwrap_or(shots.width);
        let h = c.height.unwrap_or(shots.height);
        let mut intr = Intrinsics::from_fov(w, h, c.fov_y_rad);
        intr.fx = c.fx.unwrap_or(intr.fx);
        intr.fy = c.fy.unwrap_or(if c.fx.is_some() && c.fy.is_none() { intr.fx } else { intr.fy });
        intr.cx = c.cx.unwrap_or(intr.cx);
        intr.cy = c.cy.unwrap_or(intr.cy);
        let link = match c.link.as_str() {
            "world" => "world".to_string(),
            "base" => rig.base_link.to_string(),
            "tcp" => rig.tcp_link.to_string(),
            l => {
                link(l).ok_or_else(|| {
                    RenderError::Camera(format!(
                        "cameras.{}.link: `{l}` is not a link of the AKR (nor world, base, tcp)",
                        c.name
                    ))
                })?;
                l.to_string()
            }
        };
        let mount = crate::model::kinematics::pose_from_xyz_rpy(c.xyz, c.rpy) * body_to_optical();
        cameras.push(CameraRecord {
            name: c.name.clone(),
            link,
            mount: crate::base::pose::pose7(&mount),
            intrinsics: intr,
        });
    }
    // One renderer per camera.
    let mut renderers: Vec<Renderer> = Vec::new();
    if !lengths.is_empty() {
        for c in &cameras {
            renderers.push(Renderer::new(gpu, &rig.geometry, c.intrinsics)?);
        }
    }
    let n = shots.points as usize;
    let stride = shots.stride.max(1) as usize;
    // Images are drawn one at a time (the device is one); their encoding and point clouds, the
    // larger share on a CPU, run in parallel over chunks of frames, in order.
    let mut rows = RenderRows { n, ..RenderRows::default() };
    let mut pending: Vec<(usize, usize, usize, Isometry3<f64>, Frame)> = Vec::new();
    let drain = |pending: &mut Vec<(usize, usize, usize, Isometry3<f64>, Frame)>, rows: &mut RenderRows| {
        use rayon::prelude::*;
        let done: Vec<Encoded> = pending
            .par_iter()
            .map(|(k, t, ci, cam, f)| {
                let c = &cameras[*ci];
                let cloud = back_project(f, &c.intrinsics, cam, shots.crop_m.as_ref());
                let pick = farthest_points(
                    &cloud,
                    n,
                    n * CANDIDATES_PER_POINT,
                    Rng::derive(seed, ((*k as u64) << 32) ^ ((*t as u64) << 8) ^ *ci as u64).0,
                );
                Encoded {
                    rgb: rgb_png(f),
                    depth: depth_png(f),
                    seg: segment_png(f),
                    points: pick.iter().map(|&i| cloud[i]).collect(),
                }
            })
            .collect();
        for ((k, t, ci, cam, _), e) in pending.drain(..).zip(done) {
            rows.push(k, t, t as f64 * dt_s, &cameras[ci].name, &cam, e);
        }
    };
    let camera_links: Vec<Option<usize>> = cameras
        .iter()
        .map(|c| {
            if c.link == "world" {
                Ok(None)
            } else {
                link(&c.link).map(Some).ok_or_else(|| failed("akr", &format!("no link named `{}`", c.link)))
            }
        })
        .collect::<Result<_, _>>()?;
    let sizes: Vec<(String, u32, u32)> =
        cameras.iter().map(|c| (c.name.clone(), c.intrinsics.width, c.intrinsics.height)).collect();
    let mut clips = shots.video.map(|v| Clips::new(&sizes, 1.0 / dt_s, v));
    for (k, &len) in lengths.iter().enumerate() {
        if let Some(c) = clips.as_mut() {
            c.start(len)?;
        }
        let Some(last) = len.checked_sub(1) else {
            clips.as_mut().map(Clips::end);
            continue;
        };
        let all = poses(k)?;
        let shot = |t: usize| t.is_multiple_of(stride) || t == last;
        let steps: Vec<usize> = (0..len).filter(|&t| clips.is_some() || shot(t)).collect();
        for t in steps {
            let mut poses = all[t].clone();
            poses.push(Isometry3::identity());
            for (ci, _) in cameras.iter().enumerate() {
                let link_pose = camera_links[ci].map(|l| poses[l]).unwrap_or_else(Isometry3::identity);
                let cam = link_pose * crate::base::pose::iso_of(&cameras[ci].mount);
                let f = if shot(t) {
                    renderers[ci].render(&poses, &cam)?
                } else {
                    renderers[ci].render_rgb(&poses, &cam)?
                };
                if let Some(c) = clips.as_mut() {
                    c.frame(k, t, ci, &f.rgb)?;
                }
                if shot(t) {
                    pending.push((k, t, ci, cam, f));
                }
            }
            if pending.len() >= FRAMES_PER_CHUNK {
                drain(&mut pending, &mut rows);
            }
        }
        clips.as_mut().map(Clips::end);
    }
    drain(&mut pending, &mut rows);
    let frames = rows.trajectory.len() as u64;
    let (video, video_record) = match clips.map(Clips::finish) {
        Some((b, r)) => (Some(b), Some(r)),
        None => (None, None),
    };
    let record = RenderRecord {
        adapter: gpu.adapter.clone(),
        stride: shots.stride,
        points: shots.points,
        cameras,
        segments: rig.segments,
        frames,
        video: video_record,
    };
    Ok(Rendered { rows: rows.batch(), video, record })
}

/// Frames drawn before their encoding runs (in parallel); bounds memory at about 1 MB each.
const FRAMES_PER_CHUNK: usize = 64;

/// One frame's PNGs and sampled points.
struct Encoded {
    rgb: Vec<u8>,
    depth: Vec<u8>,
    seg: Vec<u8>,
    points: Vec<Point>,
}

/// Columns of `render.parquet` as they fill.
#[derive(Default)]
struct RenderRows {
    /// Points per cloud.
    n: usize,
    trajectory: Vec<i32>,
    frame: Vec<i64>,
    ts: Vec<f64>,
    camera: Vec<String>,
    pose: Vec<f64>,
    rgb: Vec<Vec<u8>>,
    depth: Vec<Vec<u8>>,
    seg: Vec<Vec<u8>>,
    points: Vec<f32>,
    points_cam: Vec<f32>,
    points_rgb: Vec<u8>,
    points_seg: Vec<i32>,
    valid: Vec<i32>,
}

impl RenderRows {
    fn push(&mut self, k: usize, t: usize, ts: f64, camera: &str, cam: &Isometry3<f64>, e: Encoded) {
        let n = self.n;
        self.trajectory.push(k as i32);
        self.frame.push(t as i64);
        self.ts.push(ts);
        self.camera.push(camera.to_string());
        self.pose.extend_from_slice(&crate::base::pose::pose7(cam));
        self.rgb.push(e.rgb);
        self.depth.push(e.depth);
        self.seg.push(e.seg);
        self.valid.push(e.points.len() as i32);
        for j in 0..n {
            match e.points.get(j).or_else(|| (!e.points.is_empty()).then(|| &e.points[j % e.points.len()])) {
                Some(p) => {
                    self.points.extend_from_slice(&p.world);
                    self.points_cam.extend_from_slice(&p.camera);
                    self.points_rgb.extend_from_slice(&p.rgb);
                    self.points_seg.push(p.segment as i32);
                }
                None => {
                    self.points.extend_from_slice(&[0.0; 3]);
                    self.points_cam.extend_from_slice(&[0.0; 3]);
                    self.points_rgb.extend_from_slice(&[0; 3]);
                    self.points_seg.push(0);
                }
            }
        }
    }

    fn batch(self) -> RecordBatch {
        let n = self.n;
        use arrow_array::{
            Array, ArrayRef, BinaryArray, FixedSizeListArray, Float32Array, Int32Array, StringArray, UInt8Array,
        };
        use arrow_schema::{DataType, Field};
        use std::sync::Arc;
        let nested = |inner: ArrayRef, dt: DataType| -> ArrayRef {
            let item = Arc::new(Field::new("item", dt, false));
            let triples = FixedSizeListArray::new(item, 3, inner, None);
            let outer = Arc::new(Field::new("item", triples.data_type().clone(), false));
            Arc::new(FixedSizeListArray::new(outer, n as i32, Arc::new(triples), None))
        };
        let bin = |v: Vec<Vec<u8>>| Arc::new(BinaryArray::from_iter_values(v)) as ArrayRef;
        let seg_item = Arc::new(Field::new("item", DataType::Int32, false));
        batch(vec![
            ("trajectory", Arc::new(Int32Array::from(self.trajectory))),
            ("frame_index", Arc::new(arrow_array::Int64Array::from(self.frame))),
            ("camera", Arc::new(StringArray::from(self.camera))),
            ("timestamp_s", Arc::new(arrow_array::Float64Array::from(self.ts))),
            ("camera_pose", fixed_f64(self.pose, 7)),
            ("rgb_png", bin(self.rgb)),
            ("depth_png", bin(self.depth)),
            ("segmentation_png", bin(self.seg)),
            ("points", nested(Arc::new(Float32Array::from(self.points)), DataType::Float32)),
            ("points_camera", nested(Arc::new(Float32Array::from(self.points_cam)), DataType::Float32)),
            ("points_rgb", nested(Arc::new(UInt8Array::from(self.points_rgb)), DataType::UInt8)),
            (
                "points_segment",
                Arc::new(FixedSizeListArray::new(
                    seg_item,
                    n as i32,
                    Arc::new(Int32Array::from(self.points_seg)),
                    None,
                )),
            ),
            ("points_valid", Arc::new(Int32Array::from(self.valid))),
        ])
    }
}
