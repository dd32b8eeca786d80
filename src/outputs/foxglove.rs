//! Foxglove's protobuf messages as automoma writes them: the fields it fills, with Foxglove's
//! names, numbers and types (checked against the official `foxglove-schemas-protobuf` classes by
//! the dataset test), and [`descriptors`], the `FileDescriptorSet` every MCAP channel's schema
//! is, so readers decode them with no `.proto` files.

use prost::Message;
use prost_types::field_descriptor_proto::{Label, Type};
use prost_types::{DescriptorProto, FieldDescriptorProto, FileDescriptorProto, FileDescriptorSet};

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
pub(crate) struct RawImage {
    #[prost(message, optional, tag = "1")]
    pub(crate) timestamp: Option<Timestamp>,
    #[prost(fixed32, tag = "2")]
    pub(crate) width: u32,
    #[prost(fixed32, tag = "3")]
    pub(crate) height: u32,
    #[prost(string, tag = "4")]
    pub(crate) encoding: String,
    #[prost(fixed32, tag = "5")]
    pub(crate) step: u32,
    #[prost(bytes = "vec", tag = "6")]
    pub(crate) data: Vec<u8>,
    #[prost(string, tag = "7")]
    pub(crate) frame_id: String,
}

#[derive(Clone, PartialEq, Message)]
pub(crate) struct CameraCalibration {
    #[prost(message, optional, tag = "1")]
    pub(crate) timestamp: Option<Timestamp>,
    #[prost(fixed32, tag = "2")]
    pub(crate) width: u32,
    #[prost(fixed32, tag = "3")]
    pub(crate) height: u32,
    #[prost(string, tag = "4")]
    pub(crate) distortion_model: String,
    #[prost(double, repeated, tag = "5")]
    pub(crate) d: Vec<f64>,
    #[prost(double, repeated, tag = "6")]
    pub(crate) k: Vec<f64>,
    #[prost(double, repeated, tag = "7")]
    pub(crate) r: Vec<f64>,
    #[prost(double, repeated, tag = "8")]
    pub(crate) p: Vec<f64>,
    #[prost(string, tag = "9")]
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
            message(
                "RawImage",
                vec![
                    m("timestamp", 1, ts),
                    f("width", 2, Fixed32),
                    f("height", 3, Fixed32),
                    f("encoding", 4, String),
                    f("step", 5, Fixed32),
                    f("data", 6, Bytes),
                    f("frame_id", 7, String),
                ],
            ),
            message(
                "CameraCalibration",
                vec![
                    m("timestamp", 1, ts),
                    f("width", 2, Fixed32),
                    f("height", 3, Fixed32),
                    f("distortion_model", 4, String),
                    field("D", 5, Double, None, true),
                    field("K", 6, Double, None, true),
                    field("R", 7, Double, None, true),
                    field("P", 8, Double, None, true),
                    f("frame_id", 9, String),
                ],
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
