//! Batched inverse kinematics in AKR space, and clustering of the solutions into a diverse few.
//!
//! For an object state `s` the object's DoFs are held at `s` and the base and arm solve for the
//! chain's tip at its placement (the task constraint), clear of obstacles by the margin. Each
//! random seed runs Levenberg-Marquardt on the residuals of [`crate::planning::problem`]: first the tip
//! terms alone (cheap, most seeds fail or succeed here), then tip and collision together. Seeds
//! go in batches ([`batch_size`]), each batch in lock step on the evaluation kernel
//! ([`crate::planning::lm::lm_batch`]); whether a seed reached its target clear of obstacles is
//! decided in f64.
//! Seeds: the base on a ring 0.45-1.1 m around the TCP target, facing it within +-1 rad, the arm
//! uniform within its limits.
//!
//! Accepted solutions are clustered by seeded k-means (k-means++ start, Lloyd iterations) in
//! weighted joint space; each cluster is represented by its member nearest the centroid (a real
//! solution, never an average).
//!
//! Units: metres and radians. Invariants: every seed has its own generator
//! ([`crate::base::rng::Rng::derive`]), so the result does not depend on the thread count.

use crate::base::rng::Rng;
use crate::geometry::collision::Posed;
use crate::model::kinematics::JointKind;
use crate::planning::lm::lm_batch;
use crate::planning::problem::{Problem, Scales};
use nalgebra::{Isometry3, UnitQuaternion, Vector2, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

/// Gap (m) below which sphere pairs start to cost; accepted configurations need a gap >= 0.
pub(crate) const PAIR_ACTIVATION_M: f64 = 0.005;

/// A seed whose pose-only solution penetrates the world deeper than this (m) is abandoned.
pub(crate) const ABANDON_DEPTH_M: f64 = 0.05;
/// [`ABANDON_DEPTH_M`] for a pick and place, whose object rests on a counter or a shelf: the
/// pose-only solution reaching over the counter's front mostly presses the base into it by a
/// few centimetres, which the collision stage then frees (in a generated kitchen, a can 0.26 m
/// in from a counter's front gave 8 valid start and goal solutions of 2,016 seeds at 5 cm, 17
/// at 15 cm, and 0 then 10 valid trajectories).
pub(crate) const ABANDON_DEPTH_RESTING_M: f64 = 0.15;
/// A pick and place's IK converges on the TCP to this fraction of the tolerances (others to a
/// quarter): an object held 1 mm off where it rests stands 1 mm inside its support, which the
/// exact certificate rejects (at a quarter, 5 of 8 trajectories of the test's can lost so).
pub(crate) const RESTING_TIGHTNESS: f64 = 40.0;

/// Solver settings of one IK run.
#[derive(Clone, Debug)]
pub(crate) struct IkConfig {
    pub(crate) seeds: usize,
    pub(crate) clusters: usize,
    pub(crate) max_iterations: usize,
    pub(crate) position_tolerance_m: f64,
    pub(crate) rotation_tolerance_rad: f64,
    pub(crate) margin_m: f64,
}

/// What one state's IK found for one grasp.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct StateSolutions {
    pub(crate) attempted: usize,
    /// Seeds whose tip reached the tolerance, and of those the ones also clear of obstacles.
    pub(crate) reached: usize,
    pub(crate) valid: usize,
    /// Solver iterations over all seeds (a deterministic measure of work).
    pub(crate) iterations: usize,
    /// Cluster representatives, each a full AKR configuration.
    pub clusters: Vec<Vec<f64>>,
}

/// Result of solving one seed.
pub(crate) struct Outcome {
    pub(crate) x: Vec<f64>,
    pub(crate) reached: bool,
    pub(crate) valid: bool,
    pub(crate) iterations: usize,
}

/// A seed configuration for object state `q_object`.
pub(crate) fn seed(p: &Problem, q_object: &[f64], rng: &mut Rng) -> Vec<f64> {
    seed_at(p, q_object, rng, None)
}

/// [`seed`], with the base's bearing from the TCP target (radians in the world) given instead of
/// drawn (the draw happens either way, so a given bearing moves no other draw).
fn seed_at(p: &Problem, q_object: &[f64], rng: &mut Rng, bearing: Option<f64>) -> Vec<f64> {
    let target = p.tcp_target(q_object).translation.vector;
    let mut x = vec![0.0; p.n];
    let rho = rng.uniform(0.45, 1.1);
    let drawn = rng.uniform(0.0, std::f64::consts::TAU);
    let phi = bearing.unwrap_or(drawn);
    x[0] = target.x + rho * phi.cos();
    x[1] = target.y + rho * phi.sin();
    x[2] = (target.y - x[1]).atan2(target.x - x[0]) + rng.uniform(-1.0, 1.0);
    let arm = p.record.base..p.record.base + p.record.arm;
    for i in arm {
        let (lo, hi) = one_turn(p, i).unwrap_or((p.lower[i], p.upper[i]));
        x[i] = rng.uniform(lo, hi);
    }
    x[p.object_dofs.clone()].copy_from_slice(q_object);
    p.clamp(&mut x);
    x
}

/// For an arm joint that turns more than a full turn within its limits (a UR5's +-2 pi), one
/// full turn within them, as nearly centred on its home as they allow: its seeds are drawn there
/// and its solutions wrapped into it ([`wrap_turns`]), so one posture of the arm is one
/// configuration, not one per wrap (drawn over +-2 pi, a UR5's start and goal clusters lay up to
/// 12 rad apart in a joint and their straight-line seeds swept the arm through the scene). None
/// for any other joint.
fn one_turn(p: &Problem, i: usize) -> Option<(f64, f64)> {
    let kind = p.model.joints[*p.model.active.get(i)?].kind;
    let turns = matches!(kind, JointKind::Revolute | JointKind::Continuous);
    let arm = p.record.base..p.record.base + p.record.arm;
    if !arm.contains(&i) || !turns || p.upper[i] - p.lower[i] <= TAU + 1e-9 {
        return None;
    }
    let c = p.record.home.get(i).copied().unwrap_or(0.0);
    let lo = (c - PI).clamp(p.lower[i], p.upper[i] - TAU);
    Some((lo, lo + TAU))
}

/// Moves every arm joint of `x` that has [`one_turn`] by whole turns into that turn: the same
/// pose (a whole turn of a revolute joint), within the limits.
pub(crate) fn wrap_turns(p: &Problem, x: &mut [f64]) {
    for (i, q) in x.iter_mut().enumerate().skip(p.record.base).take(p.record.arm) {
        if let Some((lo, _)) = one_turn(p, i) {
            *q = lo + (*q - lo).rem_euclid(TAU);
        }
    }
}

/// `p` with its pose residual on the TCP's target for object state `q_object`.
pub(crate) fn aimed(p: &Problem, q_object: &[f64]) -> Problem {
    let mut a = p.clone();
    a.target = (p.tcp, p.tcp_target(q_object));
    a
}

/// Fewest seeds solved together in lock step ([`crate::planning::lm::lm_batch`]).
const IK_BATCH_MIN: usize = 64;

/// Seeds per lock-step batch: two batches per thread, at least [`IK_BATCH_MIN`]. A batch runs until
/// its slowest seed stops, and once fewer than sixteen seeds are live each kernel block is
/// mostly idle lanes; nearly every batch has a seed that runs to the iteration cap, so the
/// larger the batch, the more seeds share that tail. Two per thread leave rayon something to
/// balance. A seed's result does not depend on its batch, so neither does this on the threads.
fn batch_size(seeds: usize) -> usize {
    IK_BATCH_MIN.max(seeds.div_ceil(2 * rayon::current_num_threads()))
}

/// Solves seeds `xs` on an [`aimed`] problem, all in lock step; outcomes in order.
pub(crate) fn solve_seeds(p: &Problem, cfg: &IkConfig, q_object: &[f64], mut xs: Vec<Vec<f64>>) -> Vec<Outcome> {
    if xs.is_empty() {
        // A goal turn no seed of a batch took: no kernel to build.
        return Vec::new();
    }
    let free = p.record.base + p.record.arm;
    let (tp, tr) = (cfg.position_tolerance_m, cfg.rotation_tolerance_rad);
    // Converge on the TCP tightly (a resting object tighter still), accept on the tip (whose
    // position error also carries the rotation error times the lever from the handle to the
    // object's root).
    // A pick and place's object rests on a support: converge tighter, keep deeper seeds.
    let (tight, abandon) =
        if p.goal_ref.is_some() { (RESTING_TIGHTNESS, ABANDON_DEPTH_RESTING_M) } else { (4.0, ABANDON_DEPTH_M) };
    let reached = move |p: &Problem, x: &[f64], _: &mut Posed| {
        let e = p.target_error_at(x);
        e.position_m < tp / tight && e.rotation_rad < tr / tight
    };
    let first = vec![cfg.max_iterations.min(25); xs.len()];
    let used = lm_batch(p, &mut xs, free, &Scales::POSE_ONLY, &first, &reached);
    // A seed far from its target, or whose pose is deep in collision (the base inside a
    // counter, which rarely comes free), stops here.
    let mut posed = Posed::default();
    let going: Vec<usize> = (0..xs.len())
        .filter(|&i| {
            p.pose(&xs[i], &mut posed);
            let e = p.target_error(&posed);
            e.position_m <= 20.0 * tp
                && e.rotation_rad <= 5.0 * tr
                && p.body.clearance(&posed, &p.world, 0.0).world >= -abandon
        })
        .collect();
    let margin = cfg.margin_m;
    let clear = move |p: &Problem, x: &[f64], posed: &mut Posed| {
        reached(p, x, posed) && {
            p.pose(x, posed);
            p.body.clearance(posed, &p.world, margin + 1e-3).ok(margin)
        }
    };
    let full = Scales {
        tip_position: 100.0,
        tip_rotation: 30.0,
        collision: 10.0,
        activation: margin + 0.01,
        pair_activation: PAIR_ACTIVATION_M,
    };
    let mut ys: Vec<Vec<f64>> = going.iter().map(|&i| xs[i].clone()).collect();
    let rest: Vec<usize> = going.iter().map(|&i| cfg.max_iterations.saturating_sub(used[i]).max(1)).collect();
    let more = lm_batch(p, &mut ys, free, &full, &rest, &clear);
    let mut out: Vec<Outcome> = xs
        .into_iter()
        .zip(&used)
        .map(|(x, &iterations)| Outcome { x, reached: false, valid: false, iterations })
        .collect();
    for ((&i, mut x), extra) in going.iter().zip(ys).zip(more) {
        debug_assert!(x[p.object_dofs.clone()] == *q_object);
        p.pose(&x, &mut posed);
        let e = p.tip_error(&posed);
        let r = e.position_m < tp && e.rotation_rad < tr;
        let ok = p.body.clearance(&posed, &p.world, margin + 1e-3).ok(margin);
        wrap_turns(p, &mut x);
        out[i] = Outcome { x, reached: r, valid: r && ok, iterations: used[i] + extra };
    }
    out
}

/// Solves `cfg.seeds` seeds for object state `q_object` and clusters the valid solutions.
pub(crate) fn solve_state(p: &Problem, cfg: &IkConfig, q_object: &[f64], seed_base: u64) -> StateSolutions {
    let p = &aimed(p, q_object);
    let seeds: Vec<usize> = (0..cfg.seeds).collect();
    let outcomes: Vec<Vec<Outcome>> = seeds
        .par_chunks(batch_size(cfg.seeds))
        .map(|chunk| {
            let xs = chunk.iter().map(|&i| seed(p, q_object, &mut Rng::derive(seed_base, i as u64))).collect();
            solve_seeds(p, cfg, q_object, xs)
        })
        .collect();
    let outcomes = outcomes.into_iter().flatten().collect();
    clustered(p, cfg, outcomes, seed_base)
}

/// Turns of a free goal yaw tried: the goal placement turned about the object's axis by
/// `k / GOAL_TURNS` of a full turn, `k` in `0..GOAL_TURNS` (30 degrees apart: a base bearing is
/// never more than 15 degrees from one that faces it).
pub(crate) const GOAL_TURNS: usize = 12;

/// Solves a pick and place's goal for an object that is axially symmetric about its own z axis
/// (a can, a bottle, a bowl): its goal placement `goal` may be turned about that axis. Each
/// seed draws the base's bearing, then takes the turn of [`GOAL_TURNS`] whose grasp approach
/// faces it best (a grasp from above: a turn drawn at random), so every grasp reaches the
/// object from the robot's side; the valid solutions of all turns are clustered together. The
/// turn a solution took is where its tip is: the placement reached is read back by FK.
pub(crate) fn solve_turned(p: &Problem, goal: Isometry3<f64>, cfg: &IkConfig, seed_base: u64) -> StateSolutions {
    let turned: Vec<Problem> = (0..GOAL_TURNS)
        .map(|k| {
            let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), k as f64 * TAU / GOAL_TURNS as f64);
            aimed(&p.at_tip(goal * turn), &[])
        })
        .collect();
    // Each turn's approach direction in the world's plane (zero for a grasp from above).
    let approach: Vec<Vector2<f64>> = turned
        .iter()
        .map(|t| {
            let a = t.target.1.rotation * Vector3::z();
            Vector2::new(a.x, a.y)
        })
        .collect();
    let seeds: Vec<usize> = (0..cfg.seeds).collect();
    let outcomes: Vec<Vec<Outcome>> = seeds
        .par_chunks(batch_size(cfg.seeds))
        .map(|chunk| {
            // Each seed's turn and start, then the seeds of each turn solved together.
            let drawn: Vec<(usize, Vec<f64>)> = chunk
                .iter()
                .map(|&i| {
                    let mut rng = Rng::derive(seed_base, i as u64);
                    let mut turn_rng = Rng::derive(seed_base ^ 0x7475_726e, i as u64);
                    let bearing = turn_rng.uniform(0.0, TAU);
                    let towards = -Vector2::new(bearing.cos(), bearing.sin());
                    let best = (0..GOAL_TURNS)
                        .max_by(|&a, &b| approach[a].dot(&towards).total_cmp(&approach[b].dot(&towards)));
                    let drawn = (turn_rng.next_f64() * GOAL_TURNS as f64) as usize % GOAL_TURNS;
                    let k = match best {
                        Some(k) if approach[k].norm() > 0.5 => k,
                        _ => drawn,
                    };
                    (k, seed_at(&turned[k], &[], &mut rng, Some(bearing)))
                })
                .collect();
            let mut out: Vec<Option<Outcome>> = (0..chunk.len()).map(|_| None).collect();
            for (k, t) in turned.iter().enumerate() {
                let mine: Vec<usize> = (0..chunk.len()).filter(|&j| drawn[j].0 == k).collect();
                let xs = mine.iter().map(|&j| drawn[j].1.clone()).collect();
                for (j, o) in mine.into_iter().zip(solve_seeds(t, cfg, &[], xs)) {
                    out[j] = Some(o);
                }
            }
            out.into_iter().map(|o| o.expect("every seed has a turn")).collect()
        })
        .collect();
    let outcomes = outcomes.into_iter().flatten().collect();
    clustered(p, cfg, outcomes, seed_base)
}

/// The record of one state's seeds: counts, and the valid solutions clustered.
fn clustered(p: &Problem, cfg: &IkConfig, outcomes: Vec<Outcome>, seed_base: u64) -> StateSolutions {
    let valid: Vec<Vec<f64>> = outcomes.iter().filter(|o| o.valid).map(|o| o.x.clone()).collect();
    let weights: Vec<f64> = p.record.weights.clone();
    let reps = kmeans_representatives(&valid, &weights, cfg.clusters, seed_base ^ 0x6b6d_6561_6e73);
    StateSolutions {
        attempted: cfg.seeds,
        reached: outcomes.iter().filter(|o| o.reached).count(),
        valid: valid.len(),
        iterations: outcomes.iter().map(|o| o.iterations).sum(),
        clusters: reps.into_iter().map(|i| valid[i].clone()).collect(),
    }
}

/// Weighted squared distance of two configurations (missing weights count as 1).
pub(crate) fn dist2(a: &[f64], b: &[f64], w: &[f64]) -> f64 {
    a.iter().zip(b).enumerate().map(|(i, (x, y))| w.get(i).copied().unwrap_or(1.0) * (x - y) * (x - y)).sum()
}

/// Indices of up to `k` representatives of `points`: seeded k-means++, 25 Lloyd iterations, then
/// per cluster the member nearest its centroid, in cluster order.
pub(crate) fn kmeans_representatives(points: &[Vec<f64>], w: &[f64], k: usize, seed: u64) -> Vec<usize> {
    if points.len() <= k {
        return (0..points.len()).collect();
    }
    let mut rng = Rng::derive(seed, 0);
    let mut centres: Vec<Vec<f64>> =
        vec![points[(rng.next_f64() * points.len() as f64) as usize % points.len()].clone()];
    let mut d: Vec<f64> = points.iter().map(|p| dist2(p, &centres[0], w)).collect();
    while centres.len() < k {
        let total: f64 = d.iter().sum();
        if total <= 0.0 {
            break;
        }
        let mut u = rng.next_f64() * total;
        let mut pick = points.len() - 1;
        for (i, di) in d.iter().enumerate() {
            if u < *di {
                pick = i;
                break;
            }
            u -= di;
        }
        centres.push(points[pick].clone());
        for (i, p) in points.iter().enumerate() {
            d[i] = d[i].min(dist2(p, &centres[centres.len() - 1], w));
        }
    }
    let mut assign = vec![0usize; points.len()];
    for _ in 0..25 {
        let mut changed = false;
        for (i, p) in points.iter().enumerate() {
            let best = (0..centres.len())
                .min_by(|&a, &b| dist2(p, &centres[a], w).total_cmp(&dist2(p, &centres[b], w)))
                .expect("k >= 1");
            changed |= assign[i] != best;
            assign[i] = best;
        }
        for (c, centre) in centres.iter_mut().enumerate() {
            let members: Vec<&Vec<f64>> =
                points.iter().zip(&assign).filter(|(_, a)| **a == c).map(|(p, _)| p).collect();
            if members.is_empty() {
                continue;
            }
            for (j, v) in centre.iter_mut().enumerate() {
                *v = members.iter().map(|m| m[j]).sum::<f64>() / members.len() as f64;
            }
        }
        if !changed {
            break;
        }
    }
    (0..centres.len())
        .filter_map(|c| {
            points
                .iter()
                .enumerate()
                .filter(|(i, _)| assign[*i] == c)
                .min_by(|a, b| dist2(a.1, &centres[c], w).total_cmp(&dist2(b.1, &centres[c], w)))
                .map(|(i, _)| i)
        })
        .collect()
}

// ---------------------------------------------------------------------------------------------
// The `ik` stage.

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct GraspSolutions {
    pub grasp: usize,
    pub start: StateSolutions,
    pub goal: StateSolutions,
}

/// Object DoF values for the task joint at `state` (other object DoFs at zero).
pub(crate) fn object_state(p: &Problem, joint: &str, state: f64) -> Result<Vec<f64>, String> {
    let names = &p.record.joints[p.object_dofs.clone()];
    let want = format!("{}{joint}", crate::model::akr::OBJECT_PREFIX);
    let i = names
        .iter()
        .position(|n| *n == want)
        .ok_or_else(|| format!("the AKR has no object joint `{joint}` (it has {names:?})"))?;
    let mut q = vec![0.0; names.len()];
    q[i] = state;
    Ok(q)
}

/// How a pick and place's goal placement may turn about the object's own z axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum GoalYaw {
    /// As the field places it (the object keeps its heading).
    Kept,
    /// Free (an axially symmetric object): each solution's turn is its own ([`solve_turned`]).
    Free,
}

/// A task's two ends for one grasp: a pick and place's goal placement (the start is where the
/// object rests), or the object joint's values at the start and goal states.
enum Ends {
    Placed(Isometry3<f64>),
    States(Vec<f64>, Vec<f64>),
}

/// What IK found for a task: per grasp, the solutions at the `start` and `goal` states of the
/// object joint `joint` (empty for a pick and place, whose ends are the object's placements).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Found<'a> {
    pub(crate) joint: &'a str,
    pub(crate) start: f64,
    pub(crate) goal: f64,
    pub(crate) grasps: &'a [GraspSolutions],
}

impl Found<'_> {
    /// The solutions of grasp `g`.
    pub(crate) fn of(&self, g: usize) -> Option<&GraspSolutions> {
        self.grasps.iter().find(|s| s.grasp == g)
    }
}

/// Solves a task's two ends for every grasp's problem: the task joint at `start` and at `goal`,
/// or for a pick and place (the problem has a goal placement) the object where it rests and at
/// its goal placement (turned about its axis as a grasp needs where `goal_yaw` is
/// [`GoalYaw::Free`]: [`solve_turned`]). Seeds derive from `seed` and the grasp.
pub(crate) fn solve_task(
    problems: &[Problem],
    cfg: &IkConfig,
    joint: &str,
    (start, goal): (f64, f64),
    goal_yaw: GoalYaw,
    seed: u64,
) -> Result<Vec<GraspSolutions>, String> {
    // The object's states first, in grasp order (so an error is the first grasp's), then every
    // grasp's two ends at once: each end's result depends on its seeds only, not on what runs
    // beside it, and ends of unequal cost keep both threads busy.
    let ends: Vec<Ends> = problems
        .iter()
        .map(|p| match p.goal_ref {
            Some(goal_ref) => Ok(Ends::Placed(goal_ref)),
            None => Ok(Ends::States(object_state(p, joint, start)?, object_state(p, joint, goal)?)),
        })
        .collect::<Result<_, String>>()?;
    Ok(problems
        .par_iter()
        .zip(&ends)
        .map(|(p, ends)| {
            let base = Rng::derive(seed, p.grasp as u64).0;
            let (start, goal) = match (ends, goal_yaw) {
                // Pick and place: the object where it rests, then at its goal placement.
                (Ends::Placed(goal_ref), GoalYaw::Kept) => rayon::join(
                    || solve_state(p, cfg, &[], base ^ 1),
                    || solve_state(&p.at_tip(*goal_ref), cfg, &[], base ^ 2),
                ),
                (Ends::Placed(goal_ref), GoalYaw::Free) => {
                    rayon::join(|| solve_state(p, cfg, &[], base ^ 1), || solve_turned(p, *goal_ref, cfg, base ^ 2))
                }
                (Ends::States(qs, qg), _) => {
                    rayon::join(|| solve_state(p, cfg, qs, base ^ 1), || solve_state(p, cfg, qg, base ^ 2))
                }
            };
            GraspSolutions { grasp: p.grasp, start, goal }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blobs(seed: u64) -> Vec<Vec<f64>> {
        // Three well separated groups of 40 points in 3-D.
        let mut rng = Rng::derive(seed, 0);
        let centres = [[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [0.0, 5.0, 5.0]];
        (0..120).map(|i| centres[i % 3].iter().map(|c| c + 0.3 * rng.normal()).collect()).collect()
    }

    #[test]
    fn a_joint_of_more_than_a_turn_is_seeded_and_wrapped_within_one_turn_of_home() {
        let x0 = [0.0, 0.0, 0.0, 0.0, 0.3, 0.0, 0.0];
        let mut p = crate::planning::fixture::problem(&x0);
        // The pitch joint (index 4) turns from -1 to 6.5 rad: more than a turn.
        (p.lower[4], p.upper[4]) = (-1.0, 6.5);
        assert_eq!(one_turn(&p, 4), Some((-1.0, -1.0 + TAU)));
        // Prismatic lift and reach, and the base's yaw, are left alone.
        assert!([2, 3, 5].iter().all(|&i| one_turn(&p, i).is_none()));
        let mut rng = Rng::derive(5, 0);
        for _ in 0..50 {
            let x = seed(&p, &[0.0], &mut rng);
            assert!((-1.0..=-1.0 + TAU).contains(&x[4]), "seeded at {}", x[4]);
        }
        // 6 rad wraps to 6 - 2 pi, the same pose; 4 rad is in the turn and stays.
        let tip = |x: &[f64]| p.model.fk(x).unwrap()[p.tip];
        let mut x = vec![0.1, -0.2, 0.3, 0.1, 6.0, 0.2, 0.0];
        let before = tip(&x);
        wrap_turns(&p, &mut x);
        assert!((x[4] - (6.0 - TAU)).abs() < 1e-12, "{}", x[4]);
        assert!((tip(&x).translation.vector - before.translation.vector).norm() < 1e-9);
        assert_eq!(x[..4], [0.1, -0.2, 0.3, 0.1]);
        let mut y = vec![0.0, 0.0, 0.0, 0.0, 4.0, 0.0, 0.0];
        wrap_turns(&p, &mut y);
        assert_eq!(y[4], 4.0);
    }

    #[test]
    fn kmeans_picks_one_real_member_per_group_deterministically() {
        let pts = blobs(4);
        let w = [1.0, 1.0, 1.0];
        let reps = kmeans_representatives(&pts, &w, 3, 11);
        assert_eq!(reps, kmeans_representatives(&pts, &w, 3, 11), "same seed, same answer");
        assert_eq!(reps.len(), 3);
        let mut groups: Vec<usize> = reps.iter().map(|&i| i % 3).collect();
        groups.sort();
        assert_eq!(groups, vec![0, 1, 2], "one representative per group: {reps:?}");
        // Fewer points than clusters: all of them.
        assert_eq!(kmeans_representatives(&pts[..2], &w, 3, 1), vec![0, 1]);
    }
}
