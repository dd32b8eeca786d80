//! Rigid-object relocation (paper 4.3): pick, carry, place.
//!
//! A pick-and-place task's AKR holds a rigid object at a grasp; its field
//! ([`crate::geometry::esdf::EsdfHeader::goal_placement`]) says where the object rests (`placement`) and
//! where it goes (a stable pose on a support surface). IK solves both ends with the object's
//! pose fixed ([`crate::planning::problem::Problem::at_tip`]); here every start/goal pair becomes one
//! continuous trajectory of five parts, recorded as three segments (released, held, released):
//! - **approach** (released): from the grasp backed off along the approach axis to the grasp,
//!   the object standing where it rests (the back-off searched: [`crate::planning::away`]);
//! - **lift** (held): [`LIFT_M`] straight up, the object allowed to graze its support
//!   ([`crate::geometry::collision::RESTING_SLACK_M`]);
//! - **carry** (held): the AKR with its object joint *free* (no tip constraint: the object
//!   rides on the grasp) from the lifted start to above the placement, optimised like any
//!   trajectory, with the carried object's spheres checked against the field and floor
//!   ([`crate::geometry::collision::CARRIED_SLACK_M`]: its mesh never enters a solid);
//! - **set down** (held): [`LIFT_M`] straight down onto the placement;
//! - **retreat** (released): release and back off as the approach does, the object
//!   standing at its placement.
//!
//! Invariants: every sample passes [`crate::planning::postprocess::check`] on its segment's problem (the
//! released ones with the object frozen where it stands); segments meet at rest
//! (`switch::concat`); the grasp is recorded per sample (`None` while released), so
//! the dataset poses the object at its start, on the grasp, then at its placement. Carries run
//! on the stage's backend (batched on a GPU), approach and place too (one at a time,
//! `TrajConfig::device`).
//!
//! Units: metres, radians, seconds.

use crate::planning::away::{Released, back_to, first_away, out_from};
use crate::planning::ik::Found;
use crate::planning::pair::{Backend, PairJob};
use crate::planning::postprocess::{Metrics, Reason};
use crate::planning::problem::{Constraint, Problem};
use crate::planning::switch::{concat, effort, frozen_at, path_through, tcp_moved};
use crate::planning::trajectory::{Planned, Trajectory};
use crate::planning::trajopt::TrajConfig;
use nalgebra::Translation3;
use rayon::prelude::*;

/// The version of pick and place planning, a parameter of every pick-and-place `ik` and
/// `trajectories` artefact: bumping it rebuilds pick and place without rebuilding every task's.
/// 1: the approach and retreat search around a blocked back-off
/// ([`crate::planning::away::AWAY`]). 2: IK keeps pose-only seeds up to
/// [`crate::planning::ik::ABANDON_DEPTH_RESTING_M`] deep; a can's, bottle's or bowl's goal yaw
/// is free ([`crate::planning::ik::solve_turned`]). 3: IK converges on a pick's ends ten times
/// tighter ([`crate::planning::ik::RESTING_TIGHTNESS`]). 4: the carry's second seed is tucked
/// ([`crate::planning::pair::seeded`]). 5: the approach and retreat follow their move's straight
/// line, optimised only when it fails (`crate::planning::away::first_away`).
pub(crate) const VERSION: u32 = 5;

/// How far the object is lifted off its support before it is carried, and set down after,
/// metres (straight up in the world; base and arm together).
pub(crate) const LIFT_M: f64 = 0.05;

/// A pick-and-place grasp's problem with its tip (the object) free: the object rides on the
/// grasp. `in_flight` checks the object with [`crate::geometry::collision::CARRIED_SLACK_M`], otherwise
/// with the resting slack (on, or a lift's height above, its support).
pub(crate) fn free(p: &Problem, in_flight: bool) -> Problem {
    let mut c = p.clone();
    c.constraint = Constraint::Free;
    if in_flight {
        c.body = c.body.in_flight();
    }
    c
}

/// A pair's ends lifted off their supports: (start, goal).
type Lifted = (Vec<f64>, Vec<f64>);

/// Plans every start/goal pair `todo` (grasp, start cluster, goal cluster) of a pick and place.
/// `carries` plans the carry segments (the CPU's `plan_pair` per pair, or a device's batch)
/// between the lifted ends; each valid carry then gets its approach, lift, set-down and retreat.
/// Results come in the order of `todo`.
pub(crate) fn plan(
    problems: &[Problem],
    ik: Found<'_>,
    todo: &[(usize, usize, usize)],
    cfg: &TrajConfig,
    seed: u64,
    carries: &Backend<'_>,
) -> Result<Vec<Planned>, String> {
    let resting: Vec<Problem> = problems.iter().map(|p| free(p, false)).collect();
    let flying: Vec<Problem> = problems.iter().map(|p| free(p, true)).collect();
    let ends = |g: usize, i: usize, j: usize| {
        let s = ik.of(g).expect("pairs come from the record");
        (&s.start.clusters[i], &s.goal.clusters[j])
    };
    let raised: Vec<Result<Lifted, Reason>> = todo
        .par_iter()
        .map(|&(g, i, j)| {
            let (s, e) = ends(g, i, j);
            Ok((
                lifted(&flying[g], s, cfg.margin_m).ok_or("pick_lift_ik")?,
                lifted(&flying[g], e, cfg.margin_m).ok_or("place_lower_ik")?,
            ))
        })
        .collect();
    let mut out: Vec<Planned> =
        raised.iter().map(|l| (Err(l.as_ref().err().copied().unwrap_or("no_seed")), 0)).collect();
    let go: Vec<usize> = (0..todo.len()).filter(|&k| raised[k].is_ok()).collect();
    let jobs: Vec<PairJob<'_>> = go
        .iter()
        .map(|&k| {
            let (s, e) = raised[k].as_ref().expect("filtered");
            PairJob { p: &flying[todo[k].0], start: s, goal: e, seed: crate::base::rng::Rng::derive(seed, k as u64).0 }
        })
        .collect();
    let carried = carries(&jobs)?;
    let done: Vec<(usize, Planned)> = go
        .par_iter()
        .zip(carried.into_par_iter())
        .map(|(&k, (carry, it))| {
            let (g, i, j) = todo[k];
            let carry = match carry {
                Ok(c) => c,
                Err(r) => return (k, (Err(r), it)),
            };
            let (s, e) = ends(g, i, j);
            let (ls, le) = raised[k].as_ref().expect("filtered");
            match around(&problems[g], &resting[g], [s, ls, le, e], &carry, cfg) {
                Ok((mut t, more)) => {
                    t.pair = [i, j];
                    t.metrics.iterations = it + more;
                    (k, (Ok(t), it + more))
                }
                Err(r) => (k, (Err(r), it)),
            }
        })
        .collect();
    for (k, r) in done {
        out[k] = r;
    }
    Ok(out)
}

/// The configuration near `x` with the TCP [`LIFT_M`] higher (base and arm), clear of the world
/// by `margin` with the object in flight (`p` is the in-flight problem), or None.
fn lifted(p: &Problem, x: &[f64], margin: f64) -> Option<Vec<f64>> {
    tcp_moved(p, x, false, Some(margin), &|tcp| Translation3::new(0.0, 0.0, LIFT_M) * tcp)
}

/// The released path to the grasp at `x` (`to_grasp`: the approach) or from it (the retreat),
/// the object standing: the first of [`crate::planning::away::AWAY`] that holds, with its
/// clearance and iterations. Fails with the reason of the preferred move whose path failed,
/// else (no move's configuration held) the phase's IK miss.
fn released(standing: &Problem, x: &[f64], to_grasp: bool, cfg: &TrajConfig) -> Result<Released, Reason> {
    let (phase, no_ik) =
        if to_grasp { ("pick_approach", "pick_approach_ik") } else { ("place_retreat", "place_retreat_ik") };
    let via = |line: &[Vec<f64>]| if to_grasp { back_to(line, x) } else { out_from(x, line) };
    first_away(standing, x, cfg, &via).map_err(|why| why.map_or(no_ik, |r| prefixed(phase, r)))
}

/// The approach and lift before `carry` and the set-down and retreat after it, joined into one
/// trajectory, with the extra iterations they took. `ends`: the start (object resting), the
/// lifted start, the lifted goal, the goal (object placed).
fn around(
    p: &Problem,
    resting: &Problem,
    ends: [&[f64]; 4],
    carry: &Trajectory,
    cfg: &TrajConfig,
) -> Result<(Trajectory, usize), Reason> {
    let [s, ls, le, e] = ends;
    let at_start = frozen_at(p, p, s);
    let (approach, c1, i1, _) = released(&at_start, s, true, cfg)?;
    let (lift, c2, i2) =
        path_through(resting, &[s.to_vec(), ls.to_vec()], cfg).map_err(|r| prefixed("pick_lift", r))?;
    let (lower, c3, i3) =
        path_through(resting, &[le.to_vec(), e.to_vec()], cfg).map_err(|r| prefixed("place_lower", r))?;
    let at_goal = frozen_at(p, p, e);
    let (place, c4, i4, _) = released(&at_goal, e, false, cfg)?;
    let g = Some(p.grasp);
    let parts = [
        (approach.as_slice(), None),
        (lift.as_slice(), g),
        (carry.positions.as_slice(), g),
        (lower.as_slice(), g),
        (place.as_slice(), None),
    ];
    let (positions, segments) = concat(p, &parts, Some(Vec::new()), cfg)?;
    let clear = [c1, c2, c3, c4].into_iter().fold(carry.metrics.min_clearance_m, f64::min);
    let mut m = Metrics { seed: carry.metrics.seed, min_clearance_m: clear, ..Metrics::default() };
    effort(p, &positions, cfg, &mut m);
    Ok((
        Trajectory { grasp: p.grasp, pair: [0, 0], positions, metrics: m, segments, parts: Vec::new(), exact: None },
        i1 + i2 + i3 + i4,
    ))
}

/// Reasons are static strings: the phase, and whether timing or collision failed.
fn prefixed(what: &'static str, r: Reason) -> Reason {
    let collision = matches!(r, "collision" | "collision_between_samples" | "outside_field");
    match (what, r == "retime", collision) {
        ("pick_approach", true, _) => "pick_approach_retime",
        ("pick_approach", _, true) => "pick_approach_collision",
        ("pick_lift", true, _) => "pick_lift_retime",
        ("pick_lift", _, true) => "pick_lift_collision",
        ("place_lower", true, _) => "place_lower_retime",
        ("place_lower", _, true) => "place_lower_collision",
        ("place_retreat", true, _) => "place_retreat_retime",
        ("place_retreat", _, true) => "place_retreat_collision",
        ("pick_approach", ..) => "pick_approach_limits",
        ("pick_lift", ..) => "pick_lift_limits",
        ("place_lower", ..) => "place_lower_limits",
        _ => "place_retreat_limits",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::collision::Posed;
    use crate::planning::fixture::{SCALES, cost, problem};

    #[test]
    fn a_carried_object_rides_on_the_grasp_without_a_tip_constraint() {
        let x = [0.2, -0.1, 0.3, 0.0, 0.4, 0.0, 0.5];
        let p = problem(&x);
        let tip_only = crate::planning::problem::Scales { collision: 0.0, ..SCALES };
        let away = [0.8, 0.2, -0.3, 0.1, 0.2, 0.1, 0.5];
        assert!(cost(&p, &away, &tip_only) > 1.0, "held: moving away pulls the tip");
        assert_eq!(cost(&free(&p, true), &away, &tip_only), 0.0, "carried: it does not");
        assert_eq!(free(&p, false).constraint, Constraint::Free);
    }

    #[test]
    fn lifting_raises_the_tcp_straight_up_clear_of_the_world() {
        let x = [0.2, -0.1, 0.3, 0.0, 0.4, 0.0, 0.5];
        let p = free(&problem(&x), true);
        let y = lifted(&p, &x, 0.01).expect("the lift can raise the TCP 5 cm");
        let (mut a, mut b) = (Posed::default(), Posed::default());
        p.pose(&x, &mut a);
        p.pose(&y, &mut b);
        let up = b.poses[p.tcp].translation.vector - a.poses[p.tcp].translation.vector;
        assert!((up - nalgebra::Vector3::new(0.0, 0.0, LIFT_M)).norm() < 0.002, "{up}");
        assert!((a.poses[p.tcp].rotation.inverse() * b.poses[p.tcp].rotation).angle() < 0.02);
        assert!(p.body.clearance(&b, &p.world, 0.02).ok(0.01));
        // Next to the wall the reach link's sphere clears it by 1.5 cm (with the gripper's
        // slack); the lift moves the TCP, and the link rigid with it, straight up only, so it
        // cannot clear 2 cm: none, rather than a lift that does not hold its margin.
        let near = [1.07, 0.0, 0.1, 0.0, 0.2, 0.0, 0.3];
        let p = free(&problem(&near), true);
        p.pose(&near, &mut a);
        assert!(p.body.clearance(&a, &p.world, 0.03).ok(0.01) && !p.body.clearance(&a, &p.world, 0.03).ok(0.02));
        assert!(lifted(&p, &near, 0.01).is_some());
        assert_eq!(lifted(&p, &near, 0.02), None);
    }

    #[test]
    fn a_failed_phase_is_named_with_what_failed() {
        assert_eq!(prefixed("pick_approach", "retime"), "pick_approach_retime");
        assert_eq!(prefixed("pick_lift", "collision_between_samples"), "pick_lift_collision");
        assert_eq!(prefixed("place_lower", "outside_field"), "place_lower_collision");
        assert_eq!(prefixed("place_retreat", "velocity"), "place_retreat_limits");
        assert_eq!(prefixed("pick_approach", "acceleration"), "pick_approach_limits");
    }
}
