//! One start/goal pair: its seeds (the straight line, then the line plus noise, walked onto the
//! task constraint), each optimised and finished in turn until one passes ([`plan_pair`], on the
//! CPU), and the job a batch of pairs is made of ([`PairJob`], for the GPU backend's
//! `crate::planning::gpu::plan_pairs_on`).

use crate::base::rng::Rng;
use crate::planning::postprocess::{Reason, finish};
use crate::planning::problem::Problem;
use crate::planning::trajectory::{Planned, Trajectory};
use crate::planning::trajopt::{TrajConfig, initial, optimise};

/// The seeds of a start/goal pair: the straight line, then the line plus noise from the
/// pair's seed stream, each walked onto the task constraint ([`crate::planning::walk::project`]).
/// A carry's (pick and place) second seed bends the arm towards its home posture instead of at
/// random ([`tucked`]); its base keeps the noise.
pub(crate) fn seeded(p: &Problem, start: &[f64], goal: &[f64], cfg: &TrajConfig, seed: u64, k: usize) -> Vec<Vec<f64>> {
    let mut rng = Rng::derive(seed, k as u64);
    let mut w = initial(p, start, goal, cfg.steps, if k == 0 { None } else { Some(&mut rng) });
    if k == 1 && p.goal_ref.is_some() {
        tucked(p, start, goal, &mut w);
    }
    crate::planning::walk::project(p, &mut w, cfg);
    w
}

/// Bends the arm DoFs of waypoints `w` (from `start` to `goal`) towards the robot's home posture,
/// fully half-way (a sine bump, zero at both ends): the object carried close over the base
/// rather than swept along the straight line through what stands between its support and its
/// placement. On the matrix's pick and place cells this seed in place of the noisy one gave 160
/// valid of 249 pairs against 156 (the bottle 15 -> 19 of 27 on summit_franka).
fn tucked(p: &Problem, start: &[f64], goal: &[f64], w: &mut [Vec<f64>]) {
    let arm = p.record.base..p.record.base + p.record.arm;
    let last = w.len().saturating_sub(1).max(1) as f64;
    for (i, x) in w.iter_mut().enumerate() {
        let u = i as f64 / last;
        let bump = (std::f64::consts::PI * u).sin();
        for d in arm.clone() {
            let line = start[d] + (goal[d] - start[d]) * u;
            x[d] = line + (p.record.home[d] - (start[d] + goal[d]) / 2.0) * bump;
        }
        p.clamp(x);
    }
}

/// Plans one start/goal pair: seeds in order until one passes post-processing. Returns the
/// trajectory or the last seed's rejection reason, with the iterations spent.
pub fn plan_pair(p: &Problem, start: &[f64], goal: &[f64], cfg: &TrajConfig, seeds: usize, seed: u64) -> Planned {
    let mut spent = 0;
    let mut last: Reason = "no_seed";
    for k in 0..seeds.max(1) {
        let mut w = seeded(p, start, goal, cfg, seed, k);
        spent += optimise(p, &mut w, cfg);
        match finish(p, &w, cfg) {
            Ok((x, mut m)) => {
                m.iterations = spent;
                m.seed = k;
                return (
                    Ok(Trajectory {
                        grasp: p.grasp,
                        pair: [0, 0],
                        positions: x,
                        metrics: m,
                        segments: Vec::new(),
                        parts: Vec::new(),
                        exact: None,
                    }),
                    spent,
                );
            }
            Err(r) => last = r,
        }
    }
    (Err(last), spent)
}

/// Plans pairs on a backend (the CPU's rayon pool or a device): pairs in, outcomes out in the
/// same order.
pub(crate) type Backend<'a> = dyn Fn(&[PairJob<'_>]) -> Result<Vec<Planned>, String> + 'a;

/// One start/goal pair to plan: its problem, endpoints and seed stream.
pub struct PairJob<'a> {
    pub p: &'a Problem,
    pub start: &'a [f64],
    pub goal: &'a [f64],
    pub seed: u64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planning::fixture::problem;

    #[test]
    fn a_tucked_seed_keeps_its_ends_and_reaches_home_half_way() {
        let (start, goal) = ([0.0, 0.0, 0.0, 0.2, 0.5, -0.1, 0.0], [1.0, 0.5, 0.3, -0.2, 1.1, 0.1, 0.0]);
        let p = problem(&start);
        let mut w = initial(&p, &start, &goal, 9, None);
        tucked(&p, &start, &goal, &mut w);
        assert_eq!((w[0].as_slice(), w[8].as_slice()), (&start[..], &goal[..]), "the ends stay");
        let arm = p.record.base..p.record.base + p.record.arm;
        for d in arm {
            let home = p.record.home[d].clamp(p.lower[d], p.upper[d]);
            assert!((w[4][d] - home).abs() < 1e-12, "DoF {d} half-way: {} against home {home}", w[4][d]);
        }
        // The base and the object DoFs are the line's.
        assert_eq!((&w[4][..3], w[4][6]), (&[0.5, 0.25, 0.15][..], 0.0));
    }
}
