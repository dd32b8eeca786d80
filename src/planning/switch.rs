//! Grasp switching (paper 4.3): when no single grasp carries the object from its start state to
//! its goal state, switch grasps on the way. Sample an intermediate object state, solve IK for a
//! first grasp there (one that reaches the start) and for a second grasp there (one that
//! reaches the goal), plan the first segment (start to the intermediate state, first grasp),
//! a transition (release, retreat, move, approach, re-grasp; the object stands still at the
//! intermediate state) and the last segment (intermediate state to goal, second grasp), and
//! join them into one continuous trajectory with the grasp in use recorded per sample.
//!
//! Invariants:
//! - Every sample of a switched trajectory passes [`crate::planning::postprocess::check`]: the attached
//!   segments on their grasp's problem (tip, limits, velocity, acceleration, collision); the
//!   transition on a problem without the tip constraint whose object links are frozen at the
//!   intermediate state (limits, velocity, acceleration, and collision of the robot against the
//!   field and the standing object at every sample and at sub-steps of at most
//!   [`crate::planning::postprocess::SUBSTEP_M`]).
//! - Segments join at rest (the planner's segments start and end at zero velocity), so the whole
//!   is continuous in position and velocity.
//! - Deterministic: candidates are ordered by (intermediate state, weighted joint distance of
//!   the two grasps' configurations, indices) and each is planned from its own derived seed.
//!
//! Units: metres, radians, seconds.

use crate::base::rng::Rng;
use crate::geometry::collision::Posed;
use crate::planning::ik::{Found, IkConfig, dist2, object_state, solve_state};
use crate::planning::pair::plan_pair;
use crate::planning::postprocess::{Metrics, Reason, retime, within_limits, within_limits_at_rest};
use crate::planning::problem::{Problem, Scales};
use crate::planning::trajectory::{Outcome, Segment, Trajectory};
use crate::planning::trajopt::TrajConfig;
use nalgebra::{Isometry3, Translation3};
use rayon::prelude::*;
use std::collections::BTreeMap;

/// Intermediate object states tried, as fractions of the way from start to goal.
pub(crate) const FRACTIONS: [f64; 3] = [0.5, 0.35, 0.65];
/// How far the hand backs off the handle along its approach axis before moving, metres.
pub(crate) const RETREAT_M: f64 = 0.10;
/// IK seeds per grasp at an intermediate state (at most the task's own per-grasp seeds).
pub(crate) const MID_SEEDS: usize = 200;
/// Representatives kept per grasp at an intermediate state.
pub(crate) const MID_CLUSTERS: usize = 2;

/// The configuration with the TCP backed off `RETREAT_M` along its approach axis from where it
/// is at `x`, the base and the object held, or None if the arm cannot get there.
pub(crate) fn retreat(p: &Problem, x: &[f64]) -> Option<Vec<f64>> {
    tcp_moved(p, x, true, None, &|tcp| tcp * Translation3::new(0.0, 0.0, -RETREAT_M))
}

/// The configuration whose TCP is at `to(TCP at x)`, reached by the arm alone when `pin_base`
/// (else the base may move too; the object's DoFs are held), or None if it cannot get there.
/// With `clear_by` a margin, a second solve with the collision terms follows (as IK does) and
/// the result must clear the world by that margin too.
pub(crate) fn tcp_moved(
    p: &Problem,
    x: &[f64],
    pin_base: bool,
    clear_by: Option<f64>,
    to: &dyn Fn(Isometry3<f64>) -> Isometry3<f64>,
) -> Option<Vec<f64>> {
    let mut posed = Posed::default();
    p.pose(x, &mut posed);
    let mut a = p.clone();
    a.target = (p.tcp, to(posed.poses[p.tcp]));
    a.constraint = crate::planning::problem::Constraint::Fixed;
    // Limits pin the base where it is; the solver's active set holds DoFs at their limits.
    let base = p.record.base;
    if pin_base {
        a.lower[..base].copy_from_slice(&x[..base]);
        a.upper[..base].copy_from_slice(&x[..base]);
    }
    let done = |p: &Problem, x: &[f64], _: &mut Posed| {
        let e = p.target_error_at(x);
        e.position_m < 0.002 && e.rotation_rad < 0.02
    };
    let mut y = x.to_vec();
    let free = p.record.base + p.record.arm;
    crate::planning::lm::lm(&a, &mut y, free, &Scales::POSE_ONLY, 80, &done);
    a.pose(&y, &mut posed);
    let near = |e: crate::planning::problem::TipError| e.position_m < 0.005 && e.rotation_rad < 0.05;
    if !near(a.target_error(&posed)) || (pin_base && y[..base] != x[..base]) {
        return None;
    }
    let Some(margin) = clear_by else { return Some(y) };
    let clear = |p: &Problem, x: &[f64], posed: &mut Posed| {
        done(p, x, posed) && {
            p.pose(x, posed);
            p.body.clearance(posed, &p.world, margin + 1e-3).ok(margin)
        }
    };
    let full = Scales {
        tip_position: 100.0,
        tip_rotation: 30.0,
        collision: 10.0,
        activation: margin + 0.01,
        pair_activation: crate::planning::trajopt::PAIR_ACTIVATION_M,
    };
    crate::planning::lm::lm(&a, &mut y, free, &full, 60, &clear);
    a.pose(&y, &mut posed);
    (near(a.target_error(&posed))
        && a.body.clearance(&posed, &a.world, margin + 1e-3).ok(margin)
        && (!pin_base || y[..base] == x[..base]))
        .then_some(y)
}

/// The transition from `m1` (first grasp, object at the intermediate state) to `m2` (second
/// grasp, same state): release, back off, move, approach, grasp. The object's links are frozen
/// where the first grasp left them and the tip constraint is off; the path through the two
/// backed-off configurations is optimised like any trajectory (smoothness and collision, now
/// against the standing object too), then timed at the fixed dt and checked.
fn transition(
    p1: &Problem,
    p2: &Problem,
    m1: &[f64],
    m2: &[f64],
    cfg: &TrajConfig,
) -> Result<(Vec<Vec<f64>>, f64, usize), Reason> {
    let r1 = retreat(p1, m1).ok_or("retreat")?;
    let r2 = retreat(p2, m2).ok_or("approach")?;
    path_through(&frozen_at(p1, p2, m1), &[m1.to_vec(), r1, r2, m2.to_vec()], cfg)
}

/// `p` (another grasp's problem, or the same) with the object's links frozen where `held`
/// (a configuration of `held_by`) puts them and the tip constraint off: the robot moving while
/// the object stands.
pub(crate) fn frozen_at(held_by: &Problem, p: &Problem, held: &[f64]) -> Problem {
    let mut posed = Posed::default();
    held_by.pose(held, &mut posed);
    let frozen: Vec<(usize, Isometry3<f64>)> = held_by
        .model
        .links
        .iter()
        .enumerate()
        .filter(|(_, l)| l.name.starts_with(crate::model::akr::OBJECT_PREFIX))
        .map(|(i, _)| (i, posed.poses[i]))
        .collect();
    let mut p = p.clone();
    p.constraint = crate::planning::problem::Constraint::Free;
    p.freeze(frozen);
    p
}

/// A path through `via` on a problem whose object is frozen ([`frozen_at`]): waypoints spaced by
/// weighted joint distance, optimised (on `cfg.device` where there is one), timed at the fixed
/// dt and checked (limits, velocity, acceleration, collision at samples and sub-steps). Returns
/// the samples, their smallest world clearance and the solver iterations.
pub(crate) fn path_through(
    p: &Problem,
    via: &[Vec<f64>],
    cfg: &TrajConfig,
) -> Result<(Vec<Vec<f64>>, f64, usize), Reason> {
    let mut w = spaced(p, via, cfg.steps.max(4));
    let it = crate::planning::trajopt::optimise(p, &mut w, cfg);
    finished(p, &w, cfg).map(|(x, clear)| (x, clear, it))
}

/// [`path_through`] without the optimiser: the polyline through `via` itself, timed and checked
/// (a short move out of a grasp along its line, which the optimiser's smoothing would bend
/// towards what the hand just let go, unseen by its spheres).
pub(crate) fn path_along(
    p: &Problem,
    via: &[Vec<f64>],
    cfg: &TrajConfig,
) -> Result<(Vec<Vec<f64>>, f64, usize), Reason> {
    finished(p, &spaced(p, via, cfg.steps.max(4)), cfg).map(|(x, clear)| (x, clear, 0))
}

/// Waypoints `w` timed at the fixed dt and checked, with their smallest world clearance.
fn finished(p: &Problem, w: &[Vec<f64>], cfg: &TrajConfig) -> Result<(Vec<Vec<f64>>, f64), Reason> {
    let x = retime(p, w, cfg.dt_s).ok_or("retime")?;
    // With the tip constraint off and the object frozen, the post-processing checks are the
    // transition's: limits, velocity, acceleration, collision at samples and sub-steps.
    let clear = crate::planning::postprocess::check(p, &x, cfg)?.min_clearance_m;
    Ok((x, clear))
}

/// `steps` waypoints along the polyline through `via`, spaced by weighted joint distance.
fn spaced(p: &Problem, via: &[Vec<f64>], steps: usize) -> Vec<Vec<f64>> {
    let w8 = &p.record.weights;
    let len: Vec<f64> = via.windows(2).map(|v| dist2(&v[0], &v[1], w8).sqrt().max(1e-9)).collect();
    let total: f64 = len.iter().sum();
    (0..steps)
        .map(|i| {
            let mut s = total * i as f64 / (steps - 1) as f64;
            let mut k = 0;
            while k + 1 < len.len() && s > len[k] {
                s -= len[k];
                k += 1;
            }
            let u = (s / len[k]).clamp(0.0, 1.0);
            via[k].iter().zip(&via[k + 1]).map(|(a, b)| a + (b - a) * u).collect()
        })
        .collect()
}

/// Plans grasp-switching trajectories for a task whose IK record `ik` has grasps reaching the
/// start and (other) grasps reaching the goal: at most `max` candidates, `seeds` optimiser seeds
/// per segment.
pub(crate) fn plan(
    problems: &[Problem],
    ik: Found<'_>,
    ikcfg: &IkConfig,
    cfg: &TrajConfig,
    seeds: usize,
    max: usize,
    seed: u64,
) -> Outcome {
    let mut out = Outcome::default();
    let by_grasp = |g: usize| problems.iter().find(|p| p.grasp == g);
    let firsts: Vec<usize> = ik.grasps.iter().filter(|g| !g.start.clusters.is_empty()).map(|g| g.grasp).collect();
    let lasts: Vec<usize> = ik.grasps.iter().filter(|g| !g.goal.clusters.is_empty()).map(|g| g.grasp).collect();
    if firsts.is_empty() || lasts.is_empty() || problems.is_empty() || max == 0 {
        return out;
    }
    let robot_dofs = problems[0].record.base + problems[0].record.arm;
    let weights = problems[0].record.weights.clone();
    // (fraction index, distance, g1, i1, g2, i2) over every intermediate state.
    let mut candidates = Vec::new();
    let mut mids: Vec<BTreeMap<usize, Vec<Vec<f64>>>> = Vec::new();
    for fi in 0..FRACTIONS.len() {
        let grasps: std::collections::BTreeSet<usize> = firsts.iter().chain(&lasts).copied().collect();
        let (sols, iterations) = mid_solutions(problems, &ik, ikcfg, fi, &grasps, seed);
        out.iterations += iterations;
        for &g1 in &firsts {
            for &g2 in lasts.iter().filter(|&&g2| g2 != g1) {
                for (i1, a) in sols.get(&g1).into_iter().flatten().enumerate() {
                    for (i2, b) in sols.get(&g2).into_iter().flatten().enumerate() {
                        candidates.push((fi, dist2(&a[..robot_dofs], &b[..robot_dofs], &weights), g1, i1, g2, i2));
                    }
                }
            }
        }
        mids.push(sols);
    }
    candidates.sort_by(|a, b| {
        (a.0).cmp(&b.0).then(a.1.total_cmp(&b.1)).then((a.2, a.3, a.4, a.5).cmp(&(b.2, b.3, b.4, b.5)))
    });
    candidates.truncate(max);
    out.attempted = candidates.len();
    let nearest = |list: &[Vec<f64>], to: &[f64]| -> usize {
        (0..list.len())
            .min_by(|&i, &j| dist2(&list[i], to, &weights).total_cmp(&dist2(&list[j], to, &weights)))
            .unwrap_or(0)
    };
    let results: Vec<(Result<Trajectory, String>, usize)> = candidates
        .par_iter()
        .enumerate()
        .map(|(k, &(fi, _, g1, i1, g2, i2))| {
            let (p1, p2) = (by_grasp(g1).expect("grasp"), by_grasp(g2).expect("grasp"));
            let (m1, m2) = (&mids[fi][&g1][i1], &mids[fi][&g2][i2]);
            let s1 = ik.grasps.iter().find(|g| g.grasp == g1).expect("grasp");
            let s2 = ik.grasps.iter().find(|g| g.grasp == g2).expect("grasp");
            let si = nearest(&s1.start.clusters, m1);
            let gi = nearest(&s2.goal.clusters, m2);
            let base = Rng::derive(seed, k as u64).0;
            let ends = [&s1.start.clusters[si][..], m1, m2, &s2.goal.clusters[gi][..]];
            switched([(p1, g1), (p2, g2)], ends, [si, gi], cfg, seeds, base)
        })
        .collect();
    for (r, it) in results {
        out.iterations += it;
        match r {
            Ok(t) => out.trajectories.push(t),
            Err(reason) => *out.rejected.entry(reason).or_default() += 1,
        }
    }
    out
}

/// IK at the intermediate state [`FRACTIONS`]`[fi]` of the way from start to goal, for each of
/// `grasps` ([`MID_SEEDS`] seeds at most, [`MID_CLUSTERS`] representatives each): the
/// representatives per grasp, and the solver iterations spent.
pub(crate) fn mid_solutions(
    problems: &[Problem],
    ik: &Found<'_>,
    ikcfg: &IkConfig,
    fi: usize,
    grasps: &std::collections::BTreeSet<usize>,
    seed: u64,
) -> (BTreeMap<usize, Vec<Vec<f64>>>, usize) {
    let mid_cfg = IkConfig { seeds: ikcfg.seeds.clamp(1, MID_SEEDS), clusters: MID_CLUSTERS, ..ikcfg.clone() };
    let state = ik.start + (ik.goal - ik.start) * FRACTIONS[fi];
    let mut sols = BTreeMap::new();
    let mut iterations = 0;
    for &g in grasps {
        let Some(p) = problems.iter().find(|p| p.grasp == g) else { continue };
        let Ok(q) = object_state(p, ik.joint, state) else { continue };
        let s = solve_state(p, &mid_cfg, &q, Rng::derive(seed, 0x5717c4 + (fi as u64) * 1000 + g as u64).0);
        iterations += s.iterations;
        sols.insert(g, s.clusters);
    }
    (sols, iterations)
}

/// A grasp-switching trajectory: `ends` the start, the configuration at the intermediate state
/// with the first grasp `held[0]`, the one there with the second grasp `held[1]` (the same
/// grasp re-taken from elsewhere, or another) and the goal; the first segment, the transition
/// and the last segment planned in turn, `seeds` optimiser seeds per segment from `base`.
/// Returns the trajectory (recorded with cluster pair `pair`) or why it failed, and the solver
/// iterations spent.
pub(crate) fn switched(
    held: [(&Problem, usize); 2],
    ends: [&[f64]; 4],
    pair: [usize; 2],
    cfg: &TrajConfig,
    seeds: usize,
    base: u64,
) -> (Result<Trajectory, String>, usize) {
    let [(p1, g1), (p2, g2)] = held;
    let [start, m1, m2, goal] = ends;
    let (a, ia) = plan_pair(p1, start, m1, cfg, seeds, base ^ 1);
    let a = match a {
        Ok(a) => a,
        Err(r) => return (Err(format!("switch_first_{r}")), ia),
    };
    let (b, clear, ib) = match transition(p1, p2, m1, m2, cfg) {
        Ok(b) => b,
        Err(r) => return (Err(format!("switch_transition_{r}")), ia),
    };
    let (c, ic) = plan_pair(p2, m2, goal, cfg, seeds, base ^ 2);
    let c = match c {
        Ok(c) => c,
        Err(r) => return (Err(format!("switch_second_{r}")), ia + ib + ic),
    };
    (join(p1, g1, g2, pair, &a, &b, &c, clear, m1, cfg).map_err(|r| format!("switch_{r}")), ia + ib + ic)
}

/// One trajectory from the three segments (each starting where the last ended). Segments
/// meet at rest; where a segment's last step and the next one's first step together exceed an
/// acceleration bound, the joint sample is held for one more step (a dwell), which separates
/// them.
#[allow(clippy::too_many_arguments)]
fn join(
    p: &Problem,
    g1: usize,
    g2: usize,
    pair: [usize; 2],
    a: &Trajectory,
    b: &[Vec<f64>],
    c: &Trajectory,
    transition_clearance: f64,
    mid: &[f64],
    cfg: &TrajConfig,
) -> Result<Trajectory, Reason> {
    let state = mid[p.object_dofs.clone()].to_vec();
    let (positions, segments) = concat(
        p,
        &[(a.positions.as_slice(), Some(g1)), (b, None), (c.positions.as_slice(), Some(g2))],
        Some(state),
        cfg,
    )?;
    let mut m = Metrics {
        iterations: a.metrics.iterations + c.metrics.iterations,
        seed: a.metrics.seed,
        max_tip_translation_m: a.metrics.max_tip_translation_m.max(c.metrics.max_tip_translation_m),
        max_tip_rotation_rad: a.metrics.max_tip_rotation_rad.max(c.metrics.max_tip_rotation_rad),
        min_clearance_m: a.metrics.min_clearance_m.min(c.metrics.min_clearance_m).min(transition_clearance),
        ..Metrics::default()
    };
    effort(p, &positions, cfg, &mut m);
    Ok(Trajectory { grasp: g1, pair, positions, metrics: m, segments, parts: Vec::new(), exact: None })
}

/// Base and arm effort and duration of `positions` into `m`.
pub(crate) fn effort(p: &Problem, positions: &[Vec<f64>], cfg: &TrajConfig, m: &mut Metrics) {
    for k in 0..positions.len() - 1 {
        let (x, y) = (&positions[k], &positions[k + 1]);
        m.base_effort_m += ((y[0] - x[0]).powi(2) + (y[1] - x[1]).powi(2)).sqrt();
        m.arm_effort_rad += (p.record.base..p.record.base + p.record.arm).map(|d| (y[d] - x[d]).abs()).sum::<f64>();
    }
    m.duration_s = (positions.len() - 1) as f64 * cfg.dt_s;
}

/// Joins segments (each starting where the last ended, at rest) into one sample sequence with
/// its [`Segment`] records: a junction sample belongs to the held side (a release starts after
/// the held segment's last sample; a grasp holds from its first). Where a junction's two steps
/// together exceed an acceleration bound, the junction sample is held one more step (a dwell).
/// Released segments record `state` as the object's.
pub(crate) fn concat(
    p: &Problem,
    parts: &[(&[Vec<f64>], Option<usize>)],
    state: Option<Vec<f64>>,
    cfg: &TrajConfig,
) -> Result<(Vec<Vec<f64>>, Vec<Segment>), Reason> {
    let parts: Vec<Part<'_>> = parts.iter().map(|&(samples, grasp)| Part { samples, grasp, step: 0 }).collect();
    concat_parts(&p.record.velocity, &p.record.acceleration, &parts, state, cfg)
}

/// A stretch to join: samples, the grasp held (None: released) and, in a sequence, its step.
pub struct Part<'a> {
    pub(crate) samples: &'a [Vec<f64>],
    pub(crate) grasp: Option<usize>,
    pub(crate) step: usize,
}

/// [`concat`] with the velocity and acceleration limits given per DoF (a sequence's state is no
/// one problem's); consecutive parts are one segment when they hold the same grasp in the same
/// step.
pub(crate) fn concat_parts(
    vel: &[f64],
    acc: &[f64],
    parts: &[Part<'_>],
    state: Option<Vec<f64>>,
    cfg: &TrajConfig,
) -> Result<(Vec<Vec<f64>>, Vec<Segment>), Reason> {
    let mut positions: Vec<Vec<f64>> = Vec::new();
    let mut segments: Vec<Segment> = Vec::new();
    for (k, part) in parts.iter().enumerate() {
        let seg = part.samples;
        let first = if k == 0 {
            positions.extend_from_slice(seg);
            0
        } else {
            let n = positions.len();
            if n >= 2
                && seg.len() >= 2
                && !within_limits(
                    &[positions[n - 2].clone(), positions[n - 1].clone(), seg[1].clone()],
                    cfg.dt_s,
                    vel,
                    acc,
                )
            {
                positions.push(seg[0].clone());
            }
            // The segment's first sample is the last one pushed; it starts there.
            let at = positions.len() - 1;
            positions.extend_from_slice(&seg[1..]);
            if part.grasp.is_some() { at } else { at + 1 }
        };
        // Consecutive parts under one grasp of one step are one segment.
        if k > 0 && segments.last().is_some_and(|s| s.grasp == part.grasp && s.step == part.step) {
            continue;
        }
        segments.push(Segment {
            first_sample: first,
            grasp: part.grasp,
            object_state: if part.grasp.is_none() { state.clone() } else { None },
            step: part.step,
        });
    }
    if !within_limits_at_rest(&positions, cfg.dt_s, vel, acc) {
        return Err("junction");
    }
    Ok((positions, segments))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planning::fixture::{SCALES, cost, problem};

    #[test]
    fn the_released_object_stays_put_whatever_the_robot_does() {
        let held = [0.2, -0.1, 0.3, 0.1, 0.4, -0.1, 0.5];
        let p = problem(&held);
        let standing = frozen_at(&p, &p, &held);
        let (mut at_held, mut moved) = (Posed::default(), Posed::default());
        p.pose(&held, &mut at_held);
        // Base, arm and the object joint all elsewhere.
        standing.pose(&[0.6, 0.3, -0.4, -0.2, 1.0, 0.2, 1.2], &mut moved);
        for (l, link) in p.model.links.iter().enumerate() {
            if link.name.starts_with(crate::model::akr::OBJECT_PREFIX) {
                assert_eq!(moved.poses[l], at_held.poses[l], "{} stays where the first grasp left it", link.name);
                assert!(standing.movable_joints_above(l).is_empty(), "no DoF moves {}", link.name);
            } else if l == p.tcp {
                assert!((moved.poses[l].translation.vector - at_held.poses[l].translation.vector).norm() > 0.3);
            }
        }
        // The tip constraint is off: moving away from the object costs nothing.
        let free = Scales { collision: 0.0, ..SCALES };
        assert_eq!(cost(&standing, &[0.6, 0.3, -0.4, -0.2, 1.0, 0.2, 1.2], &free), 0.0);
        assert!(cost(&p, &[0.6, 0.3, -0.4, -0.2, 1.0, 0.2, 1.2], &free) > 1.0);
    }

    #[test]
    fn retreat_backs_the_tcp_off_along_its_approach_axis_with_the_base_held() {
        let x = [0.2, -0.1, 0.3, 0.0, 0.4, 0.0, 0.5];
        let p = problem(&x);
        let y = retreat(&p, &x).expect("lift and reach can back the TCP off");
        assert_eq!(y[..3], x[..3], "the base stays");
        let (mut a, mut b) = (Posed::default(), Posed::default());
        p.pose(&x, &mut a);
        p.pose(&y, &mut b);
        let want = a.poses[p.tcp] * Translation3::new(0.0, 0.0, -RETREAT_M);
        let off = want.inverse() * b.poses[p.tcp];
        assert!(off.translation.vector.norm() < 0.005 && off.rotation.angle() < 0.05, "{off}");
        // Level (pitch 0) the approach axis is the world's z: backing off is 0.1 m down, which
        // the lift at its lower limit cannot give (pitch would turn the TCP, reach is along x).
        let low = [0.2, -0.1, 0.3, -0.3, 0.0, 0.0, 0.5];
        let hx = retreat(&problem(&low), &low);
        assert!(hx.is_none(), "{hx:?}");
    }
}
