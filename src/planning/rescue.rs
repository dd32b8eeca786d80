//! A failed pair tried again through a grasp switch half-way (paper 4.3, offered per pair).
//!
//! A pair's single-grasp trajectory can fail where the pair is sound at both ends: the door's
//! last swing runs into a base that stood in its sweep all along, or the arm cannot follow the
//! whole arc from where the base stands. A person lets go half-way, steps round and takes the
//! handle again. So a pair whose trajectory failed (in planning, or against the exact geometry)
//! is planned once more as a switch ([`crate::planning::switch::switched`]): from the pair's
//! start to a configuration at the intermediate state [`crate::planning::switch::FRACTIONS`]`[0]`
//! with the pair's grasp (where the start's walk along its line to the goal stands half-way,
//! [`half_way`], else one of the grasp's IK solutions there), let go, move, take the handle with
//! a grasp that reaches the goal (the same grasp from elsewhere, or another) and finish at the
//! pair's goal (or, with another grasp, that grasp's goal nearest). Candidates are ranked by the
//! summed weighted joint distance of the path (start, the two intermediate configurations,
//! goal); the first [`TRIES`] are planned in turn and the first that passes, and holds against
//! the exact geometry (the task's certificate, asked before the pair is taken: the planner's
//! spheres leave out the hand against the handle it just let go), is the pair's trajectory. A
//! pair none rescues keeps its own outcome.
//!
//! Invariants: deterministic (candidates ordered by distance then indices, each planned from
//! its own derived seed), and every rescued trajectory passes the checks a switch's does. The
//! rescue's segments and transitions are optimised on the stage's backend (`TrajConfig::device`,
//! one trajectory at a time; IK on the CPU).

use crate::base::rng::Rng;
use crate::planning::ik::{Found, IkConfig, aimed, dist2, object_state, solve_seeds};
use crate::planning::problem::Problem;
use crate::planning::switch::{FRACTIONS, mid_solutions, switched};
use crate::planning::trajectory::Trajectory;
use crate::planning::trajopt::{TrajConfig, initial};
use crate::planning::walk::project;
use rayon::prelude::*;

/// Whether a trajectory holds against the exact geometry (the task's certificate, which it
/// then carries in `exact`): a rescued pair is taken only if it does.
pub(crate) type Exact<'a> = dyn Fn(&mut Trajectory) -> bool + Sync + 'a;

/// Switches planned per failed pair, best ranked first.
pub(crate) const TRIES: usize = 2;

/// For each failed pair of `failed` (grasp, start cluster, goal cluster of `ik`), the rescued
/// trajectory if one of its candidates passed, and the solver iterations its tries spent; with
/// the iterations of the intermediate state's IK (shared by all pairs).
#[allow(clippy::too_many_arguments)]
pub(crate) fn rescue(
    problems: &[Problem],
    ik: Found<'_>,
    ikcfg: &IkConfig,
    cfg: &TrajConfig,
    seeds: usize,
    failed: &[(usize, usize, usize)],
    seed: u64,
    exact: &Exact<'_>,
) -> (Vec<(Option<Trajectory>, usize)>, usize) {
    let Some(first) = problems.first() else { return (Vec::new(), 0) };
    if failed.is_empty() {
        return (Vec::new(), 0);
    }
    let weights = &first.record.weights;
    let robot = first.record.base + first.record.arm;
    let lasts: Vec<usize> = ik.grasps.iter().filter(|g| !g.goal.clusters.is_empty()).map(|g| g.grasp).collect();
    let grasps = failed.iter().map(|f| f.0).chain(lasts.iter().copied()).collect();
    let (mids, mid_iterations) = mid_solutions(problems, &ik, ikcfg, 0, &grasps, seed);
    let d = |a: &[f64], b: &[f64]| dist2(&a[..robot], &b[..robot], weights).sqrt();
    let none: Vec<Vec<f64>> = Vec::new();
    let at = |g: usize| mids.get(&g).unwrap_or(&none);
    let by_grasp = |g: usize| problems.iter().find(|p| p.grasp == g).expect("grasp");
    // Per failed pair, where to let go: where its start's walk stands half-way (on the start's
    // branch, solved there as IK solves), then the grasp's own solutions there.
    let firsts: Vec<Vec<Vec<f64>>> = failed
        .par_iter()
        .map(|&(g, i, j)| {
            let walked = half_way(by_grasp(g), &ik, ikcfg, cfg, (g, i, j));
            walked.into_iter().chain(at(g).iter().cloned()).collect()
        })
        .collect();
    // Per failed pair its best candidates: (pair, g2, i1 into its firsts, i2, goal cluster of g2).
    let tries: Vec<(usize, usize, usize, usize, usize)> = failed
        .iter()
        .enumerate()
        .flat_map(|(k, &(g, i, j))| {
            let sols = ik.of(g).expect("pairs come from the record");
            let start = &sols.start.clusters[i];
            let mut c: Vec<(f64, usize, usize, usize, usize)> = Vec::new();
            for (i1, m1) in firsts[k].iter().enumerate() {
                for &g2 in &lasts {
                    let goals = &ik.of(g2).expect("grasp").goal.clusters;
                    for (i2, m2) in at(g2).iter().enumerate() {
                        if g2 == g && m1 == m2 {
                            continue;
                        }
                        let gi = if g2 == g {
                            j
                        } else {
                            (0..goals.len()).min_by(|&a, &b| d(m2, &goals[a]).total_cmp(&d(m2, &goals[b]))).unwrap_or(0)
                        };
                        let length = d(start, m1) + d(m1, m2) + d(m2, &goals[gi]);
                        c.push((length, g2, i1, i2, gi));
                    }
                }
            }
            c.sort_by(|a, b| a.0.total_cmp(&b.0).then((a.1, a.2, a.3, a.4).cmp(&(b.1, b.2, b.3, b.4))));
            c.into_iter().take(TRIES).map(move |(_, g2, i1, i2, gi)| (k, g2, i1, i2, gi))
        })
        .collect();
    let plan = |t: usize| {
        let (k, g2, i1, i2, gi) = tries[t];
        let (g, i, _) = failed[k];
        let start = &ik.of(g).expect("grasp").start.clusters[i];
        let goal = &ik.of(g2).expect("grasp").goal.clusters[gi];
        let ends = [&start[..], &firsts[k][i1][..], &at(g2)[i2][..], &goal[..]];
        let (r, spent) =
            switched([(by_grasp(g), g), (by_grasp(g2), g2)], ends, [i, gi], cfg, seeds, Rng::derive(seed, t as u64).0);
        (r.ok().and_then(|mut traj| exact(&mut traj).then_some(traj)), spent)
    };
    // Each try's place among its pair's (a pair's tries are consecutive, best first).
    let mut rank = vec![0; tries.len()];
    for t in 1..tries.len() {
        if tries[t - 1].0 == tries[t].0 {
            rank[t] = rank[t - 1] + 1;
        }
    }
    // Round r plans each pair's r-th candidate if none before it passed.
    let mut out: Vec<(Option<Trajectory>, usize)> = vec![(None, 0); failed.len()];
    for round in 0..TRIES {
        let todo: Vec<usize> = (0..tries.len()).filter(|&t| rank[t] == round && out[tries[t].0].0.is_none()).collect();
        let planned: Vec<(Option<Trajectory>, usize)> = todo.par_iter().map(|&t| plan(t)).collect();
        for (t, (r, spent)) in todo.into_iter().zip(planned) {
            let k = tries[t].0;
            out[k].1 += spent;
            out[k].0 = r;
        }
    }
    (out, mid_iterations)
}

/// Waypoints of the walk whose middle one sits at the intermediate state (0.5 of the way).
const WALK_STEPS: usize = 33;

/// Where pair `(g, i, j)`'s start walks to half-way along its line to the goal
/// ([`crate::planning::walk::project`]), solved there as IK solves (tip, then tip and
/// collision); None unless valid as IK's solutions are.
fn half_way(
    p: &Problem,
    ik: &Found<'_>,
    ikcfg: &IkConfig,
    cfg: &TrajConfig,
    pair: (usize, usize, usize),
) -> Option<Vec<f64>> {
    debug_assert_eq!(FRACTIONS[0], 0.5);
    let (g, i, j) = pair;
    let sols = ik.of(g)?;
    let q = object_state(p, ik.joint, ik.start + (ik.goal - ik.start) * FRACTIONS[0]).ok()?;
    let mut w = initial(p, &sols.start.clusters[i], &sols.goal.clusters[j], WALK_STEPS, None);
    project(p, &mut w, cfg);
    let mut x = w[WALK_STEPS / 2].clone();
    x[p.object_dofs.clone()].copy_from_slice(&q);
    solve_seeds(&aimed(p, &q), ikcfg, &q, vec![x]).pop().filter(|o| o.valid).map(|o| o.x)
}
