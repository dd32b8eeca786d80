//! Levenberg-Marquardt for IK: one seed ([`lm`], on the f64 reference), or many seeds in lock
//! step on the evaluation kernel ([`lm_batch`]).
//!
//! The batch gives every seed the iteration it would get alone: each round evaluates the
//! Gauss-Newton terms of every seed still going in one kernel call, then up to [`ATTEMPTS`]
//! damped steps, the trial costs of all seeds still trying in one call each. The kernel's lanes
//! are independent, so a seed's result does not depend on which seeds share its batch (nor on
//! the thread count). Costs compared within one run are all the kernel's (f32) or all the
//! reference's (f64); the stopping test `done` and every acceptance check after it stay f64.

use crate::geometry::collision::Posed;
use crate::planning::kernel::Kernel;
use crate::planning::problem::{Gn, Problem, Scales};
use nalgebra::DMatrix;

/// Damped steps one iteration may try.
const ATTEMPTS: usize = 6;

/// Whether a seed is done at configuration `x` (f64; the [`Posed`] is scratch for checks that
/// need every link's pose).
pub(crate) type Done<'a> = dyn Fn(&Problem, &[f64], &mut Posed) -> bool + 'a;

/// One Levenberg-Marquardt run over the free DoFs `0..free` on the f64 reference; returns the
/// iterations used.
pub(crate) fn lm(p: &Problem, x: &mut [f64], free: usize, s: &Scales, iters: usize, done: &Done<'_>) -> usize {
    let n = p.n;
    let mut gn = Gn::new(n);
    let mut posed = Posed::default();
    let mut row = Vec::new();
    let mut trial = x.to_vec();
    let mut trial_posed = Posed::default();
    let mut scratch = Posed::default();
    let mut lambda = 1e-3;
    let mut used = 0;
    p.pose(x, &mut posed);
    let mut cost = p.cost(&posed, s);
    while used < iters {
        if done(p, x, &mut scratch) {
            break;
        }
        used += 1;
        gn.clear();
        p.accumulate(&posed, s, &mut gn, 0, 1.0, &mut row);
        let mut improved = false;
        for _ in 0..ATTEMPTS {
            if !limited_step(p, &gn, x, free, lambda, &mut trial) {
                lambda *= 10.0;
                continue;
            }
            p.pose(&trial, &mut trial_posed);
            let c = p.cost(&trial_posed, s);
            if c < cost {
                x.copy_from_slice(&trial);
                std::mem::swap(&mut posed, &mut trial_posed);
                cost = c;
                lambda = (lambda * 0.3).max(1e-7);
                improved = true;
                break;
            }
            lambda *= 8.0;
        }
        if !improved {
            break;
        }
    }
    used
}

/// One seed's state in [`lm_batch`].
struct Seed {
    cost: f64,
    lambda: f64,
    used: usize,
    live: bool,
    gn: Gn,
}

/// [`lm`] for every configuration of `xs` (seed `i` at most `iters[i]` iterations), in lock
/// step on the kernel; on the reference, one after another, where the kernel does not apply.
pub(crate) fn lm_batch(
    p: &Problem,
    xs: &mut [Vec<f64>],
    free: usize,
    s: &Scales,
    iters: &[usize],
    done: &Done<'_>,
) -> Vec<usize> {
    let Some(k) = Kernel::new(p, s) else {
        return xs.iter_mut().zip(iters).map(|(x, &it)| lm(p, x, free, s, it, done)).collect();
    };
    let mut seeds: Vec<Seed> = k
        .costs(xs)
        .into_iter()
        .map(|cost| Seed { cost, lambda: 1e-3, used: 0, live: true, gn: Gn::new(p.n) })
        .collect();
    let mut posed = Posed::default();
    let (mut batch, mut who, mut stepped, mut trials) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    loop {
        who.clear();
        for (i, sd) in seeds.iter_mut().enumerate() {
            if !sd.live {
                continue;
            }
            if sd.used >= iters[i] || done(p, &xs[i], &mut posed) {
                sd.live = false;
                continue;
            }
            sd.used += 1;
            who.push(i);
        }
        if who.is_empty() {
            break;
        }
        batch.clear();
        batch.extend(who.iter().map(|&i| xs[i].clone()));
        k.terms(&batch, &mut |j, c, g, h| {
            let gn = &mut seeds[who[j]].gn;
            gn.cost = c;
            gn.g.copy_from_slice(g);
            gn.h.copy_from_slice(h);
        });
        // Damped attempts, every seed still trying in one call per attempt.
        let mut trying = who.clone();
        for _ in 0..ATTEMPTS {
            let mut still = Vec::new();
            stepped.clear();
            trials.clear();
            for &i in &trying {
                let mut t = xs[i].clone();
                if limited_step(p, &seeds[i].gn, &xs[i], free, seeds[i].lambda, &mut t) {
                    stepped.push(i);
                    trials.push(t);
                } else {
                    seeds[i].lambda *= 10.0;
                    still.push(i);
                }
            }
            let costs = k.costs(&trials);
            for ((&i, t), c) in stepped.iter().zip(trials.drain(..)).zip(costs) {
                let sd = &mut seeds[i];
                if c < sd.cost {
                    xs[i] = t;
                    sd.cost = c;
                    sd.lambda = (sd.lambda * 0.3).max(1e-7);
                } else {
                    sd.lambda *= 8.0;
                    still.push(i);
                }
            }
            trying = still;
            if trying.is_empty() {
                break;
            }
        }
        // A seed no damped step improved stops, as in `lm`.
        for &i in &trying {
            seeds[i].live = false;
        }
    }
    seeds.iter().map(|s| s.used).collect()
}

/// The damped Gauss-Newton step from `x` over DoFs `0..free`, respecting the joint limits by an
/// active set: a DoF at a limit that the step would push past is held there and the step is
/// solved again without it (a clamped step would stall against the limit). Writes `x + step`
/// to `out`; false if the damped system is singular.
fn limited_step(p: &Problem, gn: &Gn, x: &[f64], free: usize, lambda: f64, out: &mut [f64]) -> bool {
    let n = gn.n;
    let mut held = vec![false; free];
    for a in 0..free {
        held[a] = (x[a] <= p.lower[a] && gn.g[a] > 0.0) || (x[a] >= p.upper[a] && gn.g[a] < 0.0);
    }
    for _ in 0..4 {
        let idx: Vec<usize> = (0..free).filter(|&a| !held[a]).collect();
        let k = idx.len();
        let h = DMatrix::from_fn(k, k, |a, b| {
            let (i, j) = (idx[a], idx[b]);
            gn.h[i * n + j] + if i == j { lambda * (gn.h[i * n + i] + 1e-6) } else { 0.0 }
        });
        let Some(ch) = h.cholesky() else {
            return false;
        };
        let d = ch.solve(&nalgebra::DVector::from_fn(k, |a, _| -gn.g[idx[a]]));
        out.copy_from_slice(x);
        let mut again = false;
        for (a, &i) in idx.iter().enumerate() {
            let v = x[i] + d[a];
            if v < p.lower[i] || v > p.upper[i] {
                held[i] = true;
                again = true;
            }
            out[i] = v.clamp(p.lower[i], p.upper[i]);
        }
        if !again {
            break;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::base::rng::Rng;
    use crate::planning::fixture::problem;

    /// Seeds around the fixture's start, the hinge held.
    fn seeds(p: &Problem, count: usize) -> Vec<Vec<f64>> {
        let mut rng = Rng::derive(3, 0);
        (0..count)
            .map(|_| {
                let mut x: Vec<f64> = (0..p.n).map(|d| rng.uniform(p.lower[d], p.upper[d]) * 0.1).collect();
                x[6] = 0.0;
                x
            })
            .collect()
    }

    #[test]
    fn a_seed_ends_where_it_ends_alone_whatever_shares_its_batch() {
        let p = problem(&[0.5, 0.0, 0.0, 0.1, 0.2, 0.1, 0.0]);
        let s = crate::planning::fixture::SCALES;
        let never = |_: &Problem, _: &[f64], _: &mut Posed| false;
        let mut all = seeds(&p, 40);
        let iters: Vec<usize> = (0..all.len()).map(|i| 5 + i % 20).collect();
        let used = lm_batch(&p, &mut all, 6, &s, &iters, &never);
        for (i, x0) in seeds(&p, 40).into_iter().enumerate() {
            let mut one = vec![x0];
            let u = lm_batch(&p, &mut one, 6, &s, &iters[i..=i], &never);
            assert_eq!(u[0], used[i], "seed {i}: iterations");
            assert_eq!(one[0], all[i], "seed {i}: solution");
        }
        // The batch converges like the f64 reference does: to the tip's reference.
        let mut posed = Posed::default();
        let close = all
            .iter()
            .filter(|x| {
                p.pose(x, &mut posed);
                p.tip_error(&posed).position_m < 1e-3
            })
            .count();
        assert!(close * 2 > all.len(), "{close} of {} reached", all.len());
    }
}
