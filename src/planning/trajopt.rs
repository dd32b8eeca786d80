//! Trajectory optimisation over an AKR, time parameterisation and post-processing.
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
//! After optimisation the waypoints are timed ([`retime`]): a cubic Hermite spline through them
//! (zero velocity at both ends) is sampled at the fixed `dt`, its knot spacing stretched until
//! every velocity and acceleration limit holds on the samples. [`check`] then re-verifies every
//! sample (post-processing, paper 4.4) and names the first reason it fails.
//!
//! Backends: the per-configuration terms (tip, collision) come from an [`Evaluate`]:
//! [`CpuEval`] (f64, one pair per rayon task) or the wgpu kernel ([`crate::planning::gpu::Evaluator`],
//! f32, every pair of a grasp in one lock-step batch, [`plan_pairs_on`]). The banded solve,
//! timing and post-processing are the same f64 code for both, so a trajectory either backend
//! returns has passed the same checks.
//!
//! Units: metres, radians, seconds. Invariants: a trajectory depends only on its problem, its
//! endpoints, its seed and the backend (no shared state), so results are identical on any
//! thread count; [`optimise_batch`] gives each trajectory the iterations it would get alone.

// Index loops over waypoints and DoFs read more plainly than iterator chains in this numeric code.
#![allow(clippy::needless_range_loop)]

use crate::base::rng::Rng;
use crate::geometry::collision::Clearance;
use crate::planning::gpu::GpuError;
use crate::planning::problem::{Gn, Posed, Problem, Scales};
use serde::{Deserialize, Serialize};

/// Settings of one optimisation.
#[derive(Clone, Debug)]
pub struct TrajConfig {
    pub steps: usize,
    pub iterations: usize,
    pub margin_m: f64,
    pub dt_s: f64,
    pub max_tip_translation_m: f64,
    pub max_tip_rotation_rad: f64,
}

impl TrajConfig {
    /// The optimisation settings of a pipeline's `[trajopt]` table.
    pub fn from_settings(st: &crate::pipeline::TrajoptSettings) -> TrajConfig {
        TrajConfig {
            steps: st.steps.max(3) as usize,
            iterations: st.iterations as usize,
            margin_m: st.collision_margin_m,
            dt_s: st.dt_s,
            max_tip_translation_m: st.max_tip_translation_m,
            max_tip_rotation_rad: st.max_tip_rotation_rad,
        }
    }
}

/// Residual scales of the optimisation (see the module doc).
pub const TIP_POSITION_SCALE: f64 = 300.0;
pub const TIP_ROTATION_SCALE: f64 = 100.0;
pub const COLLISION_SCALE: f64 = 30.0;
pub const ACCELERATION_SCALE: f64 = 4.0;
pub const VELOCITY_SCALE: f64 = 1.0;
/// Gap (m) below which sphere pairs cost in trajectory optimisation (wider than IK's: the timed
/// spline between waypoints must stay clear too).
pub const PAIR_ACTIVATION_M: f64 = 0.01;
/// Optimisation stops when a step lowers the cost by less than this fraction.
pub const REL_TOLERANCE: f64 = 1e-4;
/// Extra clearance (m) over the margin at which world contacts start to cost.
pub const ACTIVATION_EXTRA_M: f64 = 0.02;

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
    /// Solves `A x = rhs` in place by banded Cholesky; false if `A` is not positive definite.
    fn solve(mut self, rhs: &mut [f64]) -> bool {
        let (n, b) = (self.n, self.b);
        for i in 0..n {
            for j in i.saturating_sub(b)..=i {
                let mut s = self.get(i, j);
                let lo = i.saturating_sub(b).max(j.saturating_sub(b));
                for k in lo..j {
                    s -= self.get(i, k) * self.get(j, k);
                }
                if i == j {
                    if s <= 0.0 || !s.is_finite() {
                        return false;
                    }
                    *self.at(i, i) = s.sqrt();
                } else {
                    *self.at(i, j) = s / self.get(j, j);
                }
            }
        }
        for i in 0..n {
            let mut s = rhs[i];
            for k in i.saturating_sub(b)..i {
                s -= self.get(i, k) * rhs[k];
            }
            rhs[i] = s / self.get(i, i);
        }
        for i in (0..n).rev() {
            let mut s = rhs[i];
            for k in i + 1..(i + b + 1).min(n) {
                s -= self.get(k, i) * rhs[k];
            }
            rhs[i] = s / self.get(i, i);
        }
        true
    }
}

/// The residual scales of trajectory optimisation under `cfg`.
pub fn scales(cfg: &TrajConfig) -> Scales {
    Scales {
        tip_position: TIP_POSITION_SCALE,
        tip_rotation: TIP_ROTATION_SCALE,
        collision: COLLISION_SCALE,
        activation: cfg.margin_m + ACTIVATION_EXTRA_M,
        pair_activation: PAIR_ACTIVATION_M,
    }
}

/// What the optimiser needs from a backend: the per-configuration terms of a [`Problem`] (tip
/// residual, collision hinges) for a batch of configurations. [`CpuEval`] computes them in f64
/// on the calling thread; [`crate::planning::gpu::Evaluator`] in f32 with the problem resident on a device.
/// Only a device can fail (the CPU backend never does).
pub trait Evaluate {
    /// Cost of every configuration, in order.
    fn costs(&self, configs: &[Vec<f64>]) -> Result<Vec<f64>, GpuError>;
    /// Cost, gradient `g` (n) and Gauss-Newton matrix `H` (n x n, row major) of every
    /// configuration, handed to `f` in order with the configuration's index.
    fn terms(&self, configs: &[Vec<f64>], f: &mut TermSink<'_>) -> Result<(), GpuError>;
}

/// Receives one configuration's terms: index, cost, `g`, `H`.
pub type TermSink<'a> = dyn FnMut(usize, f64, &[f64], &[f64]) + 'a;

/// A pair's outcome: its trajectory or the reason its last seed failed, and the iterations spent.
pub type Planned = (Result<Trajectory, Reason>, usize);

/// A trajectory's samples and metrics, or why it was discarded.
type Finished = Result<(Vec<Vec<f64>>, Metrics), Reason>;

/// The CPU backend: [`Problem::cost`] and [`Problem::accumulate`] per configuration.
pub struct CpuEval<'a> {
    pub p: &'a Problem,
    pub s: Scales,
}

impl Evaluate for CpuEval<'_> {
    fn costs(&self, configs: &[Vec<f64>]) -> Result<Vec<f64>, GpuError> {
        let mut posed = Posed::default();
        Ok(configs
            .iter()
            .map(|x| {
                self.p.pose(x, &mut posed);
                self.p.cost(&posed, &self.s)
            })
            .collect())
    }
    fn terms(&self, configs: &[Vec<f64>], f: &mut TermSink<'_>) -> Result<(), GpuError> {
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
pub fn initial(p: &Problem, start: &[f64], goal: &[f64], steps: usize, rng: Option<&mut Rng>) -> Vec<Vec<f64>> {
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

/// Optimises waypoints in place on the CPU; returns the iterations used.
pub fn optimise(p: &Problem, w: &mut Vec<Vec<f64>>, cfg: &TrajConfig) -> usize {
    optimise_batch(&CpuEval { p, s: scales(cfg) }, p, std::slice::from_mut(w), cfg)
        .expect("the CPU backend does not fail")[0]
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
pub fn optimise_batch(
    ev: &dyn Evaluate,
    p: &Problem,
    ws: &mut [Vec<Vec<f64>>],
    cfg: &TrajConfig,
) -> Result<Vec<usize>, GpuError> {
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

/// Samples of `w` at fixed `dt` (first sample = start, last = goal, all limits respected with
/// the robot at rest before and after), or None if no stretch within 40 tries satisfies them.
pub fn retime(p: &Problem, w: &[Vec<f64>], dt: f64) -> Option<Vec<Vec<f64>>> {
    let n = p.n;
    let t = w.len();
    let vel = &p.record.velocity;
    let acc = &p.record.acceleration;
    // Lower bound on the knot spacing from the waypoints alone.
    let mut h: f64 = dt;
    for i in 0..t - 1 {
        for d in 0..n {
            h = h.max((w[i + 1][d] - w[i][d]).abs() / vel[d]);
            if i >= 1 {
                h = h.max(((w[i + 1][d] - 2.0 * w[i][d] + w[i - 1][d]).abs() / acc[d]).sqrt());
            }
        }
    }
    for _ in 0..40 {
        let samples = ((t - 1) as f64 * h / dt).ceil() as usize + 1;
        let knot = (samples - 1) as f64 * dt / (t - 1) as f64;
        // The spline may overshoot a limit that a waypoint touches by a hair: clamp (the
        // velocity and acceleration checks below see the clamped samples).
        let out: Vec<Vec<f64>> = (0..samples)
            .map(|k| {
                let mut x = hermite(w, knot, k as f64 * dt);
                p.clamp(&mut x);
                x
            })
            .collect();
        if within_limits_at_rest(&out, dt, vel, acc) {
            return Some(out);
        }
        h *= 1.15;
    }
    None
}

/// The cubic Hermite spline through `w` (knots every `knot` seconds, Catmull-Rom tangents,
/// zero at the ends) at time `time`.
fn hermite(w: &[Vec<f64>], knot: f64, time: f64) -> Vec<f64> {
    let t = w.len();
    let u = (time / knot).clamp(0.0, (t - 1) as f64);
    let i = (u.floor() as usize).min(t - 2);
    let s = u - i as f64;
    let tangent = |k: usize, d: usize| if k == 0 || k == t - 1 { 0.0 } else { 0.5 * (w[k + 1][d] - w[k - 1][d]) };
    let (h00, h10, h01, h11) = (
        2.0 * s * s * s - 3.0 * s * s + 1.0,
        s * s * s - 2.0 * s * s + s,
        -2.0 * s * s * s + 3.0 * s * s,
        s * s * s - s * s,
    );
    (0..w[0].len()).map(|d| h00 * w[i][d] + h10 * tangent(i, d) + h01 * w[i + 1][d] + h11 * tangent(i + 1, d)).collect()
}

/// [`within_limits`] with the robot at rest before the first sample and after the last (each
/// end sample held one step more): a trajectory that starts or stops may not jump.
pub(crate) fn within_limits_at_rest(x: &[Vec<f64>], dt: f64, vel: &[f64], acc: &[f64]) -> bool {
    let (Some(first), Some(last)) = (x.first(), x.last()) else { return true };
    let mut padded = Vec::with_capacity(x.len() + 2);
    padded.push(first.clone());
    padded.extend_from_slice(x);
    padded.push(last.clone());
    within_limits(&padded, dt, vel, acc)
}

pub(crate) fn within_limits(x: &[Vec<f64>], dt: f64, vel: &[f64], acc: &[f64]) -> bool {
    let n = vel.len();
    for k in 0..x.len() - 1 {
        for d in 0..n {
            if (x[k + 1][d] - x[k][d]).abs() / dt > vel[d] * (1.0 + 1e-9) {
                return false;
            }
            if k >= 1 && (x[k + 1][d] - 2.0 * x[k][d] + x[k - 1][d]).abs() / (dt * dt) > acc[d] * (1.0 + 1e-9) {
                return false;
            }
        }
    }
    true
}

/// Per-trajectory measurements (paper Fig. 4 and the post-processing checks).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Metrics {
    /// Distance the base travelled, metres.
    pub base_effort_m: f64,
    /// Summed absolute arm joint motion, radians.
    pub arm_effort_rad: f64,
    pub duration_s: f64,
    pub iterations: usize,
    /// Seeds tried for this pair before this one was valid.
    pub seed: usize,
    pub max_tip_translation_m: f64,
    pub max_tip_rotation_rad: f64,
    /// Smallest clearance to the world over all samples and sub-steps, metres.
    pub min_clearance_m: f64,
}

/// Why a trajectory was discarded.
pub type Reason = &'static str;

/// Post-processing: re-checks every sample of `x` (fixed `dt`) against the tip thresholds,
/// limits, velocity and acceleration bounds, and collision (at the samples with the margin; at
/// sub-steps of at most 1 cm of sphere motion between them without it).
pub fn check(p: &Problem, x: &[Vec<f64>], cfg: &TrajConfig) -> Result<Metrics, Reason> {
    let mut m = Metrics { min_clearance_m: f64::INFINITY, ..Metrics::default() };
    let mut posed = Posed::default();
    let horizon = cfg.margin_m + 0.05;
    for xi in x {
        if xi.iter().zip(&p.lower).zip(&p.upper).any(|((v, lo), hi)| *v < lo - 1e-9 || *v > hi + 1e-9) {
            return Err("joint_limits");
        }
        p.pose(xi, &mut posed);
        let e = p.tip_error(&posed);
        m.max_tip_translation_m = m.max_tip_translation_m.max(e.position_m);
        m.max_tip_rotation_rad = m.max_tip_rotation_rad.max(e.rotation_rad);
        if e.position_m > cfg.max_tip_translation_m || e.rotation_rad > cfg.max_tip_rotation_rad {
            return Err("tip_deviation");
        }
        let c = p.body.clearance(&posed, &p.world, horizon);
        if c.outside {
            return Err("outside_field");
        }
        if !c.ok(cfg.margin_m) {
            return Err("collision");
        }
        m.min_clearance_m = m.min_clearance_m.min(c.world);
    }
    if !within_limits_at_rest(x, cfg.dt_s, &p.record.velocity, &p.record.acceleration) {
        return Err("velocity_acceleration");
    }
    // Sub-steps between samples.
    let mut pb = Posed::default();
    for k in 0..x.len() - 1 {
        p.pose(&x[k], &mut posed);
        p.pose(&x[k + 1], &mut pb);
        let moved = posed.centres.iter().zip(&pb.centres).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
        let sub = (moved / SUBSTEP_M).ceil() as usize;
        for j in 1..sub {
            let u = j as f64 / sub as f64;
            let xi: Vec<f64> = x[k].iter().zip(&x[k + 1]).map(|(a, b)| a + (b - a) * u).collect();
            p.pose(&xi, &mut posed);
            let c: Clearance = p.body.clearance(&posed, &p.world, horizon);
            if c.world < 0.0 || c.pairs < 0.0 || c.outside {
                return Err("collision_between_samples");
            }
            m.min_clearance_m = m.min_clearance_m.min(c.world);
        }
    }
    for k in 0..x.len() - 1 {
        let (a, b) = (&x[k], &x[k + 1]);
        m.base_effort_m += ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        m.arm_effort_rad += (p.record.base..p.record.base + p.record.arm).map(|d| (b[d] - a[d]).abs()).sum::<f64>();
    }
    m.duration_s = (x.len() - 1) as f64 * cfg.dt_s;
    Ok(m)
}

/// The checks of [`check`] that need no timing, on the optimised waypoints only.
fn screen(p: &Problem, w: &[Vec<f64>], cfg: &TrajConfig) -> Result<(), Reason> {
    let mut posed = Posed::default();
    for x in w {
        p.pose(x, &mut posed);
        let e = p.tip_error(&posed);
        if e.position_m > cfg.max_tip_translation_m || e.rotation_rad > cfg.max_tip_rotation_rad {
            return Err("tip_deviation_at_waypoint");
        }
        if !p.body.clearance(&posed, &p.world, cfg.margin_m + 1e-3).ok(cfg.margin_m) {
            return Err("collision_at_waypoint");
        }
    }
    Ok(())
}

/// Largest sphere motion (m) between collision checks in [`check`].
pub const SUBSTEP_M: f64 = 0.01;

/// One planned trajectory: samples at the fixed dt.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Trajectory {
    /// The grasp at the first sample.
    pub grasp: usize,
    /// Indices of the start and goal IK clusters.
    pub pair: [usize; 2],
    pub positions: Vec<Vec<f64>>,
    pub metrics: Metrics,
    /// For a grasp switch: the segments in order, each from its first sample on (empty: one
    /// segment holding `grasp` throughout).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub segments: Vec<Segment>,
    /// For a sequence (`crate::planning::sequence`): per step, the index of the step's trajectory it was
    /// joined from.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub parts: Vec<usize>,
}

/// A stretch of a trajectory with one grasp held, or none (released: the object stays put).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Segment {
    pub first_sample: usize,
    pub grasp: Option<usize>,
    /// The object's state during a released segment, and at the switch.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub object_state: Option<Vec<f64>>,
    /// For a sequence: the step the segment belongs to (a transition's release to the step it
    /// ends, its move to the step it leads to); 0 otherwise. `grasp` is a grasp of that step's
    /// AKR.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub step: usize,
}

fn is_zero(x: &usize) -> bool {
    *x == 0
}

impl Trajectory {
    /// The grasp held at every sample (`None` while released).
    pub fn grasp_per_sample(&self) -> Vec<Option<usize>> {
        if self.segments.is_empty() {
            return vec![Some(self.grasp); self.positions.len()];
        }
        let mut out = Vec::with_capacity(self.positions.len());
        for k in 0..self.positions.len() {
            let s = self.segments.iter().rev().find(|s| s.first_sample <= k).unwrap_or(&self.segments[0]);
            out.push(s.grasp);
        }
        out
    }

    /// The step of a sequence every sample belongs to (all 0 outside sequences).
    pub fn step_per_sample(&self) -> Vec<usize> {
        (0..self.positions.len())
            .map(|k| self.segments.iter().rev().find(|s| s.first_sample <= k).map(|s| s.step).unwrap_or(0))
            .collect()
    }

    /// The (step, grasp) pairs held, in order of first use (step 0 outside sequences).
    pub fn grasp_uses(&self) -> Vec<(usize, usize)> {
        if self.parts.is_empty() {
            return self.grasps_used().into_iter().map(|g| (0, g)).collect();
        }
        let mut out = Vec::new();
        for s in &self.segments {
            if let Some(g) = s.grasp
                && !out.contains(&(s.step, g))
            {
                out.push((s.step, g));
            }
        }
        out
    }

    /// The grasps held, in order of first use.
    pub fn grasps_used(&self) -> Vec<usize> {
        let mut out = vec![self.grasp];
        for g in self.segments.iter().filter_map(|s| s.grasp) {
            if !out.contains(&g) {
                out.push(g);
            }
        }
        out
    }
}

/// After optimisation: the screen on the waypoints, timing and post-processing.
fn finish(p: &Problem, w: &[Vec<f64>], cfg: &TrajConfig) -> Finished {
    // Cheap screen on the waypoints before timing and the fine checks.
    screen(p, w, cfg)?;
    let x = retime(p, w, cfg.dt_s).ok_or("retime")?;
    let m = check(p, &x, cfg)?;
    Ok((x, m))
}

/// The seeds of a start/goal pair: the straight line, then the line plus noise from the
/// pair's seed stream.
fn seeded(p: &Problem, start: &[f64], goal: &[f64], cfg: &TrajConfig, seed: u64, k: usize) -> Vec<Vec<f64>> {
    let mut rng = Rng::derive(seed, k as u64);
    initial(p, start, goal, cfg.steps, if k == 0 { None } else { Some(&mut rng) })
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
                    }),
                    spent,
                );
            }
            Err(r) => last = r,
        }
    }
    (Err(last), spent)
}

/// One start/goal pair to plan: its problem, endpoints and seed stream.
pub struct PairJob<'a> {
    pub p: &'a Problem,
    pub start: &'a [f64],
    pub goal: &'a [f64],
    pub seed: u64,
}

/// [`plan_pair`] for many pairs at once on a device: per problem (grasp) and seed round, every
/// pair still without a valid trajectory is optimised in one [`optimise_batch`] on a
/// [`crate::planning::gpu::Evaluator`] (the problem's tables uploaded once), then timed and checked on
/// the CPU (rayon) in f64. Results come in the order of `jobs`.
pub fn plan_pairs_on(
    gpu: &crate::planning::gpu::Gpu,
    jobs: &[PairJob<'_>],
    cfg: &TrajConfig,
    seeds: usize,
) -> Result<Vec<Planned>, GpuError> {
    use rayon::prelude::*;
    let mut spent = vec![0usize; jobs.len()];
    let mut out: Vec<Result<Trajectory, Reason>> = vec![Err("no_seed"); jobs.len()];
    let s = scales(cfg);
    let mut grasps: Vec<usize> = jobs.iter().map(|j| j.p.grasp).collect();
    grasps.sort_unstable();
    grasps.dedup();
    for g in grasps {
        let mut open: Vec<usize> = (0..jobs.len()).filter(|&i| jobs[i].p.grasp == g).collect();
        let p = jobs[open[0]].p;
        let ev = crate::planning::gpu::Evaluator::new(gpu, p, &s)?;
        for k in 0..seeds.max(1) {
            if open.is_empty() {
                break;
            }
            let mut ws: Vec<Vec<Vec<f64>>> =
                open.iter().map(|&i| seeded(p, jobs[i].start, jobs[i].goal, cfg, jobs[i].seed, k)).collect();
            let used = optimise_batch(&ev, p, &mut ws, cfg)?;
            let done: Vec<Finished> = ws.par_iter().map(|w| finish(p, w, cfg)).collect();
            let mut still = Vec::new();
            for ((&i, it), r) in open.iter().zip(used).zip(done) {
                spent[i] += it;
                match r {
                    Ok((x, mut m)) => {
                        m.iterations = spent[i];
                        m.seed = k;
                        out[i] = Ok(Trajectory {
                            grasp: p.grasp,
                            pair: [0, 0],
                            positions: x,
                            metrics: m,
                            segments: Vec::new(),
                            parts: Vec::new(),
                        });
                    }
                    Err(r) => {
                        out[i] = Err(r);
                        still.push(i);
                    }
                }
            }
            open = still;
        }
    }
    Ok(out.into_iter().zip(spent).collect())
}

// ---------------------------------------------------------------------------------------------
// The `trajectories` stage.

/// `trajectories.json`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TrajectorySet {
    pub joints: Vec<String>,
    pub dt_s: f64,
    /// Start/goal pairs attempted, and those that gave a valid trajectory.
    pub attempted: usize,
    pub valid: usize,
    /// Rejected pairs by the reason of their last seed.
    pub rejected: std::collections::BTreeMap<String, usize>,
    /// Solver iterations over all pairs and seeds (a deterministic measure of work).
    pub iterations: usize,
    pub trajectories: Vec<Trajectory>,
    /// For a sequence: where each step's AKR state sits in the sequence's (`joints`: the robot's
    /// DoFs, then every step's object DoFs in step order).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub steps: Vec<StepLayout>,
}

/// A step's AKR state inside a sequence's: `[robot..., object...]` maps to the sequence's
/// first `robot` DoFs and `object_dofs` DoFs from `object_offset`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct StepLayout {
    pub robot: usize,
    pub object_offset: usize,
    pub object_dofs: usize,
}

impl StepLayout {
    /// The step's AKR state at a sequence state `x`.
    pub fn project(&self, x: &[f64]) -> Vec<f64> {
        let mut y = x[..self.robot].to_vec();
        y.extend_from_slice(&x[self.object_offset..self.object_offset + self.object_dofs]);
        y
    }

    /// `x` (a sequence state) with the robot and this step's object set from `y` (a state of
    /// the step's AKR).
    pub fn lift(&self, x: &[f64], y: &[f64]) -> Vec<f64> {
        let mut z = x.to_vec();
        z[..self.robot].copy_from_slice(&y[..self.robot]);
        z[self.object_offset..self.object_offset + self.object_dofs]
            .copy_from_slice(&y[self.robot..self.robot + self.object_dofs]);
        z
    }
}

/// Start/goal pairs of an IK record: per grasp every start cluster with every goal cluster
/// whose base turns by at most pi, closest first (weighted joint distance), at most `max`.
pub fn pairs(ik: &crate::planning::ik::IkRecord, weights: &[f64], max: usize) -> Vec<(usize, usize, usize)> {
    let mut all: Vec<(f64, usize, usize, usize)> = Vec::new();
    for g in &ik.grasps {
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

/// The `trajectories` stage: inputs role `ik` plus those of [`crate::planning::problem::from_job`];
/// parameters `seed` and `settings` ([`crate::pipeline::TrajoptSettings`]); grasp switching
/// solves its intermediate states with the IK record's own settings. When no single
/// grasp gives a valid trajectory and `grasp_switch` is on, [`crate::planning::switch::plan`] tries.
///
/// With a device ([`TrajectoriesStage::on`]) the start/goal pairs are optimised in batches on
/// it ([`plan_pairs_on`]) and the key carries the device's fingerprint; grasp switching's
/// transitions (frozen object links) stay on the CPU.
#[derive(Default)]
pub struct TrajectoriesStage {
    gpu: Option<std::sync::Arc<crate::planning::gpu::Gpu>>,
}

impl TrajectoriesStage {
    /// The CPU backend.
    pub fn cpu() -> TrajectoriesStage {
        TrajectoriesStage { gpu: None }
    }
    /// The GPU backend on `gpu`.
    pub fn on(gpu: std::sync::Arc<crate::planning::gpu::Gpu>) -> TrajectoriesStage {
        TrajectoriesStage { gpu: Some(gpu) }
    }
}

impl crate::engine::stage::Stage for TrajectoriesStage {
    fn kind(&self) -> crate::engine::stage::StageKind {
        crate::engine::stage::StageKind::Trajectories
    }
    fn version(&self) -> u32 {
        // 2: grasp switching.
        2
    }
    fn device_bound(&self) -> bool {
        self.gpu.is_some()
    }
    fn backend(&self) -> Option<String> {
        self.gpu.as_ref().map(|g| crate::planning::gpu::fingerprint(g))
    }
    fn run(
        &self,
        job: &crate::engine::stage::Job<'_>,
        out: &crate::engine::stage::OutputDir,
    ) -> Result<(), crate::engine::stage::StageError> {
        use crate::engine::stage::StageError;
        use rayon::prelude::*;
        let failed = |e: &dyn std::fmt::Display| StageError::Failed(e.to_string());
        let st: crate::pipeline::TrajoptSettings = job.param("settings")?;
        let cfg = TrajConfig::from_settings(&st);
        if let Some(steps) = job.param_opt::<usize>("steps")? {
            // A sequence: its steps' trajectories joined (on the CPU: transitions freeze links).
            return crate::planning::sequence::run(job, out, steps, &cfg);
        }
        let seed: u64 = job.param("seed")?;
        // A sequence's step tallies nothing; its sequence does.
        let tally = job.param_opt::<bool>("tally")?.unwrap_or(true);
        let ik_in = job
            .inputs_with_role("ik")
            .next()
            .ok_or_else(|| StageError::MissingInput { input: job.id.into(), file: "ik".into() })?;
        let ik: crate::planning::ik::IkRecord =
            serde_json::from_slice(&ik_in.read("ik.json")?).map_err(|e| failed(&e))?;
        let problems = crate::planning::problem::from_job(job)?;
        let weights = problems.first().map(|p| p.record.weights.clone()).unwrap_or_default();
        let todo = pairs(&ik, &weights, st.max_pairs as usize);
        let seeds = st.seeds_per_pair as usize;
        let carries = |jobs: &[PairJob<'_>]| -> Result<Vec<Planned>, String> {
            match &self.gpu {
                None => Ok(jobs.par_iter().map(|j| plan_pair(j.p, j.start, j.goal, &cfg, seeds, j.seed)).collect()),
                Some(gpu) => plan_pairs_on(gpu, jobs, &cfg, seeds).map_err(|e| e.to_string()),
            }
        };
        if problems.first().is_some_and(|p| p.goal_ref.is_some()) {
            // Pick and place: approach, carry (on the backend), place.
            let results =
                crate::planning::pick::plan(&problems, &ik, &todo, &cfg, seed, &carries).map_err(|e| failed(&e))?;
            return write_set(out, &ik, &cfg, todo.len(), results, None, tally);
        }
        let jobs: Vec<PairJob<'_>> = todo
            .iter()
            .enumerate()
            .map(|(k, &(g, i, j))| {
                let sols = &ik.grasps.iter().find(|s| s.grasp == g).expect("pairs come from the record");
                PairJob {
                    p: &problems[g],
                    start: &sols.start.clusters[i],
                    goal: &sols.goal.clusters[j],
                    seed: Rng::derive(seed, k as u64).0,
                }
            })
            .collect();
        let mut results = carries(&jobs).map_err(|e| failed(&e))?;
        for ((r, _), &(_, i, j)) in results.iter_mut().zip(&todo) {
            if let Ok(t) = r {
                t.pair = [i, j];
            }
        }
        // No single grasp carried the object from start to goal: switch grasps on the way.
        let switched = if results.iter().all(|r| r.0.is_err()) && st.grasp_switch {
            let ikcfg = crate::planning::ik::IkConfig::from_settings(&ik.settings, problems.len());
            Some(crate::planning::switch::plan(
                &problems,
                &ik,
                &ikcfg,
                &cfg,
                seeds,
                st.max_pairs as usize,
                Rng::derive(seed, 0x5717c4).0,
            ))
        } else {
            None
        };
        write_set(out, &ik, &cfg, todo.len(), results, switched, tally)
    }
    fn tally(&self) -> Option<&'static str> {
        Some("trajectories")
    }
}

/// Writes `trajectories.json` and the tally from the pairs' outcomes (and a grasp switch's).
fn write_set(
    out: &crate::engine::stage::OutputDir,
    ik: &crate::planning::ik::IkRecord,
    cfg: &TrajConfig,
    attempted: usize,
    results: Vec<Planned>,
    switched: Option<crate::planning::switch::SwitchOutcome>,
    tally: bool,
) -> Result<(), crate::engine::stage::StageError> {
    let mut set = TrajectorySet {
        joints: ik.joints.clone(),
        dt_s: cfg.dt_s,
        attempted,
        valid: 0,
        rejected: Default::default(),
        iterations: results.iter().map(|r| r.1).sum(),
        trajectories: Vec::new(),
        steps: Vec::new(),
    };
    for (r, _) in results {
        match r {
            Ok(t) => set.trajectories.push(t),
            Err(reason) => *set.rejected.entry(reason.to_string()).or_default() += 1,
        }
    }
    if let Some(sw) = switched {
        set.attempted += sw.attempted;
        set.iterations += sw.iterations;
        for (r, n) in sw.rejected {
            *set.rejected.entry(r).or_default() += n;
        }
        set.trajectories.extend(sw.trajectories);
    }
    set.valid = set.trajectories.len();
    write_trajectories(out, &set, tally)
}

/// Writes `trajectories.json` and, when `tally`, the counts the run report adds up.
pub(crate) fn write_trajectories(
    out: &crate::engine::stage::OutputDir,
    set: &TrajectorySet,
    tally: bool,
) -> Result<(), crate::engine::stage::StageError> {
    if tally {
        let counts = serde_json::json!({ "attempted": set.attempted, "valid": set.valid, "rejected": set.rejected });
        out.write(crate::engine::stage::TALLY_FILE, counts.to_string().as_bytes())?;
    }
    out.write(
        "trajectories.json",
        serde_json::to_string(set).map_err(|e| crate::engine::stage::StageError::Failed(e.to_string()))?.as_bytes(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn banded_cholesky_matches_a_dense_solve() {
        let n = 12;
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
            assert!((x[i] - want[i]).abs() < 1e-12);
        }
    }

    #[test]
    fn pairs_share_a_grasp_turn_at_most_pi_and_come_closest_first() {
        use crate::planning::ik::{GraspSolutions, IkRecord, StateSolutions};
        let sols =
            |c: Vec<Vec<f64>>| StateSolutions { attempted: 1, reached: 1, valid: c.len(), iterations: 0, clusters: c };
        let rec = IkRecord {
            joints: vec!["x".into(), "y".into(), "yaw".into()],
            joint: "j".into(),
            start: 0.0,
            goal: 1.0,
            grasps: vec![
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
            ],
            settings: Default::default(),
        };
        let p = pairs(&rec, &[1.0, 1.0, 1.0], 10);
        // (grasp 0, start 1) turns the base by 3.5 rad: dropped. Closest first.
        assert_eq!(p, vec![(1, 0, 0), (0, 0, 0), (1, 0, 1)]);
        assert_eq!(pairs(&rec, &[1.0, 1.0, 1.0], 2).len(), 2);
    }

    #[test]
    fn hermite_passes_through_its_knots_and_rests_at_the_ends() {
        let w = vec![vec![0.0], vec![1.0], vec![3.0], vec![4.0]];
        for (i, p) in w.iter().enumerate() {
            assert!((hermite(&w, 0.5, i as f64 * 0.5)[0] - p[0]).abs() < 1e-12);
        }
        let e = 1e-6;
        assert!((hermite(&w, 0.5, e)[0] - hermite(&w, 0.5, 0.0)[0]).abs() < 1e-9);
    }
}
