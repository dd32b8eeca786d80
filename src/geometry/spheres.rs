//! Collision spheres fitted to links, and the self-collision pairs worth checking.
//!
//! Fitting one link (paper appendix A.1, in its spirit): merge the link's collision geometry,
//! build its signed distance field on a voxel grid fine enough for its thinnest side and for the
//! tolerance (`2 voxel <= tolerance + shrink`), sample
//! points on its surface and move them `shrink_m` inwards (the *shrunk surface*), take interior
//! voxel centres as candidate centres with radius `exact depth + tolerance` (parry's
//! point-to-mesh distance, so no sphere sticks out of the mesh by more than the tolerance), and
//! add candidates on the shrunk surface itself (radius `tolerance - distance to the surface`,
//! for thin parts and open sheets that no interior centre reaches), and choose
//! candidates greedily, each time the one covering most uncovered shrunk-surface samples, until
//! the coverage target or the link's sphere budget is reached. URDF spheres are taken as they
//! are.
//!
//! Self-collision pairs (Algorithm 1, lines 19-22): all pairs of links with spheres, minus links
//! joined by a joint, minus pairs that touch in every sampled configuration or in the home pose
//! (always in contact), minus pairs whose spheres never come within `NEAR_M` in any sample.
//!
//! Units: metres. Sphere centres are in their link's frame.

use crate::base::rng::Rng;
use crate::geometry::esdf::{Esdf, Grid};
use crate::model::kinematics::{Model, Shape};
use crate::model::mesh::TriMesh;
use crate::model::object::{ObjectError, merge};
use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

/// How a link is fitted (metres).
#[derive(Clone, Debug, PartialEq)]
pub struct Fit {
    /// Voxel edge of the link's field (finer where the link is thin or the tolerance small).
    pub(crate) voxel_size_m: f64,
    /// Inward offset of the surface before fitting (keeps the fit conservative).
    pub(crate) shrink_m: f64,
    /// How far a sphere may stick out of its link's mesh.
    pub(crate) tolerance_m: f64,
    /// Upper bound on spheres per link.
    pub(crate) max_per_link: u32,
}

impl Default for Fit {
    fn default() -> Fit {
        Fit { voxel_size_m: 0.02, shrink_m: 0.002, tolerance_m: 0.03, max_per_link: 256 }
    }
}

/// Shrunk-surface samples per square metre of a link's surface (at least `MIN_SAMPLES`, at most
/// `MAX_SAMPLES`): dense enough that covering the samples covers the surface.
pub(crate) const SAMPLES_PER_M2: f64 = 10_000.0;
pub(crate) const MIN_SAMPLES: usize = 2048;
pub(crate) const MAX_SAMPLES: usize = 40_000;
/// Fraction of the shrunk surface the chosen spheres must cover before fitting stops.
pub(crate) const COVERAGE_TARGET: f64 = 0.98;
/// Pairs whose spheres never come closer than this in any sample are dropped, metres.
pub(crate) const NEAR_M: f64 = 0.05;
/// Largest grid a link's field may use (voxels); coarser voxels beyond it.
pub(crate) const MAX_LINK_VOXELS: usize = 1 << 21;
/// Candidate centres considered per link (a deterministic stride over the interior voxels).
pub(crate) const MAX_CANDIDATES: usize = 20_000;

/// One sphere: centre in its link's frame and radius, metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub(crate) struct Sphere {
    pub(crate) centre: [f64; 3],
    pub(crate) radius: f64,
}

/// The result of fitting one link.
#[derive(Clone, Debug, PartialEq)]
pub struct LinkFit {
    pub(crate) spheres: Vec<Sphere>,
    /// Fraction of shrunk-surface samples inside some sphere.
    pub(crate) coverage: f64,
    /// Voxel edge the link's field used, metres.
    pub(crate) voxel_m: f64,
}

/// Area-weighted samples on a mesh's surface with their triangle's unit normal (deterministic for
/// a seed).
pub(crate) fn surface_samples(m: &TriMesh, n: usize, seed: u64) -> Vec<(Point3<f64>, Vector3<f64>)> {
    let areas: Vec<f64> = m
        .triangles
        .iter()
        .map(|t| {
            let (a, b, c) = (m.vertices[t[0] as usize], m.vertices[t[1] as usize], m.vertices[t[2] as usize]);
            (b - a).cross(&(c - a)).norm() / 2.0
        })
        .collect();
    let total: f64 = areas.iter().sum();
    let mut cdf = Vec::with_capacity(areas.len());
    let mut acc = 0.0;
    for a in &areas {
        acc += a / total;
        cdf.push(acc);
    }
    let mut rng = Rng(seed | 1);
    (0..n)
        .map(|_| {
            let u = rng.next_f64();
            let ti = cdf.partition_point(|&c| c < u).min(m.triangles.len() - 1);
            let t = m.triangles[ti];
            let (a, b, c) = (m.vertices[t[0] as usize], m.vertices[t[1] as usize], m.vertices[t[2] as usize]);
            let (mut r1, mut r2) = (rng.next_f64(), rng.next_f64());
            if r1 + r2 > 1.0 {
                (r1, r2) = (1.0 - r1, 1.0 - r2);
            }
            let n = (b - a).cross(&(c - a));
            (a + (b - a) * r1 + (c - a) * r2, if n.norm() > 0.0 { n.normalize() } else { Vector3::z() })
        })
        .collect()
}

/// Moves surface samples `depth` inwards. The side is read from the field two voxels away from
/// the surface (where it is reliable), so the meshes' winding does not matter.
pub(crate) fn shrink_samples(field: &Esdf, samples: &[(Point3<f64>, Vector3<f64>)], depth: f64) -> Vec<Point3<f64>> {
    let probe = 2.0 * field.grid.voxel;
    samples
        .iter()
        .map(|(p, n)| {
            let inward = if field.sample(&(p - n * probe)).0 <= field.sample(&(p + n * probe)).0 { -n } else { *n };
            p + inward * depth
        })
        .collect()
}

/// The exact unsigned distance from a point to a mesh's surface, through parry's BVH (`None`
/// when parry refuses the mesh, e.g. with no triangles left after cleaning).
pub(crate) fn exact_distance(mesh: &TriMesh) -> Option<impl Fn(&Point3<f64>) -> f64> {
    use parry3d::query::PointQuery;
    let v: Vec<parry3d::math::Vec3> =
        mesh.vertices.iter().map(|p| parry3d::math::Vec3::new(p.x as f32, p.y as f32, p.z as f32)).collect();
    let shape = parry3d::shape::TriMesh::new(v, mesh.triangles.clone()).ok()?;
    Some(move |p: &Point3<f64>| {
        shape.distance_to_local_point(parry3d::math::Vec3::new(p.x as f32, p.y as f32, p.z as f32), false) as f64
    })
}

/// Fits spheres to one closed mesh (in its link's frame).
pub(crate) fn fit_mesh(mesh: &TriMesh, s: &Fit, seed: u64) -> LinkFit {
    let (lo, hi) = mesh.bounds().expect("a non-empty mesh");
    let ext = hi - lo;
    let thinnest = ext.x.min(ext.y).min(ext.z).max(1e-4);
    // Fine enough that a sphere can reach the shrunk surface and stay within the tolerance of the
    // real one despite the field's error (at most one voxel): 2 * voxel <= tolerance + shrink.
    let mut voxel = (thinnest / 6.0).min((s.tolerance_m + s.shrink_m) / 2.5).min(s.voxel_size_m).max(0.001);
    let pad = |v: f64| Vector3::repeat(2.0 * v);
    while Grid::covering(lo - pad(voxel), hi + pad(voxel), voxel).len() > MAX_LINK_VOXELS {
        voxel *= 1.25;
    }
    let grid = Grid::covering(lo - pad(voxel), hi + pad(voxel), voxel);
    // Each connected shell is one solid, so overlapping shells stay inside.
    let shells = mesh.shells();
    let field = Esdf::build(&shells.iter().collect::<Vec<_>>(), grid);
    // The shrunk surface: samples moved inwards along the field's gradient.
    let n_samples = ((mesh.area() * SAMPLES_PER_M2) as usize).clamp(MIN_SAMPLES, MAX_SAMPLES);
    let samples = shrink_samples(&field, &surface_samples(mesh, n_samples, seed), s.shrink_m);
    // Candidates: interior voxel centres. Their radius is the *exact* depth (parry's distance to
    // the mesh, through its BVH) plus the tolerance, so no sphere sticks out by more.
    let g = &field.grid;
    let mut interior: Vec<Point3<f64>> = Vec::new();
    for k in 0..g.dims[2] {
        for j in 0..g.dims[1] {
            for i in 0..g.dims[0] {
                if field.dist[g.index(i, j, k)] < 0.0 {
                    interior.push(g.centre(i, j, k));
                }
            }
        }
    }
    let stride = interior.len().div_ceil(MAX_CANDIDATES).max(1);
    let exact = exact_distance(mesh);
    let mut cands: Vec<(Point3<f64>, f64)> = interior
        .into_iter()
        .step_by(stride)
        .filter_map(|c| {
            let depth = match &exact {
                Some(f) => f(&c),
                None => -(field.sample(&c).0) - voxel,
            };
            // f32 geometry in parry: keep a micrometre of slack.
            let r = depth + s.tolerance_m - 1e-6;
            (depth > 0.0 && r > 0.0).then_some((c, r))
        })
        .collect();
    // Surface candidates, for thin parts, open sheets and internal faces that no interior centre
    // reaches: centred on a shrunk sample and treated as if outside (radius = tolerance - its
    // distance to the surface), which can never stick out by more than the tolerance.
    for c in &samples {
        let d = match &exact {
            Some(f) => f(c),
            None => s.shrink_m + voxel,
        };
        let r = s.tolerance_m - d - 1e-6;
        if r > 0.0 {
            cands.push((*c, r));
        }
    }
    // Which samples each candidate covers, through a hash grid of the samples.
    let cell = cands.iter().map(|c| c.1).fold(0.01, f64::max);
    let key = |p: &Point3<f64>| [p.x, p.y, p.z].map(|x| (x / cell).floor() as i64);
    let mut buckets: std::collections::HashMap<[i64; 3], Vec<u32>> = std::collections::HashMap::new();
    for (si, p) in samples.iter().enumerate() {
        buckets.entry(key(p)).or_default().push(si as u32);
    }
    let cover: Vec<Vec<u32>> = cands
        .iter()
        .map(|(c, r)| {
            let k = key(c);
            let mut out = Vec::new();
            for dz in -1..=1 {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        if let Some(b) = buckets.get(&[k[0] + dx, k[1] + dy, k[2] + dz]) {
                            out.extend(
                                b.iter().copied().filter(|&si| (samples[si as usize] - c).norm_squared() <= r * r),
                            );
                        }
                    }
                }
            }
            out.sort_unstable();
            out
        })
        .collect();
    // Lazy greedy: gains only shrink as samples get covered, so a stale gain is an upper bound
    // and only the candidate on top of the heap needs re-counting.
    let mut covered = vec![false; samples.len()];
    let mut heap: std::collections::BinaryHeap<(usize, std::cmp::Reverse<usize>)> =
        cover.iter().enumerate().map(|(ci, c)| (c.len(), std::cmp::Reverse(ci))).collect();
    let mut chosen = Vec::new();
    let mut n_covered = 0usize;
    while chosen.len() < s.max_per_link as usize && (n_covered as f64) < COVERAGE_TARGET * samples.len() as f64 {
        let Some((stale, std::cmp::Reverse(ci))) = heap.pop() else { break };
        let gain = cover[ci].iter().filter(|&&si| !covered[si as usize]).count();
        if gain == 0 {
            continue;
        }
        if heap.peek().is_some_and(|&(next, _)| gain < next) && gain < stale {
            heap.push((gain, std::cmp::Reverse(ci)));
            continue;
        }
        for &si in &cover[ci] {
            covered[si as usize] = true;
        }
        n_covered += gain;
        let (c, r) = cands[ci];
        chosen.push(Sphere { centre: [c.x, c.y, c.z], radius: r });
    }
    LinkFit { spheres: chosen, coverage: n_covered as f64 / samples.len() as f64, voxel_m: voxel }
}

/// Fits every link of a model that has collision geometry, links in parallel. Returns (link
/// index, fit) in link order; each link's result depends only on its geometry and index.
pub fn fit_model(m: &Model, s: &Fit, seed: u64) -> Result<Vec<(usize, LinkFit)>, ObjectError> {
    fit_model_per_link(m, s, seed, &std::collections::BTreeMap::new())
}

/// [`fit_model`] with per-link tolerances (metres) replacing `s.tolerance_m` for the links named.
pub(crate) fn fit_model_per_link(
    m: &Model,
    s: &Fit,
    seed: u64,
    tolerance_m: &std::collections::BTreeMap<String, f64>,
) -> Result<Vec<(usize, LinkFit)>, ObjectError> {
    use rayon::prelude::*;
    let fitted: Vec<Option<Result<(usize, LinkFit), ObjectError>>> = m
        .links
        .par_iter()
        .enumerate()
        .map(|(li, l)| {
            if l.collisions.is_empty() {
                return None;
            }
            // URDF spheres are exact; every other geometry goes through the mesh path.
            if l.collisions.iter().all(|g| matches!(g.shape, Shape::Sphere { .. })) {
                let spheres = l
                    .collisions
                    .iter()
                    .map(|g| {
                        let Shape::Sphere { radius } = g.shape else { unreachable!() };
                        let c = g.origin.translation.vector;
                        Sphere { centre: [c.x, c.y, c.z], radius: (radius - s.shrink_m).max(radius * 0.5) }
                    })
                    .collect();
                return Some(Ok((li, LinkFit { spheres, coverage: 1.0, voxel_m: 0.0 })));
            }
            Some(merge(&l.name, &l.collisions).map(|mesh| {
                let mesh = mesh.expect("collisions are not empty");
                let own = tolerance_m.get(&l.name).map(|t| Fit { tolerance_m: *t, ..s.clone() });
                (li, fit_mesh(&mesh, own.as_ref().unwrap_or(s), seed ^ (li as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)))
            }))
        })
        .collect();
    fitted.into_iter().flatten().collect()
}

/// Spheres of a model, flattened: (link, centre in link frame, radius).
pub fn flatten(fits: &[(usize, LinkFit)]) -> Vec<(usize, [f64; 3], f64)> {
    fits.iter().flat_map(|(l, f)| f.spheres.iter().map(move |s| (*l, s.centre, s.radius))).collect()
}

/// The smallest gap between the spheres of links `a` and `b` at link poses `poses`.
#[cfg(test)]
pub(crate) fn link_gap(
    poses: &[nalgebra::Isometry3<f64>],
    spheres: &[(usize, [f64; 3], f64)],
    a: usize,
    b: usize,
) -> f64 {
    let mut best = f64::INFINITY;
    for (la, ca, ra) in spheres.iter().filter(|s| s.0 == a) {
        let pa = poses[*la] * Point3::from(*ca);
        for (lb, cb, rb) in spheres.iter().filter(|s| s.0 == b) {
            let pb = poses[*lb] * Point3::from(*cb);
            best = best.min((pa - pb).norm() - ra - rb);
        }
    }
    best
}

/// A link's spheres in its frame: (centre, radius).
type LinkLocal = (usize, Vec<([f64; 3], f64)>);

/// World sphere centres grouped by link for one configuration, plus a bounding sphere per link.
struct Posed {
    /// For each link (by position in `links`): world centres and radii.
    spheres: Vec<Vec<(Point3<f64>, f64)>>,
    bound: Vec<(Point3<f64>, f64)>,
}

fn posed(poses: &[nalgebra::Isometry3<f64>], by_link: &[LinkLocal]) -> Posed {
    let spheres: Vec<Vec<(Point3<f64>, f64)>> =
        by_link.iter().map(|(l, ss)| ss.iter().map(|(c, r)| (poses[*l] * Point3::from(*c), *r)).collect()).collect();
    let bound = spheres
        .iter()
        .map(|ss| {
            let c = Point3::from(ss.iter().fold(Vector3::zeros(), |a, (p, _)| a + p.coords) / ss.len().max(1) as f64);
            let r = ss.iter().map(|(p, r)| (p - c).norm() + r).fold(0.0, f64::max);
            (c, r)
        })
        .collect();
    Posed { spheres, bound }
}

fn posed_gap(p: &Posed, a: usize, b: usize, stop_below: f64) -> f64 {
    let (ca, ra) = p.bound[a];
    let (cb, rb) = p.bound[b];
    let coarse = (ca - cb).norm() - ra - rb;
    if coarse > stop_below {
        return coarse; // a lower bound, already far enough to decide
    }
    let mut best = f64::INFINITY;
    for (pa, ra) in &p.spheres[a] {
        for (pb, rb) in &p.spheres[b] {
            best = best.min((pa - pb).norm() - ra - rb);
        }
    }
    best
}

fn group(spheres: &[(usize, [f64; 3], f64)]) -> Vec<LinkLocal> {
    let mut out: Vec<LinkLocal> = Vec::new();
    for (l, c, r) in spheres {
        match out.iter_mut().find(|(x, _)| x == l) {
            Some((_, v)) => v.push((*c, *r)),
            None => out.push((*l, vec![(*c, *r)])),
        }
    }
    out
}

/// Self-collision pairs worth checking (see the module doc). `home` is the model's rest
/// configuration; `samples` configurations are drawn uniformly within the limits.
pub fn select_pairs(
    m: &Model,
    spheres: &[(usize, [f64; 3], f64)],
    home: &[f64],
    samples: usize,
    seed: u64,
) -> Vec<(usize, usize)> {
    let by_link = group(spheres);
    let adjacent = |a: usize, b: usize| {
        m.joints.iter().any(|j| (j.parent == a && j.child == b) || (j.parent == b && j.child == a))
    };
    let mut rng = Rng(seed | 1);
    let posed_samples: Vec<Posed> = (0..samples)
        .map(|_| {
            let q: Vec<f64> = m
                .active
                .iter()
                .map(|&j| {
                    let jt = &m.joints[j];
                    let (lo, hi) = if jt.lower.is_finite() && jt.upper.is_finite() && jt.upper - jt.lower < 20.0 {
                        (jt.lower, jt.upper)
                    } else {
                        (-std::f64::consts::PI, std::f64::consts::PI)
                    };
                    lo + (hi - lo) * rng.next_f64()
                })
                .collect();
            posed(&m.fk_unchecked(&q), &by_link)
        })
        .collect();
    let home = posed(&m.fk_unchecked(home), &by_link);
    let mut out = Vec::new();
    for a in 0..by_link.len() {
        for b in a + 1..by_link.len() {
            let (la, lb) = (by_link[a].0, by_link[b].0);
            if adjacent(la, lb) || posed_gap(&home, a, b, 0.0) < 0.0 {
                continue;
            }
            // Keep the pair as soon as it is seen both apart and near; drop it if it is always
            // touching or never near.
            let (mut apart, mut near) = (false, false);
            for p in &posed_samples {
                let g = posed_gap(p, a, b, NEAR_M);
                apart |= g >= 0.0;
                near |= g <= NEAR_M;
                if apart && near {
                    break;
                }
            }
            if apart && near {
                out.push((la, lb));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kinematics::testing::shared;

    /// Worst stick-out of a sphere set from a mesh, checked on points of each sphere's surface
    /// against the mesh's own (fine) field, and the coverage of fresh shrunk-surface samples.
    fn check(mesh: &TriMesh, fit: &LinkFit, s: &Fit) -> (f64, f64) {
        let (lo, hi) = mesh.bounds().unwrap();
        let v = 0.002;
        let shells = mesh.shells();
        let field = Esdf::build(
            &shells.iter().collect::<Vec<_>>(),
            Grid::covering(lo - Vector3::repeat(0.05), hi + Vector3::repeat(0.05), v),
        );
        let exact = exact_distance(mesh).unwrap();
        let mut worst: f64 = f64::NEG_INFINITY;
        for sp in &fit.spheres {
            let c = Point3::from(sp.centre);
            for k in 0..26 {
                let d = Vector3::new(((k % 3) as f64) - 1.0, (((k / 3) % 3) as f64) - 1.0, ((k / 9) as f64) - 1.0);
                if d.norm() == 0.0 {
                    continue;
                }
                let p = c + d.normalize() * sp.radius;
                // Outside the mesh (by the field, reliable away from the surface), how far out.
                if field.sample(&p).0 > 0.0 {
                    worst = worst.max(exact(&p));
                }
            }
        }
        let fresh = shrink_samples(&field, &surface_samples(mesh, 1000, 12345), s.shrink_m);
        let covered = fresh
            .iter()
            .filter(|q| fit.spheres.iter().any(|sp| (*q - Point3::from(sp.centre)).norm() <= sp.radius))
            .count();
        (worst, covered as f64 / fresh.len() as f64)
    }

    #[test]
    fn fits_real_links_conservatively_and_cover_them() {
        let s = Fit::default();
        let cases = [
            ("franka_panda/panda.urdf", "panda_link3"),
            ("franka_panda/panda.urdf", "panda_hand"),
            ("robotnik_summit_xl/summit_xl.urdf", "summit_xl_base_link"),
            ("pal_tiago/tiago.urdf", "arm_4_link"),
            ("objects/sektion_cabinet/sektion_cabinet.urdf", "door_right_link"),
        ];
        for (f, link) in cases {
            let m = Model::from_urdf_file(&shared(f)).unwrap();
            let l = &m.links[m.link(link).unwrap()];
            let mesh = merge(&l.name, &l.collisions).unwrap().unwrap();
            let fit = fit_mesh(&mesh, &s, 7);
            let (stick_out, coverage) = check(&mesh, &fit, &s);
            eprintln!(
                "{link}: {} spheres, voxel {:.4} m, stick-out {stick_out:.4} m, coverage {coverage:.3}",
                fit.spheres.len(),
                fit.voxel_m
            );
            assert!(stick_out <= s.tolerance_m, "{link}: sticks out {stick_out}");
            assert!(coverage >= 0.95, "{link}: covers {coverage}");
            assert!(fit.spheres.len() <= s.max_per_link as usize);
        }
    }

    #[test]
    fn per_link_tolerances_tighten_thin_links() {
        // TIAGo's description fits its fingers at 8 mm instead of the pipeline's 3 cm.
        let r = crate::model::robot::Robot::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/robots/tiago.toml"),
        )
        .unwrap();
        let t = r.sphere_tolerance["gripper_left_finger_link"];
        assert_eq!(t, 0.008);
        let s = Fit::default();
        let fits = fit_model_per_link(&r.planned, &s, 7, &r.sphere_tolerance).unwrap();
        let li = r.planned.link("gripper_left_finger_link").unwrap();
        let fit = &fits.iter().find(|(l, _)| *l == li).unwrap().1;
        let mesh = merge("finger", &r.planned.links[li].collisions).unwrap().unwrap();
        let tight = Fit { tolerance_m: t, ..s.clone() };
        let (stick_out, coverage) = check(&mesh, fit, &tight);
        assert!(stick_out <= t, "sticks out {stick_out}");
        assert!(coverage >= 0.95, "covers {coverage}");
    }
}

#[cfg(test)]
mod pair_tests {
    use super::*;
    use crate::model::robot::Robot;

    #[test]
    fn selected_pairs_are_clear_at_home_and_catch_a_folded_arm() {
        let r = Robot::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/robots/summit_franka.toml"))
            .unwrap();
        let m = &r.planned;
        let fits = fit_model(m, &Fit::default(), 1).unwrap();
        let spheres = flatten(&fits);
        let pairs = select_pairs(m, &spheres, &r.home, 300, 5);
        assert!(!pairs.is_empty());
        let home = m.fk_unchecked(&r.home);
        for &(a, b) in &pairs {
            assert!(
                link_gap(&home, &spheres, a, b) >= 0.0,
                "{} - {} collide at home",
                m.links[a].name,
                m.links[b].name
            );
            assert!(
                !m.joints.iter().any(|j| (j.parent == a && j.child == b) || (j.parent == b && j.child == a)),
                "adjacent links are never checked"
            );
        }
        // The arm turned backwards and folded down onto the base.
        let mut folded = r.home.clone();
        folded[0] = 2.8;
        folded[1] = 1.6;
        folded[3] = -0.8;
        let poses = m.fk_unchecked(&folded);
        let base = m.link("summit_xl_base_link").unwrap();
        let hits: Vec<String> = pairs
            .iter()
            .filter(|&&(a, b)| link_gap(&poses, &spheres, a, b) < 0.0)
            .map(|&(a, b)| format!("{}-{}", m.links[a].name, m.links[b].name))
            .collect();
        assert!(
            pairs.iter().any(|&(a, b)| (a == base || b == base) && link_gap(&poses, &spheres, a, b) < 0.0),
            "no selected pair catches the folded arm; hits: {hits:?}"
        );
    }
}

/// `spheres.json`: spheres per link (centre in the link frame and radius, metres) and the
/// self-collision pairs, by link name. For an AKR, one pair list per grasp file.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct SphereSet {
    pub links: Vec<LinkSpheres>,
    /// `pairs[g]`: the pairs for grasp file `g` (a robot has one list).
    pub pairs: Vec<Vec<(String, String)>>,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct LinkSpheres {
    pub link: String,
    /// `[x, y, z, radius]` each.
    pub spheres: Vec<[f64; 4]>,
    pub(crate) coverage: f64,
}

/// Seed of the sampling in fitting and pair selection (fixed: a fit is a function of its inputs).
pub(crate) const SEED: u64 = 0x5eed_5bee_2026;

fn set_of(m: &Model, fits: &[(usize, LinkFit)]) -> Vec<LinkSpheres> {
    fits.iter()
        .map(|(l, f)| LinkSpheres {
            link: m.links[*l].name.clone(),
            spheres: f.spheres.iter().map(|s| [s.centre[0], s.centre[1], s.centre[2], s.radius]).collect(),
            coverage: f.coverage,
        })
        .collect()
}

fn named(m: &Model, pairs: &[(usize, usize)]) -> Vec<(String, String)> {
    pairs.iter().map(|&(a, b)| (m.links[a].name.clone(), m.links[b].name.clone())).collect()
}

/// The sphere set of a robot's planning model: links named in `skip` get no spheres, links in
/// `tolerance_m` are fitted at their own tolerance; one pair list, selected over `samples`
/// configurations around `home`.
pub(crate) fn robot_set(
    planned: &Model,
    skip: &[String],
    tolerance_m: &std::collections::BTreeMap<String, f64>,
    home: &[f64],
    fit: &Fit,
    samples: usize,
) -> Result<SphereSet, ObjectError> {
    let mut fitted = planned.clone();
    for l in &mut fitted.links {
        if skip.contains(&l.name) {
            l.collisions.clear();
        }
    }
    let fits = fit_model_per_link(&fitted, fit, SEED, tolerance_m)?;
    let pairs = select_pairs(planned, &flatten(&fits), home, samples, SEED);
    Ok(SphereSet { links: set_of(planned, &fits), pairs: vec![named(planned, &pairs)] })
}

/// The sphere set of an AKR, one model per grasp: the links (the same in every grasp's model)
/// are fitted once on the first, those in `tolerance_m` at their own tolerance; pairs are
/// selected per grasp around `home`.
pub(crate) fn akr_set(
    models: &[Model],
    home: &[f64],
    fit: &Fit,
    tolerance_m: &std::collections::BTreeMap<String, f64>,
    samples: usize,
) -> Result<SphereSet, ObjectError> {
    let m0 = &models[0];
    let fits = fit_model_per_link(m0, fit, SEED, tolerance_m)?;
    let spheres = flatten(&fits);
    let pairs = models.iter().map(|m| named(m, &select_pairs(m, &spheres, home, samples, SEED))).collect();
    Ok(SphereSet { links: set_of(m0, &fits), pairs })
}
