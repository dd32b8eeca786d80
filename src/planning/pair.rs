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
pub(crate) fn seeded(p: &Problem, start: &[f64], goal: &[f64], cfg: &TrajConfig, seed: u64, k: usize) -> Vec<Vec<f64>> {
    let mut rng = Rng::derive(seed, k as u64);
    let mut w = initial(p, start, goal, cfg.steps, if k == 0 { None } else { Some(&mut rng) });
    crate::planning::walk::project(p, &mut w, cfg);
    w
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
