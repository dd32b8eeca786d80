//! Walking a seed onto the task constraint, and the goal a start's walk reaches.
//!
//! A straight line in AKR space between two IK solutions leaves the constraint (the object's
//! ground link where it stands) between them, by tens of centimetres mid-way. [`project`]
//! walks the line from the start: each interior waypoint starts from its place on the line plus
//! the correction the previous waypoint needed, and the base and arm solve the tip's pose alone
//! (the object's DoFs held; the optimiser adds collision), so the seed holds the constraint and
//! stays on the start's branch of it.
//!
//! Start and goal solutions can lie on different branches (a wrist or the elbow turned the other
//! way): then no path that holds the handle joins them within the joint limits, and the walk
//! ends far from the goal. On the benchmark, of the 165 optimisations (of 275) whose walk ended
//! more than 1.5 rad from the goal in some DoF, 151 failed the tip check by 2-35 cm mid-way;
//! every one under 1.5 rad held the tip. Such a pair gets the goal its start's walk reaches
//! instead ([`on_branch`]), solved at the goal state as IK solves (tip, then tip and collision,
//! accepted in f64), or else the start the goal's walk back reaches.
//!
//! Units: metres and radians. Invariants: deterministic (no random draws), so a pair's seeds
//! depend only on the pair.

use crate::geometry::collision::Posed;
use crate::planning::ik::{IkConfig, aimed, solve_seeds};
use crate::planning::lm::lm;
use crate::planning::problem::{Constraint, Problem, Scales};
use crate::planning::trajopt::TrajConfig;

/// A walk whose correction at its last interior waypoint exceeds this in a joint (radians: the
/// base's yaw or an arm joint) ended on another branch than the pair's goal.
pub(crate) const BRANCH_RAD: f64 = 1.2;
/// Solver iterations per waypoint of a walk (a waypoint starts within a step of the constraint).
const ITERATIONS: usize = 30;

/// Moves every interior waypoint of `w` onto the task constraint, walking from the start (see
/// the module doc); a waypoint the solver does not bring within a quarter of the tip tolerances
/// stays where it was. Returns the correction the walk carried into the last interior waypoint
/// (per base and arm DoF), or None where the task has no fixed constraint (a carried object).
pub(crate) fn project(p: &Problem, w: &mut [Vec<f64>], cfg: &TrajConfig) -> Option<Vec<f64>> {
    if p.constraint != Constraint::Fixed || w.len() < 3 {
        return None;
    }
    let mut a = p.clone();
    a.target = (p.tip, p.tip_ref);
    let free = p.record.base + p.record.arm;
    let (position, rotation) = (0.25 * cfg.max_tip_translation_m, 0.25 * cfg.max_tip_rotation_rad);
    let held = |p: &Problem, x: &[f64], _: &mut Posed| {
        let e = p.target_error_at(x);
        e.position_m < position && e.rotation_rad < rotation
    };
    let mut carry = vec![0.0; free];
    let last = w.len() - 1;
    for waypoint in &mut w[1..last] {
        let mut x = waypoint.clone();
        x[..free].iter_mut().zip(&carry).for_each(|(v, c)| *v += c);
        a.clamp(&mut x);
        lm(&a, &mut x, free, &Scales::POSE_ONLY, ITERATIONS, &held);
        if held(&a, &x, &mut Posed::default()) {
            carry.iter_mut().zip(x.iter().zip(waypoint.iter())).for_each(|(c, (v, l))| *c = v - l);
            *waypoint = x;
        }
    }
    Some(carry)
}

/// Whether a walk that carried `carry` into its last interior waypoint ended on another branch
/// than its goal ([`BRANCH_RAD`] in the base's yaw or an arm joint).
pub(crate) fn off_branch(p: &Problem, carry: &[f64]) -> bool {
    carry.iter().skip(2).take(p.record.base + p.record.arm - 2).any(|c| c.abs() > BRANCH_RAD)
}

/// Where a pair's goal stands against its start's branch.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Branch {
    /// The walk from the start reaches the goal (or the task has no fixed constraint).
    Same,
    /// The goal lies on another branch; this configuration at the goal state is where the
    /// start's walk ends, valid as IK's solutions are.
    Goal(Vec<f64>),
    /// As `Goal` the other way round: the start's walk ends at no valid goal, and this
    /// configuration at the start state is where the goal's walk back ends.
    Start(Vec<f64>),
    /// Neither walk ends at a valid configuration (out of the tolerances, or in collision):
    /// the pair is planned as it is.
    Lost,
}

/// Where `goal` stands against `start`'s branch (see the module doc): the straight line
/// between them walked onto the constraint from the start; past [`BRANCH_RAD`], the goal plus
/// the walk's last correction solved at the goal state with the task's IK settings `ik`, and
/// failing that the same from the goal back to the start.
pub(crate) fn on_branch(p: &Problem, start: &[f64], goal: &[f64], cfg: &TrajConfig, ik: &IkConfig) -> Branch {
    let Some(carry) = walk(p, start, goal, cfg) else { return Branch::Same };
    if !off_branch(p, &carry) {
        return Branch::Same;
    }
    if let Some(x) = walked_end(p, goal, &carry, ik) {
        return Branch::Goal(x);
    }
    match walk(p, goal, start, cfg) {
        Some(back) if off_branch(p, &back) => walked_end(p, start, &back, ik).map_or(Branch::Lost, Branch::Start),
        _ => Branch::Lost,
    }
}

/// The correction a walk from `from` along the line to `to` carries into its last interior
/// waypoint (None without a fixed constraint).
fn walk(p: &Problem, from: &[f64], to: &[f64], cfg: &TrajConfig) -> Option<Vec<f64>> {
    let mut w = crate::planning::trajopt::initial(p, from, to, cfg.steps, None);
    project(p, &mut w, cfg)
}

/// `end` plus a walk's last correction `carry`, solved at `end`'s object state as IK solves;
/// None unless valid as IK's solutions are.
fn walked_end(p: &Problem, end: &[f64], carry: &[f64], ik: &IkConfig) -> Option<Vec<f64>> {
    let q = end[p.object_dofs.clone()].to_vec();
    let mut x = end.to_vec();
    x.iter_mut().zip(carry).for_each(|(v, c)| *v += c);
    p.clamp(&mut x);
    solve_seeds(&aimed(p, &q), ik, &q, vec![x]).pop().filter(|o| o.valid).map(|o| o.x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planning::fixture::problem;

    fn cfg() -> TrajConfig {
        crate::planning::fixture::traj_config(16, 40)
    }

    fn ik() -> IkConfig {
        IkConfig {
            seeds: 1,
            clusters: 1,
            max_iterations: 100,
            position_tolerance_m: 0.005,
            rotation_tolerance_rad: 0.05,
            margin_m: 0.01,
        }
    }

    /// The fixture's start (tip held there; no pitch, so the hinge stands upright and the base
    /// can follow it) and a goal with the door turned 0.6 rad, solved for the tip from the start.
    fn start_and_goal() -> (Problem, Vec<f64>, Vec<f64>) {
        let x0 = vec![0.2, -0.1, -1.0, 0.1, 0.0, -0.1, 0.0];
        let p = problem(&x0);
        let mut goal = x0.clone();
        goal[6] = 0.6;
        let held = |p: &Problem, x: &[f64], _: &mut Posed| {
            let e = p.target_error_at(x);
            e.position_m < 1e-5 && e.rotation_rad < 1e-5
        };
        lm(&p, &mut goal, 6, &Scales::POSE_ONLY, 100, &held);
        assert!(held(&p, &goal, &mut Posed::default()), "the goal holds the tip: {:?}", p.target_error_at(&goal));
        (p, x0, goal)
    }

    /// The tip's deviation at `x` as a fraction of the tolerances (1 cm, 0.05 rad).
    fn tip_error(p: &Problem, x: &[f64]) -> f64 {
        let mut posed = Posed::default();
        p.pose(x, &mut posed);
        let e = p.tip_error(&posed);
        (e.position_m / 0.01).max(e.rotation_rad / 0.05)
    }

    #[test]
    fn a_walked_line_holds_the_tip_at_every_waypoint() {
        let (p, start, goal) = start_and_goal();
        let mut w = crate::planning::trajopt::initial(&p, &start, &goal, 16, None);
        // The base turns about the hinge: its straight line cuts the arc by centimetres.
        let off = w.iter().map(|x| tip_error(&p, x)).fold(0.0, f64::max);
        assert!(off > 1.0, "the line leaves the constraint: {off} of the tolerances");
        let carry = project(&p, &mut w, &cfg()).expect("a fixed constraint");
        for (i, x) in w.iter().enumerate() {
            assert!(tip_error(&p, x) < 0.25, "waypoint {i}: {} of the tolerances", tip_error(&p, x));
        }
        assert!(!off_branch(&p, &carry), "start and goal share a branch: {carry:?}");
        assert_eq!(on_branch(&p, &start, &goal, &cfg(), &ik()), Branch::Same);
    }

    #[test]
    fn a_goal_a_full_base_turn_away_is_replaced_by_the_same_pose_on_the_starts_branch() {
        let (p, start, goal) = start_and_goal();
        // The same pose with the base turned once more: the line turns the base a full turn,
        // which no walk holding the handle follows.
        let mut turned = goal.clone();
        turned[2] += std::f64::consts::TAU;
        assert!(turned[2] < p.upper[2]);
        let Branch::Goal(x) = on_branch(&p, &start, &turned, &cfg(), &ik()) else { panic!("a walked goal") };
        assert!((x[2] - goal[2]).abs() < 0.1, "on the start's branch: yaw {} against {}", x[2], goal[2]);
        assert!(tip_error(&p, &x) < 0.5, "the walked goal holds the tip: {} of the tolerances", tip_error(&p, &x));
        assert_eq!(x[6], goal[6], "at the goal state");
    }
}
