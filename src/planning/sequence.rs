//! Multi-step tasks (paper 4.3): a task may chain steps (open a cabinet, then pick from it).
//! Each step is planned as a task of its own (IK, trajectories, on its own AKR), in a world
//! where the sequence's other objects stand as the step finds them: earlier steps' objects at
//! their goal states, later steps' at their start states (`crate::geometry::esdf`'s `others`;
//! every step's field also covers every object of the sequence, so transitions stay inside it).
//! Here the steps' trajectories are joined into one trajectory per *chain*:
//! - a chain starts as one trajectory of the first step;
//! - to go on to step `k`, a chain tries the [`CANDIDATES`] trajectories of step `k` whose first
//!   robot configuration is nearest its last (weighted joint distance); each try is a
//!   transition: release and back off (when the last step ended holding its object; the object
//!   frozen where it was left; each back-off taken only if it holds against the exact geometry
//!   of the steps so far, so a release that grazes what the hand let go tries the next), then a
//!   move to the trajectory's start (backed off and approaching when the trajectory starts
//!   holding; both back-offs the first of [`crate::planning::away::AWAY`] that holds),
//!   optimised on step `k`'s problem with its object frozen where it rests and every earlier
//!   object in the field (straight, or when that fails through the arm at home half-way), and
//!   taken only if its samples hold against the exact geometry (the planner's problem leaves out
//!   the gripper against the object it just let go);
//! - chains and trajectories are matched greedily by distance, each trajectory to one chain
//!   first; a chain with no match of its own then takes its nearest trajectory that joined.
//!
//! The joined state is the robot's DoFs, then every step's object DoFs in step order
//! ([`crate::planning::trajectory::StepLayout`]); an object not being moved keeps its state.
//! Every segment records its step and that step's grasp (None while released; a transition's
//! release and back-off belong to the step it ends, its move to the step it leads to), and
//! every sample passes its own step's checks (the step trajectories their stage's, the
//! transitions [`crate::planning::postprocess::check`] on a frozen problem); junctions meet at
//! rest (`switch::concat_parts`).
//!
//! Deterministic: candidates are ordered by (distance, chain, trajectory) and transitions use no
//! random numbers. Units: metres, radians, seconds.

use crate::planning::away::{back_to, first_away, first_away_where, out_from};
use crate::planning::postprocess::{Metrics, Reason};
use crate::planning::problem::Problem;
use crate::planning::switch::{Part, concat_parts, effort, frozen_at, path_through};
use crate::planning::trajectory::{Outcome, StepLabel, StepLayout, Trajectory};
use crate::planning::trajopt::TrajConfig;
use rayon::prelude::*;

/// The join's own version, a parameter of every sequence's `trajectories` artefact: bumping it
/// rebuilds sequences without rebuilding every task's trajectories (the stage's version).
/// 2: a transition's release and approach search around a blocked back-off
/// ([`crate::planning::away`]; was one fixed back-off, the base held). 3: a transition that
/// fails the exact-geometry check is not taken (the chain tries its next candidate). 4: a move
/// between steps that fails is tried again through the arm at home half-way. 5: each back-off
/// of a release is asked of the exact geometry before it is taken; releases and approaches
/// follow their move's straight line, optimised only when it fails.
pub(crate) const VERSION: u32 = 5;

/// How many of a step's trajectories a chain tries to join, nearest first: the nearest
/// [`FIRST_CANDIDATES`] always, the others only when none of those joined.
pub(crate) const CANDIDATES: usize = 6;
/// See [`CANDIDATES`].
pub(crate) const FIRST_CANDIDATES: usize = 3;

/// One step as the join sees it: its problems (one per grasp, indexed by grasp), its planned
/// trajectories and where its state sits in the sequence's.
pub(crate) struct Step {
    pub(crate) problems: Vec<Problem>,
    /// The step's own trajectories.
    pub(crate) trajectories: Vec<Trajectory>,
    pub(crate) layout: StepLayout,
}

/// A stretch of a chain: sequence states, grasp held, step.
type Stretch = (Vec<Vec<f64>>, Option<usize>, usize);

/// A chain so far.
#[derive(Clone)]
struct Chain {
    stretches: Vec<Stretch>,
    /// Per step joined, the index of its trajectory.
    picks: Vec<usize>,
    metrics: Metrics,
}

impl Chain {
    fn last(&self) -> &[f64] {
        self.stretches.last().and_then(|s| s.0.last()).expect("a chain has samples")
    }
}

/// A trajectory cut at its segments into (samples, grasp) stretches that
/// [`crate::planning::switch::concat`] joins back into the same samples and segments.
fn stretches(t: &Trajectory) -> Vec<(Vec<Vec<f64>>, Option<usize>)> {
    let n = t.positions.len();
    if t.segments.is_empty() {
        return vec![(t.positions.clone(), Some(t.grasp))];
    }
    let s = &t.segments;
    (0..s.len())
        .map(|i| {
            // A junction sample belongs to both sides: the held one's end, the released one's start.
            let a = if i == 0 || s[i].grasp.is_some() { s[i].first_sample } else { s[i].first_sample - 1 };
            let b = match s.get(i + 1) {
                None => n - 1,
                Some(next) if next.grasp.is_some() => next.first_sample,
                Some(next) => next.first_sample - 1,
            };
            (t.positions[a..=b].to_vec(), s[i].grasp)
        })
        .collect()
}

/// The phase and the failure as one reason.
fn reason(phase: &str, r: &str) -> String {
    format!("sequence_{phase}_{r}")
}

/// What the join asks of a transition into step `k` before taking it: whether the samples
/// `part` of the chain it would make (sequence states, each labelled with its step and the grasp
/// held; the chain through step `k`'s trajectory) hold against the exact geometry of steps
/// `..=k` (the stage's `crate::planning::certify::SequenceCertifier`), or why not
/// (`exact_penetration`, or `unposed` when the samples cannot be posed).
pub(crate) type Exact<'a> =
    &'a (dyn Fn(usize, &[Vec<f64>], &[StepLabel], std::ops::Range<usize>) -> Result<(), &'static str> + Sync);

/// Half-way between `a` and `b` with the arm at its home posture (the base and the object DoFs
/// half-way), within limits.
fn arm_home_between(p: &Problem, a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut x: Vec<f64> = a.iter().zip(b).map(|(a, b)| (a + b) / 2.0).collect();
    let arm = p.record.base..p.record.base + p.record.arm;
    x[arm.clone()].copy_from_slice(&p.record.home[arm]);
    p.clamp(&mut x);
    x
}

/// A chain's transition into step `k` and its trajectory `t` (step `k`'s AKR): the stretches
/// to add (transition, then `t`), the transition's smallest clearance and iterations.
fn transition(
    steps: &[Step],
    k: usize,
    chain: &Chain,
    t: &Trajectory,
    cfg: &TrajConfig,
    exact: Exact<'_>,
) -> Result<(Vec<Stretch>, f64, usize), String> {
    let (prev, next) = (&steps[k - 1], &steps[k]);
    let r = next.layout.robot;
    let end = chain.last().to_vec();
    let mut out: Vec<Stretch> = Vec::new();
    let (mut clear, mut iterations) = (f64::INFINITY, 0);
    let mut from = end.clone();
    // Let go of the last step's object (frozen where the hand leaves it) and back off.
    if let Some(g) = chain.stretches.last().and_then(|s| s.1) {
        let p = prev.problems.get(g).ok_or_else(|| reason("release", "no_problem"))?;
        let x = prev.layout.project(&end);
        let via = |line: &[Vec<f64>]| out_from(&x, line);
        // Each back-off is asked of the exact geometry as it is tried (among the steps so far:
        // step `k`'s object is posed from its first grasp on, which the chain has not reached;
        // the whole transition is checked among all of them below): a release that grazes what
        // the hand let go would fail every candidate of the next step alike.
        let (chain_x, chain_labels) = flattened(&chain.stretches);
        let accept = |samples: &[Vec<f64>]| -> Result<(), Reason> {
            let (mut x, mut labels) = (chain_x.clone(), chain_labels.clone());
            x.extend(samples.iter().map(|y| prev.layout.lift(&end, y)));
            labels.resize(x.len(), (k - 1, None));
            exact(k - 1, &x, &labels, chain_x.len()..x.len()).map_err(|_| "exact_penetration")
        };
        let (samples, c, it, _) = first_away_where(&frozen_at(p, p, &x), &x, cfg, &via, &accept)
            .map_err(|why| reason("release", why.unwrap_or("ik")))?;
        from = prev.layout.lift(&end, samples.last().expect("samples"));
        out.push((samples.iter().map(|y| prev.layout.lift(&end, y)).collect(), None, k - 1));
        clear = clear.min(c);
        iterations += it;
    }
    // Move to `t`'s start with its object frozen where `t` first holds it.
    let parts = stretches(t);
    let t_parts = parts.len();
    let held = t
        .segments
        .iter()
        .find(|s| s.grasp.is_some())
        .map(|s| (s.first_sample, s.grasp.expect("held")))
        .or_else(|| t.segments.is_empty().then_some((0, t.grasp)));
    let (at, g) = held.ok_or_else(|| reason("move", "never_held"))?;
    let p = next.problems.get(g).ok_or_else(|| reason("move", "no_problem"))?;
    let frozen = frozen_at(p, p, &t.positions[at]);
    let first = t.positions[0].clone();
    let mut start = from[..r].to_vec();
    start.extend_from_slice(&first[r..]);
    // The straight move first; when it fails, one through the arm at home half-way (the hand
    // drawn in over the base rather than swept through the cabinet).
    let (samples, c, it) = if parts[0].1.is_some() {
        // `t` starts holding: move to a backed-off hand, then approach the grasp.
        let straight = |line: &[Vec<f64>]| [vec![start.clone()], back_to(line, &first)].concat();
        let drawn_in = |line: &[Vec<f64>]| {
            let far = line.last().expect("a line ends backed off");
            [vec![start.clone(), arm_home_between(p, &start, far)], back_to(line, &first)].concat()
        };
        let (samples, c, it, _) = first_away(&frozen, &first, cfg, &straight)
            .or_else(|why| first_away(&frozen, &first, cfg, &drawn_in).map_err(|_| why))
            .map_err(|why| match why {
                Some(e) => reason("move", e),
                None => reason("approach", "ik"),
            })?;
        (samples, c, it)
    } else {
        path_through(&frozen, &[start.clone(), first.clone()], cfg)
            .or_else(|e| {
                path_through(&frozen, &[start.clone(), arm_home_between(p, &start, &first), first], cfg).map_err(|_| e)
            })
            .map_err(|e| reason("move", e))?
    };
    out.push((samples.iter().map(|y| next.layout.lift(&from, y)).collect(), None, k));
    clear = clear.min(c);
    iterations += it;
    for (samples, grasp) in parts {
        out.push((samples.iter().map(|y| next.layout.lift(&from, y)).collect(), grasp, k));
    }
    // The planner's spheres let a finger graze what the hand just let go (the pairs of the
    // gripper and the released object are not in the planner's problem): the exact geometry
    // decides, so the chain tries its next candidate instead of failing its certificate.
    let before: usize = chain.stretches.iter().map(|s| s.0.len()).sum();
    let transition: usize = out.iter().take(out.len() - t_parts).map(|s| s.0.len()).sum();
    let (x, labels): (Vec<Vec<f64>>, Vec<StepLabel>) =
        chain.stretches.iter().chain(&out).flat_map(|(x, g, s)| x.iter().map(move |y| (y.clone(), (*s, *g)))).unzip();
    exact(k, &x, &labels, before..before + transition).map_err(|why| reason("transition", why))?;
    Ok((out, clear, iterations))
}

/// The samples of `stretches` in order, each with its label.
fn flattened(stretches: &[Stretch]) -> (Vec<Vec<f64>>, Vec<StepLabel>) {
    stretches.iter().flat_map(|(x, g, s)| x.iter().map(move |y| (y.clone(), (*s, *g)))).unzip()
}

/// Joins the steps' trajectories into sequences (see the module doc). `vel`, `acc`: the
/// sequence state's velocity and acceleration limits per DoF; `exact` checks each transition.
pub(crate) fn join(steps: &[Step], vel: &[f64], acc: &[f64], cfg: &TrajConfig, exact: Exact<'_>) -> Outcome {
    let mut out = Outcome::default();
    let Some(first) = steps.first() else { return out };
    let r = first.layout.robot;
    let weights: Vec<f64> =
        first.problems.first().map(|p| p.record.weights[..r].to_vec()).unwrap_or_else(|| vec![1.0; r]);
    let dist = |a: &[f64], b: &[f64]| -> f64 { (0..r).map(|d| weights[d] * (a[d] - b[d]).powi(2)).sum() };
    // The sequence's state before anything moves: every object at its first step's start.
    let mut initial = vec![0.0; vel.len()];
    for s in steps {
        if let Some(t) = s.trajectories.first() {
            initial = s.layout.lift(&initial, &t.positions[0]);
        }
    }
    let mut chains: Vec<Chain> = first
        .trajectories
        .iter()
        .enumerate()
        .map(|(i, t)| Chain {
            stretches: stretches(t)
                .into_iter()
                .map(|(x, g)| (x.iter().map(|y| first.layout.lift(&initial, y)).collect(), g, 0))
                .collect(),
            picks: vec![i],
            metrics: t.metrics.clone(),
        })
        .collect();
    out.attempted = chains.len().max(1);
    if chains.is_empty() {
        out.rejected.insert("step0_no_valid_trajectory".into(), 1);
        return out;
    }
    for k in 1..steps.len() {
        let trajs = &steps[k].trajectories;
        if trajs.is_empty() {
            *out.rejected.entry(format!("step{k}_no_valid_trajectory")).or_default() += chains.len();
            return out;
        }
        // Per chain, its nearest trajectories of step k.
        let tries: Vec<(usize, usize, f64)> = chains
            .iter()
            .enumerate()
            .flat_map(|(ci, c)| {
                let mut near: Vec<(usize, usize, f64)> =
                    trajs.iter().enumerate().map(|(ti, t)| (ci, ti, dist(c.last(), &t.positions[0]))).collect();
                near.sort_by(|a, b| a.2.total_cmp(&b.2).then(a.1.cmp(&b.1)));
                near.truncate(CANDIDATES);
                near
            })
            .collect();
        // The nearest [`FIRST_CANDIDATES`] of every chain, then the rest of a chain's only if
        // none of those joined.
        let mut planned: Vec<Option<Result<_, String>>> = vec![None; tries.len()];
        let plan = |planned: &mut Vec<Option<Result<_, String>>>, todo: Vec<usize>| {
            let done: Vec<_> = todo
                .par_iter()
                .map(|&i| {
                    let (ci, ti, _) = tries[i];
                    transition(steps, k, &chains[ci], &trajs[ti], cfg, exact)
                })
                .collect();
            for (i, d) in todo.into_iter().zip(done) {
                planned[i] = Some(d);
            }
        };
        // Each try's place among its chain's, nearest first (a chain's tries are consecutive).
        let mut rank = vec![0; tries.len()];
        for i in 1..tries.len() {
            if tries[i - 1].0 == tries[i].0 {
                rank[i] = rank[i - 1] + 1;
            }
        }
        plan(&mut planned, (0..tries.len()).filter(|&i| rank[i] < FIRST_CANDIDATES).collect());
        let mut joined = vec![false; chains.len()];
        for (t, p) in tries.iter().zip(&planned) {
            joined[t.0] |= matches!(p, Some(Ok(_)));
        }
        plan(&mut planned, (0..tries.len()).filter(|&i| rank[i] >= FIRST_CANDIDATES && !joined[tries[i].0]).collect());
        // Untried candidates are a joined chain's: their reason is never reported.
        let planned: Vec<Result<_, String>> =
            planned.into_iter().map(|p| p.unwrap_or_else(|| Err("sequence_not_tried".into()))).collect();
        out.iterations += planned.iter().map(|p| p.as_ref().map(|x| x.2).unwrap_or(0)).sum::<usize>();
        let ok: Vec<bool> = planned.iter().map(|p| p.is_ok()).collect();
        let taken = assign(&tries, &ok, chains.len(), trajs.len());
        let mut next = Vec::new();
        for (ci, c) in chains.into_iter().enumerate() {
            let Some(i) = taken[ci] else {
                // The chain's nearest candidate says why it was lost.
                let why = tries
                    .iter()
                    .zip(&planned)
                    .find(|(t, _)| t.0 == ci)
                    .and_then(|(_, p)| p.as_ref().err().cloned())
                    .unwrap_or_else(|| "sequence_no_candidate".into());
                *out.rejected.entry(why).or_default() += 1;
                continue;
            };
            let (ti, (more, clear, it)) = (tries[i].1, planned[i].as_ref().expect("planned"));
            let t = &trajs[ti];
            let mut c = c;
            c.stretches.extend(more.iter().cloned());
            c.picks.push(ti);
            let m = &mut c.metrics;
            m.iterations += t.metrics.iterations + it;
            m.max_tip_translation_m = m.max_tip_translation_m.max(t.metrics.max_tip_translation_m);
            m.max_tip_rotation_rad = m.max_tip_rotation_rad.max(t.metrics.max_tip_rotation_rad);
            m.min_clearance_m = m.min_clearance_m.min(t.metrics.min_clearance_m).min(*clear);
            next.push(c);
        }
        chains = next;
    }
    for c in chains {
        let parts: Vec<Part<'_>> =
            c.stretches.iter().map(|(x, g, s)| Part { samples: x, grasp: *g, step: *s }).collect();
        match concat_parts(vel, acc, &parts, None, cfg) {
            Ok((positions, segments)) => {
                let t0 = &first.trajectories[c.picks[0]];
                let mut m = Metrics { base_effort_m: 0.0, arm_effort_rad: 0.0, duration_s: 0.0, ..c.metrics };
                if let Some(p) = first.problems.first() {
                    effort(p, &positions, cfg, &mut m);
                }
                out.trajectories.push(Trajectory {
                    grasp: t0.grasp,
                    pair: t0.pair,
                    positions,
                    metrics: m,
                    segments,
                    parts: c.picks,
                    exact: None,
                });
            }
            Err(r) => *out.rejected.entry(reason("join", r)).or_default() += 1,
        }
    }
    out
}

/// Which joined try each chain takes (an index into `tries`, `ok` whether it joined): the
/// nearest first, each of step k's trajectories to one chain while others are left, then any.
fn assign(tries: &[(usize, usize, f64)], ok: &[bool], chains: usize, trajs: usize) -> Vec<Option<usize>> {
    let mut order: Vec<usize> = (0..tries.len()).filter(|&i| ok[i]).collect();
    order.sort_by(|&a, &b| {
        tries[a].2.total_cmp(&tries[b].2).then((tries[a].0, tries[a].1).cmp(&(tries[b].0, tries[b].1)))
    });
    let mut taken: Vec<Option<usize>> = vec![None; chains];
    let mut used = vec![false; trajs];
    for &i in &order {
        let (ci, ti, _) = tries[i];
        if taken[ci].is_none() && !used[ti] {
            taken[ci] = Some(i);
            used[ti] = true;
        }
    }
    for &i in &order {
        let ci = tries[i].0;
        if taken[ci].is_none() {
            taken[ci] = Some(i);
        }
    }
    taken
}

/// The grasps of step `k` that `set`'s trajectories hold (with repeats).
pub(crate) fn grasps_of_step(trajectories: &[Trajectory], k: usize) -> impl Iterator<Item = usize> + '_ {
    trajectories.iter().flat_map(|t| t.grasp_uses()).filter(move |u| u.0 == k).map(|u| u.1)
}

/// Every link of a sequence's trajectory `t` posed per sample: `steps` each step's AKR models and
/// object name, `layouts` where each step's state sits in the sequence's.
pub(crate) fn episode_poses(
    steps: &[(&std::collections::BTreeMap<usize, crate::model::kinematics::Model>, &str)],
    layouts: &[StepLayout],
    t: &Trajectory,
) -> Result<crate::model::poses::SequencePoses, String> {
    let positions: Vec<Vec<Vec<f64>>> =
        layouts.iter().map(|l| t.positions.iter().map(|x| l.project(x)).collect()).collect();
    crate::model::poses::sequence_poses(steps, &t.step_per_sample(), &t.grasp_per_sample(), &positions)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planning::trajectory::Segment;

    #[test]
    fn a_trajectory_cut_at_its_segments_joins_back_into_itself() {
        // Released, held, released (a pick); samples are their own index.
        let positions: Vec<Vec<f64>> = (0..10).map(|i| vec![i as f64 * 1e-3]).collect();
        let seg = |first_sample, grasp| Segment { first_sample, grasp, object_state: None, step: 0 };
        let t = Trajectory {
            grasp: 2,
            pair: [0, 0],
            positions: positions.clone(),
            metrics: Metrics::default(),
            segments: vec![seg(0, None), seg(3, Some(2)), seg(7, None)],
            parts: Vec::new(),
            exact: None,
        };
        let cut = stretches(&t);
        let firsts: Vec<f64> = cut.iter().map(|(x, _)| x[0][0] * 1e3).collect();
        assert_eq!(firsts, [0.0, 3.0, 6.0], "a release starts at the held stretch's last sample");
        let cfg = crate::planning::fixture::traj_config(8, 10);
        let parts: Vec<Part<'_>> = cut.iter().map(|(x, g)| Part { samples: x, grasp: *g, step: 0 }).collect();
        let (x, segments) = concat_parts(&[10.0], &[1000.0], &parts, None, &cfg).unwrap();
        assert_eq!(x, positions);
        assert_eq!(segments, t.segments);
    }

    #[test]
    fn the_drawn_in_via_point_has_the_arm_at_home_and_the_rest_half_way() {
        let p = crate::planning::fixture::problem(&[0.0; 7]);
        let (a, b) = ([0.0, 1.0, 0.2, 0.3, 1.0, 0.2, 0.4], [1.0, 0.0, 0.4, -0.1, -0.5, 0.3, 0.8]);
        let x = arm_home_between(&p, &a, &b);
        // The fixture's home is all zeros: the arm (lift, pitch, reach) there, base and hinge half-way.
        let want = [0.5, 0.5, 0.3, 0.0, 0.0, 0.0, 0.6];
        assert!(x.iter().zip(want).all(|(x, w)| (x - w).abs() < 1e-12), "{x:?}");
    }

    #[test]
    fn a_step_layout_projects_and_lifts() {
        let l = StepLayout { robot: 2, object_offset: 3, object_dofs: 1 };
        let x = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(l.project(&x), [1.0, 2.0, 4.0]);
        assert_eq!(l.lift(&x, &[5.0, 6.0, 7.0]), [5.0, 6.0, 3.0, 7.0]);
    }
}
