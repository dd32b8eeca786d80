//! Time parameterisation and post-processing (paper 4.4) of optimised waypoints.
//!
//! [`retime`]: a cubic Hermite spline through the waypoints (zero velocity at both ends) is
//! sampled at the fixed `dt`, its knot spacing stretched until every velocity and acceleration
//! limit holds on the samples. [`check`] then re-verifies every sample and names the first reason
//! it fails. [`finish`] is both after a cheap screen on the waypoints themselves.
//!
//! Units: metres, radians, seconds.

// Index loops over waypoints and DoFs read more plainly than iterator chains in this numeric code.
#![allow(clippy::needless_range_loop)]

use crate::geometry::collision::Clearance;
use crate::geometry::collision::Posed;
use crate::planning::problem::Problem;
use crate::planning::trajopt::TrajConfig;
use serde::{Deserialize, Serialize};

/// A trajectory's samples and metrics, or why it was discarded.
pub(crate) type Finished = Result<(Vec<Vec<f64>>, Metrics), Reason>;

/// Samples of `w` at fixed `dt` (first sample = start, last = goal, all limits respected with
/// the robot at rest before and after), or None if no stretch within 40 tries satisfies them.
pub(crate) fn retime(p: &Problem, w: &[Vec<f64>], dt: f64) -> Option<Vec<Vec<f64>>> {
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
    pub(crate) base_effort_m: f64,
    /// Summed absolute arm joint motion, radians.
    pub(crate) arm_effort_rad: f64,
    pub(crate) duration_s: f64,
    pub(crate) iterations: usize,
    /// Seeds tried for this pair before this one was valid.
    pub(crate) seed: usize,
    pub(crate) max_tip_translation_m: f64,
    pub(crate) max_tip_rotation_rad: f64,
    /// Smallest clearance to the world over all samples and sub-steps, metres.
    pub(crate) min_clearance_m: f64,
}

/// Why a trajectory was discarded.
pub(crate) type Reason = &'static str;

/// Post-processing: re-checks every sample of `x` (fixed `dt`) against the tip thresholds,
/// limits, velocity and acceleration bounds, and collision (at the samples with the margin; at
/// sub-steps of at most 1 cm of sphere motion between them without it).
pub(crate) fn check(p: &Problem, x: &[Vec<f64>], cfg: &TrajConfig) -> Result<Metrics, Reason> {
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
pub(crate) const SUBSTEP_M: f64 = 0.01;

/// After optimisation: the screen on the waypoints, timing and post-processing.
pub(crate) fn finish(p: &Problem, w: &[Vec<f64>], cfg: &TrajConfig) -> Finished {
    // Cheap screen on the waypoints before timing and the fine checks.
    screen(p, w, cfg)?;
    let x = retime(p, w, cfg.dt_s).ok_or("retime")?;
    let m = check(p, &x, cfg)?;
    Ok((x, m))
}

#[cfg(test)]
mod tests {
    use super::*;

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
