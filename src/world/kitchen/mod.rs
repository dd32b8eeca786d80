//! Procedural kitchens: floor, walls, counters along the walls, an island, a table, wall
//! cabinets, an open shelf and appliances, with the pipeline's articulated objects embedded
//! along the back wall, facing open floor.
//!
//! One knob, `confinement` in [0, 1], moves a kitchen from open (0: a large room, counters
//! far from the target, no island) to tight (1: a small room, a fridge beside the target, an
//! island an aisle's width in front of it, counters on three walls). The paper's benchmark of six
//! scenes is `confinement = (k - 1) / 5` for k = 1..6 ([`benchmark_confinement`]).
//!
//! Rigid objects embedded with `surface` rest on a counter-height support surface (a counter,
//! the island or the table; [`RIGID_SURFACE_MAX_M`]) in their preferred stable pose, clear of
//! every solid. A counter against a wall offers its front [`PLACING_DEPTH_M`] as its surface.
//!
//! Layout (world frame, metres): the room spans x in [-W/2, W/2], y in [-D/2, D/2], the floor's
//! top is z = 0, the back wall's inner face is y = D/2. Embedded objects stand (or hang) with
//! their back against the back wall and their front (+x of the object's frame) facing -y.
//!
//! Invariants:
//! - Output bytes are a pure function of (seed, confinement, the embedded objects' files,
//!   [`GENERATOR_VERSION`]).
//! - Every solid lies inside the room; no two of the generated solids overlap, and none overlaps
//!   an embedded object's bounding box.
//! - `kitchen.json` records the free floor area (floor not under any solid that reaches below
//!   [`BLOCKING_BELOW_M`]) and, per embedded handle, whether a robot base disc of
//!   [`BASE_RADIUS_M`] can stand clear of everything within [`REACH_M`] of it.

use crate::base::files::Files;
use crate::base::rng::Rng;
use crate::model::mesh::{Rgba, TriMesh};
use crate::model::object;
use crate::world::placement::Surface;
use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

mod layout;

pub use layout::generate;

/// Bumped whenever a kitchen's bytes change. 4: counters against a wall offer their front
/// [`PLACING_DEPTH_M`] only as support surfaces.
pub(crate) const GENERATOR_VERSION: u32 = 4;
/// How far into a counter against a wall its support surface reaches from the front edge,
/// metres: where a mobile manipulator standing at the counter puts things and takes them from.
/// The back of a 0.6 m counter lies under the wall cabinets and shelves, out of a side grasp's
/// reach (summit_franka found almost no IK start for a can there).
pub(crate) const PLACING_DEPTH_M: f64 = 0.4;
/// Highest support surface (m) a rigid object is put on: counters, the island and the table
/// (0.75-0.9 m), not the wall shelves (1.43 m).
pub(crate) const RIGID_SURFACE_MAX_M: f64 = 1.2;
/// Solids whose bottom is below this height block the floor (a mobile base's height), metres.
pub(crate) const BLOCKING_BELOW_M: f64 = 0.5;
/// Radius of the disc a mobile base needs to stand, metres (summit_xl's half diagonal plus a
/// margin).
pub(crate) const BASE_RADIUS_M: f64 = 0.42;
/// Horizontal reach from a base's centre to a handle, metres: (nearest, farthest).
pub(crate) const REACH_M: (f64, f64) = (0.35, 1.05);
/// Floor grid cell used for areas, metres.
pub(crate) const CELL_M: f64 = 0.02;
/// Heights a handle must lie between to be reached from the floor, metres.
pub(crate) const HANDLE_HEIGHT_M: (f64, f64) = (0.15, 1.7);
/// Wall thickness and height, metres.
const WALL_T: f64 = 0.1;
const WALL_H: f64 = 2.5;
const COUNTER_D: f64 = 0.6;
const COUNTER_H: f64 = 0.9;

/// The confinement of benchmark kitchen `k` (1 = open ... 6 = tight).
#[cfg(test)]
#[cfg(test)]
pub(crate) fn benchmark_confinement(k: u32) -> f64 {
    (k.clamp(1, 6) - 1) as f64 / 5.0
}

/// How an embedded object is mounted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mount {
    /// Stands on the floor against the back wall.
    Floor,
    /// Hangs on the back wall, its bottom at `wall_mount_m`, open floor beneath.
    Wall,
    /// Stands on a counter against the back wall.
    Counter,
    /// A rigid object resting on one of the kitchen's support surfaces (counter tops, the
    /// island, the table, the shelf), in a stable pose, clear of everything else.
    Surface,
}

/// An object to embed: its pipeline name, mount, bounds at its zero state (object frame) and
/// its handles' centres (object frame).
#[derive(Clone, Debug)]
pub struct Embed {
    pub name: String,
    pub(crate) mount: Mount,
    pub(crate) bounds: (Point3<f64>, Point3<f64>),
    pub(crate) handles: Vec<(String, Point3<f64>)>,
    /// A rigid object's closed mesh and resting poses (needed for [`Mount::Surface`]).
    pub(crate) rigid: Option<(TriMesh, Vec<crate::world::rigid::StablePose>)>,
}

impl Embed {
    /// The embedding of a URDF model at its zero state (handles: links named `*handle*` or
    /// `*nob*`, or every link with geometry on a movable joint's subtree when none is named so).
    pub fn of_model(name: &str, mount: Mount, model: &crate::model::kinematics::Model) -> Result<Embed, String> {
        let poses = model.fk(&vec![0.0; model.dof()]).map_err(|e| e.to_string())?;
        let mut lo = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
        let mut hi = -lo;
        let mut handles = Vec::new();
        for (li, l) in model.links.iter().enumerate() {
            let geoms = if l.collisions.is_empty() { &l.visuals } else { &l.collisions };
            if let Some(mut m) = crate::model::object::merge(&l.name, geoms).map_err(|e| e.to_string())? {
                m.transform(&poses[li]);
                if let Some((a, b)) = m.bounds() {
                    lo = lo.inf(&a);
                    hi = hi.sup(&b);
                    if l.name.contains("handle") || l.name.contains("nob") {
                        handles.push((l.name.clone(), nalgebra::center(&a, &b)));
                    }
                }
            }
        }
        if !lo.x.is_finite() {
            return Err(format!("object `{name}` has no geometry"));
        }
        Ok(Embed { name: name.into(), mount, bounds: (lo, hi), handles, rigid: None })
    }
}

/// What a kitchen is made from.
#[derive(Clone, Debug)]
pub struct KitchenSpec {
    pub name: String,
    pub seed: u64,
    /// 0 (open) to 1 (tight).
    pub confinement: f64,
    /// Height of a wall-mounted object's bottom above the floor, metres.
    pub wall_mount_m: f64,
    pub embed: Vec<Embed>,
}

/// A solid box of the kitchen.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct KBox {
    pub(crate) name: String,
    pub(crate) centre: Vector3<f64>,
    pub(crate) size: Vector3<f64>,
    pub(crate) rgba: Rgba,
}

impl KBox {
    fn lo(&self) -> Vector3<f64> {
        self.centre - self.size / 2.0
    }
    fn hi(&self) -> Vector3<f64> {
        self.centre + self.size / 2.0
    }
}

/// A handle of an embedded object and whether a base can reach it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HandleReach {
    pub(crate) object: String,
    pub(crate) link: String,
    /// World position, metres.
    pub xyz: [f64; 3],
    pub reachable: bool,
    /// Horizontal distance to the nearest cell a base can stand on, metres.
    pub nearest_standing_m: f64,
}

/// Area metrics of a kitchen (what `kitchen.json` records).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    pub room_m: [f64; 2],
    /// Floor not covered by anything that reaches below [`BLOCKING_BELOW_M`], m^2.
    pub free_floor_m2: f64,
    /// Floor where a base disc of [`BASE_RADIUS_M`] fits, m^2.
    pub standing_m2: f64,
    pub handles: Vec<HandleReach>,
}

/// A generated kitchen.
#[derive(Clone, Debug)]
pub struct Kitchen {
    pub(crate) spec_name: String,
    pub(crate) seed: u64,
    pub(crate) confinement: f64,
    pub(crate) boxes: Vec<KBox>,
    /// Static appliances as meshes in the world frame.
    pub(crate) meshes: Vec<(String, TriMesh)>,
    /// Embedded objects: name, pose of the root link, mount.
    pub(crate) objects: Vec<(String, Isometry3<f64>, Mount)>,
    pub(crate) surfaces: Vec<Surface>,
    pub metrics: Metrics,
}

fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

const WORKTOPS: [Rgba; 4] =
    [[0.25, 0.25, 0.27, 1.0], [0.62, 0.48, 0.33, 1.0], [0.85, 0.85, 0.82, 1.0], [0.40, 0.42, 0.45, 1.0]];
const FRONTS: [Rgba; 5] = [
    [0.93, 0.93, 0.91, 1.0],
    [0.26, 0.33, 0.40, 1.0],
    [0.55, 0.36, 0.22, 1.0],
    [0.36, 0.45, 0.34, 1.0],
    [0.70, 0.72, 0.68, 1.0],
];
const WALL: Rgba = [0.88, 0.86, 0.82, 1.0];
const FLOOR: Rgba = [0.58, 0.47, 0.36, 1.0];

fn pick<T: Copy>(rng: &mut Rng, xs: &[T]) -> T {
    xs[(rng.next_f64() * xs.len() as f64) as usize % xs.len()]
}

/// Distance from point (x, y) to an axis-aligned rectangle (0 inside).
fn rect_distance(x: f64, y: f64, lo: (f64, f64), hi: (f64, f64)) -> f64 {
    let dx = (lo.0 - x).max(0.0).max(x - hi.0);
    let dy = (lo.1 - y).max(0.0).max(y - hi.1);
    dx.hypot(dy)
}

impl Kitchen {
    /// Footprints (x/y rectangles) of everything that blocks the floor.
    pub(crate) fn footprints(&self, embedded: &[(Vector3<f64>, Vector3<f64>)]) -> Vec<((f64, f64), (f64, f64))> {
        let mut out: Vec<((f64, f64), (f64, f64))> = Vec::new();
        for b in self.boxes.iter().filter(|b| b.name != "floor") {
            let (lo, hi) = (b.lo(), b.hi());
            if lo.z < BLOCKING_BELOW_M {
                out.push(((lo.x, lo.y), (hi.x, hi.y)));
            }
        }
        for (_, m) in &self.meshes {
            if let Some((lo, hi)) = m.bounds()
                && lo.z < BLOCKING_BELOW_M
            {
                out.push(((lo.x, lo.y), (hi.x, hi.y)));
            }
        }
        for (lo, hi) in embedded {
            if lo.z < BLOCKING_BELOW_M {
                out.push(((lo.x, lo.y), (hi.x, hi.y)));
            }
        }
        out
    }

    fn measure(&self, spec: &KitchenSpec, embedded: &[(Vector3<f64>, Vector3<f64>)]) -> Metrics {
        let [w, d] = self.metrics.room_m;
        let rects = self.footprints(embedded);
        let (nx, ny) = ((w / CELL_M) as usize, (d / CELL_M) as usize);
        let mut free = 0usize;
        let mut standing: Vec<(f64, f64)> = Vec::new();
        for iy in 0..ny {
            for ix in 0..nx {
                let (x, y) = (-w / 2.0 + (ix as f64 + 0.5) * CELL_M, -d / 2.0 + (iy as f64 + 0.5) * CELL_M);
                let dist = rects.iter().map(|(lo, hi)| rect_distance(x, y, *lo, *hi)).fold(f64::INFINITY, f64::min);
                let dist = dist.min(x + w / 2.0).min(w / 2.0 - x).min(y + d / 2.0).min(d / 2.0 - y);
                if dist > 0.0 {
                    free += 1;
                }
                if dist >= BASE_RADIUS_M {
                    standing.push((x, y));
                }
            }
        }
        let mut handles = Vec::new();
        for (name, pose, _) in &self.objects {
            let Some(e) = spec.embed.iter().find(|e| &e.name == name) else { continue };
            for (link, p) in &e.handles {
                let wp = pose * p;
                let nearest = standing.iter().map(|(x, y)| (x - wp.x).hypot(y - wp.y)).fold(f64::INFINITY, f64::min);
                let reachable = (HANDLE_HEIGHT_M.0..=HANDLE_HEIGHT_M.1).contains(&wp.z)
                    && standing.iter().any(|(x, y)| (REACH_M.0..=REACH_M.1).contains(&(x - wp.x).hypot(y - wp.y)));
                handles.push(HandleReach {
                    object: name.clone(),
                    link: link.clone(),
                    xyz: [wp.x, wp.y, wp.z],
                    reachable,
                    nearest_standing_m: nearest,
                });
            }
        }
        let cell = CELL_M * CELL_M;
        Metrics {
            room_m: [w, d],
            free_floor_m2: free as f64 * cell,
            standing_m2: standing.len() as f64 * cell,
            handles,
        }
    }

    /// The scene file (format 2); embedded objects reference `objects/<name>/object.urdf`.
    pub(crate) fn scene_toml(&self) -> String {
        let mut s = String::new();
        let v3 = |v: &[f64]| format!("[{}]", v.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(", "));
        let _ = writeln!(
            s,
            "# Generated by automoma's kitchen generator (version {GENERATOR_VERSION}): seed {}, confinement {}.",
            self.seed, self.confinement
        );
        let _ = writeln!(
            s,
            "# Scene format 2 (see src/scene.rs); metres, radians, z up; the back wall's inner face is y = {:?}.",
            self.metrics.room_m[1] / 2.0
        );
        let _ = writeln!(s, "format = 2\nname = \"{}\"", self.spec_name);
        for b in &self.boxes {
            let rgba = b.rgba.map(|x| x as f64);
            let _ = writeln!(
                s,
                "\n[[box]]\nname = \"{}\"\ncentre = {}\nsize = {}\nrgba = {}",
                b.name,
                v3(b.centre.as_slice()),
                v3(b.size.as_slice()),
                v3(&rgba)
            );
        }
        for (n, _) in &self.meshes {
            let _ = writeln!(s, "\n[[mesh]]\nname = \"{n}\"\nfile = \"meshes/{n}.obj\"");
        }
        for (n, pose, _) in &self.objects {
            let t = pose.translation.vector;
            let rpy = crate::model::kinematics::rpy_of(&pose.rotation);
            let _ = writeln!(
                s,
                "\n[[object]]\nname = \"{n}\"\nxyz = {}\nrpy = {}\nurdf = \"{}/{}\"",
                v3(t.as_slice()),
                v3(&rpy),
                files::object_dir(n),
                object::files::URDF
            );
        }
        for sf in &self.surfaces {
            let _ = writeln!(
                s,
                "\n[[surface]]\nname = \"{}\"\ncentre = {}\nsize = {}",
                sf.name,
                v3(&sf.centre),
                v3(&sf.size)
            );
        }
        s
    }

    /// `scene.toml`, `meshes/*.obj|.mtl`, `kitchen.json` and `SOURCE.txt` (embedded objects'
    /// files are the caller's to copy, under [`files::object_dir`]).
    pub fn files(&self) -> Files {
        let mut out = Files::new();
        out.put(files::SCENE, self.scene_toml());
        for (n, m) in &self.meshes {
            object::put_mesh(&mut out, n, m);
        }
        let record = serde_json::json!({ "generator": "kitchen", "version": GENERATOR_VERSION, "seed": self.seed, "confinement": self.confinement,
            "objects": self.objects.iter().map(|(n, _, m)| serde_json::json!({ "name": n, "mount": m })).collect::<Vec<_>>(), "metrics": self.metrics });
        out.put(files::RECORD, serde_json::to_string_pretty(&record).expect("json"));
        out.put(files::SOURCE, format!("Generated by automoma's kitchen generator (version {GENERATOR_VERSION}) with seed {} and confinement {}.\nEverything here but objects/ was computed by automoma; released under the Apache License, Version 2.0, like automoma.\nobjects/ holds copies of the pipeline's scaled objects; their own licences and provenance ship beside them in a dataset's assets/.\n", self.seed, self.confinement));
        out
    }
}

/// The files of a generated kitchen.
pub(crate) mod files {
    /// The scene, format 2 (`crate::world::scene`).
    pub(crate) const SCENE: &str = "scene.toml";
    /// Generator, seed, confinement, embedded objects and layout metrics.
    pub(crate) const RECORD: &str = "kitchen.json";
    pub(crate) const SOURCE: &str = "SOURCE.txt";

    /// Where an embedded object's files go (the scene file's `urdf` of that object is in it).
    pub(crate) fn object_dir(name: &str) -> String {
        format!("objects/{name}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall_cabinet() -> Embed {
        let r =
            crate::world::procgen::Params::default().resolve(crate::world::procgen::Family::WallCabinet, 1).unwrap();
        let g = crate::world::procgen::generate("wall_cabinet", &r);
        let m = g.merged_at_zero();
        let (lo, hi) = m.bounds().unwrap();
        let handles = g
            .handles()
            .iter()
            .map(|h| {
                let li = g.links.iter().position(|l| l.name == h.link).unwrap();
                let hm = g.link_mesh_at_zero(li);
                let (a, b) = hm.bounds().unwrap();
                (h.link.clone(), nalgebra::center(&a, &b))
            })
            .collect();
        Embed { name: "wall_cabinet".into(), mount: Mount::Wall, bounds: (lo, hi), handles, rigid: None }
    }

    #[test]
    fn the_six_benchmark_kitchens_shrink_and_keep_the_handle_reachable() {
        let mut areas = Vec::new();
        for k in 1..=6 {
            let spec = KitchenSpec {
                name: format!("bench-{k}"),
                seed: 0,
                confinement: benchmark_confinement(k),
                wall_mount_m: 1.0,
                embed: vec![wall_cabinet()],
            };
            let kit = generate(&spec);
            assert!(kit.metrics.handles.iter().all(|h| h.reachable), "kitchen {k}: {:?}", kit.metrics.handles);
            areas.push(kit.metrics.free_floor_m2);
            // Same spec, same bytes.
            assert_eq!(kit.scene_toml(), generate(&spec).scene_toml());
        }
        assert!(areas.windows(2).all(|w| w[1] < w[0]), "free floor must shrink: {areas:?}");
    }

    #[test]
    fn rigid_objects_find_a_surface_in_every_kitchen() {
        let mug =
            crate::world::rigid::Rigid::generate("mug", crate::world::rigid::RigidFamily::Mug, &Default::default(), 3)
                .unwrap();
        let (lo, hi) = mug.mesh.bounds().unwrap();
        let rigid = Embed {
            name: "mug".into(),
            mount: Mount::Surface,
            bounds: (lo, hi),
            handles: Vec::new(),
            rigid: Some((mug.mesh.clone(), mug.stable.clone())),
        };
        for seed in 0..100 {
            let c = seed as f64 / 99.0;
            let kit = generate(&KitchenSpec {
                name: "k".into(),
                seed,
                confinement: c,
                wall_mount_m: 1.0,
                embed: vec![wall_cabinet(), rigid.clone()],
            });
            let (_, pose, _) = kit
                .objects
                .iter()
                .find(|o| o.0 == "mug")
                .unwrap_or_else(|| panic!("seed {seed}, confinement {c}: no room for the mug"));
            assert!((pose.rotation * Vector3::z()).z > 0.999);
        }
    }

    #[test]
    fn generated_solids_do_not_overlap_each_other_or_the_embedded_object() {
        for seed in 0..20 {
            for c in [0.0, 0.35, 0.7, 1.0] {
                let e = wall_cabinet();
                let kit = generate(&KitchenSpec {
                    name: "k".into(),
                    seed,
                    confinement: c,
                    wall_mount_m: 1.0,
                    embed: vec![e.clone()],
                });
                let mut boxes: Vec<(String, Vector3<f64>, Vector3<f64>)> = kit
                    .boxes
                    .iter()
                    .filter(|b| !b.name.starts_with("wall_") && b.name != "floor")
                    .map(|b| (b.name.clone(), b.lo(), b.hi()))
                    .collect();
                for (n, m) in &kit.meshes {
                    let (lo, hi) = m.bounds().unwrap();
                    boxes.push((n.clone(), lo.coords, hi.coords));
                }
                let (_, pose, _) = &kit.objects[0];
                let mut om = TriMesh::cuboid(e.bounds.1 - e.bounds.0, [1.0; 4]);
                om.transform(
                    &(pose
                        * Isometry3::translation(
                            nalgebra::center(&e.bounds.0, &e.bounds.1).x,
                            nalgebra::center(&e.bounds.0, &e.bounds.1).y,
                            nalgebra::center(&e.bounds.0, &e.bounds.1).z,
                        )),
                );
                let (olo, ohi) = om.bounds().unwrap();
                boxes.push(("object".into(), olo.coords, ohi.coords));
                let [w, d] = kit.metrics.room_m;
                for (i, a) in boxes.iter().enumerate() {
                    assert!(
                        a.1.x >= -w / 2.0 - 1e-9
                            && a.2.x <= w / 2.0 + 1e-9
                            && a.1.y >= -d / 2.0 - 1e-9
                            && a.2.y <= d / 2.0 + 1e-9,
                        "seed {seed} c {c}: {} leaves the room",
                        a.0
                    );
                    for b in &boxes[i + 1..] {
                        let overlap = (0..3).all(|k| a.1[k] < b.2[k] - 1e-6 && b.1[k] < a.2[k] - 1e-6);
                        // A counter's top sits on its carcass; legs under a table top: touching, not overlapping.
                        assert!(!overlap, "seed {seed} c {c}: {} overlaps {}", a.0, b.0);
                    }
                }
            }
        }
    }
}
