//! `esdf/<scene>/<object>/<joint>/<start>..<goal>` (`.../to=<surface>` for a pick and place; a
//! sequence's step adds `/with=...`): the signed distance field a task plans in, [`ESDF_JSON`]
//! ([`EsdfHeader`]) beside its values in [`ESDF_F32`] (little-endian f32, x fastest).
//!
//! Inputs role [`SCENE`] (the scene file first, then the files it uses, or a `generate_scene`
//! artefact), [`OBJECT`] (a `scale_object` artefact) and, for a sequence's step, one [`OTHER`] per
//! entry of the parameter `others` (the sequence's other objects and their states); parameters
//! `placement` (the object's name in the scene), `joint`, `start`, `goal`, settings `[esdf]`. The
//! field covers the box spanned by the object at its start and goal states plus the margin and
//! holds what `crate::world::workspace` says a task's field holds: the scene's solids above the
//! floor, the sequence's other objects and the object's *static* links (those the task joint does
//! not move, other joints at zero). With a parameter `to` (and `seed`) instead of `joint`, the
//! task is a pick and place: the field records a goal placement on the named surface, covers both
//! poses and leaves the object out (it is carried, not static).

use super::generate_scene::load_scene;
use super::scale_object::{OBJECT_URDF, STABLE};
use super::{failed, input, pretty};
use crate::base::pose::pose7;
use crate::engine::stage::{InputArtefact, Job, OutputDir, Stage, StageError, StageKind};
use crate::geometry::esdf::{Esdf, Grid};
use crate::model::kinematics::Model;
use crate::model::mesh::TriMesh;
use crate::world::rigid::StablePose;
use crate::world::workspace::{self, Aabb, Workspace};
use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

pub(crate) const KIND: StageKind = StageKind::new("esdf");

/// Input role: the scene (its file and what it references, or a `generate_scene` artefact).
pub(crate) const SCENE: &str = "scene";
/// Input role: the task's object.
pub(crate) const OBJECT: &str = "object";
/// Input role: one of a sequence's other objects, in the order of the parameter `others`.
pub(crate) const OTHER: &str = "other";

/// The field's header.
pub(crate) const ESDF_JSON: &str = "esdf.json";
/// The field's values.
pub(crate) const ESDF_F32: &str = "esdf.f32";
/// The solids the field was built from, exactly (the certificate's obstacles; not the task
/// object's links, which its AKR has): those within [`OBSTACLE_REACH_M`] of the field's box.
/// Little-endian: `AMOBST1\n`, a u32 count, then per solid a u32 name length, the name (UTF-8),
/// a u8 (1: one of a sequence's other objects), u32 vertex and triangle counts, the vertices
/// (3 f64 each, world frame, metres) and the triangles (3 u32 each).
pub const OBSTACLES_BIN: &str = "obstacles.bin";
/// How far outside the field's box obstacles are kept, m (the planner keeps every sphere
/// inside the box; the links' geometry is within the fit tolerance of its spheres).
pub(crate) const OBSTACLE_REACH_M: f64 = 0.5;
const OBSTACLES_MAGIC: &[u8; 8] = b"AMOBST1\n";

/// `[esdf]`: the scene's signed distance field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct EsdfSettings {
    /// Voxel edge, metres (the paper's code: 0.02).
    pub(crate) voxel_size_m: f64,
    /// Margin around the box spanned by the object's start and goal states, metres.
    pub(crate) crop_margin_m: f64,
}

impl Default for EsdfSettings {
    fn default() -> Self {
        EsdfSettings { voxel_size_m: 0.02, crop_margin_m: 1.5 }
    }
}

/// Most voxels a scene field may hold (256 MB of f32 distances): a field that would need more
/// is refused, at load for a 1 m object and at build time for the real one.
pub(crate) const MAX_FIELD_VOXELS: usize = 1 << 26;

impl EsdfSettings {
    pub(crate) fn bounds(&self) -> Vec<super::Bound> {
        use super::Bound;
        vec![
            Bound::new("voxel_size_m", self.voxel_size_m, 0.005, 0.2),
            Bound::new("crop_margin_m", self.crop_margin_m, 0.0, 3.0),
        ]
    }

    /// Voxels of the field around an object `extent_m` across (the crop's margin on each side).
    pub(crate) fn voxels_for(&self, extent_m: f64) -> f64 {
        ((extent_m + 2.0 * self.crop_margin_m) / self.voxel_size_m).ceil().powi(3)
    }

    /// Whether a field around a 1 m object fits [`MAX_FIELD_VOXELS`].
    pub(crate) fn budget(&self) -> Result<(), String> {
        let n = self.voxels_for(1.0);
        if n > MAX_FIELD_VOXELS as f64 {
            return Err(format!(
                "voxel_size_m = {} with crop_margin_m = {} gives {:.3e} voxels around a 1 m object, over the \
                 budget of {MAX_FIELD_VOXELS} ({} MB); use a coarser voxel or a smaller margin",
                self.voxel_size_m,
                self.crop_margin_m,
                n,
                (MAX_FIELD_VOXELS * 4) >> 20
            ));
        }
        Ok(())
    }
}

/// `esdf.json`: the grid beside the raw values in `esdf.f32`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct EsdfHeader {
    pub(crate) origin_m: [f64; 3],
    pub(crate) voxel_m: f64,
    pub(crate) dims: [usize; 3],
    /// The articulated object's bounds over its start and goal states (world frame, metres),
    /// before the crop margin.
    pub object_bounds_m: [[f64; 3]; 2],
    /// The object's root pose in the world, `[x, y, z, qw, qx, qy, qz]` (metres, unit
    /// quaternion): where the AKR's tip must stay.
    pub placement: [f64; 7],
    /// Object links in the field (those the task joint does not move, at their zero state).
    pub static_links: Vec<String>,
    /// A pick-and-place task's goal: the rigid object's pose at its placement on the target
    /// surface (`placement` is where it rests at the start). The object is then carried: it is
    /// not in the field and its spheres are checked against it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal_placement: Option<[f64; 7]>,
    /// The surface the goal placement is on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal_surface: Option<String>,
}

impl EsdfHeader {
    /// The field's grid.
    pub fn grid(&self) -> Grid {
        Grid { origin: Point3::from(self.origin_m), voxel: self.voxel_m, dims: self.dims }
    }
}

/// The header and the field of an `esdf` artefact.
pub(crate) fn read_field(input: &InputArtefact) -> Result<(EsdfHeader, Esdf), StageError> {
    let header: EsdfHeader = serde_json::from_slice(&input.read(ESDF_JSON)?).map_err(failed)?;
    let field = Esdf::from_bytes(header.grid(), &input.read(ESDF_F32)?)
        .ok_or_else(|| failed(format!("{}: {ESDF_F32} does not match {ESDF_JSON}", input.label)))?;
    Ok((header, field))
}

/// One of a sequence's other objects as a step finds it (`crate::pipeline::ObjectState`).
#[derive(Debug, Default, Deserialize)]
struct OtherState {
    object: String,
    joint: Option<String>,
    state: f64,
}

pub(crate) fn stage() -> Arc<dyn Stage> {
    Arc::new(EsdfStage)
}

struct EsdfStage;

impl Stage for EsdfStage {
    fn kind(&self) -> StageKind {
        KIND
    }
    fn version(&self) -> u32 {
        // 4: a pick and place's goal keeps the object's heading. 5: the obstacles, exactly.
        5
    }
    fn run(&self, job: &Job<'_>, out: &OutputDir) -> Result<(), StageError> {
        let placement: String = job.param("placement")?;
        let settings: EsdfSettings = job.param("settings")?;
        let scene = load_scene(input(job, SCENE)?)?;
        let object_in = input(job, OBJECT)?;
        let object = Model::from_urdf_file(object_in.file(OBJECT_URDF)?).map_err(failed)?;
        let mut ws = Workspace::new(&scene, &placement);
        let place = ws.placement(&placement).map_err(failed)?;
        let states: Vec<OtherState> = job.param_opt("others")?.unwrap_or_default();
        let others: Vec<&InputArtefact> = job.inputs_with_role(OTHER).collect();
        if others.len() != states.len() {
            return Err(StageError::Param {
                name: "others".into(),
                message: format!("{} object states for {} `{OTHER}` inputs", states.len(), others.len()),
            });
        }
        for (w, other) in states.iter().zip(others) {
            let model = Model::from_urdf_file(other.file(OBJECT_URDF)?).map_err(failed)?;
            ws.add_other(&w.object, &model, w.joint.as_deref(), w.state).map_err(failed)?;
        }
        let field = if let Ok(to) = job.param::<String>("to") {
            pick_place_field(job, &ws, object_in, &object, &place, &to)?
        } else {
            articulated_field(job, &ws, &object, &place)?
        };
        let Field { solids, bounds: (lo, hi), static_links, goal } = field;
        let named = ws.named_obstacles();
        let margin = Vector3::repeat(settings.crop_margin_m);
        let extent = (hi - lo) + 2.0 * margin;
        let voxels = [extent.x, extent.y, extent.z].map(|e| (e / settings.voxel_size_m).ceil().max(1.0)).iter().product::<f64>();
        if voxels.is_nan() || voxels > MAX_FIELD_VOXELS as f64 {
            return Err(failed(format!(
                "the field around this object would hold {voxels:.3e} voxels ({:.2} x {:.2} x {:.2} m at {} m), over the \
                 budget of {MAX_FIELD_VOXELS}; use a coarser [esdf] voxel_size_m or a smaller crop_margin_m",
                extent.x, extent.y, extent.z, settings.voxel_size_m
            )));
        }
        let grid = Grid::covering(lo - margin, hi + margin, settings.voxel_size_m);
        let esdf = Esdf::build(&solids.iter().collect::<Vec<_>>(), grid);
        let (goal_placement, goal_surface) = match goal {
            Some((surface, g)) => (Some(pose7(&g)), Some(surface)),
            None => (None, None),
        };
        let header = EsdfHeader {
            origin_m: esdf.grid.origin.coords.into(),
            voxel_m: esdf.grid.voxel,
            dims: esdf.grid.dims,
            object_bounds_m: [lo.coords.into(), hi.coords.into()],
            placement: pose7(&place),
            static_links,
            goal_placement,
            goal_surface,
        };
        out.write(ESDF_JSON, &pretty(&header)?)?;
        out.write(ESDF_F32, &esdf.to_bytes())?;
        let reach = Vector3::repeat(OBSTACLE_REACH_M);
        let (blo, bhi) = (esdf.grid.origin - reach, esdf.grid.max() + reach);
        let near = named.into_iter().filter(|o| {
            o.mesh.bounds().is_some_and(|(a, b)| (0..3).all(|k| a[k] <= bhi[k] && b[k] >= blo[k]))
        });
        out.write(OBSTACLES_BIN, &obstacles_bytes(near))
    }
}

fn obstacles_bytes(obstacles: impl Iterator<Item = workspace::Obstacle>) -> Vec<u8> {
    let obstacles: Vec<workspace::Obstacle> = obstacles.collect();
    let mut b = OBSTACLES_MAGIC.to_vec();
    b.extend((obstacles.len() as u32).to_le_bytes());
    for o in &obstacles {
        b.extend((o.name.len() as u32).to_le_bytes());
        b.extend(o.name.as_bytes());
        b.push(u8::from(o.other));
        b.extend((o.mesh.vertices.len() as u32).to_le_bytes());
        b.extend((o.mesh.triangles.len() as u32).to_le_bytes());
        for v in &o.mesh.vertices {
            for x in [v.x, v.y, v.z] {
                b.extend(x.to_le_bytes());
            }
        }
        for t in &o.mesh.triangles {
            for i in t {
                b.extend(i.to_le_bytes());
            }
        }
    }
    b
}

/// The obstacles of an `esdf` artefact ([`OBSTACLES_BIN`]): name, whether one of a sequence's
/// other objects, mesh.
pub(crate) fn read_obstacles(input: &InputArtefact) -> Result<Vec<workspace::Obstacle>, StageError> {
    let bytes = input.read(OBSTACLES_BIN)?;
    parse_obstacles(&bytes).ok_or_else(|| failed(format!("{}: {OBSTACLES_BIN} is malformed", input.label)))
}

fn parse_obstacles(b: &[u8]) -> Option<Vec<workspace::Obstacle>> {
    let mut at = 0usize;
    let mut take = |n: usize| -> Option<&[u8]> {
        let s = b.get(at..at.checked_add(n)?)?;
        at += n;
        Some(s)
    };
    if take(8)? != OBSTACLES_MAGIC {
        return None;
    }
    let u32_of = |s: &[u8]| u32::from_le_bytes(s.try_into().expect("4 bytes")) as usize;
    let count = u32_of(take(4)?);
    let mut out = Vec::new();
    for _ in 0..count {
        let n = u32_of(take(4)?);
        let name = String::from_utf8(take(n)?.to_vec()).ok()?;
        let other = take(1)?[0] == 1;
        let (nv, nt) = (u32_of(take(4)?), u32_of(take(4)?));
        let mut mesh = TriMesh { materials: vec![crate::model::mesh::DEFAULT_RGBA], ..TriMesh::default() };
        for c in take(nv.checked_mul(24)?)?.chunks_exact(24) {
            let f = |k: usize| f64::from_le_bytes(c[k * 8..k * 8 + 8].try_into().expect("8 bytes"));
            mesh.vertices.push(Point3::new(f(0), f(1), f(2)));
        }
        for c in take(nt.checked_mul(12)?)?.chunks_exact(12) {
            let t = [0, 1, 2].map(|k| u32_of(&c[k * 4..k * 4 + 4]) as u32);
            if t.iter().any(|&i| i as usize >= nv) {
                return None;
            }
            mesh.triangles.push(t);
        }
        mesh.material = vec![0; mesh.triangles.len()];
        out.push(workspace::Obstacle { name, mesh, other });
    }
    (at == b.len()).then_some(out)
}

/// What a field is built from.
struct Field {
    solids: Vec<TriMesh>,
    /// The object's bounds to cover, before the margin.
    bounds: Aabb,
    static_links: Vec<String>,
    /// A pick and place's goal surface and placement.
    goal: Option<(String, Isometry3<f64>)>,
}

/// An articulated object's task (parameters `joint`, `start`, `goal`).
fn articulated_field(job: &Job<'_>, ws: &Workspace<'_>, object: &Model, place: &Isometry3<f64>) -> Result<Field, StageError> {
    let joint: String = job.param("joint")?;
    let (start, goal): (f64, f64) = (job.param("start")?, job.param("goal")?);
    let qi = workspace::active_index(object, &object.name, &joint).map_err(failed)?;
    let ji = object.joint(&joint).map_err(failed)?;
    let states: Vec<Vec<f64>> = [start, goal]
        .into_iter()
        .map(|v| {
            let mut q = vec![0.0; object.dof()];
            q[qi] = v;
            q
        })
        .collect();
    let bounds = workspace::swept_bounds(object, place, &states)
        .map_err(failed)?
        .ok_or_else(|| failed(format!("object `{}` has no collision geometry", object.name)))?;
    let mut solids = ws.obstacles();
    let mut static_links = Vec::new();
    let moving = |li: usize| object.path_to(li).contains(&ji);
    for (li, m) in workspace::posed_links(object, &vec![0.0; object.dof()], place, &|li| !moving(li)).map_err(failed)? {
        solids.extend(m.shells());
        static_links.push(object.links[li].name.clone());
    }
    Ok(Field { solids, bounds: ws.covering(bounds), static_links, goal: None })
}

/// A pick and place's field (parameters `to`, `seed`): the rigid object (one link, its
/// `stable.json` beside it) gets a goal placement on the surface; the field covers both poses and
/// holds every solid but the object.
fn pick_place_field(
    job: &Job<'_>,
    ws: &Workspace<'_>,
    object_in: &InputArtefact,
    object: &Model,
    place: &Isometry3<f64>,
    to: &str,
) -> Result<Field, StageError> {
    let seed: u64 = job.param("seed")?;
    if object.dof() != 0 || object.links.len() != 1 {
        return Err(failed(format!("pick_place: `{}` is not a rigid object (one link, no joints)", object.name)));
    }
    let stable: Vec<StablePose> = serde_json::from_slice(&object_in.read(STABLE)?).map_err(failed)?;
    let root = &object.links[object.root];
    let mesh = crate::model::object::merge(&root.name, &root.collisions)
        .map_err(failed)?
        .ok_or_else(|| failed(format!("object `{}` has no collision geometry", object.name)))?;
    let start = workspace::placed_bounds(&mesh, place).ok_or_else(|| failed("empty object mesh"))?;
    let placement: String = job.param("placement")?;
    let (surface, goal) = ws.goal_placement(&placement, &mesh, &stable, to, place, seed).map_err(failed)?;
    let at_goal = workspace::placed_bounds(&mesh, &goal).expect("a mesh with bounds");
    let bounds = ws.covering((start.0.inf(&at_goal.0), start.1.sup(&at_goal.1)));
    Ok(Field { solids: ws.obstacles(), bounds, static_links: Vec::new(), goal: Some((surface, goal)) })
}

#[cfg(test)]
mod obstacle_tests {
    use super::*;

    #[test]
    fn obstacles_round_trip_and_a_damaged_file_is_refused() {
        let mut box_ = TriMesh::cuboid(Vector3::new(0.5, 0.2, 1.0), crate::model::mesh::DEFAULT_RGBA);
        box_.transform(&Isometry3::translation(1.0, 2.0, 0.5));
        let all = vec![
            workspace::Obstacle { name: "wall".into(), mesh: box_.clone(), other: false },
            workspace::Obstacle { name: "mug/body".into(), mesh: box_, other: true },
        ];
        let bytes = obstacles_bytes(all.clone().into_iter());
        let back = parse_obstacles(&bytes).unwrap();
        assert_eq!(back.len(), 2);
        for (a, b) in all.iter().zip(&back) {
            assert_eq!((&a.name, a.other, &a.mesh.vertices, &a.mesh.triangles), (&b.name, b.other, &b.mesh.vertices, &b.mesh.triangles));
        }
        assert!(parse_obstacles(&bytes[..bytes.len() - 1]).is_none(), "truncated");
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(parse_obstacles(&longer).is_none(), "trailing bytes");
        let mut bad = bytes.clone();
        let last = bad.len() - 4;
        bad[last..].copy_from_slice(&9999u32.to_le_bytes());
        assert!(parse_obstacles(&bad).is_none(), "a vertex index out of range");
        assert!(parse_obstacles(b"AMOBST2\n\0\0\0\0").is_none(), "another format");
    }
}
