//! Rigid objects for pick and place (paper 4.1): a watertight mesh, parallel-gripper grasps in
//! the object's frame, and the object's stable resting poses; procedural families (box, can,
//! bottle, mug, bowl) and any watertight mesh a user brings.
//!
//! Conventions: the object's frame is at the centre of its footprint on its base (z = 0 is the
//! bottom, z up). A grasp is a TCP pose in the object's frame with the same gripper convention
//! as [`crate::world::grasp`] (+z approach into the object, +y the fingers' closing direction). Units:
//! metres, radians, kilograms.
//!
//! Invariants:
//! - A mesh is accepted only when it is watertight: after welding vertices that coincide, every
//!   edge is shared by exactly two triangles running it in opposite directions. Inward-facing
//!   meshes are flipped; anything else is refused with the count and place of the bad edges.
//! - Output bytes are a pure function of (family, parameters, seed) or of the user's mesh bytes.
//! - A stable pose is a face of the convex hull that the centre of mass projects into, at least
//!   [`STABLE_MARGIN_M`] inside its edges.

use crate::base::files::Files;
use crate::base::rng::Rng;
use crate::model::mesh::{Rgba, TriMesh};
use crate::model::object;
use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Widest opening of the parallel gripper the grasps are made for (Franka hand), metres.
pub(crate) const MAX_OPENING_M: f64 = 0.08;
/// Finger length, metres: how deep a grasp may reach past the object's surface.
pub(crate) const FINGER_DEPTH_M: f64 = 0.04;
/// A stable pose keeps the centre of mass at least this far inside its support face, metres.
pub(crate) const STABLE_MARGIN_M: f64 = 0.005;
/// Density used for inertials, kg/m^3 (water; rigid objects are household items).
pub(crate) const DENSITY_KG_M3: f64 = 1000.0;
/// Segments around the axis of revolved shapes.
pub(crate) const SEGMENTS: usize = 32;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RigidError {
    #[error("unknown rigid object generator `{0}` (expected one of: box, can, bottle, mug, bowl, mesh)")]
    UnknownFamily(String),
    #[error(
        "{what}: not watertight: {bad} of {edges} edges are not shared by exactly two oppositely wound triangles (first near [{x:.4}, {y:.4}, {z:.4}] m)"
    )]
    NotWatertight { what: String, bad: usize, edges: usize, x: f64, y: f64, z: f64 },
    #[error("{what}: the mesh is empty or has no volume")]
    Empty { what: String },
    #[error("{what}: {source}")]
    Mesh { what: String, source: crate::model::mesh::MeshError },
    #[error("{family}: parameter `{name}` = {value}: expected {expected}")]
    Param { family: &'static str, name: &'static str, value: f64, expected: &'static str },
    #[error("{what}: no parallel-gripper grasp fits (widest opening {MAX_OPENING_M} m)")]
    NoGrasp { what: String },
}

/// A rigid object family.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RigidFamily {
    Box,
    Can,
    Bottle,
    Mug,
    Bowl,
    /// A user's mesh (the `mesh` input).
    Mesh,
}

impl RigidFamily {
    pub(crate) const ALL: [RigidFamily; 6] = [
        RigidFamily::Box,
        RigidFamily::Can,
        RigidFamily::Bottle,
        RigidFamily::Mug,
        RigidFamily::Bowl,
        RigidFamily::Mesh,
    ];

    pub fn name(self) -> &'static str {
        match self {
            RigidFamily::Box => "box",
            RigidFamily::Can => "can",
            RigidFamily::Bottle => "bottle",
            RigidFamily::Mug => "mug",
            RigidFamily::Bowl => "bowl",
            RigidFamily::Mesh => "mesh",
        }
    }

    /// Whether the family's shapes are revolved about the object's z axis (the lathe's), so a
    /// turn about that axis rests, collides and grasps alike (to the [`SEGMENTS`] facets).
    pub(crate) fn is_axially_symmetric(self) -> bool {
        matches!(self, RigidFamily::Can | RigidFamily::Bottle | RigidFamily::Bowl)
    }

    pub(crate) fn from_name(s: &str) -> Result<RigidFamily, RigidError> {
        RigidFamily::ALL.into_iter().find(|f| f.name() == s).ok_or_else(|| RigidError::UnknownFamily(s.to_string()))
    }
}

/// A rigid family's parameters (`[objects.<name>.params]`), drawn from the family's ranges with
/// the seed when left out: `radius_m` for round families, `size_m` for boxes, `height_m`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigidParams {
    pub(crate) radius_m: Option<f64>,
    pub(crate) height_m: Option<f64>,
    pub(crate) size_m: Option<[f64; 3]>,
    /// Wall thickness of mugs and bowls, metres.
    pub(crate) wall_m: Option<f64>,
}

/// A resting pose on a horizontal surface: the object's orientation, the height of its frame
/// above the surface, and how safe it is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StablePose {
    /// `[qw, qx, qy, qz]` of the object in a frame whose z is the surface normal.
    pub(crate) rotation: [f64; 4],
    /// Height of the object's frame above the surface, metres.
    pub z_m: f64,
    /// Distance of the projected centre of mass from the support polygon's edge, metres.
    pub(crate) margin_m: f64,
    /// Support polygon area, m^2.
    pub area_m2: f64,
}

impl StablePose {
    /// The object's orientation resting so ([`StablePose::rotation`] as a unit quaternion).
    pub(crate) fn orientation(&self) -> nalgebra::UnitQuaternion<f64> {
        let [w, i, j, k] = self.rotation;
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, i, j, k))
    }
}

/// The most upright of `stable` when one is upright, else the best supported.
pub(crate) fn preferred_pose(stable: &[StablePose]) -> Option<&StablePose> {
    let up = |p: &StablePose| 1.0 - 2.0 * (p.rotation[1] * p.rotation[1] + p.rotation[2] * p.rotation[2]);
    stable.iter().find(|p| up(p) > 0.999).or(stable.first())
}

/// A generated or imported rigid object.
#[derive(Clone, Debug)]
pub struct Rigid {
    pub(crate) name: String,
    pub(crate) family: RigidFamily,
    pub(crate) seed: u64,
    /// Resolved parameters as written to `object.json`.
    pub(crate) params: serde_json::Value,
    pub mesh: TriMesh,
    pub(crate) grasps: Vec<Isometry3<f64>>,
    pub stable: Vec<StablePose>,
}

/// A solid of revolution about z from a profile of (r, z) points. A profile that starts and ends
/// on the axis (r = 0) is closed by poles; one that does not (`closed_loop`) wraps round (a
/// torus). Orientation is made outward afterwards.
pub(crate) fn lathe(profile: &[(f64, f64)], segments: usize, closed_loop: bool, rgba: Rgba) -> TriMesh {
    let mut m = TriMesh { materials: vec![rgba], ..TriMesh::default() };
    let mut ring: Vec<Vec<u32>> = Vec::new();
    for &(r, z) in profile {
        if r == 0.0 {
            m.vertices.push(Point3::new(0.0, 0.0, z));
            ring.push(vec![(m.vertices.len() - 1) as u32; segments]);
        } else {
            let start = m.vertices.len() as u32;
            for k in 0..segments {
                let a = std::f64::consts::TAU * k as f64 / segments as f64;
                m.vertices.push(Point3::new(r * a.cos(), r * a.sin(), z));
            }
            ring.push((0..segments as u32).map(|k| start + k).collect());
        }
    }
    let n = profile.len();
    let pairs = if closed_loop { n } else { n - 1 };
    for i in 0..pairs {
        let (a, b) = (&ring[i], &ring[(i + 1) % n]);
        for k in 0..segments {
            let k1 = (k + 1) % segments;
            for t in [[a[k], b[k], b[k1]], [a[k], b[k1], a[k1]]] {
                if t[0] != t[1] && t[1] != t[2] && t[0] != t[2] {
                    m.triangles.push(t);
                }
            }
        }
    }
    m.material = vec![0; m.triangles.len()];
    if signed_volume(&m) < 0.0 {
        m.triangles.iter_mut().for_each(|t| t.swap(1, 2));
    }
    m
}

/// Signed volume enclosed by a mesh (positive when its triangles face outward), m^3.
pub(crate) fn signed_volume(m: &TriMesh) -> f64 {
    m.triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| m.vertices[i as usize].coords);
            a.dot(&b.cross(&c)) / 6.0
        })
        .sum()
}

/// Volume centroid of a closed mesh.
pub(crate) fn volume_centroid(m: &TriMesh) -> Point3<f64> {
    let (mut v, mut c) = (0.0, Vector3::zeros());
    for t in &m.triangles {
        let [a, b, cc] = t.map(|i| m.vertices[i as usize].coords);
        let dv = a.dot(&b.cross(&cc)) / 6.0;
        v += dv;
        c += (a + b + cc) * (dv / 4.0);
    }
    Point3::from(c / v)
}

/// Welds coinciding vertices (to 1e-7 m) and checks that the mesh is watertight; flips an
/// inward-facing mesh. `what` names the mesh in errors.
pub fn check_watertight(mut m: TriMesh, what: &str) -> Result<TriMesh, RigidError> {
    let key = |p: &Point3<f64>| [(p.x * 1e7).round() as i64, (p.y * 1e7).round() as i64, (p.z * 1e7).round() as i64];
    let mut index: HashMap<[i64; 3], u32> = HashMap::new();
    let mut welded = Vec::new();
    let remap: Vec<u32> = m
        .vertices
        .iter()
        .map(|p| {
            *index.entry(key(p)).or_insert_with(|| {
                welded.push(*p);
                (welded.len() - 1) as u32
            })
        })
        .collect();
    let mut tris = Vec::new();
    let mut mats = Vec::new();
    for (t, mat) in m.triangles.iter().zip(&m.material) {
        let t = t.map(|i| remap[i as usize]);
        if t[0] != t[1] && t[1] != t[2] && t[0] != t[2] {
            tris.push(t);
            mats.push(*mat);
        }
    }
    if tris.is_empty() {
        return Err(RigidError::Empty { what: what.into() });
    }
    // Directed edge counts: a closed, consistently wound surface uses each edge once each way.
    let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
    for t in &tris {
        for e in 0..3 {
            *directed.entry((t[e], t[(e + 1) % 3])).or_default() += 1;
        }
    }
    let mut bad: Vec<(u32, u32)> =
        directed.iter().filter(|&(&(a, b), &n)| n != 1 || directed.get(&(b, a)) != Some(&1)).map(|(e, _)| *e).collect();
    if !bad.is_empty() {
        bad.sort();
        let p = welded[bad[0].0 as usize];
        return Err(RigidError::NotWatertight {
            what: what.into(),
            bad: bad.len(),
            edges: directed.len(),
            x: p.x,
            y: p.y,
            z: p.z,
        });
    }
    m.vertices = welded;
    m.triangles = tris;
    m.material = mats;
    let v = signed_volume(&m);
    if v.abs() < 1e-12 {
        return Err(RigidError::Empty { what: what.into() });
    }
    if v < 0.0 {
        m.triangles.iter_mut().for_each(|t| t.swap(1, 2));
    }
    Ok(m)
}

/// The TCP pose approaching along `approach` (unit, into the object) with the fingers closing
/// along `closing` (unit, perpendicular), at `at`.
fn tcp(at: Point3<f64>, approach: Vector3<f64>, closing: Vector3<f64>) -> Isometry3<f64> {
    let z = approach.normalize();
    let y = (closing - z * closing.dot(&z)).normalize();
    let x = y.cross(&z);
    let r = UnitQuaternion::from_rotation_matrix(&Rotation3::from_basis_unchecked(&[x, y, z]));
    Isometry3::from_parts(Translation3::from(at.coords), r)
}

/// Extent along `axis` of the mesh's cross-section at height `z` (where triangle edges cross
/// it), together with the vertices within `band` of it: (min, max).
fn slice_extent(m: &TriMesh, z: f64, band: f64, axis: &Vector3<f64>) -> Option<(f64, f64)> {
    let mut out: Option<(f64, f64)> = None;
    let mut add = |p: Vector3<f64>| {
        let d = p.dot(axis);
        out = Some(match out {
            None => (d, d),
            Some((a, b)) => (a.min(d), b.max(d)),
        });
    };
    for v in m.vertices.iter().filter(|v| (v.z - z).abs() <= band) {
        add(v.coords);
    }
    for t in &m.triangles {
        for e in 0..3 {
            let (a, b) = (m.vertices[t[e] as usize], m.vertices[t[(e + 1) % 3] as usize]);
            if (a.z - z) * (b.z - z) < 0.0 {
                let s = (z - a.z) / (b.z - a.z);
                add(a.coords + (b - a) * s);
            }
        }
    }
    out
}

/// Side grasps (horizontal approach at several heights and yaws) and top grasps (straight down)
/// wherever the gripper's opening spans the object; rim grasps for open vessels
/// (`rim = Some((radius at the wall's middle, wall thickness, rim height))`).
pub(crate) fn grasps(m: &TriMesh, rim: Option<(f64, f64, f64)>) -> Vec<Isometry3<f64>> {
    let Some((lo, hi)) = m.bounds() else { return Vec::new() };
    let h = hi.z - lo.z;
    let mut out = Vec::new();
    let yaws = 8;
    for frac in [0.35, 0.5, 0.65] {
        let z = lo.z + frac * h;
        let band = 0.005;
        for k in 0..yaws {
            let a = std::f64::consts::TAU * k as f64 / yaws as f64;
            let approach = Vector3::new(-a.cos(), -a.sin(), 0.0);
            let closing = Vector3::new(-a.sin(), a.cos(), 0.0);
            let (Some((c0, c1)), Some((d0, d1))) =
                (slice_extent(m, z, band, &closing), slice_extent(m, z, band, &approach))
            else {
                continue;
            };
            if c1 - c0 > MAX_OPENING_M - 0.005 {
                continue;
            }
            // The TCP sits mid-way across; along the approach, at the middle or a finger's
            // depth past the near surface, whichever is shallower.
            let near = d0; // the approach points inward, so the near surface is the minimum
            let depth = ((d1 - d0) / 2.0).min(FINGER_DEPTH_M * 0.75);
            let at = Point3::from(closing * ((c0 + c1) / 2.0) + approach * (near + depth) + Vector3::z() * z);
            out.push(tcp(at, approach, closing));
        }
    }
    // Top grasps: straight down, closing across the footprint.
    for k in 0..4 {
        let a = std::f64::consts::PI * k as f64 / 4.0;
        let closing = Vector3::new(a.cos(), a.sin(), 0.0);
        let Some((c0, c1)) = slice_extent(m, hi.z - 0.01, 0.02, &closing) else { continue };
        if c1 - c0 <= MAX_OPENING_M - 0.005 && rim.is_none() {
            let at = Point3::new(0.0, 0.0, 0.0)
                + closing * ((c0 + c1) / 2.0)
                + Vector3::z() * (hi.z - (FINGER_DEPTH_M * 0.75).min(h / 2.0));
            out.push(tcp(at, -Vector3::z(), closing));
        }
    }
    if let Some((r, wall, top)) = rim
        && wall < MAX_OPENING_M
    {
        for k in 0..yaws {
            let a = std::f64::consts::TAU * k as f64 / yaws as f64;
            let radial = Vector3::new(a.cos(), a.sin(), 0.0);
            let at = Point3::from(radial * r + Vector3::z() * (top - 0.015));
            out.push(tcp(at, -Vector3::z(), radial));
        }
    }
    out
}

/// The stable resting poses of a closed mesh, best supported first.
pub(crate) fn stable_poses(m: &TriMesh) -> Vec<StablePose> {
    let com = volume_centroid(m);
    let pts: Vec<parry3d::math::Vector> =
        m.vertices.iter().map(|p| parry3d::math::Vector::new(p.x as f32, p.y as f32, p.z as f32)).collect();
    let Ok((hv, ht)) = parry3d::transformation::try_convex_hull(&pts) else { return Vec::new() };
    let hv: Vec<Point3<f64>> = hv.iter().map(|p| Point3::new(p.x as f64, p.y as f64, p.z as f64)).collect();
    // Group hull triangles into faces by normal.
    let mut faces: Vec<(Vector3<f64>, Vec<[u32; 3]>)> = Vec::new();
    for t in &ht {
        let [a, b, c] = t.map(|i| hv[i as usize]);
        let n = (b - a).cross(&(c - a));
        if n.norm() < 1e-12 {
            continue;
        }
        let n = n.normalize();
        match faces.iter_mut().find(|(fnorm, _)| fnorm.dot(&n) > 0.9995) {
            Some(f) => f.1.push(*t),
            None => faces.push((n, vec![*t])),
        }
    }
    let mut out = Vec::new();
    for (n, tris) in &faces {
        // Project the centre of mass along the normal onto the face's plane.
        let a = hv[tris[0][0] as usize];
        let p = com - n * (com - a).dot(n);
        let inside = tris.iter().any(|t| {
            let [a, b, c] = t.map(|i| hv[i as usize]);
            let s = |u: &Point3<f64>, v: &Point3<f64>| (v - u).cross(&(p - u)).dot(n);
            s(&a, &b) >= 0.0 && s(&b, &c) >= 0.0 && s(&c, &a) >= 0.0
        });
        if !inside {
            continue;
        }
        // Boundary edges (used once within the face) bound the support polygon.
        let mut count: HashMap<(u32, u32), u32> = HashMap::new();
        for t in tris {
            for e in 0..3 {
                let (u, v) = (t[e], t[(e + 1) % 3]);
                *count.entry((u.min(v), u.max(v))).or_default() += 1;
            }
        }
        let margin = count
            .iter()
            .filter(|(_, c)| **c == 1)
            .map(|((u, v), _)| {
                let (a, b) = (hv[*u as usize], hv[*v as usize]);
                let ab = b - a;
                let t = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
                (a + ab * t - p).norm()
            })
            .fold(f64::INFINITY, f64::min);
        if margin < STABLE_MARGIN_M {
            continue;
        }
        let area: f64 = tris
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| hv[i as usize]);
                (b - a).cross(&(c - a)).norm() / 2.0
            })
            .sum();
        // Rotate the face's outward normal onto -z; the object then rests on it.
        let rot = UnitQuaternion::rotation_between(n, &-Vector3::z())
            .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
        let z = -m.vertices.iter().map(|v| (rot * v).z).fold(f64::INFINITY, f64::min);
        out.push(StablePose { rotation: [rot.w, rot.i, rot.j, rot.k], z_m: z, margin_m: margin, area_m2: area });
    }
    // Larger support first; among supports of about the same area (a mug on its base or its
    // rim), the one closest to upright.
    let upright = |p: &StablePose| 1.0 - 2.0 * (p.rotation[1] * p.rotation[1] + p.rotation[2] * p.rotation[2]);
    out.sort_by(|a, b| {
        if (a.area_m2 - b.area_m2).abs() <= 0.02 * a.area_m2.max(b.area_m2) {
            upright(b).total_cmp(&upright(a)).then(b.area_m2.total_cmp(&a.area_m2))
        } else {
            b.area_m2.total_cmp(&a.area_m2)
        }
    });
    out
}

impl Rigid {
    /// Generates a member of a procedural family.
    pub fn generate(name: &str, family: RigidFamily, p: &RigidParams, seed: u64) -> Result<Rigid, RigidError> {
        let mut rng = Rng::derive(seed, 0x121_61d);
        let fam = family.name();
        let pick = |given: Option<f64>, rng: &mut Rng, lo: f64, hi: f64| {
            let drawn = rng.uniform(lo, hi);
            given.unwrap_or(drawn)
        };
        let check = |pname: &'static str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(v)
            } else {
                Err(RigidError::Param {
                    family: fam,
                    name: pname,
                    value: v,
                    expected: "a size within the family's range (see `rigid` docs)",
                })
            }
        };
        let colour: Rgba =
            [rng.uniform(0.2, 0.9) as f32, rng.uniform(0.2, 0.9) as f32, rng.uniform(0.2, 0.9) as f32, 1.0];
        let (mesh, rim, params) = match family {
            RigidFamily::Box => {
                let drawn = [rng.uniform(0.04, 0.07), rng.uniform(0.06, 0.15), rng.uniform(0.05, 0.2)];
                let s = p.size_m.unwrap_or(drawn);
                for v in s {
                    check("size_m", v, 0.01, 0.5)?;
                }
                let mut m = TriMesh::cuboid(Vector3::from(s), colour);
                m.transform(&Isometry3::translation(0.0, 0.0, s[2] / 2.0));
                (m, None, serde_json::json!({ "size_m": s }))
            }
            RigidFamily::Can | RigidFamily::Bottle => {
                let (rl, rh, hl, hh) =
                    if family == RigidFamily::Can { (0.026, 0.038, 0.08, 0.16) } else { (0.03, 0.038, 0.18, 0.30) };
                let r = check("radius_m", pick(p.radius_m, &mut rng, rl, rh), 0.005, 0.2)?;
                let h = check("height_m", pick(p.height_m, &mut rng, hl, hh), 0.01, 0.6)?;
                let profile: Vec<(f64, f64)> = if family == RigidFamily::Can {
                    vec![(0.0, 0.0), (r * 0.9, 0.0), (r, 0.006), (r, h - 0.006), (r * 0.9, h), (0.0, h)]
                } else {
                    let neck = (r * 0.4).max(0.012);
                    vec![(0.0, 0.0), (r, 0.0), (r, 0.6 * h), (neck, 0.82 * h), (neck, h), (0.0, h)]
                };
                (lathe(&profile, SEGMENTS, false, colour), None, serde_json::json!({ "radius_m": r, "height_m": h }))
            }
            RigidFamily::Mug | RigidFamily::Bowl => {
                let (rl, rh, hl, hh) =
                    if family == RigidFamily::Mug { (0.035, 0.045, 0.08, 0.11) } else { (0.06, 0.09, 0.05, 0.08) };
                let r = check("radius_m", pick(p.radius_m, &mut rng, rl, rh), 0.01, 0.3)?;
                let h = check("height_m", pick(p.height_m, &mut rng, hl, hh), 0.01, 0.4)?;
                let w = check("wall_m", pick(p.wall_m, &mut rng, 0.006, 0.009), 0.002, r / 2.0)?;
                let profile: Vec<(f64, f64)> = if family == RigidFamily::Mug {
                    vec![(0.0, 0.0), (r, 0.0), (r, h), (r - w, h), (r - w, w), (0.0, w)]
                } else {
                    let rb = r * 0.55;
                    vec![(0.0, 0.0), (rb, 0.0), (r, h), (r - w, h), (rb - w, w), (0.0, w)]
                };
                let mut m = lathe(&profile, SEGMENTS, false, colour);
                if family == RigidFamily::Mug {
                    // The handle: a closed ring (torus of square section) on the side, sunk into
                    // the wall; its own closed shell.
                    let (major, half) = (0.025, ((w - 0.001) / 2.0).min(0.005));
                    let mut ring = lathe(
                        &[(major - half, -0.006), (major + half, -0.006), (major + half, 0.006), (major - half, 0.006)],
                        24,
                        true,
                        colour,
                    );
                    let centre = Vector3::new(r - w + major + half + 0.0005, 0.0, h * 0.55);
                    ring.transform(&Isometry3::from_parts(
                        Translation3::from(centre),
                        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
                    ));
                    m.append(&ring);
                }
                (m, Some((r - w / 2.0, w, h)), serde_json::json!({ "radius_m": r, "height_m": h, "wall_m": w }))
            }
            RigidFamily::Mesh => {
                return Err(RigidError::UnknownFamily("mesh (needs a mesh file: use Rigid::from_mesh)".into()));
            }
        };
        Rigid::finish(name, &format!("rigid object `{name}`"), family, seed, params, mesh, rim)
    }

    /// Imports a user's mesh (any format [`TriMesh::load`] reads), refusing one that is not
    /// watertight. Its frame is moved so the footprint's centre is the origin and its bottom is
    /// z = 0.
    pub fn from_mesh(name: &str, file: &std::path::Path, scale: f64) -> Result<Rigid, RigidError> {
        let what = file.display().to_string();
        let mut m = TriMesh::load(file, Vector3::repeat(scale))
            .map_err(|e| RigidError::Mesh { what: what.clone(), source: e })?;
        if let Some((lo, hi)) = m.bounds() {
            m.transform(&Isometry3::translation(-(lo.x + hi.x) / 2.0, -(lo.y + hi.y) / 2.0, -lo.z));
        }
        Rigid::finish(
            name,
            &format!("rigid object `{name}` ({what})"),
            RigidFamily::Mesh,
            0,
            serde_json::json!({ "file": file.file_name().map(|f| f.to_string_lossy().into_owned()), "scale": scale }),
            m,
            None,
        )
    }

    fn finish(
        name: &str,
        what: &str,
        family: RigidFamily,
        seed: u64,
        params: serde_json::Value,
        mesh: TriMesh,
        rim: Option<(f64, f64, f64)>,
    ) -> Result<Rigid, RigidError> {
        let what = what.to_string();
        let mesh = check_watertight(mesh, &what)?;
        let grasps = grasps(&mesh, rim);
        if grasps.is_empty() {
            return Err(RigidError::NoGrasp { what });
        }
        let stable = stable_poses(&mesh);
        Ok(Rigid { name: name.into(), family, seed, params, mesh, grasps, stable })
    }

    /// Mass (kg), centre of mass and inertia about it, by integrating the closed mesh.
    pub(crate) fn inertial(&self) -> (f64, Point3<f64>, nalgebra::Matrix3<f64>) {
        let m = &self.mesh;
        let c = volume_centroid(m);
        let vol = signed_volume(m);
        // Second moments by signed tetrahedra from the centroid (canonical tetrahedron formula).
        let mut cov = nalgebra::Matrix3::zeros();
        for t in &m.triangles {
            let [a, b, d] = t.map(|i| m.vertices[i as usize] - c);
            let det = a.dot(&b.cross(&d));
            let s = a + b + d;
            cov += (a * a.transpose() + b * b.transpose() + d * d.transpose() + s * s.transpose()) * (det / 120.0);
        }
        let mass = DENSITY_KG_M3 * vol;
        let cov = cov * DENSITY_KG_M3;
        let inertia = nalgebra::Matrix3::identity() * cov.trace() - cov;
        (mass, c, inertia)
    }

    /// Writes `object.urdf` (one link `body`), its meshes, `object.json`, `grasps.json`,
    /// `stable.json` and `SOURCE.txt`.
    pub fn files(&self) -> Files {
        let mut out = Files::new();
        let (mass, c, i) = self.inertial();
        let urdf = format!(
            "<?xml version=\"1.0\"?>\n<!-- Generated by automoma (rigid `{}`); see SOURCE.txt. Metres, kilograms. -->\n<robot name=\"{}\">\n  <link name=\"body\">\n    <inertial>\n      <origin xyz=\"{} {} {}\" rpy=\"0 0 0\"/>\n      <mass value=\"{mass}\"/>\n      <inertia ixx=\"{}\" ixy=\"{}\" ixz=\"{}\" iyy=\"{}\" iyz=\"{}\" izz=\"{}\"/>\n    </inertial>\n    <visual>\n      <origin xyz=\"0 0 0\" rpy=\"0 0 0\"/>\n      <geometry><mesh filename=\"meshes/000_body.visual.obj\"/></geometry>\n    </visual>\n    <collision>\n      <origin xyz=\"0 0 0\" rpy=\"0 0 0\"/>\n      <geometry><mesh filename=\"meshes/000_body.collision.obj\"/></geometry>\n    </collision>\n  </link>\n</robot>\n",
            self.family.name(),
            self.name,
            c.x,
            c.y,
            c.z,
            i[(0, 0)],
            i[(0, 1)],
            i[(0, 2)],
            i[(1, 1)],
            i[(1, 2)],
            i[(2, 2)]
        );
        out.put(object::files::URDF, urdf);
        for kind in ["visual", "collision"] {
            object::put_mesh(&mut out, &format!("000_body.{kind}"), &self.mesh);
        }
        let grasps: Vec<serde_json::Value> = self
            .grasps
            .iter()
            .map(|g| {
                let (t, r) = (g.translation.vector, g.rotation);
                serde_json::json!({ "link": "body", "pose": [t.x, t.y, t.z, r.w, r.i, r.j, r.k] })
            })
            .collect();
        let json = |v: &serde_json::Value| serde_json::to_string_pretty(v).expect("json");
        out.put(object::files::RECORD, json(&serde_json::json!({ "generator": self.family.name(), "seed": self.seed, "params": self.params, "rigid": true, "handles": [] })));
        out.put(object::files::GRASPS, json(&serde_json::json!({ "frame": "body", "convention": "TCP pose [x, y, z, qw, qx, qy, qz] in the object's frame; +z approach, +y closing", "grasps": grasps })));
        out.put(object::files::STABLE, json(&serde_json::to_value(&self.stable).expect("json")));
        let source = match self.family {
            RigidFamily::Mesh => {
                "Imported by automoma from the user's mesh named in object.json (its licence is the user's).\n"
                    .to_string()
            }
            f => format!(
                "Generated by automoma's rigid object generator `{}` with seed {}; no third-party content.\nReleased under the Apache License, Version 2.0, like automoma.\n",
                f.name(),
                self.seed
            ),
        };
        out.put(object::files::SOURCE, source);
        out
    }
}

/// The grasps of a rigid object's `grasps.json` (entries with a TCP `pose` `[x, y, z, qw, qx,
/// qy, qz]` in the object's frame), as grasps of link `link`.
pub(crate) fn grasps_of(grasps_json: &[u8], link: &str) -> Result<Vec<crate::world::grasp::Grasp>, String> {
    #[derive(serde::Deserialize)]
    struct Entry {
        pose: [f64; 7],
    }
    #[derive(serde::Deserialize)]
    struct File {
        grasps: Vec<Entry>,
    }
    let f: File = serde_json::from_slice(grasps_json).map_err(|e| format!("{}: {e}", object::files::GRASPS))?;
    Ok(f.grasps
        .iter()
        .map(|g| crate::world::grasp::Grasp {
            link: link.to_string(),
            tcp_in_handle: crate::base::pose::iso_of(&g.pose),
        })
        .collect())
}

/// A rigid object's `grasps.json` after the object is scaled by `s`: every TCP position scales,
/// orientations stay.
pub(crate) fn scaled_grasps(grasps_json: &[u8], s: f64) -> Result<Vec<u8>, serde_json::Error> {
    let mut g: serde_json::Value = serde_json::from_slice(grasps_json)?;
    for grasp in g["grasps"].as_array_mut().into_iter().flatten() {
        for v in grasp["pose"].as_array_mut().into_iter().flatten().take(3) {
            *v = serde_json::json!(v.as_f64().unwrap_or(f64::NAN) * s);
        }
    }
    serde_json::to_string_pretty(&g).map(String::into_bytes)
}

/// A rigid object's `stable.json` after the object is scaled by `s`: heights and margins scale
/// by `s`, areas by `s^2`.
pub(crate) fn scaled_stable(stable_json: &[u8], s: f64) -> Result<Vec<u8>, serde_json::Error> {
    let mut poses: Vec<StablePose> = serde_json::from_slice(stable_json)?;
    for p in &mut poses {
        p.z_m *= s;
        p.margin_m *= s;
        p.area_m2 *= s * s;
    }
    serde_json::to_string_pretty(&poses).map(String::into_bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_family_is_watertight_and_graspable() {
        for f in [RigidFamily::Box, RigidFamily::Can, RigidFamily::Bottle, RigidFamily::Mug, RigidFamily::Bowl] {
            for seed in 0..5 {
                let r = Rigid::generate("o", f, &RigidParams::default(), seed).unwrap();
                assert!(signed_volume(&r.mesh) > 0.0, "{f:?}");
                assert!(!r.grasps.is_empty(), "{f:?}");
                // Upright is the best-supported pose of every family but the box (whose
                // largest face may be a side).
                assert!(!r.stable.is_empty(), "{f:?} seed {seed}: no stable pose");
                {
                    // Every family can stand upright, and that is where it is placed.
                    let sp = preferred_pose(&r.stable).unwrap();
                    let up = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                        sp.rotation[0],
                        sp.rotation[1],
                        sp.rotation[2],
                        sp.rotation[3],
                    ));
                    assert!((up * Vector3::z()).z > 0.999, "{f:?} seed {seed}: {sp:?}");
                    assert!(sp.z_m.abs() < 1e-6);
                }
                let (mass, _, i) = r.inertial();
                assert!(mass > 0.0);
                let e = i.symmetric_eigenvalues();
                assert!(e.iter().all(|x| *x > 0.0), "{f:?}: {e}");
            }
        }
    }

    #[test]
    fn a_box_has_six_stable_faces_and_its_textbook_inertia() {
        let r = Rigid::generate(
            "b",
            RigidFamily::Box,
            &RigidParams { size_m: Some([0.05, 0.1, 0.2]), ..Default::default() },
            0,
        )
        .unwrap();
        assert_eq!(r.stable.len(), 6);
        assert!((r.stable[0].area_m2 - 0.02).abs() < 1e-6);
        let (m, c, i) = r.inertial();
        assert!((m - 1.0).abs() < 1e-9, "{m}");
        assert!((c.z - 0.1).abs() < 1e-12);
        assert!((i[(0, 0)] - m / 12.0 * (0.01 + 0.04)).abs() < 1e-9, "{i}");
    }

    #[test]
    fn an_open_mesh_is_refused_with_where() {
        let mut m = TriMesh::cuboid(Vector3::repeat(0.1), [1.0; 4]);
        m.triangles.pop();
        m.material.pop();
        let e = check_watertight(m, "cup.obj").unwrap_err().to_string();
        assert!(e.contains("cup.obj") && e.contains("not watertight"), "{e}");
        // A cube given inside out is flipped, not refused.
        let mut m = TriMesh::cuboid(Vector3::repeat(0.1), [1.0; 4]);
        m.triangles.iter_mut().for_each(|t| t.swap(1, 2));
        assert!(signed_volume(&check_watertight(m, "x").unwrap()) > 0.0);
    }

    #[test]
    fn can_grasps_close_across_its_width_and_touch_it() {
        let r = Rigid::generate(
            "c",
            RigidFamily::Can,
            &RigidParams { radius_m: Some(0.033), height_m: Some(0.12), ..Default::default() },
            1,
        )
        .unwrap();
        assert!(!r.grasps.is_empty());
        for g in &r.grasps {
            let p = g.translation.vector;
            assert!(p.x.hypot(p.y) <= 0.033 + 1e-9 && p.z > 0.0 && p.z < 0.12, "TCP inside the can's body: {p}");
            // The fingers close along the TCP's +y, horizontally (across the can, not along its
            // axis), and meet the can's side on both sides of the TCP: the chord through the TCP
            // along +y is the can's width there, which must fit the gripper's opening.
            let y = g.rotation * Vector3::y();
            assert!(y.z.abs() < 1e-9, "the fingers close along the can's axis: {y}");
            let y = Vector3::new(y.x, y.y, 0.0).normalize();
            let off_axis = (p.x * y.y - p.y * y.x).abs();
            let chord = 2.0 * (0.033f64.powi(2) - off_axis.powi(2)).max(0.0).sqrt();
            assert!(
                chord > 0.03 && chord <= MAX_OPENING_M,
                "the fingers span {chord} m of can ({off_axis} m off its axis)"
            );
        }
    }
}
