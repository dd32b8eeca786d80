//! Planning one task: which start/goal pairs ([`pairs`]), and the dispatch between the kinds of
//! task ([`plan_task`]): a plain open or close (every pair on the backend), a pick and place
//! (`crate::planning::pick`: approach, carry on the backend, place), and grasp switching
//! (`crate::planning::switch`) when no single grasp gives a valid trajectory; a failed pair
//! is tried again through a switch half-way (`crate::planning::rescue`).

use crate::base::rng::Rng;
use crate::planning::ik::{Found, GraspSolutions, IkConfig};
use crate::planning::pair::{Backend, PairJob};
use crate::planning::problem::Problem;
use crate::planning::rescue::Exact;
use crate::planning::trajectory::Outcome;
use crate::planning::trajopt::TrajConfig;
use crate::planning::walk::{Branch, on_branch};
use rayon::prelude::*;

/// The cluster recorded for a pair's end that a walk from its other end reached
/// ([`Branch::Goal`], [`Branch::Start`]): no IK cluster (-1 in the dataset's `ik_clusters`).
pub(crate) const WALKED: usize = usize::MAX;

/// How a task's pairs are planned.
#[derive(Clone, Debug)]
pub(crate) struct TaskSettings {
    /// Start/goal pairs tried, closest first.
    pub(crate) max_pairs: usize,
    /// Optimiser seeds per pair (and per segment of a grasp switch).
    pub(crate) seeds: usize,
    /// Switch grasps on the way when no single grasp reaches from start to goal, and try a failed
    /// pair again through a switch half-way (`crate::planning::rescue`).
    pub(crate) grasp_switch: bool,
    /// The task's IK settings: for a grasp switch's intermediate object states and a goal
    /// walked onto its start's branch ([`crate::planning::walk`]).
    pub(crate) ik: IkConfig,
}

/// Plans a task: its `problems` (one per grasp) between the IK solutions `found`. A pick and
/// place (the problems have a goal placement) approaches, carries and places; otherwise every
/// pair is planned on `backend`, and when none gives a valid trajectory (and switching is on)
/// the task switches grasps on the way. Seeds derive from `seed`.
pub(crate) fn plan_task(
    problems: &[Problem],
    found: Found<'_>,
    cfg: &TrajConfig,
    settings: &TaskSettings,
    seed: u64,
    backend: &Backend<'_>,
    exact: &Exact<'_>,
) -> Result<Outcome, String> {
    let weights = problems.first().map(|p| p.record.weights.clone()).unwrap_or_default();
    let todo = pairs(found.grasps, &weights, settings.max_pairs);
    if problems.first().is_some_and(|p| p.goal_ref.is_some()) {
        let results = crate::planning::pick::plan(problems, found, &todo, cfg, seed, backend)?;
        return Ok(Outcome::of_pairs(todo.len(), results));
    }
    // A goal on another branch than its start: the goal the start's walk reaches instead (or
    // the start the goal's walk back reaches).
    let branches: Vec<Branch> = todo
        .par_iter()
        .map(|&(g, i, j)| {
            let sols = found.of(g).expect("pairs come from the record");
            on_branch(&problems[g], &sols.start.clusters[i], &sols.goal.clusters[j], cfg, &settings.ik)
        })
        .collect();
    let (jobs, planned): (Vec<PairJob<'_>>, Vec<[usize; 2]>) = todo
        .iter()
        .zip(&branches)
        .enumerate()
        .map(|(k, (&(g, i, j), branch))| {
            let sols = found.of(g).expect("pairs come from the record");
            let (start, goal) = (sols.start.clusters[i].as_slice(), sols.goal.clusters[j].as_slice());
            let (start, goal, pair) = match branch {
                Branch::Goal(x) => (start, x.as_slice(), [i, WALKED]),
                Branch::Start(x) => (x.as_slice(), goal, [WALKED, j]),
                // Neither walk ends at a valid configuration: planned as it is (on the
                // benchmark, 3 of 24 such pairs still gave a valid trajectory).
                Branch::Same | Branch::Lost => (start, goal, [i, j]),
            };
            (PairJob { p: &problems[g], start, goal, seed: Rng::derive(seed, k as u64).0 }, pair)
        })
        .unzip();
    let mut results = backend(&jobs)?;
    for ((r, _), pair) in results.iter_mut().zip(planned) {
        if let Ok(t) = r {
            t.pair = pair;
        }
    }
    let mut rescue_iterations = 0;
    if settings.grasp_switch {
        // A failed pair tried again through a switch half-way; so is one whose trajectory the
        // exact geometry rejects (kept if no switch holds: the certificate records it).
        let holds: Vec<bool> = results.par_iter_mut().map(|r| r.0.as_mut().is_ok_and(exact)).collect();
        let failed: Vec<usize> = (0..results.len()).filter(|&k| !holds[k]).collect();
        let pairs: Vec<(usize, usize, usize)> = failed.iter().map(|&k| todo[k]).collect();
        let rescue_seed = Rng::derive(seed, 0x2e5c7e).0;
        let (rescued, mid) = crate::planning::rescue::rescue(
            problems,
            found,
            &settings.ik,
            cfg,
            settings.seeds,
            &pairs,
            rescue_seed,
            exact,
        );
        rescue_iterations = mid;
        for (k, (t, spent)) in failed.into_iter().zip(rescued) {
            results[k].1 += spent;
            if let Some(t) = t {
                results[k].0 = Ok(t);
            }
        }
    }
    let none_valid = results.iter().all(|r| r.0.is_err());
    let mut out = Outcome::of_pairs(todo.len(), results);
    out.iterations += rescue_iterations;
    // No single grasp carried the object from start to goal: switch grasps on the way.
    if none_valid && settings.grasp_switch {
        let switch_seed = Rng::derive(seed, 0x5717c4).0;
        out.absorb(crate::planning::switch::plan(
            problems,
            found,
            &settings.ik,
            cfg,
            settings.seeds,
            settings.max_pairs,
            switch_seed,
        ));
    }
    Ok(out)
}

/// Start/goal pairs of a task's IK solutions: per grasp every start cluster with every goal cluster
/// whose base turns by at most pi, closest first (weighted joint distance), at most `max`.
pub fn pairs(grasps: &[GraspSolutions], weights: &[f64], max: usize) -> Vec<(usize, usize, usize)> {
    let mut all: Vec<(f64, usize, usize, usize)> = Vec::new();
    for g in grasps {
        for (i, s) in g.start.clusters.iter().enumerate() {
            for (j, e) in g.goal.clusters.iter().enumerate() {
                if (s[2] - e[2]).abs() > std::f64::consts::PI {
                    continue;
                }
                let d: f64 = s.iter().zip(e).zip(weights).map(|((a, b), w)| w * (a - b) * (a - b)).sum();
                all.push((d, g.grasp, i, j));
            }
        }
    }
    all.sort_by(|a, b| a.0.total_cmp(&b.0).then((a.1, a.2, a.3).cmp(&(b.1, b.2, b.3))));
    all.into_iter().take(max).map(|(_, g, i, j)| (g, i, j)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planning::ik::StateSolutions;

    #[test]
    fn pairs_share_a_grasp_turn_at_most_pi_and_come_closest_first() {
        let sols =
            |c: Vec<Vec<f64>>| StateSolutions { attempted: 1, reached: 1, valid: c.len(), iterations: 0, clusters: c };
        let grasps = vec![
            GraspSolutions {
                grasp: 0,
                start: sols(vec![vec![0.0, 0.0, 0.0], vec![1.0, 0.0, 3.5]]),
                goal: sols(vec![vec![0.5, 0.0, 0.0]]),
            },
            GraspSolutions {
                grasp: 1,
                start: sols(vec![vec![0.0, 0.0, 0.0]]),
                goal: sols(vec![vec![0.1, 0.0, 0.0], vec![2.0, 0.0, 0.0]]),
            },
        ];
        let p = pairs(&grasps, &[1.0, 1.0, 1.0], 10);
        // (grasp 0, start 1) turns the base by 3.5 rad: dropped. Closest first.
        assert_eq!(p, vec![(1, 0, 0), (0, 0, 0), (1, 0, 1)]);
        assert_eq!(pairs(&grasps, &[1.0, 1.0, 1.0], 2).len(), 2);
    }
}
