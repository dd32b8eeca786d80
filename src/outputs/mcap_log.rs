//! MCAP visual logs of a dataset, with Foxglove's protobuf schemas, so the robot, the object and
//! the scene move in Foxglove (or any MCAP reader) with no ROS install.
//!
//! One file per (robot, object, scene), `mcap/<robot>_<object>_<scene>.mcap`, its episodes one
//! after another in log time (each starts [`EPISODE_GAP_S`] after the previous one ends), so
//! the meshes are stored once per scene. Channels:
//! - `/scene` (`foxglove.SceneUpdate`), once at the start: the scene's solids in `world` and one
//!   entity per AKR link with geometry, an embedded binary STL locked to the link's frame;
//! - `/tf` (`foxglove.FrameTransforms`): parent link to child link per joint, as a tree rooted
//!   at `world`; fixed joints (the grasp among them) at each episode's start, moving joints at
//!   every sample;
//! - `/joint_states` (`foxglove.JointStates`), every sample: the AKR state by joint name;
//! - per camera, at its rendered samples: `/camera/<name>/image` (`foxglove.CompressedImage`,
//!   PNG), `/camera/<name>/depth` (`foxglove.RawImage`, `16UC1`: millimetres, 0 = no hit),
//!   `/camera/<name>/calibration` (`foxglove.CameraCalibration`: the pinhole intrinsics, so
//!   images project into the 3D view), `/camera/<name>/points` (`foxglove.PointCloud`, world
//!   frame, xyz float32 + rgba), and the camera's optical frame `camera/<name>` on `/tf`.
//!
//! The file's `automoma.episodes` metadata record maps each episode (and its task) to its
//! log-time range.
//! Schemas are protobuf `FileDescriptorSet`s holding the fields automoma writes of Foxglove's
//! messages (same names, numbers and types, so Foxglove's own decoders read them).
//!
//! A sequence's file (its objects joined by `_`: `summit_franka_sektion_can_<scene>.mcap`) draws every link of its
//! episodes (the robot's and each step's object's, named `<object>/<link>`) and publishes each
//! link's world pose at every sample on `/tf` (each step's AKR poses its own object), and the
//! sequence state on `/joint_states`.
//!
//! Invariants: log time is nanoseconds from [`LOG_EPOCH_NS`] (2026-01-01T00:00:00Z), where the
//! file's first episode starts; messages are written in time order, single-threaded
//! compression, so files are byte-identical run to run.

use crate::model::kinematics::Model;
use crate::outputs::episodes::{Collected, Episode, TaskData, by_step, sequence_poses};
use crate::outputs::foxglove::{
    CameraCalibration, Color, CompressedImage, FrameTransform, FrameTransforms, JointState, JointStates,
    ModelPrimitive, PackedElementField, PointCloud, Pose, Quaternion, RawImage, SceneEntity, SceneUpdate, Timestamp,
    Vector3, descriptors,
};
use crate::outputs::parquet::{DatasetError, FileEntry};
use prost::Message;
use std::collections::BTreeMap;
use std::path::Path;

/// The fixed frame everything hangs from (the AKR's root sits on it).
pub(crate) const WORLD: &str = "world";

/// Pause between consecutive episodes of one file, seconds.
pub(crate) const EPISODE_GAP_S: f64 = 1.0;

/// Where every file's log time starts: 2026-01-01T00:00:00Z, in nanoseconds since the Unix epoch.
/// A fixed instant (not the clock) so files stay byte-identical; viewers show real dates, not
/// 1970.
pub(crate) const LOG_EPOCH_NS: u64 = 1_767_225_600 * 1_000_000_000;

/// The timestamp of `ns` nanoseconds into a file (from [`LOG_EPOCH_NS`]).
fn stamp(ns: u64) -> Option<Timestamp> {
    let t = LOG_EPOCH_NS + ns;
    Some(Timestamp { seconds: (t / 1_000_000_000) as i64, nanos: (t % 1_000_000_000) as i32 })
}

fn v3(v: &nalgebra::Vector3<f64>) -> Option<Vector3> {
    Some(Vector3 { x: v.x, y: v.y, z: v.z })
}

fn quat(q: &nalgebra::UnitQuaternion<f64>) -> Option<Quaternion> {
    let q = q.quaternion();
    Some(Quaternion { x: q.i, y: q.j, z: q.k, w: q.w })
}

fn model_entity(id: String, frame: &str, mesh: &crate::model::mesh::TriMesh, ns: u64, locked: bool) -> SceneEntity {
    let c = mesh.materials.first().copied().unwrap_or(crate::model::mesh::DEFAULT_RGBA);
    SceneEntity {
        timestamp: stamp(ns),
        frame_id: frame.into(),
        id,
        frame_locked: locked,
        models: vec![ModelPrimitive {
            pose: Some(Pose {
                position: Some(Vector3::default()),
                orientation: Some(Quaternion { w: 1.0, ..Default::default() }),
            }),
            scale: Some(Vector3 { x: 1.0, y: 1.0, z: 1.0 }),
            color: Some(Color { r: c[0] as f64, g: c[1] as f64, b: c[2] as f64, a: c[3] as f64 }),
            override_color: true,
            media_type: "model/stl".into(),
            data: mesh.to_stl(),
        }],
    }
}

/// The entities of one task: the scene's solids and the AKR's link meshes (visual geometry;
/// links with none, like collision-only hulls, are not drawn).
fn scene_update(scene: &Path, object: &str, model: &Model, ns: u64) -> Result<SceneUpdate, DatasetError> {
    scene_entities(scene, &[object.to_string()], model.links.iter().map(|l| (l.name.as_str(), l)), ns)
}

/// The scene's solids but the placed objects in `except`, then each link with visual geometry
/// as an entity on the frame `name` (its name in the file).
fn scene_entities<'a>(
    scene: &Path,
    except: &[String],
    links: impl Iterator<Item = (&'a str, &'a crate::model::kinematics::Link)>,
    ns: u64,
) -> Result<SceneUpdate, DatasetError> {
    let input =
        |e: &dyn std::fmt::Display| DatasetError::Input { what: scene.display().to_string(), message: e.to_string() };
    let s = crate::world::scene::Scene::load(scene).map_err(|e| input(&e))?;
    let mut entities: Vec<SceneEntity> = s
        .solids_except_all(except)
        .map(|solid| model_entity(format!("scene/{}", solid.name), WORLD, &solid.mesh, ns, false))
        .collect();
    for (name, l) in links {
        if let Some(m) = crate::model::object::merge(&l.name, &l.visuals).map_err(|e| input(&e))?
            && !m.is_empty()
        {
            entities.push(model_entity(format!("link/{name}"), name, &m, ns, true));
        }
    }
    Ok(SceneUpdate { entities })
}

/// A sequence's `/scene`: the scene's solids but the sequence's objects, and every link of its
/// episodes (the robot's, then each step's object's, named `<object>/<link>`) on its own frame.
fn sequence_scene_update(t: &TaskData, ns: u64) -> Result<SceneUpdate, DatasetError> {
    let input = |e: &dyn std::fmt::Display| DatasetError::Input {
        what: t.scene_path.display().to_string(),
        message: e.to_string(),
    };
    let steps = by_step(&t.steps, &t.param.steps);
    let links = crate::model::poses::sequence_links(&steps).map_err(|e| input(&e))?;
    let objects: Vec<String> = t.param.steps.iter().map(|p| p.object.to_string()).collect();
    // Every step in `links` has a model (sequence_links checked it).
    let model = |l: &crate::model::poses::SequenceLink| steps[l.step].0.values().next().expect("a model per step");
    scene_entities(&t.scene_path, &objects, links.iter().map(|l| (l.name.as_str(), &model(l).links[l.link])), ns)
}

/// The camera's frame transform and its image, depth, point-cloud and calibration messages for
/// row `row` of a render batch.
fn camera_messages(
    b: &arrow_array::RecordBatch,
    row: usize,
    frame_id: &str,
    intr: &crate::outputs::render::Intrinsics,
    ns: u64,
) -> Result<(FrameTransform, [Vec<u8>; 4]), String> {
    use arrow_array::{Array, BinaryArray, FixedSizeListArray, Float32Array, Float64Array, UInt8Array};
    let col = |n: &str| b.column_by_name(n).ok_or_else(|| format!("render rows have no `{n}`"));
    let bin = |n: &str| -> Result<Vec<u8>, String> {
        Ok(col(n)?.as_any().downcast_ref::<BinaryArray>().ok_or("binary")?.value(row).to_vec())
    };
    let fsl = |n: &str| -> Result<FixedSizeListArray, String> {
        col(n)?
            .as_any()
            .downcast_ref::<FixedSizeListArray>()
            .cloned()
            .ok_or_else(|| format!("`{n}` is not a fixed-size list"))
    };
    let pose = fsl("camera_pose")?.value(row);
    let p = pose.as_any().downcast_ref::<Float64Array>().ok_or("camera_pose")?.values().to_vec();
    let tf = FrameTransform {
        timestamp: stamp(ns),
        parent_frame_id: WORLD.into(),
        child_frame_id: frame_id.into(),
        translation: Some(Vector3 { x: p[0], y: p[1], z: p[2] }),
        rotation: Some(Quaternion { w: p[3], x: p[4], y: p[5], z: p[6] }),
    };
    let image = CompressedImage {
        timestamp: stamp(ns),
        data: bin("rgb_png")?,
        format: "png".into(),
        frame_id: frame_id.into(),
    };
    // Depth as Foxglove shows it: raw 16-bit millimetres, little-endian (`16UC1`).
    let (width, height, data) = depth_raw(&bin("depth_png")?)?;
    let depth = RawImage {
        timestamp: stamp(ns),
        width,
        height,
        encoding: "16UC1".into(),
        step: 2 * width,
        data,
        frame_id: frame_id.into(),
    };
    let (fx, fy, cx, cy) = (intr.fx, intr.fy, intr.cx, intr.cy);
    let calibration = CameraCalibration {
        timestamp: stamp(ns),
        width: intr.width,
        height: intr.height,
        // A pinhole without distortion.
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: vec![fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        frame_id: frame_id.into(),
    };
    let flat = |n: &str| -> Result<arrow_array::ArrayRef, String> {
        Ok(fsl(n)?.value(row).as_any().downcast_ref::<FixedSizeListArray>().ok_or("nested")?.values().clone())
    };
    let xyz = flat("points")?;
    let xyz = xyz.as_any().downcast_ref::<Float32Array>().ok_or("points")?;
    let rgb = flat("points_rgb")?;
    let rgb = rgb.as_any().downcast_ref::<UInt8Array>().ok_or("points_rgb")?;
    let mut data = Vec::with_capacity(xyz.len() / 3 * 16);
    for k in 0..xyz.len() / 3 {
        for a in 0..3 {
            data.extend_from_slice(&xyz.value(3 * k + a).to_le_bytes());
        }
        data.extend_from_slice(&[rgb.value(3 * k), rgb.value(3 * k + 1), rgb.value(3 * k + 2), 255]);
    }
    let field = |name: &str, offset: u32, t: i32| PackedElementField { name: name.into(), offset, r#type: t };
    let cloud = PointCloud {
        timestamp: stamp(ns),
        frame_id: WORLD.into(),
        pose: Some(Pose {
            position: Some(Vector3::default()),
            orientation: Some(Quaternion { w: 1.0, ..Default::default() }),
        }),
        point_stride: 16,
        fields: vec![
            field("x", 0, 7),
            field("y", 4, 7),
            field("z", 8, 7),
            field("red", 12, 1),
            field("green", 13, 1),
            field("blue", 14, 1),
            field("alpha", 15, 1),
        ],
        data,
    };
    Ok((tf, [image.encode_to_vec(), depth.encode_to_vec(), cloud.encode_to_vec(), calibration.encode_to_vec()]))
}

/// A 16-bit grey PNG's size and pixels as little-endian bytes.
fn depth_raw(png_bytes: &[u8]) -> Result<(u32, u32, Vec<u8>), String> {
    let mut d =
        png::Decoder::new(std::io::Cursor::new(png_bytes)).read_info().map_err(|e| format!("depth PNG: {e}"))?;
    if d.output_color_type() != (png::ColorType::Grayscale, png::BitDepth::Sixteen) {
        return Err(format!("depth PNG: {:?}, expected 16-bit grey", d.output_color_type()));
    }
    let mut buf = vec![0; d.output_buffer_size().ok_or("depth PNG: too large")?];
    let info = d.next_frame(&mut buf).map_err(|e| format!("depth PNG: {e}"))?;
    // PNG stores 16-bit samples big-endian.
    let le = buf[..info.buffer_size()].chunks_exact(2).flat_map(|b| [b[1], b[0]]).collect();
    Ok((info.width, info.height, le))
}

/// A task's rendered images by (trajectory, step): camera, batch and row in its render rows.
type Shots = BTreeMap<(i32, i64), Vec<(String, usize, usize)>>;

/// A file name from name parts (characters other than letters, digits, `-` and `.` become `_`).
pub(crate) fn file_name(parts: &[&str]) -> String {
    let clean: String =
        parts.join("_").chars().map(|c| if c.is_ascii_alphanumeric() || "-.".contains(c) { c } else { '_' }).collect();
    format!("{clean}.mcap")
}

/// Writes one MCAP file per (robot, object, scene) that has episodes, its episodes in dataset
/// order; returns the files relative to the dataset root.
/// One MCAP file being written: its channels' message sequence numbers and the message count.
struct Log<W: std::io::Write + std::io::Seek> {
    w: mcap::Writer<W>,
    path: std::path::PathBuf,
    schema: Vec<u8>,
    seq: BTreeMap<u16, u32>,
    count: u64,
}

impl<W: std::io::Write + std::io::Seek> Log<W> {
    fn error(&self, e: &dyn std::fmt::Display) -> DatasetError {
        DatasetError::Input { what: self.path.display().to_string(), message: e.to_string() }
    }

    /// A channel on `topic` of protobuf messages of `schema_name` (a Foxglove schema).
    fn channel(&mut self, topic: &str, schema_name: &str) -> Result<u16, DatasetError> {
        let s = self.w.add_schema(schema_name, "protobuf", &self.schema).map_err(|e| self.error(&e))?;
        self.w.add_channel(s, topic, "protobuf", &BTreeMap::new()).map_err(|e| self.error(&e))
    }

    /// Message `data` on channel `ch` at `ns`.
    fn put(&mut self, ch: u16, ns: u64, data: Vec<u8>) -> Result<(), DatasetError> {
        let sq = self.seq.entry(ch).or_insert(0);
        let t = LOG_EPOCH_NS + ns;
        let header = mcap::records::MessageHeader { channel_id: ch, sequence: *sq, log_time: t, publish_time: t };
        *sq += 1;
        self.count += 1;
        self.w
            .write_to_known_channel(&header, &data)
            .map_err(|e| DatasetError::Input { what: self.path.display().to_string(), message: e.to_string() })
    }
}

/// The channels every file has, and each camera's.
struct Channels {
    scene: u16,
    tf: u16,
    joint_states: u16,
    /// Per camera: image, depth, points, calibration.
    cameras: BTreeMap<String, [u16; 4]>,
}

/// The MCAP files of a dataset being written, a window of tasks at a time: one per (robot,
/// object, scene) with episodes, opened at its first episode and closed after its last task.
pub(crate) struct Writer {
    dir: std::path::PathBuf,
    schema: Vec<u8>,
    /// Per task (in pipeline order), its file's key: an index into `keys`.
    key_of: Vec<usize>,
    /// The (robot, object, scene) keys in first-seen order, and each one's last task.
    keys: Vec<([String; 3], usize)>,
    tasks_seen: usize,
    open: BTreeMap<usize, File>,
    done: Vec<(usize, FileEntry)>,
}

/// A file being written.
struct File {
    log: Log<std::io::BufWriter<std::fs::File>>,
    ch: Channels,
    name: String,
    /// `<robot>/<object>/<scene>`.
    of: String,
    /// Each episode's log-time range so far, and where the next one starts.
    ranges: Vec<serde_json::Value>,
    offset_s: f64,
}

impl Writer {
    /// The files of the tasks `params` (every task, in order) into `dir`.
    pub(crate) fn new(dir: &Path, params: &[crate::outputs::episodes::TaskParam<'_>]) -> Writer {
        let mut keys: Vec<([String; 3], usize)> = Vec::new();
        let mut key_of = Vec::with_capacity(params.len());
        for (ti, p) in params.iter().enumerate() {
            let k = [p.robot.to_string(), p.object.to_string(), p.scene.to_string()];
            let at = keys.iter().position(|(x, _)| *x == k).unwrap_or_else(|| {
                keys.push((k, ti));
                keys.len() - 1
            });
            keys[at].1 = ti;
            key_of.push(at);
        }
        Writer {
            dir: dir.into(),
            schema: descriptors().encode_to_vec(),
            key_of,
            keys,
            tasks_seen: 0,
            open: BTreeMap::new(),
            done: Vec::new(),
        }
    }

    /// Writes the window's episodes; closes the files whose last task it holds.
    pub(crate) fn add(&mut self, c: &Collected) -> Result<(), DatasetError> {
        for (ti, t) in c.tasks.iter().enumerate() {
            let task = self.tasks_seen + ti;
            let key = *self.key_of.get(task).ok_or_else(|| DatasetError::Input {
                what: t.param.id.to_string(),
                message: "a task the MCAP writer was not told of".into(),
            })?;
            let eps: Vec<&Episode> = c.episodes.iter().filter(|e| e.task == ti).collect();
            if let Some(&first) = eps.first() {
                if !self.open.contains_key(&key) {
                    let f = self.create(key, c, first)?;
                    self.open.insert(key, f);
                }
                let f = self.open.get_mut(&key).expect("opened above");
                f.add_task(c, t, &eps)?;
            }
            if self.keys[key].1 == task
                && let Some(f) = self.open.remove(&key)
            {
                self.done.push((key, f.close()?));
            }
        }
        self.tasks_seen += c.tasks.len();
        Ok(())
    }

    /// Key `key`'s file, with its channels and the scene at its first episode `first`.
    fn create(&self, key: usize, c: &Collected, first: &Episode) -> Result<File, DatasetError> {
        let [robot, object, scene] = &self.keys[key].0;
        let name = file_name(&[robot, object, scene]);
        let path = self.dir.join(&name);
        std::fs::create_dir_all(&self.dir).map_err(|e| DatasetError::Io { path: self.dir.clone(), source: e })?;
        let file = std::fs::File::create(&path).map_err(|e| DatasetError::Io { path: path.clone(), source: e })?;
        let opts = mcap::WriteOptions::new().library("automoma").compression_threads(0);
        let w = opts
            .create(std::io::BufWriter::new(file))
            .map_err(|e| DatasetError::Input { what: path.display().to_string(), message: e.to_string() })?;
        let mut log = Log { w, path, schema: self.schema.clone(), seq: BTreeMap::new(), count: 0 };
        let (scene_ch, tf_ch, js_ch) = (
            log.channel("/scene", "foxglove.SceneUpdate")?,
            log.channel("/tf", "foxglove.FrameTransforms")?,
            log.channel("/joint_states", "foxglove.JointStates")?,
        );
        let ch = Channels { scene: scene_ch, tf: tf_ch, joint_states: js_ch, cameras: BTreeMap::new() };
        let of = format!("{robot}/{object}/{scene}");
        let mut f = File { log, ch, name, of, ranges: Vec::new(), offset_s: 0.0 };
        let t0 = &c.tasks[first.task];
        f.add_cameras(t0)?;
        let update = if t0.steps.is_empty() {
            scene_update(&t0.scene_path, &t0.param.object, &t0.models[&c.trajectory(first).grasp], 0)?
        } else {
            sequence_scene_update(t0, 0)?
        };
        f.log.put(f.ch.scene, 0, update.encode_to_vec())?;
        Ok(f)
    }

    /// Closes what is open; returns the files written, relative to the dataset root, in the
    /// order of their keys' first tasks.
    pub(crate) fn finish(mut self) -> Result<Vec<FileEntry>, DatasetError> {
        for (key, f) in std::mem::take(&mut self.open) {
            self.done.push((key, f.close()?));
        }
        self.done.sort_by_key(|(k, _)| *k);
        Ok(self.done.into_iter().map(|(_, f)| f).collect())
    }
}

impl File {
    /// Channels for the cameras of task `t`'s renders that the file lacks.
    fn add_cameras(&mut self, t: &TaskData) -> Result<(), DatasetError> {
        let Some(r) = &t.render else { return Ok(()) };
        for cam in &r.record.cameras {
            if !self.ch.cameras.contains_key(&cam.name) {
                let ids = [
                    self.log.channel(&format!("/camera/{}/image", cam.name), "foxglove.CompressedImage")?,
                    self.log.channel(&format!("/camera/{}/depth", cam.name), "foxglove.RawImage")?,
                    self.log.channel(&format!("/camera/{}/points", cam.name), "foxglove.PointCloud")?,
                    self.log.channel(&format!("/camera/{}/calibration", cam.name), "foxglove.CameraCalibration")?,
                ];
                self.ch.cameras.insert(cam.name.clone(), ids);
            }
        }
        Ok(())
    }

    /// Task `t`'s episodes `eps`, one after another.
    fn add_task(&mut self, c: &Collected, t: &TaskData, eps: &[&Episode]) -> Result<(), DatasetError> {
        self.add_cameras(t)?;
        let shots = t.render.as_ref().map(|r| {
            let mut m = Shots::new();
            for (tr, fr, cam, b, row) in r.index() {
                m.entry((tr, fr)).or_default().push((cam, b, row));
            }
            m
        });
        for e in eps {
            self.ranges.push(write_episode(&mut self.log, &self.ch, c, e, shots.as_ref(), self.offset_s)?);
            self.offset_s += (c.trajectory(e).positions.len() - 1) as f64 / c.fps + EPISODE_GAP_S;
        }
        Ok(())
    }

    /// Writes the episodes' metadata and the summary; returns the file's entry.
    fn close(mut self) -> Result<FileEntry, DatasetError> {
        let mut meta = BTreeMap::new();
        meta.insert("episodes".to_string(), serde_json::Value::Array(std::mem::take(&mut self.ranges)).to_string());
        let record = mcap::records::Metadata { name: "automoma.episodes".into(), metadata: meta };
        let done = self.log.w.write_metadata(&record).and_then(|_| self.log.w.finish());
        done.map_err(|e| self.log.error(&e))?;
        let (count, path) = (self.log.count, self.log.path.clone());
        drop(self.log);
        let bytes = std::fs::metadata(&path).map_err(|e| DatasetError::Io { path: path.clone(), source: e })?.len();
        Ok(FileEntry { path: format!("mcap/{}", self.name), rows: count, bytes, of: self.of })
    }
}

/// Episode `e`'s messages from `offset_s` on: its fixed joints once, per sample its moving
/// joints (a sequence: every link's world pose), joint states and camera shots. Returns the
/// episode's time range for the file's metadata.
fn write_episode<W: std::io::Write + std::io::Seek>(
    log: &mut Log<W>,
    ch: &Channels,
    c: &Collected,
    e: &Episode,
    shots: Option<&Shots>,
    offset_s: f64,
) -> Result<serde_json::Value, DatasetError> {
    let t = &c.tasks[e.task];
    let tr = c.trajectory(e);
    let start_ns = (offset_s * 1e9).round() as u64;
    let frame = |ns: u64, parent: &str, child: &str, p: &nalgebra::Isometry3<f64>| FrameTransform {
        timestamp: stamp(ns),
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: v3(&p.translation.vector),
        rotation: quat(&p.rotation),
    };
    // A sequence publishes every link's world pose (its steps' AKRs pose it); a task its
    // AKR's joint tree.
    let (sequence, model) = if t.steps.is_empty() {
        (None, Some(&t.models[&tr.grasp]))
    } else {
        (Some(sequence_poses(&t.steps, &t.param.steps, &t.set.steps, tr).map_err(|e| log.error(&e))?), None)
    };
    let names = if t.steps.is_empty() { &t.record.joints } else { &c.groups[e.group].joints };
    let mut switched = None;
    if let Some(model) = model {
        // Fixed joints (the grasp among them) once per episode, moving joints every sample.
        let mut fixed = vec![frame(start_ns, WORLD, &model.links[model.root].name, &nalgebra::Isometry3::identity())];
        for j in model.joints.iter().filter(|j| j.kind == crate::model::kinematics::JointKind::Fixed) {
            fixed.push(frame(start_ns, &model.links[j.parent].name, &model.links[j.child].name, &j.origin));
        }
        log.put(ch.tf, start_ns, FrameTransforms { transforms: fixed }.encode_to_vec())?;
        // Through a grasp switch the grasp joint changes (and while released it is
        // whatever keeps the object standing): it is published with every sample.
        if !tr.segments.is_empty() {
            let gj = model.joint(crate::model::akr::GRASP_JOINT).map_err(|e| log.error(&e))?;
            let poses = crate::model::poses::trajectory_poses(&t.models, &tr.grasp_per_sample(), &tr.positions)
                .map_err(|e| log.error(&e))?;
            switched = Some((gj, poses));
        }
    }
    for (k, x) in tr.positions.iter().enumerate() {
        let ns = ((offset_s + k as f64 / c.fps) * 1e9).round() as u64;
        let transforms: Vec<FrameTransform> = match (&sequence, model) {
            (Some((links, poses)), _) => {
                links.iter().zip(&poses[k]).map(|(l, p)| frame(ns, WORLD, &l.name, p)).collect()
            }
            (None, Some(model)) => {
                let mut v: Vec<FrameTransform> = model
                    .joints
                    .iter()
                    .enumerate()
                    .filter(|(_, j)| j.kind != crate::model::kinematics::JointKind::Fixed)
                    .map(|(ji, j)| {
                        frame(
                            ns,
                            &model.links[j.parent].name,
                            &model.links[j.child].name,
                            &(j.origin * j.motion(model.joint_value(ji, x))),
                        )
                    })
                    .collect();
                if let Some((gj, poses)) = &switched {
                    let j = &model.joints[*gj];
                    v.push(frame(
                        ns,
                        &model.links[j.parent].name,
                        &model.links[j.child].name,
                        &(poses[k][j.parent].inverse() * poses[k][j.child]),
                    ));
                }
                v
            }
            (None, None) => unreachable!("a task has its model"),
        };
        log.put(ch.tf, ns, FrameTransforms { transforms }.encode_to_vec())?;
        let joints = names.iter().zip(x).map(|(n, v)| JointState { name: n.clone(), position: *v }).collect();
        log.put(ch.joint_states, ns, JointStates { timestamp: stamp(ns), joints }.encode_to_vec())?;
        let at = shots.and_then(|m| m.get(&(e.trajectory as i32, k as i64)));
        for (cam, b, row) in at.into_iter().flatten() {
            let r = t.render.as_ref().expect("indexed renders exist");
            let ids = ch.cameras[cam];
            let frame_id = format!("camera/{cam}");
            let intr = r.record.cameras.iter().find(|c| &c.name == cam).map(|c| &c.intrinsics);
            let intr = intr.ok_or_else(|| log.error(&format!("render.json has no camera `{cam}`")))?;
            let (tf, msgs) = camera_messages(&r.rows[*b], *row, &frame_id, intr, ns).map_err(|e| log.error(&e))?;
            log.put(ch.tf, ns, FrameTransforms { transforms: vec![tf] }.encode_to_vec())?;
            for (id, data) in ids.iter().zip(msgs) {
                log.put(*id, ns, data)?;
            }
        }
    }
    let end_ns = ((offset_s + (tr.positions.len() - 1) as f64 / c.fps) * 1e9).round() as u64;
    Ok(
        serde_json::json!({ "episode_index": e.index, "task": t.param.instruction(), "start_ns": LOG_EPOCH_NS + start_ns, "end_ns": LOG_EPOCH_NS + end_ns }),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_decode_as_they_were_encoded() {
        let m = FrameTransforms {
            transforms: vec![FrameTransform {
                timestamp: stamp(1_500_000_000),
                parent_frame_id: "world".into(),
                child_frame_id: "a".into(),
                translation: Some(Vector3 { x: 1.0, y: 2.0, z: 3.0 }),
                rotation: Some(Quaternion { w: 1.0, ..Default::default() }),
            }],
        };
        let back = FrameTransforms::decode(m.encode_to_vec().as_slice()).unwrap();
        assert_eq!(back, m);
        // 1.5 s into the file is 1.5 s after 2026-01-01T00:00:00Z.
        assert_eq!(back.transforms[0].timestamp, Some(Timestamp { seconds: 1_767_225_601, nanos: 500_000_000 }));
        // The descriptor set names every message a channel uses.
        let set = descriptors();
        let names: Vec<String> = set.file[1].message_type.iter().map(|d| d.name.clone().unwrap()).collect();
        for n in ["FrameTransforms", "JointStates", "SceneUpdate", "RawImage", "CameraCalibration"] {
            assert!(names.iter().any(|x| x == n), "{n}");
        }
    }

    #[test]
    fn depth_goes_raw_little_endian_and_other_pngs_are_refused() {
        let (w, h) = (3u32, 2u32);
        let mm: Vec<u16> = vec![0, 1, 258, 1000, 65535, 7];
        let mut png16 = Vec::new();
        {
            let mut e = png::Encoder::new(&mut png16, w, h);
            e.set_color(png::ColorType::Grayscale);
            e.set_depth(png::BitDepth::Sixteen);
            let mut wr = e.write_header().unwrap();
            wr.write_image_data(&mm.iter().flat_map(|v| v.to_be_bytes()).collect::<Vec<_>>()).unwrap();
        }
        let (gw, gh, data) = depth_raw(&png16).unwrap();
        assert_eq!((gw, gh), (w, h));
        assert_eq!(data, mm.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<_>>());
        let mut png8 = Vec::new();
        {
            let mut e = png::Encoder::new(&mut png8, 1, 1);
            e.set_color(png::ColorType::Rgb);
            e.write_header().unwrap().write_image_data(&[1, 2, 3]).unwrap();
        }
        assert!(depth_raw(&png8).unwrap_err().contains("expected 16-bit grey"));
    }

    #[test]
    fn file_names_are_flat() {
        assert_eq!(
            file_name(&["summit_franka", "sektion", "kitchen/open 1"]),
            "summit_franka_sektion_kitchen_open_1.mcap"
        );
    }
}
