//! Laying a kitchen out, phase by phase, each drawing from one seeded generator in a fixed order
//! (so the same spec always gives the same kitchen): the room and its walls, the embedded row
//! along the back wall, counters and a fridge beside it, wall cabinets or a shelf over them,
//! counters along the side walls, an island, a table, and the rigid objects on the surfaces.

use super::{
    COUNTER_D, COUNTER_H, Embed, FLOOR, FRONTS, KBox, Kitchen, KitchenSpec, Metrics, Mount, PLACING_DEPTH_M,
    RIGID_SURFACE_MAX_M, WALL, WALL_H, WALL_T, WORKTOPS, lerp, pick,
};
use crate::base::rng::Rng;
use crate::model::mesh::{Rgba, TriMesh};
use crate::world::placement::Surface;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

/// The yaw that turns an object's front (+x) to face -y: -pi/2.
const FACING_ROOM: f64 = -std::f64::consts::FRAC_PI_2;

/// A box from its corners.
fn bx(name: &str, lo: [f64; 3], hi: [f64; 3], rgba: Rgba) -> KBox {
    let (lo, hi) = (Vector3::from(lo), Vector3::from(hi));
    KBox { name: name.into(), centre: (lo + hi) / 2.0, size: hi - lo, rgba }
}

/// A kitchen being laid out: the room, its palette and what stands in it so far.
struct Layout<'a> {
    spec: &'a KitchenSpec,
    rng: Rng,
    /// Confinement, room width (x) and depth (y), metres.
    c: f64,
    w: f64,
    d: f64,
    worktop: Rgba,
    front: Rgba,
    boxes: Vec<KBox>,
    meshes: Vec<(String, TriMesh)>,
    objects: Vec<(String, Isometry3<f64>, Mount)>,
    surfaces: Vec<Surface>,
    /// The world bounds of the embedded row's objects.
    embedded_boxes: Vec<(Vector3<f64>, Vector3<f64>)>,
    /// The row's x extent and the depth of its deepest object, metres.
    row_lo: f64,
    row_hi: f64,
    row_depth: f64,
}

/// Lays out a kitchen (no file is read or written).
pub fn generate(spec: &KitchenSpec) -> Kitchen {
    let c = spec.confinement.clamp(0.0, 1.0);
    let mut rng = Rng::derive(spec.seed, 0x4b17_c4e7);
    let w = lerp(6.0, 3.4, c) + rng.uniform(-0.15, 0.15);
    let d = lerp(5.0, 3.2, c) + rng.uniform(-0.15, 0.15);
    let worktop = pick(&mut rng, &WORKTOPS);
    let front = pick(&mut rng, &FRONTS);
    let mut l = Layout {
        spec,
        rng,
        c,
        w,
        d,
        worktop,
        front,
        boxes: Vec::new(),
        meshes: Vec::new(),
        objects: Vec::new(),
        surfaces: Vec::new(),
        embedded_boxes: Vec::new(),
        row_lo: 0.0,
        row_hi: 0.0,
        row_depth: COUNTER_D,
    };
    l.walls();
    l.row();
    l.back_counters();
    l.side_counters();
    l.island();
    l.table();
    l.rigid_objects();
    let mut k = Kitchen {
        spec_name: spec.name.clone(),
        seed: spec.seed,
        confinement: c,
        boxes: l.boxes,
        meshes: l.meshes,
        objects: l.objects,
        surfaces: l.surfaces,
        metrics: Metrics { room_m: [w, d], free_floor_m2: 0.0, standing_m2: 0.0, handles: Vec::new() },
    };
    k.metrics = k.measure(spec, &l.embedded_boxes);
    k
}

impl Layout<'_> {
    /// The floor slab and the four walls.
    fn walls(&mut self) {
        let (w, d) = (self.w, self.d);
        self.boxes.push(bx(
            "floor",
            [-w / 2.0 - WALL_T, -d / 2.0 - WALL_T, -0.1],
            [w / 2.0 + WALL_T, d / 2.0 + WALL_T, 0.0],
            FLOOR,
        ));
        self.boxes.push(bx(
            "wall_back",
            [-w / 2.0 - WALL_T, d / 2.0, 0.0],
            [w / 2.0 + WALL_T, d / 2.0 + WALL_T, WALL_H],
            WALL,
        ));
        self.boxes.push(bx(
            "wall_front",
            [-w / 2.0 - WALL_T, -d / 2.0 - WALL_T, 0.0],
            [w / 2.0 + WALL_T, -d / 2.0, WALL_H],
            WALL,
        ));
        self.boxes.push(bx("wall_left", [-w / 2.0 - WALL_T, -d / 2.0, 0.0], [-w / 2.0, d / 2.0, WALL_H], WALL));
        self.boxes.push(bx("wall_right", [w / 2.0, -d / 2.0, 0.0], [w / 2.0 + WALL_T, d / 2.0, WALL_H], WALL));
    }

    /// The embedded row along the back wall, centred near the middle, with a counter under a
    /// counter-mounted object and a worktop over a low floor unit.
    fn row(&mut self) {
        let (w, d, spec) = (self.w, self.d, self.spec);
        let gap = 0.02;
        let row_embeds: Vec<&Embed> = spec.embed.iter().filter(|e| e.mount != Mount::Surface).collect();
        let widths: Vec<f64> = row_embeds.iter().map(|e| e.bounds.1.y - e.bounds.0.y).collect();
        let row: f64 = widths.iter().sum::<f64>() + gap * widths.len().saturating_sub(1) as f64;
        let slack = (w / 2.0 - row / 2.0 - 1.0).max(0.0) * 0.5;
        let row_lo = self.rng.uniform(-slack, slack) - row / 2.0;
        let mut x = row_lo;
        for (e, &ew) in row_embeds.iter().zip(&widths) {
            let (lo, hi) = e.bounds;
            let z = match e.mount {
                Mount::Floor => -lo.z,
                Mount::Wall => spec.wall_mount_m - lo.z,
                Mount::Counter | Mount::Surface => COUNTER_H - lo.z,
            };
            // Object frame to world: rotate by FACING_ROOM (x -> -y, y -> x), back (min x) on the wall.
            let t = Vector3::new(x - lo.y, d / 2.0 + lo.x, z);
            let pose = Isometry3::from_parts(
                Translation3::from(t),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FACING_ROOM),
            );
            let depth = hi.x - lo.x;
            self.row_depth = self.row_depth.max(depth);
            let wlo = Vector3::new(x, d / 2.0 - depth, z + lo.z);
            let whi = Vector3::new(x + ew, d / 2.0, z + hi.z);
            self.embedded_boxes.push((wlo, whi));
            if e.mount == Mount::Counter {
                self.boxes.push(bx(
                    &format!("counter_under_{}", e.name),
                    [x - 0.01, d / 2.0 - COUNTER_D, 0.0],
                    [x + ew + 0.01, d / 2.0, COUNTER_H],
                    self.front,
                ));
            } else if e.mount == Mount::Floor && hi.z - lo.z < 0.95 {
                // A worktop over a base unit.
                let top = (hi.z - lo.z).max(COUNTER_H - 0.03) + 0.005;
                self.boxes.push(bx(
                    &format!("worktop_over_{}", e.name),
                    [x - 0.01, d / 2.0 - depth.max(COUNTER_D) - 0.02, top],
                    [x + ew + 0.01, d / 2.0, top + 0.03],
                    self.worktop,
                ));
                let front_y = d / 2.0 - depth.max(COUNTER_D);
                let placing = depth.max(COUNTER_D).min(PLACING_DEPTH_M);
                self.surfaces.push(Surface {
                    name: format!("worktop_over_{}", e.name),
                    centre: [x + ew / 2.0, front_y + placing / 2.0, top + 0.03],
                    size: [ew, placing],
                });
            }
            self.objects.push((e.name.clone(), pose, e.mount));
            x += ew + gap;
        }
        let row_hi = x - gap;
        (self.row_lo, self.row_hi) = if row_embeds.is_empty() { (-0.3, 0.3) } else { (row_lo, row_hi) };
    }

    /// Counters along the back wall, beside the row, with an open gap next to it that closes
    /// with confinement; a fridge at one end once the kitchen is not open; over each counter run
    /// wall cabinets, or over one of them an open shelf.
    fn back_counters(&mut self) {
        let (w, d, c) = (self.w, self.d, self.c);
        let side_gap = lerp(1.1, 0.05, c);
        let fridge_side = if self.rng.next_f64() < 0.5 { -1.0 } else { 1.0 };
        let fridge_near = c >= 0.7;
        let mut runs: Vec<(f64, f64)> = Vec::new();
        for side in [-1.0, 1.0] {
            let (a, b) =
                if side < 0.0 { (-w / 2.0, self.row_lo - side_gap) } else { (self.row_hi + side_gap, w / 2.0) };
            if b - a < 0.3 {
                continue;
            }
            let (mut a, mut b) = (a, b);
            if c >= 0.3 && side == fridge_side && b - a >= 0.8 {
                let fw = 0.72;
                let fx = if fridge_near == (side < 0.0) { b - fw / 2.0 } else { a + fw / 2.0 };
                if fridge_near == (side < 0.0) {
                    b -= fw + 0.02;
                } else {
                    a += fw + 0.02;
                }
                let r = crate::world::procgen::Params { width_m: Some(0.7), depth_m: Some(0.66), ..Default::default() }
                    .resolve(crate::world::procgen::Family::Fridge, self.spec.seed)
                    .expect("fridge parameters are in range");
                let fridge = crate::world::procgen::generate("fridge", &r);
                let mut m = fridge.merged_at_zero();
                let back = m.bounds().map(|(lo, _)| lo.x).unwrap_or(-0.33);
                m.transform(&Isometry3::from_parts(
                    Translation3::new(fx, d / 2.0 + back, 0.0),
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FACING_ROOM),
                ));
                self.meshes.push(("fridge".to_string(), m));
            }
            if b - a >= 0.3 {
                runs.push((a, b));
            }
        }
        let shelf_run =
            if runs.is_empty() { usize::MAX } else { (self.rng.next_f64() * runs.len() as f64) as usize % runs.len() };
        let (front, worktop) = (self.front, self.worktop);
        for (i, &(a, b)) in runs.iter().enumerate() {
            let n = format!("counter_back_{i}");
            self.boxes.push(bx(&n, [a, d / 2.0 - COUNTER_D, 0.0], [b, d / 2.0, COUNTER_H - 0.03], front));
            self.boxes.push(bx(
                &format!("{n}_top"),
                [a, d / 2.0 - COUNTER_D - 0.02, COUNTER_H - 0.03],
                [b, d / 2.0, COUNTER_H],
                worktop,
            ));
            self.surfaces.push(Surface {
                name: format!("{n}_top"),
                centre: [(a + b) / 2.0, d / 2.0 - COUNTER_D + PLACING_DEPTH_M / 2.0, COUNTER_H],
                size: [b - a, PLACING_DEPTH_M],
            });
            if i == shelf_run {
                // An open shelf instead of wall cabinets over this run.
                self.boxes.push(bx(&format!("shelf_{i}"), [a, d / 2.0 - 0.28, 1.40], [b, d / 2.0, 1.43], worktop));
                self.surfaces.push(Surface {
                    name: format!("shelf_{i}"),
                    centre: [(a + b) / 2.0, d / 2.0 - 0.14, 1.43],
                    size: [b - a, 0.28],
                });
            } else {
                self.boxes.push(bx(
                    &format!("upper_cabinet_{i}"),
                    [a, d / 2.0 - 0.35, 1.45],
                    [b, d / 2.0, 2.15],
                    front,
                ));
            }
        }
    }

    /// Counters along the side walls: one from c = 0.4, both from c = 0.75.
    fn side_counters(&mut self) {
        let (w, d, c) = (self.w, self.d, self.c);
        let side_len = lerp(1.4, 2.4, c).min(d - self.row_depth - 1.2);
        let first_side = if self.rng.next_f64() < 0.5 { -1.0 } else { 1.0 };
        for (k, side) in [first_side, -first_side].into_iter().enumerate() {
            if (k == 0 && c < 0.4) || (k == 1 && c < 0.75) || side_len < 0.5 {
                continue;
            }
            let y1 = d / 2.0 - self.row_depth.max(0.75) - 0.05;
            let y0 = y1 - side_len;
            let (x0, x1) = if side < 0.0 { (-w / 2.0, -w / 2.0 + COUNTER_D) } else { (w / 2.0 - COUNTER_D, w / 2.0) };
            // Keep clear of the row and the fridge.
            if x1 > self.row_lo - 0.05 && x0 < self.row_hi + 0.05 {
                continue;
            }
            let n = format!("counter_side_{k}");
            self.boxes.push(bx(&n, [x0, y0, 0.0], [x1, y1, COUNTER_H - 0.03], self.front));
            self.boxes.push(bx(&format!("{n}_top"), [x0, y0, COUNTER_H - 0.03], [x1, y1, COUNTER_H], self.worktop));
            // Its front faces the room (+x on the left wall, -x on the right).
            let front_x = if side < 0.0 { x1 - PLACING_DEPTH_M / 2.0 } else { x0 + PLACING_DEPTH_M / 2.0 };
            self.surfaces.push(Surface {
                name: format!("{n}_top"),
                centre: [front_x, (y0 + y1) / 2.0, COUNTER_H],
                size: [PLACING_DEPTH_M, y1 - y0],
            });
        }
    }

    /// An island an aisle in front of the row (from c = 0.15).
    fn island(&mut self) {
        let (w, d, c) = (self.w, self.d, self.c);
        if c >= 0.15 {
            let aisle = lerp(2.3, 1.05, c);
            let len = lerp(1.2, 2.4, c).min(w - 1.6);
            let depth = lerp(0.8, 1.0, c);
            let y1 = d / 2.0 - self.row_depth - aisle;
            let y0 = y1 - depth;
            let cx = (self.row_lo + self.row_hi) / 2.0 + self.rng.uniform(-0.3, 0.3) * (1.0 - c);
            let (x0, x1) = ((cx - len / 2.0).max(-w / 2.0 + 0.8), (cx + len / 2.0).min(w / 2.0 - 0.8));
            if y0 > -d / 2.0 + 0.8 && x1 - x0 > 0.6 {
                self.boxes.push(bx("island", [x0, y0, 0.0], [x1, y1, COUNTER_H - 0.03], self.front));
                self.boxes.push(bx("island_top", [x0, y0, COUNTER_H - 0.03], [x1, y1, COUNTER_H], self.worktop));
                self.surfaces.push(Surface {
                    name: "island_top".into(),
                    centre: [(x0 + x1) / 2.0, (y0 + y1) / 2.0, COUNTER_H],
                    size: [x1 - x0, y1 - y0],
                });
            }
        }
    }

    /// A table near the front wall in the middle range of confinement, clear of the island and
    /// the side counters.
    fn table(&mut self) {
        let (w, d, c) = (self.w, self.d, self.c);
        if !(0.1..=0.65).contains(&c) {
            return;
        }
        let (tw, td, th) = (1.2, 0.8, 0.75);
        let cx = self.rng.uniform(-w / 2.0 + 1.0, w / 2.0 - 1.0);
        let cy = -d / 2.0 + 0.6 + td / 2.0;
        let (x0, x1, y0, y1) = (cx - tw / 2.0, cx + tw / 2.0, cy - td / 2.0, cy + td / 2.0);
        let clear = self
            .boxes
            .iter()
            .filter(|b| b.name.starts_with("island") || b.name.starts_with("counter_side"))
            .all(|b| x1 <= b.lo().x || x0 >= b.hi().x || y1 <= b.lo().y - 0.6 || y0 >= b.hi().y + 0.6);
        if clear {
            let worktop = self.worktop;
            self.boxes.push(bx("table_top", [x0, y0, th - 0.04], [x1, y1, th], worktop));
            for (i, (lx, ly)) in
                [(x0, y0), (x1 - 0.05, y0), (x0, y1 - 0.05), (x1 - 0.05, y1 - 0.05)].into_iter().enumerate()
            {
                self.boxes.push(bx(
                    &format!("table_leg_{i}"),
                    [lx, ly, 0.0],
                    [lx + 0.05, ly + 0.05, th - 0.04],
                    worktop,
                ));
            }
            self.surfaces.push(Surface { name: "table_top".into(), centre: [cx, cy, th], size: [tw, td] });
        }
    }

    /// Rigid objects on the counter-height surfaces (the wall shelves are out of a mobile
    /// manipulator's reach), clear of every solid and of each other.
    fn rigid_objects(&mut self) {
        let spec = self.spec;
        let mut obstacles: Vec<(Point3<f64>, Point3<f64>)> = self
            .boxes
            .iter()
            .filter(|b| b.name != "floor")
            .map(|b| (Point3::from(b.lo()), Point3::from(b.hi())))
            .collect();
        obstacles.extend(self.meshes.iter().filter_map(|(_, m)| m.bounds()));
        obstacles.extend(self.embedded_boxes.iter().map(|(a, b)| (Point3::from(*a), Point3::from(*b))));
        let within_reach: Vec<Surface> =
            self.surfaces.iter().filter(|s| s.centre[2] <= RIGID_SURFACE_MAX_M).cloned().collect();
        for (i, e) in spec.embed.iter().enumerate().filter(|(_, e)| e.mount == Mount::Surface) {
            let Some((mesh, stable)) = &e.rigid else { continue };
            if let Some((_, pose)) = crate::world::placement::placements_of(
                mesh,
                stable,
                &within_reach,
                &obstacles,
                1,
                spec.seed ^ (0x5u64 << 32) ^ i as u64,
            )
            .into_iter()
            .next()
            {
                let mut m = mesh.clone();
                m.transform(&pose);
                obstacles.extend(m.bounds());
                self.objects.push((e.name.clone(), pose, Mount::Surface));
            }
        }
    }
}
