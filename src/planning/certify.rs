//! The exact-geometry certificate: the final word on whether a planned trajectory is
//! physically valid, after the planner's sphere checks (`crate::planning::postprocess`).
//!
//! Every link with collision geometry (`crate::geometry::exact` solids from the AKR's URDF:
//! meshes and primitives, concave shells kept concave) is checked at every sample and at points
//! interpolated between samples wherever a link moves more than [`STEP_FRACTION`] of its
//! smallest dimension, against:
//! - the scene's solids (the obstacles its field was built from) and the floor plane z = 0
//!   (links the arm moves; those rigid on the mobile base stand on it);
//! - every link of the object (the gripper against the held handle link excused: it holds it);
//! - the robot itself: every pair of its links except those rigid with each other, adjacent
//!   ones (one movable joint apart) and those already in contact at the home configuration
//!   (listed in [`Certifier::excused`]);
//! - a carried rigid object (pick and place), while it rides on the grasp, against the scene
//!   and the floor.
//!
//! Clearances within [`TOUCH_M`] of zero count as contact (0): an object resting on its support,
//! a finger at a handle. A penetration deeper than that rejects the trajectory, naming the link
//! pair. Not checked (deliberately): an articulated object's links against the scene or each
//! other (its own articulation is taken as valid in its placement).
//!
//! Units: metres, radians.

use crate::geometry::exact::{ExactError, HULL_TOLERANCE_M, Solid, TOUCH_M, bounds_gap, clearance_under, link_solids};
use crate::model::akr::{AkrRecord, OBJECT_PREFIX};
use crate::model::kinematics::{Model, Source};
use crate::model::poses::trajectory_poses;
pub use crate::planning::trajectory::{Certificate, Excused};
use crate::planning::trajectory::{CertificateRecord, Outcome, StepLabel, Trajectory};
use nalgebra::Isometry3;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::ops::Range;

/// Between checked points a link moves at most this fraction of its smallest dimension.
pub(crate) const STEP_FRACTION: f64 = 0.5;
/// Thinnest a link is taken to be when choosing sub-steps, m (a flat piece is not 0 thick).
pub(crate) const MIN_THICKNESS_M: f64 = 0.002;
/// Most sub-steps between two samples.
const MAX_SUBSTEPS: usize = 512;

/// Name of the floor in link pairs.
pub(crate) const FLOOR: &str = "floor";

/// One obstacle: a solid placed in the world.
#[derive(Clone, Debug)]
pub struct Obstacle {
    pub name: String,
    pub solid: Solid,
}

/// Why a trajectory failed its certificate.
#[derive(Clone, Debug, PartialEq)]
pub struct Penetration {
    pub links: [String; 2],
    pub depth_m: f64,
    /// Where: the sample (fractional between samples).
    pub sample: f64,
}

/// The rejection reason of a trajectory that penetrates.
pub const REASON: &str = "exact_penetration";

#[derive(Clone, Copy, Debug, PartialEq)]
enum Role {
    Robot { floor: bool, gripper: bool },
    Object { handle: bool, carried: bool, step: usize },
}

#[derive(Clone, Debug)]
struct Part {
    /// Index of the link in the poses the certificate is given.
    link: usize,
    name: String,
    solids: Vec<Solid>,
    role: Role,
    /// Largest reach of its solids from the link's origin, and its smallest dimension (the
    /// thinnest edge of their bounds together), m.
    reach_m: f64,
    thickness_m: f64,
}

type Bounds = ([f32; 3], [f32; 3]);

/// The checks of one task (or sequence): its parts, the obstacles, the pairs.
#[derive(Clone, Debug)]
pub struct Certifier {
    parts: Vec<Part>,
    obstacles: Vec<(Obstacle, Bounds)>,
    self_pairs: Vec<(usize, usize)>,
    /// Pairs left out, with why (self-collision: adjacent or touching at home; the grasp).
    pub(crate) excused: Vec<Excused>,
}

/// One link of what the certificate checks, as a caller describes it.
pub struct LinkSpec<'a> {
    /// Index into the poses.
    pub(crate) link: usize,
    pub(crate) name: String,
    pub(crate) model: &'a Model,
    /// Index of the link in `model`.
    pub(crate) model_link: usize,
    /// Movable joints above it (indices of `model`'s joints), and whether they are all the
    /// virtual base's.
    pub(crate) robot: Option<RobotLink>,
    /// For an object link: whether it is a handle the gripper holds, whether it is carried,
    /// and the step of a sequence that moves it (0 outside sequences).
    pub(crate) object: Option<(bool, bool, usize)>,
}

/// A robot link's place in the chain.
#[derive(Clone, Debug)]
pub struct RobotLink {
    pub(crate) above: Vec<usize>,
    pub(crate) base_rigid: bool,
    pub(crate) gripper: bool,
}

/// The links of a task's AKR `model` (`record`'s): robot links (but those named in `skip`),
/// then object links; a rigid object is `carried`.
pub fn task_links<'a>(model: &'a Model, record: &AkrRecord, carried: bool, skip: &[String]) -> Vec<LinkSpec<'a>> {
    let above: Vec<Vec<usize>> = (0..model.links.len()).map(|l| model.movable_above(l)).collect();
    let tcp = model.link(&record.tcp_link).ok();
    let base_joint = |j: usize| matches!(model.joints[j].source, Source::Active(i) if i < record.base);
    model
        .links
        .iter()
        .enumerate()
        .filter(|(_, l)| !skip.contains(&l.name))
        .map(|(i, l)| {
            let is_object = l.name.starts_with(OBJECT_PREFIX);
            LinkSpec {
                link: i,
                name: l.name.clone(),
                model,
                model_link: i,
                robot: (!is_object).then(|| RobotLink {
                    above: above[i].clone(),
                    base_rigid: above[i].iter().all(|&j| base_joint(j)),
                    // The hand and fingers: rigid with the TCP, but not the arm's last link (the
                    // one the last movable joint turns), which holds nothing.
                    gripper: tcp.is_some_and(|t| above[t] == above[i])
                        && l.parent_joint.is_none_or(|j| model.joints[j].source == Source::None),
                }),
                object: is_object.then_some((l.name == record.handle_link, carried, 0)),
            }
        })
        .collect()
}

impl Certifier {
    /// The certifier of `links` among `obstacles`; self-collision pairs are chosen with the
    /// robot at `home` (link poses, indexed like the poses `certify` is given).
    pub fn new(
        links: Vec<LinkSpec<'_>>,
        obstacles: Vec<Obstacle>,
        home: &[Isometry3<f64>],
    ) -> Result<Certifier, ExactError> {
        let mut parts = Vec::new();
        let mut chain = Vec::new();
        for s in links {
            let solids = link_solids(&s.name, &s.model.links[s.model_link].collisions)?;
            if solids.is_empty() {
                continue;
            }
            let role = match (&s.robot, s.object) {
                (Some(r), _) => Role::Robot { floor: !r.base_rigid, gripper: r.gripper },
                (None, Some((handle, carried, step))) => Role::Object { handle, carried, step },
                (None, None) => continue,
            };
            let reach_m = solids.iter().map(|x| x.reach_m).fold(0.0, f64::max);
            // The link's smallest dimension: the thinnest edge of its solids' bounds together.
            let (lo, hi) = union(&solids.iter().map(|x| x.bounds(&Isometry3::identity())).collect::<Vec<_>>());
            let thickness_m =
                (0..3).map(|k| f64::from(hi[k] - lo[k])).fold(f64::INFINITY, f64::min).max(MIN_THICKNESS_M);
            chain.push(s.robot.map(|r| r.above));
            parts.push(Part { link: s.link, name: s.name, solids, role, reach_m, thickness_m });
        }
        let obstacles = obstacles
            .into_iter()
            .map(|o| {
                let b = o.solid.bounds(&Isometry3::identity());
                (o, b)
            })
            .collect();
        let mut c = Certifier { parts, obstacles, self_pairs: Vec::new(), excused: Vec::new() };
        let home_boxes: Vec<Vec<Bounds>> =
            c.parts.iter().map(|p| p.solids.iter().map(|s| s.bounds(&home[p.link])).collect()).collect();
        for a in 0..c.parts.len() {
            for b in a + 1..c.parts.len() {
                let (Some(ua), Some(ub)) = (&chain[a], &chain[b]) else { continue };
                let rigid = ua == ub;
                let adjacent = (ua.len() + 1 == ub.len() && ub.starts_with(ua))
                    || (ub.len() + 1 == ua.len() && ua.starts_with(ub));
                let names = [c.parts[a].name.clone(), c.parts[b].name.clone()];
                let touching = c.solid_pairs(a, b, home, (&home_boxes[a], &home_boxes[b]), f64::INFINITY) <= TOUCH_M;
                if adjacent {
                    c.excused.push(Excused { links: names, why: "adjacent".into() });
                } else if touching {
                    c.excused.push(Excused { links: names, why: "in contact at home".into() });
                } else if !rigid {
                    c.self_pairs.push((a, b));
                }
            }
        }
        for p in &c.parts {
            if let Role::Object { handle: true, .. } = p.role {
                for g in c.parts.iter().filter(|g| matches!(g.role, Role::Robot { gripper: true, .. })) {
                    c.excused.push(Excused { links: [g.name.clone(), p.name.clone()], why: "grasp".into() });
                }
            }
        }
        Ok(c)
    }

    /// Smallest clearance between parts `a` and `b` at `poses` (their solids' bounds), looking
    /// no further than `below`: solid pairs whose bounds are `below` apart or more are not
    /// measured (infinity when none is).
    fn solid_pairs(
        &self,
        a: usize,
        b: usize,
        poses: &[Isometry3<f64>],
        bounds: (&[Bounds], &[Bounds]),
        below: f64,
    ) -> f64 {
        let (pa, pb) = (&self.parts[a], &self.parts[b]);
        let (xa, xb) = (&poses[pa.link], &poses[pb.link]);
        let mut best = f64::INFINITY;
        for (sa, ba) in pa.solids.iter().zip(bounds.0) {
            for (sb, bb) in pb.solids.iter().zip(bounds.1) {
                let floor = below.min(best);
                if bounds_gap(ba, bb) < floor {
                    best = best.min(clearance_under(sa, xa, sb, xb, floor));
                }
            }
        }
        best
    }

    /// Sub-steps between each pair of consecutive samples (their link poses `samples`) so that
    /// no part moves more than [`STEP_FRACTION`] of its thickness between checked points.
    pub(crate) fn substeps(&self, samples: &[Vec<Isometry3<f64>>]) -> Vec<usize> {
        samples
            .windows(2)
            .map(|w| {
                let worst = self
                    .parts
                    .iter()
                    .map(|p| moved(&w[0][p.link], &w[1][p.link], p.reach_m) / (STEP_FRACTION * p.thickness_m))
                    .fold(0.0, f64::max);
                (worst.ceil() as usize).clamp(1, MAX_SUBSTEPS)
            })
            .collect()
    }

    /// Every pair the certificate may measure: each part that meets the world against each
    /// obstacle, the robot against the object's links (the gripper and the handle excused),
    /// and the robot's self pairs.
    fn pair_list(&self) -> Vec<Pair> {
        let mut out = Vec::new();
        for (ia, pa) in self.parts.iter().enumerate() {
            let meets_world = matches!(pa.role, Role::Robot { .. } | Role::Object { carried: true, .. });
            if meets_world {
                out.extend((0..self.obstacles.len()).map(|o| Pair::World(ia, o)));
            }
            if let Role::Robot { gripper, .. } = pa.role {
                for (ib, pb) in self.parts.iter().enumerate() {
                    if let Role::Object { handle, .. } = pb.role
                        && !(gripper && handle)
                    {
                        out.push(Pair::Parts(ia, ib));
                    }
                }
            }
        }
        out.extend(self.self_pairs.iter().map(|&(a, b)| Pair::Parts(a, b)));
        out
    }

    /// Checks every point of `dense` (link poses; `held[k]`: the step whose object the grasp
    /// holds there, if any; `sample[k]`: which sample, fractional between samples).
    ///
    /// Exact without measuring every pair at every point: a pair's clearance falls by at most
    /// how far its parts move (a point of a link moves at most `|dt| + angle * reach` between
    /// two poses), so each pair keeps a lower bound (its last clearance, less the motion since,
    /// or the gap of its bounds), and only pairs whose bound is under the closest clearance so
    /// far are measured, nearest bound first.
    pub(crate) fn certify(
        &self,
        dense: &[Vec<Isometry3<f64>>],
        held: &[Option<usize>],
        sample: &[f64],
    ) -> Result<Certificate, Penetration> {
        let mut closest = Closest { clearance_m: f64::INFINITY, links: [String::new(), String::new()], sample: 0.0 };
        let pairs = self.pair_list();
        let mut lower = vec![f64::NEG_INFINITY; pairs.len()];
        let mut last: Vec<Option<Measured>> = vec![None; pairs.len()];
        let mut motion = vec![0.0; self.parts.len()];
        for (k, poses) in dense.iter().enumerate() {
            closest.sample = sample[k];
            if k > 0 {
                for (p, m) in self.parts.iter().zip(&mut motion) {
                    *m = moved(&dense[k - 1][p.link], &poses[p.link], p.reach_m);
                }
                for (l, pair) in lower.iter_mut().zip(&pairs) {
                    *l -= match *pair {
                        Pair::World(a, _) => motion[a],
                        Pair::Parts(a, b) => motion[a] + motion[b],
                    };
                }
            }
            self.check_point(poses, held[k], &pairs, (&mut lower, &mut last), &mut closest)?;
        }
        Ok(Certificate { min_exact_clearance_m: closest.clearance_m, links: closest.links })
    }

    /// Every pair at one point (link poses `poses`; the step whose object is `held`) whose
    /// lower bound is under the closest clearance so far; the floor for every part that meets it.
    /// A bound is also taken from how far a pair moved since last measured (`last`: the part's
    /// pose, or two parts' pose *relative to each other*, and the clearance then), which is
    /// nothing for parts rigid with each other and little for links of one arm.
    fn check_point(
        &self,
        poses: &[Isometry3<f64>],
        held: Option<usize>,
        pairs: &[Pair],
        (lower, last): (&mut [f64], &mut [Option<Measured>]),
        closest: &mut Closest,
    ) -> Result<(), Penetration> {
        let relative = |a: usize, b: usize| poses[self.parts[a].link].inverse() * poses[self.parts[b].link];
        let active = |part: usize| match self.parts[part].role {
            Role::Robot { .. } => true,
            Role::Object { carried, step, .. } => !carried || held == Some(step),
        };
        let mut boxes: Vec<Option<(Vec<Bounds>, Bounds)>> = vec![None; self.parts.len()];
        let boxes_of = |p: usize, boxes: &mut Vec<Option<(Vec<Bounds>, Bounds)>>| {
            if boxes[p].is_none() {
                let part = &self.parts[p];
                let b: Vec<Bounds> = part.solids.iter().map(|s| s.bounds(&poses[part.link])).collect();
                let u = union(&b);
                boxes[p] = Some((b, u));
            }
        };
        for (ip, p) in self.parts.iter().enumerate() {
            let floor = match p.role {
                Role::Robot { floor, .. } => floor,
                Role::Object { carried: true, step, .. } => held == Some(step),
                Role::Object { .. } => false,
            };
            if floor {
                boxes_of(ip, &mut boxes);
                if f64::from(boxes[ip].as_ref().expect("computed").1.0[2]) < closest.clearance_m {
                    let x = &poses[p.link];
                    let lowest = p.solids.iter().map(|s| s.floor_clearance(x)).fold(f64::INFINITY, f64::min);
                    closest.note(lowest, &p.name, FLOOR)?;
                }
            }
        }
        // Candidates, nearest bound first.
        let mut todo: Vec<(f64, usize)> = Vec::new();
        for (i, pair) in pairs.iter().enumerate() {
            if lower[i] >= closest.clearance_m {
                continue;
            }
            let gap = match *pair {
                Pair::World(a, o) => {
                    if !active(a) {
                        continue;
                    }
                    if let Some((x0, c0)) = &last[i] {
                        let m = moved(x0, &poses[self.parts[a].link], self.parts[a].reach_m);
                        lower[i] = lower[i].max(c0 - m);
                        if lower[i] >= closest.clearance_m {
                            continue;
                        }
                    }
                    boxes_of(a, &mut boxes);
                    bounds_gap(&boxes[a].as_ref().expect("computed").1, &self.obstacles[o].1)
                }
                Pair::Parts(a, b) => {
                    if let Some((rel0, c0)) = &last[i] {
                        let m = moved(rel0, &relative(a, b), self.parts[b].reach_m);
                        lower[i] = lower[i].max(c0 - m);
                        if lower[i] >= closest.clearance_m {
                            continue;
                        }
                    }
                    boxes_of(a, &mut boxes);
                    boxes_of(b, &mut boxes);
                    bounds_gap(&boxes[a].as_ref().expect("computed").1, &boxes[b].as_ref().expect("computed").1)
                }
            };
            lower[i] = lower[i].max(gap);
            if lower[i] < closest.clearance_m {
                todo.push((lower[i], i));
            }
        }
        todo.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
        for (bound, i) in todo {
            let below = closest.clearance_m;
            if bound >= below {
                continue;
            }
            let (c, a, b) = match pairs[i] {
                Pair::World(a, o) => {
                    let (p, (obstacle, _)) = (&self.parts[a], &self.obstacles[o]);
                    let x = &poses[p.link];
                    let mut best = f64::INFINITY;
                    for (s, sb) in p.solids.iter().zip(&boxes[a].as_ref().expect("computed").0) {
                        let floor = below.min(best);
                        if bounds_gap(sb, &self.obstacles[o].1) < floor {
                            best = best.min(clearance_under(s, x, &obstacle.solid, &Isometry3::identity(), floor));
                        }
                    }
                    (best, &p.name, &obstacle.name)
                }
                Pair::Parts(a, b) => {
                    let (ba, bb) = (boxes[a].as_ref().expect("computed"), boxes[b].as_ref().expect("computed"));
                    (self.solid_pairs(a, b, poses, (&ba.0, &bb.0), below), &self.parts[a].name, &self.parts[b].name)
                }
            };
            // Not measured (every solid pair's bounds at least `below` apart): at least `below`.
            lower[i] = if c.is_finite() { c } else { below };
            last[i] = Some(match pairs[i] {
                Pair::Parts(a, b) => (relative(a, b), lower[i]),
                Pair::World(a, _) => (poses[self.parts[a].link], lower[i]),
            });
            if c.is_finite() {
                closest.note(c, a, b)?;
            }
        }
        Ok(())
    }
}

/// Where a pair was last measured: the part's pose (or the second part's relative to the
/// first) and the clearance (or lower bound) then.
type Measured = (Isometry3<f64>, f64);

/// What certifying one trajectory gives: its certificate or where it penetrates; an error when
/// it cannot be posed.
pub type Verdict = Result<Result<Certificate, Penetration>, String>;

/// One pair the certificate may measure: a part and an obstacle, or two parts.
#[derive(Clone, Copy, Debug)]
enum Pair {
    World(usize, usize),
    Parts(usize, usize),
}

/// How far any point of a solid reaching `reach` from its frame's origin moves when the frame
/// goes from `a` to `b`: at most the translation plus the turn times the reach (m).
fn moved(a: &Isometry3<f64>, b: &Isometry3<f64>, reach: f64) -> f64 {
    (b.translation.vector - a.translation.vector).norm() + (a.rotation.inverse() * b.rotation).angle() * reach
}

/// The union of boxes.
fn union(b: &[Bounds]) -> Bounds {
    b.iter().fold(([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]), |(lo, hi), (a, c)| {
        (std::array::from_fn(|k| lo[k].min(a[k])), std::array::from_fn(|k| hi[k].max(c[k])))
    })
}

/// The closest pair so far, and where the certificate is.
struct Closest {
    clearance_m: f64,
    links: [String; 2],
    sample: f64,
}

impl Closest {
    /// Notes clearance `c` between `a` and `b`: a penetration beyond [`TOUCH_M`] is an error,
    /// contact within it counts as 0.
    fn note(&mut self, c: f64, a: &str, b: &str) -> Result<(), Penetration> {
        if c < -TOUCH_M {
            return Err(Penetration { links: [a.into(), b.into()], depth_m: -c, sample: self.sample });
        }
        if c.max(0.0) < self.clearance_m {
            self.clearance_m = c.max(0.0);
            self.links = [a.into(), b.into()];
        }
        Ok(())
    }
}

/// Certifies one task's trajectory `t` through its AKR models by grasp `models` (the grasp
/// may switch or be let go: `crate::model::poses::trajectory_poses`).
pub fn certify_trajectory(c: &Certifier, models: &BTreeMap<usize, Model>, t: &Trajectory) -> Verdict {
    let grasps = t.grasp_per_sample();
    let samples = trajectory_poses(models, &grasps, &t.positions)?;
    let (x, g, s) = densify(&t.positions, &grasps, &c.substeps(&samples));
    let dense = trajectory_poses(models, &g, &x)?;
    let held: Vec<Option<usize>> = g.iter().map(|g| g.map(|_| 0)).collect();
    Ok(c.certify(&dense, &held, &s))
}

/// Certifies every trajectory of a task's `outcome` with `c` (a task without a problem has no
/// trajectory to certify).
pub(crate) fn certify_task(outcome: &mut Outcome, c: Option<&TaskCertifier>) -> Result<CertificateRecord, String> {
    match c {
        Some(c) => c.certify(outcome),
        None => certify_outcome(outcome, Vec::new(), &|_| unreachable_check()),
    }
}

/// The certifier of one task's trajectories: its links by [`task_links`], its AKR models by
/// grasp, among the scene's obstacles. Planning asks it of a pair's trajectory before rescuing
/// the pair or taking a rescue (`crate::planning::rescue`); the task's trajectories are then
/// certified whole, each certificate found in planning kept.
pub(crate) struct TaskCertifier {
    c: Certifier,
    models: BTreeMap<usize, Model>,
}

impl TaskCertifier {
    /// The certifier of the task planned over `problems` (one per grasp) among `obstacles`;
    /// None without a problem.
    pub(crate) fn new(
        problems: &[crate::planning::problem::Problem],
        obstacles: Vec<Obstacle>,
    ) -> Result<Option<TaskCertifier>, String> {
        let Some(p) = problems.first() else { return Ok(None) };
        let carried = p.goal_ref.is_some();
        let links = task_links(&p.model, &p.record, carried, &p.record.skip_links);
        let home = p.model.fk(&p.record.home).map_err(|e| e.to_string())?;
        let c = Certifier::new(links, obstacles, &home).map_err(|e| e.to_string())?;
        let models = problems.iter().map(|p| (p.grasp, p.model.clone())).collect();
        Ok(Some(TaskCertifier { c, models }))
    }

    /// Whether trajectory `t` holds against the exact geometry; if it does, its certificate is
    /// `t.exact` from now on (so [`TaskCertifier::certify`] does not check it again).
    pub(crate) fn holds(&self, t: &mut Trajectory) -> bool {
        match certify_trajectory(&self.c, &self.models, t) {
            Ok(Ok(cert)) => {
                t.exact = Some(cert);
                true
            }
            _ => false,
        }
    }

    /// Certifies every trajectory of the task's `outcome` ([`certify_outcome`]); one that
    /// [`TaskCertifier::holds`] already certified keeps its certificate.
    pub(crate) fn certify(&self, outcome: &mut Outcome) -> Result<CertificateRecord, String> {
        certify_outcome(outcome, self.c.excused.clone(), &|t| match &t.exact {
            Some(cert) => Ok(Ok(cert.clone())),
            None => certify_trajectory(&self.c, &self.models, t),
        })
    }
}

fn unreachable_check() -> Verdict {
    Err("a trajectory without a problem".into())
}

/// The certifier of a sequence's joined trajectories: every step's links in one set of poses
/// (`crate::model::poses::sequence_links`), among the scene's obstacles without the sequence's
/// objects (every step's AKR poses its own). The join asks it of each transition before taking
/// it ([`crate::planning::sequence::join`]); the joined trajectories are then certified whole.
pub(crate) struct SequenceCertifier {
    c: Certifier,
    /// Per step, its AKR models by grasp, and its name in link names (`step{k}`).
    models: Vec<BTreeMap<usize, Model>>,
    names: Vec<String>,
    layouts: Vec<crate::planning::trajectory::StepLayout>,
}

impl SequenceCertifier {
    /// The certifier of `steps` among `obstacles`; None when the first step has no problem
    /// (no grasp: nothing is ever joined).
    pub(crate) fn new(
        steps: &[crate::planning::sequence::Step],
        obstacles: Vec<Obstacle>,
    ) -> Result<Option<SequenceCertifier>, String> {
        let models: Vec<BTreeMap<usize, Model>> =
            steps.iter().map(|s| s.problems.iter().map(|p| (p.grasp, p.model.clone())).collect()).collect();
        let names: Vec<String> = (0..steps.len()).map(|k| format!("step{k}")).collect();
        let by_step: Vec<(&BTreeMap<usize, Model>, &str)> =
            models.iter().zip(&names).map(|(m, n)| (m, n.as_str())).collect();
        let links = crate::model::poses::sequence_links(&by_step)?;
        let Some(p0) = steps.first().and_then(|s| s.problems.first()) else { return Ok(None) };
        let robot = task_links(&p0.model, &p0.record, false, &p0.record.skip_links);
        let mut specs = Vec::new();
        for (i, l) in links.iter().enumerate() {
            if let Some(r) = robot
                .iter()
                .find(|r| r.robot.is_some() && r.model_link == l.link && l.step == 0 && !l.name.contains('/'))
            {
                specs.push(LinkSpec {
                    link: i,
                    name: l.name.clone(),
                    model: r.model,
                    model_link: r.model_link,
                    robot: r.robot.clone(),
                    object: None,
                });
            } else if l.name.contains('/') {
                let p = &steps[l.step].problems[0];
                let handle = p.model.links[l.link].name == p.record.handle_link;
                specs.push(LinkSpec {
                    link: i,
                    name: l.name.clone(),
                    model: &p.model,
                    model_link: l.link,
                    robot: None,
                    object: Some((handle, p.goal_ref.is_some(), l.step)),
                });
            }
        }
        // Home: the first step's AKR at its home, the other objects wherever (no self pair needs them).
        let home_akr = p0.model.fk(&p0.record.home).map_err(|e| e.to_string())?;
        let home: Vec<Isometry3<f64>> =
            links.iter().map(|l| if l.step == 0 { home_akr[l.link] } else { Isometry3::identity() }).collect();
        let c = Certifier::new(specs, obstacles, &home).map_err(|e| e.to_string())?;
        let layouts = steps.iter().map(|s| s.layout.clone()).collect();
        Ok(Some(SequenceCertifier { c, models, names, layouts }))
    }

    /// Certifies the samples `part` of sequence states `positions`, labelled per sample; the
    /// samples around `part` are posed with it (they say where a released handle is) but not
    /// checked.
    pub(crate) fn check(&self, positions: &[Vec<f64>], labels: &[StepLabel], part: Range<usize>) -> Verdict {
        let by_step: Vec<(&BTreeMap<usize, Model>, &str)> =
            self.models.iter().zip(&self.names).map(|(m, n)| (m, n.as_str())).collect();
        let pose = |x: &[Vec<f64>], l: &[StepLabel]| {
            let positions: Vec<Vec<Vec<f64>>> =
                self.layouts.iter().map(|ly| x.iter().map(|x| ly.project(x)).collect()).collect();
            let (step_of, held): (Vec<usize>, Vec<Option<usize>>) = l.iter().copied().unzip();
            crate::model::poses::sequence_poses(&by_step, &step_of, &held, &positions).map(|p| p.1)
        };
        let samples = pose(positions, labels)?;
        let Range { start, end } = part;
        let (x, l, s) = densify(&positions[start..end], &labels[start..end], &self.c.substeps(&samples[start..end]));
        let n = x.len();
        let dense = pose(
            &[&positions[..start], &x, &positions[end..]].concat(),
            &[&labels[..start], &l, &labels[end..]].concat(),
        )?;
        let held: Vec<Option<usize>> = l.iter().map(|(k, g)| g.map(|_| *k)).collect();
        let s: Vec<f64> = s.iter().map(|v| v + start as f64).collect();
        Ok(self.c.certify(&dense[start..start + n], &held, &s))
    }

    /// Certifies every joined trajectory of a sequence's `outcome` ([`certify_outcome`]).
    pub(crate) fn certify(&self, outcome: &mut Outcome) -> Result<CertificateRecord, String> {
        certify_outcome(outcome, self.c.excused.clone(), &|t| {
            let labels: Vec<StepLabel> = t.step_per_sample().into_iter().zip(t.grasp_per_sample()).collect();
            self.check(&t.positions, &labels, 0..labels.len())
        })
    }
}

/// Certifies every joined trajectory of a sequence's `outcome` with `c` (a sequence without a
/// first step's problem has no trajectory to certify).
pub(crate) fn certify_sequence(
    outcome: &mut Outcome,
    c: Option<&SequenceCertifier>,
) -> Result<CertificateRecord, String> {
    match c {
        Some(c) => c.certify(outcome),
        None => certify_outcome(outcome, Vec::new(), &|_| unreachable_check()),
    }
}

/// Certifies every trajectory of `outcome` with `check` (in parallel): one that penetrates is
/// rejected ([`REASON`]) and counted by its link pair in the returned record; the others keep
/// their certificate.
pub(crate) fn certify_outcome(
    outcome: &mut Outcome,
    excused: Vec<Excused>,
    check: &(dyn Fn(&Trajectory) -> Verdict + Sync),
) -> Result<CertificateRecord, String> {
    let results: Vec<_> = outcome.trajectories.par_iter().map(check).collect::<Result<_, _>>()?;
    let mut record = CertificateRecord {
        touch_m: TOUCH_M,
        step_fraction: STEP_FRACTION,
        hull_tolerance_m: HULL_TOLERANCE_M,
        excused,
        penetrations: BTreeMap::new(),
        deepest_m: BTreeMap::new(),
    };
    let mut kept = Vec::with_capacity(results.len());
    for (mut t, r) in std::mem::take(&mut outcome.trajectories).into_iter().zip(results) {
        match r {
            Ok(cert) => {
                t.exact = Some(cert);
                kept.push(t);
            }
            Err(p) => {
                *outcome.rejected.entry(REASON.to_string()).or_default() += 1;
                let pair = p.links.join(" | ");
                let deepest = record.deepest_m.entry(pair.clone()).or_insert(0.0);
                *deepest = deepest.max(p.depth_m);
                *record.penetrations.entry(pair).or_default() += 1;
            }
        }
    }
    outcome.trajectories = kept;
    Ok(record)
}

/// `positions` with `subs[k] - 1` points interpolated linearly between samples `k` and `k + 1`,
/// each labelled like sample `k`; with each point's sample (fractional between samples).
pub(crate) fn densify<L: Clone>(
    positions: &[Vec<f64>],
    labels: &[L],
    subs: &[usize],
) -> (Vec<Vec<f64>>, Vec<L>, Vec<f64>) {
    let (mut x, mut l, mut s) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..positions.len() {
        x.push(positions[k].clone());
        l.push(labels[k].clone());
        s.push(k as f64);
        if let (Some(&n), Some(next)) = (subs.get(k), positions.get(k + 1)) {
            for j in 1..n {
                let u = j as f64 / n as f64;
                x.push(positions[k].iter().zip(next).map(|(a, b)| a + (b - a) * u).collect());
                l.push(labels[k].clone());
                s.push(k as f64 + u);
            }
        }
    }
    (x, l, s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sequence_check_looks_only_at_its_part_and_names_the_sample() {
        use crate::model::kinematics::{Geometry, Shape};
        use crate::planning::trajectory::StepLayout;
        // The fixture's reach cube spans x 0.35..0.45 m at base x 0; a wall stands at 0.7..0.8 m.
        let x = |base_x: f64| vec![base_x, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let step = crate::planning::sequence::Step {
            problems: vec![crate::planning::fixture::problem_with_solids(&x(0.0))],
            trajectories: Vec::new(),
            layout: StepLayout { robot: 6, object_offset: 6, object_dofs: 1 },
        };
        let wall = Geometry {
            origin: Isometry3::translation(0.75, 0.0, 0.5),
            shape: Shape::Box { size: nalgebra::Vector3::new(0.1, 2.0, 2.0) },
            rgba: None,
        };
        let obstacles: Vec<Obstacle> = link_solids("wall", &[wall])
            .unwrap()
            .into_iter()
            .map(|solid| Obstacle { name: "wall".into(), solid })
            .collect();
        let c = SequenceCertifier::new(&[step], obstacles).unwrap().expect("a first step with a problem");
        // Clear, clear, 5 cm into the wall, clear; held throughout.
        let positions = vec![x(0.0), x(0.1), x(0.35), x(0.1)];
        let labels = vec![(0, Some(0)); 4];
        let deep = c.check(&positions, &labels, 0..4).unwrap().expect_err("the wall is hit");
        assert_eq!(deep.links, ["reach".to_string(), "wall".to_string()]);
        // Between samples 1 and 2, where the cube passes 0.7 m (a sub-step short of sample 2).
        assert!(deep.sample > 1.6 && deep.sample < 2.0, "{}", deep.sample);
        let clear = c.check(&positions, &labels, 0..2).unwrap().expect("the first two samples are clear");
        assert!((clear.min_exact_clearance_m - 0.15).abs() < 1e-3, "{}", clear.min_exact_clearance_m);
        // A part from sample 2 names it by its place in the whole.
        let deep = c.check(&positions, &labels, 2..4).unwrap().expect_err("hit");
        assert_eq!(deep.sample, 2.0);
        assert!(deep.depth_m > 0.05, "{}", deep.depth_m);
    }

    #[test]
    fn densify_interpolates_between_samples_and_keeps_the_ends() {
        let x = vec![vec![0.0], vec![1.0], vec![1.0]];
        let (d, l, s) = densify(&x, &['a', 'b', 'c'], &[4, 1]);
        assert_eq!(d, vec![vec![0.0], vec![0.25], vec![0.5], vec![0.75], vec![1.0], vec![1.0]]);
        assert_eq!(l, vec!['a', 'a', 'a', 'a', 'b', 'c']);
        assert_eq!(s, vec![0.0, 0.25, 0.5, 0.75, 1.0, 2.0]);
    }
}
