//! Procedural articulated objects: seven families (hinged cabinet door, drawer unit, wall
//! cabinet, dishwasher, microwave, fridge, oven), each a function of its parameters and a seed,
//! written as URDF with OBJ meshes, inertials and a provenance note.
//!
//! Conventions (every family): the root link is `body`, its frame at the centre of the object's
//! footprint on the floor (z = 0 is the object's bottom), +x pointing out of the front, z up.
//! Seen from the front, the object's right is +y. Doors are `door_link` (`door_top_link` and
//! `door_bottom_link` for the fridge) on `door_joint`; drawers `drawer_<i>_link` on
//! `drawer_<i>_joint` (0 is the lowest); every door and drawer carries a handle link
//! `<part>_handle_link` on a fixed joint. `object.json` lists them. Units: metres, radians,
//! kilograms.
//!
//! Invariants:
//! - Output bytes are a pure function of (family, parameters, seed, [`GENERATOR_VERSION`]).
//!   Parameters left out are drawn from the family's ranges with the seed; the resolved values
//!   are written to `object.json`.
//! - Every part is a box; parts of one link may overlap, parts of different links never do at
//!   any joint state within limits (a moving part keeps at least [`GAP_M`] from the frame when
//!   closed and swings clear of it when open).
//! - Inertials come from the parts' volumes at [`DENSITY_KG_M3`] (handles at steel's density),
//!   combined with the parallel-axis theorem about the link's centre of mass.

use crate::base::files::Files;
use crate::base::rng::Rng;
use crate::model::mesh::{Rgba, TriMesh};
use crate::model::object;
use nalgebra::{Isometry3, Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;

/// Bumped whenever a family's output bytes change.
pub(crate) const GENERATOR_VERSION: u32 = 1;
/// Panel thickness, metres.
pub(crate) const PANEL_M: f64 = 0.018;
/// Gap between a closed door or drawer front and the frame, metres.
pub(crate) const GAP_M: f64 = 0.003;
/// Density of panels (MDF), kg/m^3.
pub(crate) const DENSITY_KG_M3: f64 = 700.0;
/// Density of handles (steel), kg/m^3.
pub(crate) const HANDLE_DENSITY_KG_M3: f64 = 7850.0;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ProcgenError {
    #[error("unknown object generator `{0}` (expected one of: {list})", list = Family::ALL.iter().map(|f| f.name()).collect::<Vec<_>>().join(", "))]
    UnknownFamily(String),
    #[error("{family}: parameter `{name}` = {value}: expected {expected}")]
    Param { family: &'static str, name: &'static str, value: f64, expected: String },
}

/// An object family.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Family {
    /// A base cabinet with one hinged door (left or right) and a shelf.
    CabinetDoor,
    /// A base unit of 2-4 drawers.
    DrawerUnit,
    /// A shallow cabinet hung on a wall, one hinged door, handle near the bottom.
    WallCabinet,
    /// A door hinged at the bottom (the paper's grasp-switching case).
    Dishwasher,
    /// A countertop box with a side-hinged door and a control panel.
    Microwave,
    /// A tall box with a freezer door above the main door, hinged on one side.
    Fridge,
    /// A cooker: bottom-hinged oven door, control strip and hob.
    Oven,
}

impl Family {
    pub const ALL: [Family; 7] = [
        Family::CabinetDoor,
        Family::DrawerUnit,
        Family::WallCabinet,
        Family::Dishwasher,
        Family::Microwave,
        Family::Fridge,
        Family::Oven,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Family::CabinetDoor => "cabinet_door",
            Family::DrawerUnit => "drawer_unit",
            Family::WallCabinet => "wall_cabinet",
            Family::Dishwasher => "dishwasher",
            Family::Microwave => "microwave",
            Family::Fridge => "fridge",
            Family::Oven => "oven",
        }
    }

    pub fn from_name(s: &str) -> Result<Family, ProcgenError> {
        Family::ALL.into_iter().find(|f| f.name() == s).ok_or_else(|| ProcgenError::UnknownFamily(s.to_string()))
    }

    /// Ranges of (width, height, depth) in metres.
    fn size_ranges(self) -> [(f64, f64); 3] {
        match self {
            Family::CabinetDoor => [(0.40, 0.60), (0.70, 0.88), (0.50, 0.60)],
            Family::DrawerUnit => [(0.40, 0.80), (0.70, 0.88), (0.50, 0.60)],
            Family::WallCabinet => [(0.40, 0.80), (0.60, 0.80), (0.30, 0.37)],
            Family::Dishwasher => [(0.58, 0.62), (0.80, 0.86), (0.55, 0.60)],
            Family::Microwave => [(0.45, 0.60), (0.28, 0.35), (0.35, 0.45)],
            Family::Fridge => [(0.60, 0.75), (1.70, 1.90), (0.60, 0.70)],
            Family::Oven => [(0.58, 0.62), (0.85, 0.90), (0.58, 0.62)],
        }
    }
}

/// A handle's shape.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum HandleKind {
    /// A bar on two posts.
    Bar,
    /// A small square knob on a post.
    Knob,
}

/// Which side a door's hinge is on, seen from the front.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum Side {
    Left,
    Right,
}

/// A family's parameters as a pipeline gives them (`[objects.<name>.params]`); every one is
/// optional and drawn from the family's range with the seed when left out.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    pub(crate) width_m: Option<f64>,
    pub(crate) height_m: Option<f64>,
    pub(crate) depth_m: Option<f64>,
    pub(crate) handle: Option<HandleKind>,
    /// Bar handle length, metres.
    pub(crate) handle_length_m: Option<f64>,
    /// Where the handle sits along the door's free edge, as a fraction of the door's height
    /// from its bottom (side-hinged doors only).
    pub(crate) handle_height: Option<f64>,
    pub(crate) hinge: Option<Side>,
    /// Upper joint limit of doors, radians.
    pub(crate) open_limit_rad: Option<f64>,
    /// Drawer travel as a fraction of the drawer's depth.
    pub(crate) travel: Option<f64>,
    /// Number of drawers (drawer units only).
    pub(crate) drawers: Option<u32>,
}

/// Parameters after the seed filled the gaps: what `object.json` records.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Resolved {
    pub(crate) family: Family,
    pub(crate) seed: u64,
    pub(crate) width_m: f64,
    pub(crate) height_m: f64,
    pub(crate) depth_m: f64,
    pub(crate) handle: HandleKind,
    pub(crate) handle_length_m: f64,
    pub(crate) handle_height: f64,
    pub(crate) hinge: Side,
    pub(crate) open_limit_rad: f64,
    pub(crate) travel: f64,
    pub(crate) drawers: u32,
}

impl Params {
    /// Fills the gaps from `family`'s ranges with `seed` and checks every value.
    pub fn resolve(&self, family: Family, seed: u64) -> Result<Resolved, ProcgenError> {
        let mut rng = Rng::derive(seed, 0x000b_1ec7);
        // Every draw happens whether or not the parameter is given, so giving one parameter
        // does not change the others.
        let [w, h, d] = family.size_ranges().map(|(lo, hi)| rng.uniform(lo, hi));
        let handle = if rng.next_f64() < 0.5 { HandleKind::Bar } else { HandleKind::Knob };
        let handle_length = rng.uniform(0.12, 0.30);
        let hinge = if rng.next_f64() < 0.5 { Side::Left } else { Side::Right };
        let limit = rng.uniform(1.6, 1.9);
        let travel = rng.uniform(0.6, 0.8);
        let drawers = 2 + (rng.next_f64() * 3.0) as u32;
        let default_handle_height = match family {
            Family::WallCabinet => 0.12,
            Family::Microwave => 0.5,
            _ => 0.85,
        };
        let (width_m, height_m) = (self.width_m.unwrap_or(w), self.height_m.unwrap_or(h));
        let fits = (width_m.min(height_m) - 0.1).min(0.6 * width_m.min(height_m)).max(0.05);
        let r = Resolved {
            family,
            seed,
            width_m,
            height_m,
            depth_m: self.depth_m.unwrap_or(d),
            // Appliances carry bars; only cabinets take knobs.
            handle: self.handle.unwrap_or(match family {
                Family::CabinetDoor | Family::WallCabinet | Family::DrawerUnit => handle,
                _ => HandleKind::Bar,
            }),
            handle_length_m: self.handle_length_m.unwrap_or(handle_length.min(fits)),
            handle_height: self.handle_height.unwrap_or(default_handle_height),
            hinge: self.hinge.unwrap_or(if family == Family::Microwave { Side::Left } else { hinge }),
            open_limit_rad: self.open_limit_rad.unwrap_or(match family {
                Family::Dishwasher | Family::Oven => 1.5,
                _ => limit,
            }),
            travel: self.travel.unwrap_or(travel),
            drawers: self.drawers.unwrap_or(drawers),
        };
        let name = family.name();
        let check = |pname: &'static str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err(ProcgenError::Param {
                    family: name,
                    name: pname,
                    value: v,
                    expected: format!("a number in [{lo}, {hi}]"),
                })
            }
        };
        check("width_m", r.width_m, 0.2, 2.0)?;
        check("height_m", r.height_m, 0.2, 2.5)?;
        check("depth_m", r.depth_m, 0.2, 1.0)?;
        check("handle_length_m", r.handle_length_m, 0.05, (r.width_m.min(r.height_m) - 0.1).max(0.05))?;
        check("handle_height", r.handle_height, 0.05, 0.95)?;
        let max_open =
            if matches!(family, Family::Dishwasher | Family::Oven) { std::f64::consts::FRAC_PI_2 } else { 2.0 };
        check("open_limit_rad", r.open_limit_rad, 0.1, max_open)?;
        check("travel", r.travel, 0.1, 0.9)?;
        check("drawers", r.drawers as f64, 1.0, 6.0)?;
        Ok(r)
    }
}

/// A box in its link's frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Part {
    pub centre: Vector3<f64>,
    pub size: Vector3<f64>,
    pub(crate) rgba: Rgba,
    pub(crate) density: f64,
}

/// A link of a generated object.
#[derive(Clone, Debug, PartialEq)]
pub struct GenLink {
    pub name: String,
    pub parts: Vec<Part>,
}

/// A joint of a generated object (joint frames are translations of their parent's frame).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct GenJoint {
    pub(crate) name: String,
    /// `revolute`, `prismatic` or `fixed`.
    pub(crate) kind: &'static str,
    pub(crate) parent: usize,
    pub(crate) child: usize,
    pub(crate) xyz: Vector3<f64>,
    pub(crate) axis: Vector3<f64>,
    pub(crate) lower: f64,
    pub(crate) upper: f64,
    /// rad/s or m/s.
    pub(crate) velocity: f64,
}

/// One graspable part: its handle link and the joint it actuates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct Handle {
    pub(crate) link: String,
    pub(crate) joint: String,
    pub(crate) kind: String,
    pub(crate) lower: f64,
    pub(crate) upper: f64,
}

/// A generated object before it is written.
#[derive(Clone, Debug, PartialEq)]
pub struct Generated {
    pub(crate) name: String,
    pub(crate) params: Resolved,
    pub links: Vec<GenLink>,
    pub(crate) joints: Vec<GenJoint>,
}

const WHITE: Rgba = [0.92, 0.92, 0.90, 1.0];
const STEEL: Rgba = [0.62, 0.64, 0.67, 1.0];
const DARK: Rgba = [0.12, 0.12, 0.13, 1.0];
const GLASS: Rgba = [0.20, 0.24, 0.28, 1.0];

fn part(centre: [f64; 3], size: [f64; 3], rgba: Rgba) -> Part {
    Part { centre: Vector3::from(centre), size: Vector3::from(size), rgba, density: DENSITY_KG_M3 }
}

/// A front colour drawn from a small palette of kitchen finishes.
fn front_colour(rng: &mut Rng) -> Rgba {
    const PALETTE: [Rgba; 6] = [
        [0.93, 0.93, 0.91, 1.0],
        [0.55, 0.36, 0.22, 1.0],
        [0.26, 0.33, 0.40, 1.0],
        [0.70, 0.72, 0.68, 1.0],
        [0.36, 0.45, 0.34, 1.0],
        [0.80, 0.70, 0.55, 1.0],
    ];
    PALETTE[(rng.next_f64() * PALETTE.len() as f64) as usize % PALETTE.len()]
}

struct Builder {
    links: Vec<GenLink>,
    joints: Vec<GenJoint>,
}

impl Builder {
    fn link(&mut self, name: &str, parts: Vec<Part>) -> usize {
        self.links.push(GenLink { name: name.into(), parts });
        self.links.len() - 1
    }

    #[allow(clippy::too_many_arguments)]
    fn joint(
        &mut self,
        name: &str,
        kind: &'static str,
        parent: usize,
        child: usize,
        xyz: [f64; 3],
        axis: [f64; 3],
        range: (f64, f64),
        velocity: f64,
    ) {
        self.joints.push(GenJoint {
            name: name.into(),
            kind,
            parent,
            child,
            xyz: Vector3::from(xyz),
            axis: Vector3::from(axis),
            lower: range.0,
            upper: range.1,
            velocity,
        });
    }

    /// A carcass of width w, height h, depth d, its bottom panel at `plinth` above the floor.
    fn carcass(w: f64, h: f64, d: f64, plinth: f64, rgba: Rgba) -> Vec<Part> {
        let t = PANEL_M;
        // Panels touch but never overlap: the sides run the full height, bottom, top and back
        // fit between them.
        let inner = w - 2.0 * t;
        let mut p = vec![
            part([0.0, 0.0, plinth + t / 2.0], [d, inner, t], rgba),
            part([0.0, 0.0, h - t / 2.0], [d, inner, t], rgba),
            part([0.0, -w / 2.0 + t / 2.0, h / 2.0], [d, t, h], rgba),
            part([0.0, w / 2.0 - t / 2.0, h / 2.0], [d, t, h], rgba),
            part(
                [-d / 2.0 + t / 2.0, 0.0, plinth + t + (h - plinth - 2.0 * t) / 2.0],
                [t, inner, h - plinth - 2.0 * t],
                rgba,
            ),
        ];
        if plinth > 0.0 {
            p.push(part([d / 2.0 - 0.05, 0.0, plinth / 2.0], [t, w - 2.0 * t, plinth], DARK));
        }
        p
    }

    /// A handle link on `parent` at `xyz` (on the part's outer surface, +x outward): a bar
    /// along `along` (`'y'` or `'z'`) or a knob.
    fn handle(&mut self, name: &str, parent: usize, xyz: [f64; 3], kind: HandleKind, length: f64, along: char) {
        let standoff = 0.035;
        let post = 0.012;
        let mut parts = Vec::new();
        match kind {
            HandleKind::Knob => {
                parts.push(part([0.0125, 0.0, 0.0], [0.025, post, post], STEEL));
                parts.push(part([0.035, 0.0, 0.0], [0.02, 0.035, 0.035], STEEL));
            }
            HandleKind::Bar => {
                let (bar, offset): ([f64; 3], [f64; 3]) = match along {
                    'y' => ([0.02, length, 0.02], [0.0, length / 2.0 - 0.015, 0.0]),
                    _ => ([0.02, 0.02, length], [0.0, 0.0, length / 2.0 - 0.015]),
                };
                for s in [-1.0, 1.0] {
                    parts.push(part([standoff / 2.0, s * offset[1], s * offset[2]], [standoff, post, post], STEEL));
                }
                parts.push(part([standoff + 0.01, 0.0, 0.0], bar, STEEL));
            }
        }
        for p in &mut parts {
            p.density = HANDLE_DENSITY_KG_M3;
        }
        let child = self.link(name, parts);
        self.joint(&format!("{name}_joint"), "fixed", parent, child, xyz, [1.0, 0.0, 0.0], (0.0, 0.0), 0.0);
    }

    /// A side-hinged door covering the front between heights z0 and z1 of a body of width w and
    /// depth d, with its handle at `handle_height` of the door's height along its free edge.
    #[allow(clippy::too_many_arguments)]
    fn side_door(
        &mut self,
        prefix: &str,
        body: usize,
        r: &Resolved,
        w: f64,
        d: f64,
        z0: f64,
        z1: f64,
        handle_height: f64,
        rgba: Rgba,
    ) {
        let (t, g) = (PANEL_M, GAP_M);
        let dw = w - 2.0 * g;
        let dh = z1 - z0 - 2.0 * g;
        // The hinge axis runs up the door's back edge on the hinge side. Seen from the front the
        // right is +y; opening swings the free edge out to +x.
        let (sy, axis) = match r.hinge {
            Side::Right => (1.0, [0.0, 0.0, 1.0]),
            Side::Left => (-1.0, [0.0, 0.0, -1.0]),
        };
        let door =
            self.link(&format!("{prefix}_link"), vec![part([t / 2.0, -sy * dw / 2.0, dh / 2.0], [t, dw, dh], rgba)]);
        self.joint(
            &format!("{prefix}_joint"),
            "revolute",
            body,
            door,
            [d / 2.0 + g, sy * (w / 2.0 - g), z0 + g],
            axis,
            (0.0, r.open_limit_rad),
            1.0,
        );
        let free = -sy * (dw - 0.05);
        let length = r.handle_length_m.min(dh - 0.1);
        let hz = (handle_height * dh).clamp(length / 2.0 + 0.03, dh - length / 2.0 - 0.03);
        self.handle(&format!("{prefix}_handle_link"), door, [t, free, hz], r.handle, length, 'z');
    }

    /// A door hinged along its bottom edge (dishwasher, oven) between heights z0 and z1.
    #[allow(clippy::too_many_arguments)]
    fn bottom_door(&mut self, body: usize, r: &Resolved, w: f64, d: f64, z0: f64, z1: f64, rgba: Rgba) {
        let (t, g) = (PANEL_M, GAP_M);
        let dw = w - 2.0 * g;
        let dh = z1 - z0 - 2.0 * g;
        let door = self.link("door_link", vec![part([t / 2.0, 0.0, dh / 2.0], [t, dw, dh], rgba)]);
        // Rotation about +y takes the door's top (+z) out to +x.
        self.joint(
            "door_joint",
            "revolute",
            body,
            door,
            [d / 2.0 + g, 0.0, z0 + g],
            [0.0, 1.0, 0.0],
            (0.0, r.open_limit_rad),
            1.0,
        );
        let length = r.handle_length_m.min(dw - 0.1).max(0.3f64.min(dw - 0.1));
        self.handle("door_handle_link", door, [t, 0.0, dh - 0.05], HandleKind::Bar, length, 'y');
    }
}

/// Generates an object of `r.family` named `name`.
pub fn generate(name: &str, r: &Resolved) -> Generated {
    let mut rng = Rng::derive(r.seed, 0x00c0_100e);
    let front = front_colour(&mut rng);
    let (w, h, d) = (r.width_m, r.height_m, r.depth_m);
    let t = PANEL_M;
    let mut b = Builder { links: Vec::new(), joints: Vec::new() };
    match r.family {
        Family::CabinetDoor => {
            let plinth = 0.08;
            let mut parts = Builder::carcass(w, h, d, plinth, WHITE);
            parts.push(part([0.01, 0.0, plinth + (h - plinth) / 2.0], [d - t - 0.02, w - 2.0 * t, t], WHITE));
            let body = b.link("body", parts);
            b.side_door("door", body, r, w, d, plinth, h, r.handle_height, front);
        }
        Family::WallCabinet => {
            let mut parts = Builder::carcass(w, h, d, 0.0, WHITE);
            parts.push(part([0.01, 0.0, h / 2.0], [d - t - 0.02, w - 2.0 * t, t], WHITE));
            let body = b.link("body", parts);
            b.side_door("door", body, r, w, d, 0.0, h, r.handle_height, front);
        }
        Family::DrawerUnit => {
            let plinth = 0.08;
            let body = b.link("body", Builder::carcass(w, h, d, plinth, WHITE));
            let n = r.drawers as usize;
            let span = h - plinth - t;
            let hf = span / n as f64;
            let dd = d - t - 0.03;
            for i in 0..n {
                let z0 = plinth + t + i as f64 * hf;
                let fh = hf - 2.0 * GAP_M;
                let tw = w - 2.0 * t - 0.01;
                let side_h = (fh * 0.6).min(fh - PANEL_M - 0.03);
                let parts = vec![
                    part([t / 2.0, 0.0, fh / 2.0], [t, w - 2.0 * GAP_M, fh], front),
                    part([-dd / 2.0, 0.0, 0.015], [dd, tw, 0.01], WHITE),
                    part([-dd / 2.0, -tw / 2.0 + 0.005, 0.01 + side_h / 2.0], [dd, 0.01, side_h], WHITE),
                    part([-dd / 2.0, tw / 2.0 - 0.005, 0.01 + side_h / 2.0], [dd, 0.01, side_h], WHITE),
                    part([-dd + 0.005, 0.0, 0.01 + side_h / 2.0], [0.01, tw - 0.02, side_h], WHITE),
                ];
                let link = b.link(&format!("drawer_{i}_link"), parts);
                b.joint(
                    &format!("drawer_{i}_joint"),
                    "prismatic",
                    body,
                    link,
                    [d / 2.0 + GAP_M, 0.0, z0 + GAP_M],
                    [1.0, 0.0, 0.0],
                    (0.0, r.travel * dd),
                    0.3,
                );
                let length = r.handle_length_m.min(w - 0.1);
                let kind = r.handle;
                b.handle(&format!("drawer_{i}_handle_link"), link, [t, 0.0, fh * 0.7], kind, length, 'y');
            }
        }
        Family::Dishwasher => {
            let plinth = 0.08;
            let mut parts = Builder::carcass(w, h, d, plinth, STEEL);
            // Racks inside the tub.
            for z in [0.3, 0.6] {
                parts.push(part(
                    [0.0, 0.0, plinth + z * (h - plinth)],
                    [d - 2.0 * t - 0.04, w - 2.0 * t - 0.04, 0.01],
                    STEEL,
                ));
            }
            let body = b.link("body", parts);
            b.bottom_door(body, r, w, d, plinth, h, front);
        }
        Family::Oven => {
            let plinth = 0.08;
            let mut parts = Builder::carcass(w, h, d, plinth, DARK);
            let strip = 0.12;
            // Control strip above the door and a hob on the top.
            parts.push(part([d / 2.0 + t / 2.0, 0.0, h - strip / 2.0 - t], [t, w, strip], STEEL));
            parts.push(part([0.0, 0.0, h + 0.005], [d, w, 0.01], DARK));
            parts.push(part(
                [-0.05, 0.0, plinth + 0.4 * (h - plinth)],
                [d - 2.0 * t - 0.1, w - 2.0 * t - 0.02, 0.01],
                STEEL,
            ));
            let body = b.link("body", parts);
            b.bottom_door(body, r, w, d, plinth, h - strip - t - GAP_M, GLASS);
        }
        Family::Microwave => {
            let mut parts = Builder::carcass(w, h, d, 0.0, WHITE);
            let panel_w = (0.25 * w).max(0.1);
            // The control panel is the front's right (+y) quarter.
            parts.push(part([d / 2.0 + t / 2.0, w / 2.0 - panel_w / 2.0, h / 2.0], [t, panel_w, h], DARK));
            let body = b.link("body", parts);
            // The door covers the rest; it is hinged on the left as microwaves are.
            let door_w = w - panel_w - GAP_M;
            let mut rr = r.clone();
            rr.hinge = Side::Left;
            // Shift the door's frame so its width is door_w, its hinge at the left edge.
            let before = b.links.len();
            b.side_door("door", body, &rr, door_w, d, 0.0, h, r.handle_height, GLASS);
            // side_door placed the hinge at y = -(door_w/2 - g); move it to the body's left edge.
            let j = b.joints.iter_mut().find(|j| j.child == before).expect("door joint");
            j.xyz.y = -(w / 2.0 - GAP_M);
        }
        Family::Fridge => {
            let mut parts = Builder::carcass(w, h, d, 0.02, WHITE);
            for z in [0.3, 0.5, 0.75] {
                parts.push(part([0.0, 0.0, z * h], [d - 2.0 * t - 0.04, w - 2.0 * t, 0.01], WHITE));
            }
            let body = b.link("body", parts);
            let split = 0.02 + 0.68 * (h - 0.02);
            b.side_door("door_bottom", body, r, w, d, 0.02, split, 0.85, front);
            b.side_door("door_top", body, r, w, d, split, h, 0.15, front);
        }
    }
    Generated { name: name.to_string(), params: r.clone(), links: b.links, joints: b.joints }
}

/// Mass, centre of mass and inertia about it (link frame) of a set of boxes.
pub(crate) fn inertial(parts: &[Part]) -> (f64, Vector3<f64>, Matrix3<f64>) {
    let masses: Vec<f64> = parts.iter().map(|p| p.density * p.size.x * p.size.y * p.size.z).collect();
    let m: f64 = masses.iter().sum();
    let com = parts.iter().zip(&masses).fold(Vector3::zeros(), |s, (p, mi)| s + p.centre * *mi) / m;
    let mut inertia = Matrix3::zeros();
    for (p, &mi) in parts.iter().zip(&masses) {
        let s = p.size.component_mul(&p.size);
        inertia += Matrix3::from_diagonal(&Vector3::new(s.y + s.z, s.x + s.z, s.x + s.y)) * (mi / 12.0);
        let r = p.centre - com;
        inertia += (Matrix3::identity() * r.norm_squared() - r * r.transpose()) * mi;
    }
    (m, com, inertia)
}

impl Generated {
    /// The link's merged mesh (with colours when `visual`).
    pub(crate) fn link_mesh(&self, li: usize) -> TriMesh {
        let mut out = TriMesh::default();
        for p in &self.links[li].parts {
            let mut m = TriMesh::cuboid(p.size, p.rgba);
            m.transform(&Isometry3::translation(p.centre.x, p.centre.y, p.centre.z));
            out.append(&m);
        }
        out
    }

    /// Each link's origin at the zero state, in the root's frame (joint frames are pure
    /// translations, and joints are listed parents first).
    pub(crate) fn zero_origins(&self) -> Vec<Vector3<f64>> {
        let mut p = vec![Vector3::zeros(); self.links.len()];
        for j in &self.joints {
            p[j.child] = p[j.parent] + j.xyz;
        }
        p
    }

    /// Link `li`'s mesh at the zero state, in the root's frame.
    #[cfg(test)]
    pub(crate) fn link_mesh_at_zero(&self, li: usize) -> TriMesh {
        self.mesh_at(li, &self.zero_origins()[li])
    }

    fn mesh_at(&self, li: usize, o: &Vector3<f64>) -> TriMesh {
        let mut m = self.link_mesh(li);
        m.transform(&Isometry3::translation(o.x, o.y, o.z));
        m
    }

    /// Every link's mesh at the zero state, merged (a static appliance in a scene).
    pub(crate) fn merged_at_zero(&self) -> TriMesh {
        let mut out = TriMesh::default();
        for (li, o) in self.zero_origins().iter().enumerate() {
            out.append(&self.mesh_at(li, o));
        }
        out
    }

    /// The handles with the joint each one's part moves on.
    pub(crate) fn handles(&self) -> Vec<Handle> {
        let mut out = Vec::new();
        for j in self.joints.iter().filter(|j| j.kind == "fixed" && self.links[j.child].name.ends_with("_handle_link"))
        {
            // The handle's parent part hangs on a movable joint.
            if let Some(pj) = self.joints.iter().find(|k| k.child == j.parent && k.kind != "fixed") {
                out.push(Handle {
                    link: self.links[j.child].name.clone(),
                    joint: pj.name.clone(),
                    kind: pj.kind.to_string(),
                    lower: pj.lower,
                    upper: pj.upper,
                });
            }
        }
        out
    }

    fn mesh_stem(li: usize, link: &str, kind: &str) -> String {
        format!("{li:03}_{link}.{kind}")
    }

    /// The URDF text (meshes referenced as `meshes/...`, relative to it).
    pub(crate) fn urdf(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "<?xml version=\"1.0\"?>");
        let _ = writeln!(
            s,
            "<!-- Generated by automoma (generator `{}` v{GENERATOR_VERSION}, seed {}); see SOURCE.txt. Metres, radians, kilograms. -->",
            self.params.family.name(),
            self.params.seed
        );
        let _ = writeln!(s, "<robot name=\"{}\">", self.name);
        for (li, l) in self.links.iter().enumerate() {
            let (m, c, i) = inertial(&l.parts);
            let _ = writeln!(s, "  <link name=\"{}\">", l.name);
            let _ = writeln!(
                s,
                "    <inertial>\n      <origin xyz=\"{} {} {}\" rpy=\"0 0 0\"/>\n      <mass value=\"{m}\"/>",
                c.x, c.y, c.z
            );
            let _ = writeln!(
                s,
                "      <inertia ixx=\"{}\" ixy=\"{}\" ixz=\"{}\" iyy=\"{}\" iyz=\"{}\" izz=\"{}\"/>\n    </inertial>",
                i[(0, 0)],
                i[(0, 1)],
                i[(0, 2)],
                i[(1, 1)],
                i[(1, 2)],
                i[(2, 2)]
            );
            for kind in ["visual", "collision"] {
                let _ = writeln!(
                    s,
                    "    <{kind}>\n      <origin xyz=\"0 0 0\" rpy=\"0 0 0\"/>\n      <geometry><mesh filename=\"meshes/{}.obj\"/></geometry>\n    </{kind}>",
                    Self::mesh_stem(li, &l.name, kind)
                );
            }
            let _ = writeln!(s, "  </link>");
        }
        for j in &self.joints {
            let _ = writeln!(s, "  <joint name=\"{}\" type=\"{}\">", j.name, j.kind);
            let _ = writeln!(
                s,
                "    <parent link=\"{}\"/>\n    <child link=\"{}\"/>",
                self.links[j.parent].name, self.links[j.child].name
            );
            let _ = writeln!(s, "    <origin xyz=\"{} {} {}\" rpy=\"0 0 0\"/>", j.xyz.x, j.xyz.y, j.xyz.z);
            if j.kind != "fixed" {
                let _ = writeln!(s, "    <axis xyz=\"{} {} {}\"/>", j.axis.x, j.axis.y, j.axis.z);
                let _ = writeln!(
                    s,
                    "    <limit lower=\"{}\" upper=\"{}\" effort=\"50\" velocity=\"{}\"/>",
                    j.lower, j.upper, j.velocity
                );
            }
            let _ = writeln!(s, "  </joint>");
        }
        s.push_str("</robot>\n");
        s
    }

    /// The provenance note: what made these files, and that nothing third-party is in them.
    pub(crate) fn provenance(&self) -> String {
        format!(
            "Generated by automoma's procedural object generator `{}` (version {GENERATOR_VERSION}) with seed {}.\n\
             Every mesh and number in this folder was computed by automoma from the parameters in object.json;\n\
             no third-party content is included. Released under the Apache License, Version 2.0, like automoma.\n",
            self.params.family.name(),
            self.params.seed
        )
    }

    /// `object.urdf`, `meshes/*.obj|.mtl`, `object.json` and `SOURCE.txt`.
    pub fn files(&self) -> Files {
        let mut out = Files::new();
        out.put(object::files::URDF, self.urdf());
        for (li, l) in self.links.iter().enumerate() {
            let mesh = self.link_mesh(li);
            for kind in ["visual", "collision"] {
                object::put_mesh(&mut out, &Self::mesh_stem(li, &l.name, kind), &mesh);
            }
        }
        let record = serde_json::json!({ "generator": self.params.family.name(), "version": GENERATOR_VERSION, "params": self.params, "handles": self.handles() });
        out.put(object::files::RECORD, serde_json::to_string_pretty(&record).expect("json"));
        out.put(object::files::SOURCE, self.provenance());
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_family_resolves_and_writes_the_same_bytes_twice() {
        for f in Family::ALL {
            let r = Params::default().resolve(f, 7).unwrap();
            let a = generate("x", &r).urdf();
            let b = generate("x", &Params::default().resolve(f, 7).unwrap()).urdf();
            assert_eq!(a, b);
            assert_ne!(
                a,
                generate("x", &Params::default().resolve(f, 8).unwrap()).urdf(),
                "{f:?}: the seed must matter"
            );
            assert!(!generate("x", &r).handles().is_empty(), "{f:?} has no handle");
        }
    }

    #[test]
    fn a_given_parameter_does_not_move_the_others() {
        let a = Params::default().resolve(Family::CabinetDoor, 3).unwrap();
        let b = Params { width_m: Some(0.5), ..Params::default() }.resolve(Family::CabinetDoor, 3).unwrap();
        assert_eq!(b.width_m, 0.5);
        assert_eq!((a.height_m, a.depth_m, a.hinge, a.handle), (b.height_m, b.depth_m, b.hinge, b.handle));
        let e = Params { open_limit_rad: Some(3.5), ..Params::default() }.resolve(Family::Dishwasher, 3).unwrap_err();
        assert!(e.to_string().contains("open_limit_rad"), "{e}");
    }

    #[test]
    fn inertia_of_one_box_is_the_textbook_one() {
        let p = part([1.0, 2.0, 3.0], [0.1, 0.2, 0.3], WHITE);
        let (m, c, i) = inertial(&[p]);
        assert!((m - 700.0 * 0.006).abs() < 1e-12);
        assert_eq!(c, Vector3::new(1.0, 2.0, 3.0));
        assert!((i[(0, 0)] - m / 12.0 * (0.04 + 0.09)).abs() < 1e-12);
        assert!(i[(0, 1)].abs() < 1e-15);
    }
}
