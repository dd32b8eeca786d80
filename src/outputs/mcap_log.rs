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
//! - per camera, at its rendered samples: `/camera/<name>/image` and `/camera/<name>/depth`
//!   (`foxglove.CompressedImage`, PNG; depth 16-bit millimetres), `/camera/<name>/points`
//!   (`foxglove.PointCloud`, world frame, xyz float32 + rgba), and the camera's optical frame
//!   `camera/<name>` on `/tf`.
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
//! Invariants: log time is nanoseconds from the file's first episode; messages are written in
//! time order, single-threaded compression, so files are byte-identical run to run.

use crate::model::kinematics::Model;
use crate::outputs::episodes::{Collected, Episode, TaskData, by_step, sequence_poses};
use crate::outputs::parquet::{DatasetError, FileEntry};
use prost::Message;
use prost_types::field_descriptor_proto::{Label, Type};
use prost_types::{DescriptorProto, FieldDescriptorProto, FileDescriptorProto, FileDescriptorSet};
use std::collections::BTreeMap;
use std::path::Path;

/// The fixed frame everything hangs from (the AKR's root sits on it).
pub(crate) const WORLD: &str = "world";

/// Pause between consecutive episodes of one file, seconds.
pub(crate) const EPISODE_GAP_S: f64 = 1.0;

// Foxglove messages (the fields written; numbering as in foxglove/schemas).

#[derive(Clone, PartialEq, Message)]
pub(crate) struct Timestamp {
    #[prost(int64, tag = "1")]
    pub(crate) seconds: i64,
    #[prost(int32, tag = "2")]
    pub(crate) nanos: i32,
}

#[derive(Clone, PartialEq, Message)]
pub(crate) struct Vector3 {
    #[prost(double, tag = "1")]
    pub(crate) x: f64,
    #[prost(double, tag = "2")]
    pub(crate) y: f64,
    #[prost(double, tag = "3")]
    pub(crate) z: f64,
}

#[derive(Clone, PartialEq, Message)]
pub(crate) struct Quaternion {
    #[prost(double, tag = "1")]
    pub(crate) x: f64,
    #[prost(double, tag = "2")]
    pub(crate) y: f64,
    #[prost(double, tag = "3")]
    pub(crate) z: f64,
    #[prost(double, tag = "4")]
    pub(crate) w: f64,
}

#[derive(Clone, PartialEq, Message)]
pub(crate) struct FrameTransform {
    #[prost(message, optional, tag = "1")]
    pub(crate) timestamp: Option<Timestamp>,
    #[prost(string, tag = "2")]
    pub(crate) parent_frame_id: String,
    #[prost(string, tag = "3")]
    pub(crate) child_frame_id: String,
    #[prost(message, optional, tag = "4")]
    pub(crate) translation: Option<Vector3>,
    #[prost(message, optional, tag = "5")]
    pub(crate) rotation: Option<Quaternion>,
}

#[derive(Clone, PartialEq, Message)]
pub(crate) struct FrameTransforms {
    #[prost(message, repeated, tag = "1")]
    pub(crate) transforms: Vec<FrameTransform>,
}

#[derive(Clone, PartialEq, Message)]
pub(crate) struct JointState {
    #[prost(string, tag = "1")]
    pub(crate) name: String,
    #[prost(double, tag = "2")]
    pub(crate) position: f64,
}

#[derive(Clone, PartialEq, Message)]
pub(crate) struct JointStates {
    #[prost(message, optional, tag = "1")]
    pub(crate) timestamp: Option<Timestamp>,
    #[prost(message, repeated, tag = "2")]
    pub(crate) joints: Vec<JointState>,
}

#[derive(Clone, PartialEq, Message)]
pub(crate) struct Color {
    #[prost(double, tag = "1")]
    pub(crate) r: f64,
    #[prost(double, tag = "2")]
    pub(crate) g: f64,
    #[prost(double, tag = "3")]
    pub(crate) b: f64,
    #[prost(double, tag = "4")]
    pub(crate) a: f64,
}

#[derive(Clone, PartialEq, Message)]
pub(crate) struct Pose {
    #[prost(message, optional, tag = "1")]
    pub(crate) position: Option<Vector3>,
    #[prost(message, optional, tag = "2")]
    pub(crate) orientation: Option<Quaternion>,
}

#[derive(Clone, PartialEq, Message)]
pub(crate) struct ModelPrimitive {
    #[prost(message, optional, tag = "1")]
    pub(crate) pose: Option<Pose>,
    #[prost(message, optional, tag = "2")]
    pub(crate) scale: Option<Vector3>,
    #[prost(message, optional, tag = "3")]
    pub(crate) color: Option<Color>,
    #[prost(bool, tag = "4")]
    pub(crate) override_color: bool,
    #[prost(string, tag = "6")]
    pub(crate) media_type: String,
    #[prost(bytes = "vec", tag = "7")]
    pub(crate) data: Vec<u8>,
}

#[derive(Clone, PartialEq, Message)]
pub(crate) struct SceneEntity {
    #[prost(message, optional, tag = "1")]
    pub(crate) timestamp: Option<Timestamp>,
    #[prost(string, tag = "2")]
    pub(crate) frame_id: String,
    #[prost(string, tag = "3")]
    pub(crate) id: String,
    #[prost(bool, tag = "5")]
    pub(crate) frame_locked: bool,
    #[prost(message, repeated, tag = "14")]
    pub(crate) models: Vec<ModelPrimitive>,
}

#[derive(Clone, PartialEq, Message)]
pub(crate) struct SceneUpdate {
    #[prost(message, repeated, tag = "2")]
    pub(crate) entities: Vec<SceneEntity>,
}

#[derive(Clone, PartialEq, Message)]
pub(crate) struct CompressedImage {
    #[prost(message, optional, tag = "1")]
    pub(crate) timestamp: Option<Timestamp>,
    #[prost(bytes = "vec", tag = "2")]
    pub(crate) data: Vec<u8>,
    #[prost(string, tag = "3")]
    pub(crate) format: String,
    #[prost(string, tag = "4")]
    pub(crate) frame_id: String,
}

#[derive(Clone, PartialEq, Message)]
pub(crate) struct PackedElementField {
    #[prost(string, tag = "1")]
    pub(crate) name: String,
    #[prost(fixed32, tag = "2")]
    pub(crate) offset: u32,
    /// foxglove.PackedElementField.NumericType: 1 UINT8, 7 FLOAT32.
    #[prost(int32, tag = "3")]
    pub r#type: i32,
}

#[derive(Clone, PartialEq, Message)]
pub(crate) struct PointCloud {
    #[prost(message, optional, tag = "1")]
    pub(crate) timestamp: Option<Timestamp>,
    #[prost(string, tag = "2")]
    pub(crate) frame_id: String,
    #[prost(message, optional, tag = "3")]
    pub(crate) pose: Option<Pose>,
    #[prost(fixed32, tag = "4")]
    pub(crate) point_stride: u32,
    #[prost(message, repeated, tag = "5")]
    pub(crate) fields: Vec<PackedElementField>,
    #[prost(bytes = "vec", tag = "6")]
    pub(crate) data: Vec<u8>,
}

// Their descriptors.

fn field(name: &str, number: i32, ty: Type, type_name: Option<&str>, repeated: bool) -> FieldDescriptorProto {
    FieldDescriptorProto {
        name: Some(name.into()),
        number: Some(number),
        label: Some(if repeated { Label::Repeated } else { Label::Optional } as i32),
        r#type: Some(ty as i32),
        type_name: type_name.map(str::to_string),
        json_name: Some(name.into()),
        ..Default::default()
    }
}

fn message(name: &str, fields: Vec<FieldDescriptorProto>) -> DescriptorProto {
    DescriptorProto { name: Some(name.into()), field: fields, ..Default::default() }
}

/// The descriptor set behind every schema of the file: `google/protobuf/timestamp.proto` and
/// one `foxglove` file with the messages above.
pub(crate) fn descriptors() -> FileDescriptorSet {
    use Type::*;
    let f = |n: &str, k: i32, t: Type| field(n, k, t, None, false);
    let m = |n: &str, k: i32, t: &str| field(n, k, Message, Some(t), false);
    let r = |n: &str, k: i32, t: &str| field(n, k, Message, Some(t), true);
    let ts = ".google.protobuf.Timestamp";
    let timestamp = FileDescriptorProto {
        name: Some("google/protobuf/timestamp.proto".into()),
        package: Some("google.protobuf".into()),
        message_type: vec![message("Timestamp", vec![f("seconds", 1, Int64), f("nanos", 2, Int32)])],
        syntax: Some("proto3".into()),
        ..Default::default()
    };
    let foxglove = FileDescriptorProto {
        name: Some("foxglove/automoma.proto".into()),
        package: Some("foxglove".into()),
        dependency: vec!["google/protobuf/timestamp.proto".into()],
        message_type: vec![
            message("Vector3", vec![f("x", 1, Double), f("y", 2, Double), f("z", 3, Double)]),
            message("Quaternion", vec![f("x", 1, Double), f("y", 2, Double), f("z", 3, Double), f("w", 4, Double)]),
            message(
                "FrameTransform",
                vec![
                    m("timestamp", 1, ts),
                    f("parent_frame_id", 2, String),
                    f("child_frame_id", 3, String),
                    m("translation", 4, ".foxglove.Vector3"),
                    m("rotation", 5, ".foxglove.Quaternion"),
                ],
            ),
            message("FrameTransforms", vec![r("transforms", 1, ".foxglove.FrameTransform")]),
            message("JointState", vec![f("name", 1, String), f("position", 2, Double)]),
            message("JointStates", vec![m("timestamp", 1, ts), r("joints", 2, ".foxglove.JointState")]),
            message("Color", vec![f("r", 1, Double), f("g", 2, Double), f("b", 3, Double), f("a", 4, Double)]),
            message("Pose", vec![m("position", 1, ".foxglove.Vector3"), m("orientation", 2, ".foxglove.Quaternion")]),
            message(
                "ModelPrimitive",
                vec![
                    m("pose", 1, ".foxglove.Pose"),
                    m("scale", 2, ".foxglove.Vector3"),
                    m("color", 3, ".foxglove.Color"),
                    f("override_color", 4, Bool),
                    f("media_type", 6, String),
                    f("data", 7, Bytes),
                ],
            ),
            message(
                "SceneEntity",
                vec![
                    m("timestamp", 1, ts),
                    f("frame_id", 2, String),
                    f("id", 3, String),
                    f("frame_locked", 5, Bool),
                    r("models", 14, ".foxglove.ModelPrimitive"),
                ],
            ),
            message("SceneUpdate", vec![r("entities", 2, ".foxglove.SceneEntity")]),
            message(
                "CompressedImage",
                vec![m("timestamp", 1, ts), f("data", 2, Bytes), f("format", 3, String), f("frame_id", 4, String)],
            ),
            DescriptorProto {
                name: Some("PackedElementField".into()),
                field: vec![
                    f("name", 1, String),
                    f("offset", 2, Fixed32),
                    field("type", 3, Enum, Some(".foxglove.PackedElementField.NumericType"), false),
                ],
                enum_type: vec![prost_types::EnumDescriptorProto {
                    name: Some("NumericType".into()),
                    value: ["UNKNOWN", "UINT8", "INT8", "UINT16", "INT16", "UINT32", "INT32", "FLOAT32", "FLOAT64"]
                        .iter()
                        .enumerate()
                        .map(|(k, n)| prost_types::EnumValueDescriptorProto {
                            name: Some(n.to_string()),
                            number: Some(k as i32),
                            options: None,
                        })
                        .collect(),
                    ..Default::default()
                }],
                ..Default::default()
            },
            message(
                "PointCloud",
                vec![
                    m("timestamp", 1, ts),
                    f("frame_id", 2, String),
                    m("pose", 3, ".foxglove.Pose"),
                    f("point_stride", 4, Fixed32),
                    r("fields", 5, ".foxglove.PackedElementField"),
                    f("data", 6, Bytes),
                ],
            ),
        ],
        syntax: Some("proto3".into()),
        ..Default::default()
    };
    FileDescriptorSet { file: vec![timestamp, foxglove] }
}

fn stamp(ns: u64) -> Option<Timestamp> {
    Some(Timestamp { seconds: (ns / 1_000_000_000) as i64, nanos: (ns % 1_000_000_000) as i32 })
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

/// The camera's frame transform and its image, depth and point-cloud messages for row `row` of
/// a render batch.
fn camera_messages(
    b: &arrow_array::RecordBatch,
    row: usize,
    frame_id: &str,
    ns: u64,
) -> Result<(FrameTransform, [Vec<u8>; 3]), String> {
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
    let depth = CompressedImage {
        timestamp: stamp(ns),
        data: bin("depth_png")?,
        format: "png".into(),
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
    Ok((tf, [image.encode_to_vec(), depth.encode_to_vec(), cloud.encode_to_vec()]))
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
        let header = mcap::records::MessageHeader { channel_id: ch, sequence: *sq, log_time: ns, publish_time: ns };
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
    cameras: BTreeMap<String, [u16; 3]>,
}

/// Writes one MCAP file per (robot, object, scene) of the dataset's episodes into `dir`.
pub(crate) fn write(c: &Collected, dir: &Path) -> Result<Vec<FileEntry>, DatasetError> {
    let mut files = Vec::new();
    let schema = descriptors().encode_to_vec();
    let mut keys: Vec<(&str, &str, &str)> = Vec::new();
    for t in &c.tasks {
        let k = (&*t.param.robot, &*t.param.object, &*t.param.scene);
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    for (robot, object, scene) in keys {
        let eps: Vec<&Episode> = c
            .episodes
            .iter()
            .filter(|e| {
                let p = &c.tasks[e.task].param;
                (&*p.robot, &*p.object, &*p.scene) == (robot, object, scene)
            })
            .collect();
        if eps.is_empty() {
            continue;
        }
        let name = file_name(&[robot, object, scene]);
        let path = dir.join(&name);
        std::fs::create_dir_all(dir).map_err(|e| DatasetError::Io { path: dir.into(), source: e })?;
        let file = std::fs::File::create(&path).map_err(|e| DatasetError::Io { path: path.clone(), source: e })?;
        let opts = mcap::WriteOptions::new().library("automoma").compression_threads(0);
        let mc = |e: &dyn std::fmt::Display| DatasetError::Input {
            what: path.display().to_string(),
            message: e.to_string(),
        };
        let w = opts.create(std::io::BufWriter::new(file)).map_err(|e| mc(&e))?;
        let mut log = Log { w, path: path.clone(), schema: schema.clone(), seq: BTreeMap::new(), count: 0 };
        let (scene_ch, tf_ch, js_ch) = (
            log.channel("/scene", "foxglove.SceneUpdate")?,
            log.channel("/tf", "foxglove.FrameTransforms")?,
            log.channel("/joint_states", "foxglove.JointStates")?,
        );
        let mut ch = Channels { scene: scene_ch, tf: tf_ch, joint_states: js_ch, cameras: BTreeMap::new() };
        for e in &eps {
            if let Some(r) = &c.tasks[e.task].render {
                for cam in &r.record.cameras {
                    if !ch.cameras.contains_key(&cam.name) {
                        let ids = [
                            log.channel(&format!("/camera/{}/image", cam.name), "foxglove.CompressedImage")?,
                            log.channel(&format!("/camera/{}/depth", cam.name), "foxglove.CompressedImage")?,
                            log.channel(&format!("/camera/{}/points", cam.name), "foxglove.PointCloud")?,
                        ];
                        ch.cameras.insert(cam.name.clone(), ids);
                    }
                }
            }
        }
        let t0 = &c.tasks[eps[0].task];
        let first = if t0.steps.is_empty() {
            scene_update(&t0.scene_path, &t0.param.object, &t0.models[&c.trajectory(eps[0]).grasp], 0)?
        } else {
            sequence_scene_update(t0, 0)?
        };
        log.put(ch.scene, 0, first.encode_to_vec())?;
        let mut ranges = Vec::new();
        let mut offset_s = 0.0f64;
        let indexes: BTreeMap<usize, Shots> = eps
            .iter()
            .map(|e| e.task)
            .collect::<std::collections::BTreeSet<_>>()
            .into_iter()
            .filter_map(|ti| {
                let r = c.tasks[ti].render.as_ref()?;
                let mut m = Shots::new();
                for (tr, fr, cam, b, row) in r.index() {
                    m.entry((tr, fr)).or_default().push((cam, b, row));
                }
                Some((ti, m))
            })
            .collect();
        for e in &eps {
            ranges.push(write_episode(&mut log, &ch, c, e, indexes.get(&e.task), offset_s)?);
            offset_s += (c.trajectory(e).positions.len() - 1) as f64 / c.fps + EPISODE_GAP_S;
        }
        let mut meta = BTreeMap::new();
        meta.insert("episodes".to_string(), serde_json::Value::Array(ranges).to_string());
        log.w
            .write_metadata(&mcap::records::Metadata { name: "automoma.episodes".into(), metadata: meta })
            .map_err(|e| mc(&e))?;
        log.w.finish().map_err(|e| mc(&e))?;
        let count = log.count;
        drop(log);
        let bytes = std::fs::metadata(&path).map_err(|e| DatasetError::Io { path: path.clone(), source: e })?.len();
        files.push(FileEntry {
            path: format!("mcap/{name}"),
            rows: count,
            bytes,
            of: format!("{robot}/{object}/{scene}"),
        });
    }
    Ok(files)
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
            let (tf, msgs) = camera_messages(&r.rows[*b], *row, &frame_id, ns).map_err(|e| log.error(&e))?;
            log.put(ch.tf, ns, FrameTransforms { transforms: vec![tf] }.encode_to_vec())?;
            for (id, data) in ids.iter().zip(msgs) {
                log.put(*id, ns, data)?;
            }
        }
    }
    let end_ns = ((offset_s + (tr.positions.len() - 1) as f64 / c.fps) * 1e9).round() as u64;
    Ok(
        serde_json::json!({ "episode_index": e.index, "task": t.param.instruction(), "start_ns": start_ns, "end_ns": end_ns }),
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
        assert_eq!(back.transforms[0].timestamp, Some(Timestamp { seconds: 1, nanos: 500_000_000 }));
        // The descriptor set names every message a channel uses.
        let set = descriptors();
        let names: Vec<String> = set.file[1].message_type.iter().map(|d| d.name.clone().unwrap()).collect();
        for n in ["FrameTransforms", "JointStates", "SceneUpdate"] {
            assert!(names.iter().any(|x| x == n), "{n}");
        }
    }

    #[test]
    fn file_names_are_flat() {
        assert_eq!(
            file_name(&["summit_franka", "sektion", "kitchen/open 1"]),
            "summit_franka_sektion_kitchen_open_1.mcap"
        );
    }
}
