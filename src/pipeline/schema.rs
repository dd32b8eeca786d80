//! The pipeline file as written: serde types with `deny_unknown_fields` everywhere, spans kept
//! for every value an error may point at.

use super::TaskKind;
use crate::stages::dataset::DatasetSettings;
use crate::stages::esdf::EsdfSettings;
use crate::stages::ik::IkSettings;
use crate::stages::render::RenderSettings;
use crate::stages::spheres::SpheresSettings;
use crate::stages::trajectories::TrajoptSettings;
use serde::de::{self, IntoDeserializer, Visitor};
use serde::{Deserialize, Deserializer};
use std::collections::BTreeMap;
use std::fmt;
use std::marker::PhantomData;
use toml::Spanned;

/// A list written either as one value or as an array (`scene = "k1"` or `scene = ["k1", "k2"]`).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct OneOrMany<T>(pub(crate) Vec<T>);

impl<'de, T: Deserialize<'de>> Deserialize<'de> for OneOrMany<T> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<T>(PhantomData<T>);
        impl<'de, T: Deserialize<'de>> Visitor<'de> for V<T> {
            type Value = OneOrMany<T>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a value or an array of values")
            }
            fn visit_seq<A: de::SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut v = Vec::new();
                while let Some(x) = seq.next_element()? {
                    v.push(x);
                }
                if v.is_empty() {
                    return Err(de::Error::custom("the array is empty; give at least one value"));
                }
                Ok(OneOrMany(v))
            }
            fn visit_str<E: de::Error>(self, s: &str) -> Result<Self::Value, E> {
                T::deserialize(s.into_deserializer()).map(|x| OneOrMany(vec![x]))
            }
            fn visit_i64<E: de::Error>(self, x: i64) -> Result<Self::Value, E> {
                T::deserialize(x.into_deserializer()).map(|x| OneOrMany(vec![x]))
            }
            fn visit_u64<E: de::Error>(self, x: u64) -> Result<Self::Value, E> {
                T::deserialize(x.into_deserializer()).map(|x| OneOrMany(vec![x]))
            }
            fn visit_f64<E: de::Error>(self, x: f64) -> Result<Self::Value, E> {
                T::deserialize(x.into_deserializer()).map(|x| OneOrMany(vec![x]))
            }
        }
        d.deserialize_any(V(PhantomData))
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawPipeline {
    pub(super) pipeline: RawHeader,
    #[serde(default)]
    pub(super) robots: BTreeMap<String, Spanned<RawRobot>>,
    #[serde(default)]
    pub(super) objects: BTreeMap<String, Spanned<RawObject>>,
    #[serde(default)]
    pub(super) scenes: BTreeMap<String, Spanned<RawScene>>,
    #[serde(default)]
    pub(super) tasks: Vec<Spanned<RawTask>>,
    #[serde(default)]
    pub(super) spheres: SpheresSettings,
    #[serde(default)]
    pub(super) esdf: EsdfSettings,
    #[serde(default)]
    pub(super) ik: IkSettings,
    #[serde(default)]
    pub(super) trajopt: TrajoptSettings,
    #[serde(default)]
    pub(super) render: RenderSettings,
    #[serde(default)]
    pub(super) dataset: DatasetSettings,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawHeader {
    pub(super) name: Spanned<String>,
    #[serde(default)]
    pub(super) seed: u64,
    pub(super) output: Option<Spanned<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRobot {
    /// The robot's description TOML (see `assets/robots/`).
    pub(super) description: Spanned<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawObject {
    pub(super) urdf: Option<Spanned<String>>,
    pub(super) from: Option<Spanned<String>>,
    /// A procedural family (`crate::world::procgen::Family` or `crate::world::rigid::RigidFamily` name).
    pub(super) generator: Option<Spanned<String>>,
    /// A user's watertight mesh, imported as a rigid object.
    pub(super) mesh: Option<Spanned<String>>,
    /// The family's parameters.
    pub(super) params: Option<Spanned<toml::Table>>,
    /// Seed of a generated object (member i of a family of `count` gets seed + i - 1).
    pub(super) seed: Option<u64>,
    /// Members of a generated family: `<name>-1` ... `<name>-<count>`.
    pub(super) count: Option<Spanned<u32>>,
    /// A grasp file that replaces the generated grasps (see `crate::world::grasp::GraspFile`).
    pub(super) grasps: Option<Spanned<String>>,
    pub(super) scale: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawScene {
    pub(super) file: Option<Spanned<String>>,
    /// `kitchen`: a procedural kitchen (`crate::world::kitchen`).
    pub(super) generator: Option<Spanned<String>>,
    pub(super) seed: Option<u64>,
    /// Members: `<name>-1` ... `<name>-<count>`, seeds seed, seed + 1, ...
    pub(super) count: Option<Spanned<u32>>,
    /// A value, or `[first, last]` spread evenly over the members.
    pub(super) confinement: Option<Spanned<OneOrMany<f64>>>,
    /// Height of wall-mounted objects' bottoms, metres.
    pub(super) wall_mount_m: Option<f64>,
    /// Objects (or object families) to embed and how: `floor`, `wall` or `counter`.
    pub(super) objects: Option<Spanned<BTreeMap<String, crate::world::kitchen::Mount>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawTask {
    pub(super) name: Option<Spanned<String>>,
    pub(super) kind: TaskKind,
    pub(super) robot: Spanned<OneOrMany<String>>,
    /// The task's object(s); a `sequence` names one per step instead.
    pub(super) object: Option<Spanned<OneOrMany<String>>>,
    pub(super) scene: Spanned<OneOrMany<String>>,
    /// `sequence`: the steps, in order (each an `open`, `close` or `pick_place` of one object).
    pub(super) steps: Option<Spanned<Vec<Spanned<RawStep>>>>,
    /// The object joint the task actuates (`open`, `close`).
    pub(super) joint: Option<String>,
    /// The object link the gripper holds (`pick_place`: `body`, the default).
    pub(super) handle: Option<String>,
    /// Start state of `joint` (rad or m).
    pub(super) start: Option<Spanned<f64>>,
    /// Goal state(s) of `joint` (rad or m); a list expands the matrix.
    pub(super) goal: Option<Spanned<OneOrMany<f64>>>,
    /// `pick_place`: the support surface(s) to place the object on, by name or name prefix
    /// (`shelf` matches `shelf_0`, `shelf_1`); a list expands the matrix.
    pub(super) to: Option<Spanned<OneOrMany<String>>>,
}

/// One step of a `sequence` task: a task of one object, without the matrix (single values).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawStep {
    pub(super) kind: TaskKind,
    pub(super) object: Spanned<String>,
    pub(super) joint: Option<String>,
    pub(super) handle: Option<String>,
    pub(super) start: Option<Spanned<f64>>,
    pub(super) goal: Option<Spanned<f64>>,
    pub(super) to: Option<Spanned<String>>,
}
