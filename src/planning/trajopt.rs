//! Trajectory optimisation over an AKR.
//!
//! Unknowns: the interior waypoints `x[1..T-1]` of `T` waypoints (start and goal come from IK and
//! stay put). Residuals, all squared and summed (cost (7) of the paper as least squares):
//! - smoothness: per DoF, weighted by the AKR's weights, acceleration `x[t-1] - 2 x[t] + x[t+1]`
//!   (roughness) and velocity `x[t+1] - x[t]` (path length);
//! - task constraint (2) and collision at every interior waypoint and at every segment midpoint
//!   (so a segment cannot jump through a thin obstacle), from [`crate::planning::problem::Problem`];
//! - limits (4) by an active set in each step (a DoF at a limit is held there).
//!
//! The solver is Levenberg-Marquardt. The normal equations of these residuals are banded (a
//! waypoint only meets its two neighbours on each side), so each step is one banded Cholesky
//! solve of size `(T-2) n` with half-bandwidth `2n`: about 0.15 M multiply-adds for T = 32
//! and n = 11, which converges in tens of iterations where first-order methods need hundreds.
//! Seeds: the straight line in AKR space, then the line plus smooth noise (a sine bump per DoF).
//!
//! After optimisation the waypoints are timed and checked (`crate::planning::postprocess`).
//!
//! Backends: the per-configuration terms (tip, collision) come from an [`Evaluate`]: on the
//! CPU (one pair per rayon task) the blocked f32 kernel ([`crate::planning::kernel::Kernel`],
//! [`Evaluator::Kernel`], the default) or the f64 reference [`CpuEval`], or the wgpu kernel
//! ([`crate::planning::gpu::Evaluator`], f32, every pair of a grasp in one lock-step batch,
//! `crate::planning::gpu::plan_pairs_on`; every other optimisation through
//! [`TrajConfig::device`]). The banded solve, timing and post-processing are the same f64 code
//! for both, so a trajectory either backend returns has passed the same checks.
//!
//! Units: metres, radians, seconds. Invariants: a trajectory depends only on its problem, its
//! endpoints, its seed and the backend (no shared state), so results are identical on any
//! thread count; [`optimise_batch`] gives each trajectory the iterations it would get alone.

// Index loops over waypoints and DoFs read more plainly than iterator chains in this numeric code.
#![allow(clippy::needless_range_loop)]

use crate::base::rng::Rng;
use crate::geometry::collision::Posed;
use crate::planning::kernel::Kernel;
use crate::planning::problem::{Gn, Problem, Scales};

/// Settings of one optimisation.
#[derive(Clone, Debug)]
pub struct TrajConfig {
    pub steps: usize,
    pub iterations: usize,
    pub margin_m: f64,
    pub dt_s: f64,
    pub max_tip_translation_m: f64,
    pub max_tip_rotation_rad: f64,
    /// What evaluates the per-configuration terms on the CPU.
    pub evaluator: Evaluator,
    /// The device every optimisation of this configuration runs on instead of the CPU (the
    /// stage's `--backend gpu`): transitions and single segments as well as the batched pairs.
    pub device: Option<std::sync::Arc<dyn Device>>,
}

/// A device the optimiser can run on ([`crate::planning::gpu::Run`]). A device can fail where
/// the CPU cannot: a failure is recorded on the device (the optimisation that met it returns
/// its waypoints unchanged) and whoever set the device up fails its work on it.
pub trait Device: Send + Sync + std::fmt::Debug {
    /// An evaluator of `p`'s terms under scales `s`, its tables resident on the device.
    fn evaluator<'a>(&'a self, p: &Problem, s: &Scales) -> Result<Box<dyn Evaluate + 'a>, EvalError>;
    /// Records that an evaluation failed.
    fn failed(&self, e: EvalError);
}

/// The CPU code that evaluates the per-configuration terms: the blocked f32 kernel
/// ([`crate::planning::kernel`]) or the f64 reference ([`Problem::accumulate`]). Either way the
/// trajectory is judged by the same f64 checks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Evaluator {
    #[default]
    Kernel,
    Reference,
}

/// Residual scales of the optimisation (see the module doc).
pub(crate) const TIP_POSITION_SCALE: f64 = 300.0;
pub(crate) const TIP_ROTATION_SCALE: f64 = 100.0;
pub(crate) const COLLISION_SCALE: f64 = 30.0;
pub(crate) const ACCELERATION_SCALE: f64 = 4.0;
pub(crate) const VELOCITY_SCALE: f64 = 1.0;
/// Gap (m) below which sphere pairs cost in trajectory optimisation (wider than IK's: the timed
/// spline between waypoints must stay clear too).
pub(crate) const PAIR_ACTIVATION_M: f64 = 0.01;
/// Optimisation stops when a step lowers the cost by less than this fraction. At 1e-4 the
/// benchmark's optimisations took 52 iterations on average and at 1e-3 28, with the same valid
/// trajectories and durations (the last iterations only polish smoothness by fractions of a
/// per cent); at 3e-3 the matrix lost 7 of 589 valid pairs.
pub(crate) const REL_TOLERANCE: f64 = 1e-3;
/// Extra clearance (m) over the margin at which world contacts start to cost.
pub(crate) const ACTIVATION_EXTRA_M: f64 = 0.02;

/// A symmetric positive definite banded matrix (lower band stored row by row).
struct Band {
    n: usize,
    b: usize,
    a: Vec<f64>,
}

impl Band {
    fn new(n: usize, b: usize) -> Band {
        Band { n, b, a: vec![0.0; n * (b + 1)] }
    }
    #[inline]
    fn at(&mut self, i: usize, j: usize) -> &mut f64 {
        debug_assert!(j <= i && i - j <= self.b);
        &mut self.a[i * (self.b + 1) + (j + self.b - i)]
    }
    fn get(&self, i: usize, j: usize) -> f64 {
        self.a[i * (self.b + 1) + (j + self.b - i)]
    }
    /// Entry `(i, j)` (`j <= i`) of the Cholesky factor, in place, from the entries of rows `i`
    /// and `j` left of column `j`; false if `(i, i)`'s pivot is not positive.
    #[inline(always)]
    fn factor(&mut self, i: usize, j: usize) -> bool {
        let b = self.b;
        let w = b + 1;
        // Row i holds columns i-b..=i at offsets 0..=b; column j of row i is at j + b - i.
        let lo = i.saturating_sub(b).max(j.saturating_sub(b));
        let (ri, rj) = (&self.a[i * w..(i + 1) * w], &self.a[j * w..(j + 1) * w]);
        let li = &ri[lo + b - i..j + b - i];
        let lj = &rj[lo + b - j..b];
        let mut s = ri[j + b - i];
        for (x, y) in li.iter().zip(lj) {
            s -= x * y;
        }
        if i == j {
            if s <= 0.0 || !s.is_finite() {
                return false;
            }
            self.a[i * w + b] = s.sqrt();
        } else {
            self.a[i * w + j + b - i] = s / rj[b];
        }
        true
    }

    /// The Cholesky factor in place; false if `A` is not positive definite. Sums run over
    /// contiguous row slices (no per-element index checks), in the textbook order. Rows are
    /// factored two at a time, their entries interleaved column by column: each entry ends in a
    /// division by the pivot and the next entry of its row waits for it, so two independent rows
    /// keep the divider busy. Every entry is the same sum in the same order as row by row, so the
    /// bits are too.
    fn factorise(&mut self) -> bool {
        let (n, b) = (self.n, self.b);
        let mut i = 0;
        while i < n {
            let pair = i + 1 < n;
            for j in i.saturating_sub(b)..=i {
                if !self.factor(i, j) {
                    return false;
                }
                // Row i + 1's entry j needs row j up to column j - 1, and (j = i) row i's pivot.
                if pair && j >= (i + 1).saturating_sub(b) && !self.factor(i + 1, j) {
                    return false;
                }
            }
            if pair && !self.factor(i + 1, i + 1) {
                return false;
            }
            i += if pair { 2 } else { 1 };
        }
        true
    }

    /// Solves `A x = rhs` in place by banded Cholesky ([`Band::factorise`], then forward and
    /// back substitution); false if `A` is not positive definite.
    fn solve(mut self, rhs: &mut [f64]) -> bool {
        if !self.factorise() {
            return false;
        }
        let (n, b) = (self.n, self.b);
        let w = b + 1;
        for i in 0..n {
            let lo = i.saturating_sub(b);
            let row = &self.a[i * w..(i + 1) * w];
            let mut s = rhs[i];
            for (x, y) in row[lo + b - i..b].iter().zip(&rhs[lo..i]) {
                s -= x * y;
            }
            rhs[i] = s / row[b];
        }
        for i in (0..n).rev() {
            let mut s = rhs[i];
            for k in i + 1..(i + b + 1).min(n) {
                s -= self.a[k * w + i + b - k] * rhs[k];
            }
            rhs[i] = s / self.a[i * w + b];
        }
        true
    }
}

/// The residual scales of trajectory optimisation under `cfg`.
pub(crate) fn scales(cfg: &TrajConfig) -> Scales {
    Scales {
        tip_position: TIP_POSITION_SCALE,
        tip_rotation: TIP_ROTATION_SCALE,
        collision: COLLISION_SCALE,
        activation: cfg.margin_m + ACTIVATION_EXTRA_M,
        pair_activation: PAIR_ACTIVATION_M,
    }
}

/// Why a backend could not evaluate a batch (a lost device, a buffer over its limit).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct EvalError(pub(crate) String);

/// What the optimiser needs from a backend: the per-configuration terms of a [`Problem`] (tip
/// residual, collision hinges) for a batch of configurations. `CpuEval` computes them in f64
/// on the calling thread; [`crate::planning::gpu::Evaluator`] in f32 with the problem resident on a device.
/// Only a device can fail (the CPU backend never does).
pub trait Evaluate {
    /// Cost of every configuration, in order.
    fn costs(&self, configs: &[Vec<f64>]) -> Result<Vec<f64>, EvalError>;
    /// Cost, gradient `g` (n) and Gauss-Newton matrix `H` (n x n, row major) of every
    /// configuration, handed to `f` in order with the configuration's index.
    fn terms(&self, configs: &[Vec<f64>], f: &mut TermSink<'_>) -> Result<(), EvalError>;
}

/// Receives one configuration's terms: index, cost, `g`, `H`.
pub type TermSink<'a> = dyn FnMut(usize, f64, &[f64], &[f64]) + 'a;

/// The CPU backend: [`Problem::cost`] and [`Problem::accumulate`] per configuration.
pub(crate) struct CpuEval<'a> {
    pub(crate) p: &'a Problem,
    pub(crate) s: Scales,
}

impl Evaluate for CpuEval<'_> {
    fn costs(&self, configs: &[Vec<f64>]) -> Result<Vec<f64>, EvalError> {
        let mut posed = Posed::default();
        Ok(configs
            .iter()
            .map(|x| {
                self.p.pose(x, &mut posed);
                self.p.cost(&posed, &self.s)
            })
            .collect())
    }
    fn terms(&self, configs: &[Vec<f64>], f: &mut TermSink<'_>) -> Result<(), EvalError> {
        let (mut posed, mut gn, mut row) = (Posed::default(), Gn::new(self.p.n), Vec::new());
        for (i, x) in configs.iter().enumerate() {
            gn.clear();
            self.p.pose(x, &mut posed);
            self.p.accumulate(&posed, &self.s, &mut gn, 0, 1.0, &mut row);
            f(i, gn.cost, &gn.g, &gn.h);
        }
        Ok(())
    }
}

/// The configurations whose terms enter the cost of waypoints `w`: the interior waypoints, then
/// every segment's midpoint.
fn evaluated(w: &[Vec<f64>], into: &mut Vec<Vec<f64>>) {
    let t = w.len();
    for x in &w[1..t - 1] {
        into.push(x.clone());
    }
    for i in 0..t - 1 {
        into.push(w[i].iter().zip(&w[i + 1]).map(|(a, b)| 0.5 * (a + b)).collect());
    }
}

/// The whole cost of waypoints `w` (T x n), given the costs of its [`evaluated`] configurations.
fn total_cost(p: &Problem, w: &[Vec<f64>], per_config: &[f64]) -> f64 {
    let n = p.n;
    let t = w.len();
    let mut c = 0.0;
    let sw: Vec<f64> = p.record.weights.iter().map(|x| x.sqrt()).collect();
    for i in 1..t - 1 {
        for d in 0..n {
            let a = (w[i - 1][d] - 2.0 * w[i][d] + w[i + 1][d]) * ACCELERATION_SCALE * sw[d];
            c += a * a;
        }
        c += per_config[i - 1];
    }
    for i in 0..t - 1 {
        for d in 0..n {
            let v = (w[i + 1][d] - w[i][d]) * VELOCITY_SCALE * sw[d];
            c += v * v;
        }
        c += per_config[t - 2 + i];
    }
    c
}

/// Initial waypoints: the straight line from `start` to `goal`, plus for `seed > 0` a smooth
/// bump per robot DoF (object DoFs stay on the line).
pub(crate) fn initial(p: &Problem, start: &[f64], goal: &[f64], steps: usize, rng: Option<&mut Rng>) -> Vec<Vec<f64>> {
    let n = p.n;
    let mut bump = vec![0.0; n];
    if let Some(r) = rng {
        for (d, b) in bump.iter_mut().enumerate() {
            let sigma = if d < 2 {
                0.15
            } else if d < p.object_dofs.start {
                0.3
            } else {
                0.0
            };
            *b = sigma * r.normal();
        }
    }
    (0..steps)
        .map(|i| {
            let u = i as f64 / (steps - 1) as f64;
            let s = (std::f64::consts::PI * u).sin();
            let mut x: Vec<f64> = (0..n).map(|d| start[d] + (goal[d] - start[d]) * u + bump[d] * s).collect();
            p.clamp(&mut x);
            x
        })
        .collect()
}

impl Evaluate for Kernel {
    fn costs(&self, configs: &[Vec<f64>]) -> Result<Vec<f64>, EvalError> {
        Ok(Kernel::costs(self, configs))
    }
    fn terms(&self, configs: &[Vec<f64>], f: &mut TermSink<'_>) -> Result<(), EvalError> {
        Kernel::terms(self, configs, f);
        Ok(())
    }
}

/// Optimises waypoints in place: on `cfg.device` where there is one, otherwise on the CPU (on
/// the kernel where `cfg.evaluator` asks for it and the problem allows it); returns the
/// iterations used.
pub(crate) fn optimise(p: &Problem, w: &mut Vec<Vec<f64>>, cfg: &TrajConfig) -> usize {
    let s = scales(cfg);
    if let Some(device) = &cfg.device {
        let mut tried = w.clone();
        let done = device
            .evaluator(p, &s)
            .and_then(|ev| optimise_batch(ev.as_ref(), p, std::slice::from_mut(&mut tried), cfg));
        return match done {
            Ok(it) => {
                *w = tried;
                it[0]
            }
            Err(e) => {
                device.failed(e);
                0
            }
        };
    }
    let kernel = match cfg.evaluator {
        Evaluator::Kernel => Kernel::new(p, &s),
        Evaluator::Reference => None,
    };
    let reference = CpuEval { p, s };
    let ev: &dyn Evaluate = match &kernel {
        Some(k) => k,
        None => &reference,
    };
    optimise_batch(ev, p, std::slice::from_mut(w), cfg).expect("the CPU backend does not fail")[0]
}

/// Damped steps an iteration may try before the optimisation stops.
const MAX_ATTEMPTS: usize = 6;

/// One trajectory's Levenberg-Marquardt state in [`optimise_batch`].
struct Lm {
    cost: f64,
    lambda: f64,
    used: usize,
    attempts: usize,
    /// The normal equations of the current waypoints, once assembled.
    normal: Option<(Band, Vec<f64>)>,
    trial: Vec<Vec<f64>>,
    done: bool,
}

/// Optimises every trajectory of `ws` (each T x n, all on problem `p`) in lock step: each
/// round evaluates the terms of every trajectory that needs its normal equations in one call of
/// `ev`, and the trial costs of every trajectory in another, so a device sees whole batches.
/// Each trajectory follows exactly the iteration it would follow alone. Returns the iterations
/// used per trajectory.
pub(crate) fn optimise_batch(
    ev: &dyn Evaluate,
    p: &Problem,
    ws: &mut [Vec<Vec<f64>>],
    cfg: &TrajConfig,
) -> Result<Vec<usize>, EvalError> {
    let n = p.n;
    let mut configs = Vec::new();
    for w in ws.iter() {
        evaluated(w, &mut configs);
    }
    let per = configs.first().map(|_| configs.len() / ws.len().max(1)).unwrap_or(0);
    let costs = ev.costs(&configs)?;
    let mut lm: Vec<Lm> = ws
        .iter()
        .enumerate()
        .map(|(k, w)| Lm {
            cost: total_cost(p, w, &costs[k * per..(k + 1) * per]),
            lambda: 1e-3,
            used: 0,
            attempts: 0,
            normal: None,
            trial: w.clone(),
            done: false,
        })
        .collect();
    loop {
        // Normal equations for every trajectory that moved (or starts).
        let mut need = Vec::new();
        configs.clear();
        for (k, s) in lm.iter_mut().enumerate() {
            if s.done || s.normal.is_some() {
                continue;
            }
            if s.used >= cfg.iterations {
                s.done = true;
                continue;
            }
            s.used += 1;
            s.attempts = 0;
            need.push(k);
            evaluated(&ws[k], &mut configs);
        }
        if !need.is_empty() {
            let mut terms: Vec<(Vec<f64>, Vec<f64>)> = Vec::with_capacity(configs.len());
            ev.terms(&configs, &mut |_, _, g, h| terms.push((g.to_vec(), h.to_vec())))?;
            for (slot, &k) in need.iter().enumerate() {
                lm[k].normal = Some(assemble(p, &ws[k], &terms[slot * per..(slot + 1) * per]));
            }
        }
        // A damped step for every trajectory still going.
        let mut trying = Vec::new();
        configs.clear();
        for (k, s) in lm.iter_mut().enumerate() {
            if s.done {
                continue;
            }
            let (h, g) = s.normal.as_ref().expect("assembled above");
            let w = &ws[k];
            let t = w.len();
            let mut stepped = false;
            while s.attempts < MAX_ATTEMPTS {
                let mut hd = Band { n: h.n, b: h.b, a: h.a.clone() };
                for i in 0..h.n {
                    let v = hd.get(i, i);
                    *hd.at(i, i) = v + s.lambda * (v + 1e-6);
                }
                // Active set: a DoF at a limit that the gradient pushes outward is held.
                for i in 1..t - 1 {
                    for d in 0..n {
                        let k = (i - 1) * n + d;
                        let at_lo = w[i][d] <= p.lower[d] && g[k] > 0.0;
                        let at_hi = w[i][d] >= p.upper[d] && g[k] < 0.0;
                        if at_lo || at_hi {
                            *hd.at(k, k) += 1e12;
                        }
                    }
                }
                let mut step: Vec<f64> = g.iter().map(|v| -v).collect();
                if !hd.solve(&mut step) {
                    s.lambda *= 10.0;
                    s.attempts += 1;
                    continue;
                }
                for i in 1..t - 1 {
                    for d in 0..n {
                        s.trial[i][d] = w[i][d] + step[(i - 1) * n + d];
                    }
                    p.clamp(&mut s.trial[i]);
                }
                stepped = true;
                break;
            }
            if !stepped {
                s.done = true;
                continue;
            }
            trying.push(k);
            evaluated(&s.trial, &mut configs);
        }
        if trying.is_empty() {
            if lm.iter().all(|s| s.done) {
                break;
            }
            continue;
        }
        let costs = ev.costs(&configs)?;
        for (slot, &k) in trying.iter().enumerate() {
            let s = &mut lm[k];
            let c = total_cost(p, &s.trial, &costs[slot * per..(slot + 1) * per]);
            if c < s.cost {
                let rel = (s.cost - c) / s.cost.max(1e-12);
                ws[k].clone_from_slice(&s.trial);
                s.cost = c;
                s.lambda = (s.lambda * 0.3).max(1e-7);
                s.normal = None;
                if rel < REL_TOLERANCE {
                    s.done = true;
                }
            } else {
                s.lambda *= 8.0;
                s.attempts += 1;
                if s.attempts >= MAX_ATTEMPTS {
                    s.done = true;
                }
            }
        }
    }
    Ok(lm.iter().map(|s| s.used).collect())
}

/// The banded normal equations `(H, g)` of waypoints `w`, given the terms `(g, H)` of its
/// [`evaluated`] configurations.
fn assemble(p: &Problem, w: &[Vec<f64>], terms: &[(Vec<f64>, Vec<f64>)]) -> (Band, Vec<f64>) {
    let n = p.n;
    let t = w.len();
    let size = (t - 2) * n;
    let sw2 = &p.record.weights;
    let unknown = |i: usize| i >= 1 && i < t - 1;
    let mut h = Band::new(size, 2 * n);
    let mut g = vec![0.0; size];
    let add_block = |h: &mut Band, g: &mut [f64], bi: usize, bj: usize, hh: &[f64], gg: Option<&[f64]>, f: f64| {
        // Block (bi, bj) with bi >= bj (waypoint indices 1..t-1), scaled by f.
        let (oi, oj) = ((bi - 1) * n, (bj - 1) * n);
        for a in 0..n {
            for c in 0..n {
                if bi == bj && c > a {
                    continue;
                }
                let v = hh[a * n + c] * f;
                if v != 0.0 {
                    *h.at(oi + a, oj + c) += v;
                }
            }
        }
        if let Some(gg) = gg {
            for a in 0..n {
                g[oi + a] += gg[a];
            }
        }
    };
    for i in 1..t - 1 {
        let (tg, th) = &terms[i - 1];
        add_block(&mut h, &mut g, i, i, th, Some(tg), 1.0);
    }
    for i in 0..t - 1 {
        let (tg, th) = &terms[t - 2 + i];
        let half_g: Vec<f64> = tg.iter().map(|v| 0.5 * v).collect();
        if unknown(i) {
            add_block(&mut h, &mut g, i, i, th, Some(&half_g), 0.25);
        }
        if unknown(i + 1) {
            add_block(&mut h, &mut g, i + 1, i + 1, th, Some(&half_g), 0.25);
        }
        if unknown(i) && unknown(i + 1) {
            add_block(&mut h, &mut g, i + 1, i, th, None, 0.25);
        }
    }
    // Smoothness: per DoF, residuals r = sum_k c_k x[i_k][d] (a finite difference) with
    // weight `wt`: g += wt c_k r and H += wt c_a c_b over the unknown waypoints.
    let difference = |h: &mut Band, g: &mut [f64], d: usize, wt: f64, terms: &[(usize, f64)]| {
        let r: f64 = terms.iter().map(|&(i, c)| c * w[i][d]).sum();
        for &(ia, ca) in terms {
            if !unknown(ia) {
                continue;
            }
            g[(ia - 1) * n + d] += wt * ca * r;
            for &(ib, cb) in terms {
                if unknown(ib) && ib <= ia {
                    *h.at((ia - 1) * n + d, (ib - 1) * n + d) += wt * ca * cb;
                }
            }
        }
    };
    for d in 0..n {
        let wa = ACCELERATION_SCALE * ACCELERATION_SCALE * sw2[d];
        for i in 1..t - 1 {
            difference(&mut h, &mut g, d, wa, &[(i - 1, 1.0), (i, -2.0), (i + 1, 1.0)]);
        }
        let wv = VELOCITY_SCALE * VELOCITY_SCALE * sw2[d];
        for i in 0..t - 1 {
            difference(&mut h, &mut g, d, wv, &[(i, -1.0), (i + 1, 1.0)]);
        }
    }
    (h, g)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn factoring_two_rows_at_a_time_gives_the_row_by_rows_bits() {
        for (n, b) in [(37, 5), (36, 5), (9, 12)] {
            let mut rng = Rng::derive(4, n as u64);
            let mut pairs = Band::new(n, b);
            for i in 0..n {
                for j in i.saturating_sub(b)..=i {
                    *pairs.at(i, j) = if i == j { 4.0 + b as f64 + rng.next_f64() } else { rng.next_f64() - 0.5 };
                }
            }
            let mut rows = Band { n, b, a: pairs.a.clone() };
            assert!(pairs.factorise());
            for i in 0..n {
                for j in i.saturating_sub(b)..=i {
                    assert!(rows.factor(i, j));
                }
            }
            let bits = |m: &Band| m.a.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&pairs), bits(&rows), "n {n}, b {b}");
        }
    }

    #[test]
    fn banded_cholesky_matches_a_dense_solve() {
        // An even and an odd size: rows are factored in pairs, the last one alone.
        for n in [12, 13] {
            let b = 3;
            let mut band = Band::new(n, b);
            let mut dense = nalgebra::DMatrix::<f64>::zeros(n, n);
            let mut rng = Rng::derive(1, 2);
            for i in 0..n {
                for j in i.saturating_sub(b)..=i {
                    let v = if i == j { 10.0 + rng.next_f64() } else { rng.next_f64() - 0.5 };
                    *band.at(i, j) = v;
                    dense[(i, j)] = v;
                    dense[(j, i)] = v;
                }
            }
            let rhs: Vec<f64> = (0..n).map(|i| i as f64 - 3.0).collect();
            let mut x = rhs.clone();
            assert!(band.solve(&mut x));
            let want = dense.cholesky().unwrap().solve(&nalgebra::DVector::from_vec(rhs));
            for i in 0..n {
                assert!((x[i] - want[i]).abs() < 1e-12, "n {n}, row {i}");
            }
        }
    }
}
