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
/// the robot at rest before and after), or None if no knot spacing within [`STRETCHES`] tries
/// satisfies them.
///
/// Knots are spaced per segment (non-uniform): each segment starts at the time its own
/// velocity and acceleration need, and only the segments around a sample that breaks a limit
/// are stretched. With one spacing for all, the ramp from rest at either end (where a Hermite
/// spline with zero end tangents accelerates hardest) set the pace of the whole trajectory.
pub(crate) fn retime(p: &Problem, w: &[Vec<f64>], dt: f64) -> Option<Vec<Vec<f64>>> {
    let (vel, acc) = (&p.record.velocity, &p.record.acceleration);
    let mut h = spacing(w, dt, vel, acc);
    for _ in 0..STRETCHES {
        // Whole samples: every spacing scaled up alike so the last knot falls on a sample.
        let total: f64 = h.iter().sum();
        let samples = (total / dt - 1e-9).ceil().max(1.0) as usize + 1;
        let scale = (samples - 1) as f64 * dt / total;
        let knots: Vec<f64> = h.iter().map(|v| v * scale).collect();
        let spline = Spline::new(w, &knots);
        // The spline may overshoot a limit that a waypoint touches by a hair: clamp (the
        // velocity and acceleration checks below see the clamped samples).
        // The last sample is the goal itself (the summed spacings may miss it by an ulp).
        let out: Vec<Vec<f64>> = (0..samples)
            .map(|k| {
                let mut x = if k + 1 == samples { w[w.len() - 1].clone() } else { spline.at(k as f64 * dt) };
                p.clamp(&mut x);
                x
            })
            .collect();
        let broken = broken_samples(&out, dt, vel, acc);
        if broken.is_empty() {
            return Some(out);
        }
        let mut stretched = vec![false; h.len()];
        for k in broken {
            for j in k.saturating_sub(1)..=(k + 1).min(samples - 1) {
                stretched[spline.segment(j as f64 * dt)] = true;
            }
        }
        h.iter_mut().zip(&stretched).filter(|(_, s)| **s).for_each(|(v, _)| *v *= STRETCH);
        even_out(&mut h);
    }
    None
}

/// Most rounds of stretching in [`retime`], and the factor of each.
const STRETCHES: usize = 80;
const STRETCH: f64 = 1.15;
/// Most ratio between neighbouring segments' durations (a spline whose knots jump in spacing
/// overshoots between them).
const NEIGHBOUR_RATIO: f64 = 1.5;

/// Each segment's first duration: the time its motion takes at the velocity limits, the time
/// the change of direction at its knots takes at the acceleration limits (from rest at the
/// ends, where the tangent is zero: a Hermite segment from rest accelerates at up to
/// `6 |w1 - w0| / h^2`), and at least half a sample.
fn spacing(w: &[Vec<f64>], dt: f64, vel: &[f64], acc: &[f64]) -> Vec<f64> {
    let t = w.len();
    let mut h: Vec<f64> = (0..t - 1)
        .map(|i| {
            let mut v: f64 = 0.5 * dt;
            for d in 0..vel.len() {
                let step = (w[i + 1][d] - w[i][d]).abs();
                v = v.max(step / vel[d]);
                if i == 0 || i == t - 2 {
                    v = v.max((6.0 * step / acc[d]).sqrt());
                }
                for k in [i, i + 1] {
                    if k >= 1 && k + 1 < t {
                        v = v.max(((w[k + 1][d] - 2.0 * w[k][d] + w[k - 1][d]).abs() / acc[d]).sqrt());
                    }
                }
            }
            v
        })
        .collect();
    even_out(&mut h);
    h
}

/// Raises durations until no segment is more than [`NEIGHBOUR_RATIO`] shorter than a neighbour.
fn even_out(h: &mut [f64]) {
    for i in 1..h.len() {
        h[i] = h[i].max(h[i - 1] / NEIGHBOUR_RATIO);
    }
    for i in (0..h.len().saturating_sub(1)).rev() {
        h[i] = h[i].max(h[i + 1] / NEIGHBOUR_RATIO);
    }
}

/// The samples of `x` (non-empty; at rest before the first and after the last) where a
/// velocity (to the next sample) or an acceleration breaks its limit, as indices into `x`.
fn broken_samples(x: &[Vec<f64>], dt: f64, vel: &[f64], acc: &[f64]) -> Vec<usize> {
    let last = x.len() - 1;
    let at = |k: usize| &x[k.min(last)];
    (0..x.len())
        .filter(|&k| {
            let (a, b, c) = (&x[k.saturating_sub(1)], &x[k], at(k + 1));
            (0..vel.len()).any(|d| {
                (c[d] - b[d]).abs() / dt > vel[d] * (1.0 + 1e-9)
                    || (c[d] - 2.0 * b[d] + a[d]).abs() / (dt * dt) > acc[d] * (1.0 + 1e-9)
            })
        })
        .collect()
}

/// A cubic Hermite spline through waypoints with its own duration per segment: tangents from
/// the three-point derivative of non-uniform knots (Catmull-Rom when evenly spaced), zero at
/// both ends.
struct Spline<'a> {
    w: &'a [Vec<f64>],
    /// Each knot's time, seconds.
    times: Vec<f64>,
    /// Each knot's velocity per DoF (per second).
    tangents: Vec<Vec<f64>>,
}

impl<'a> Spline<'a> {
    fn new(w: &'a [Vec<f64>], h: &[f64]) -> Spline<'a> {
        let t = w.len();
        let times: Vec<f64> = std::iter::once(0.0)
            .chain(h.iter().scan(0.0, |s, v| {
                *s += v;
                Some(*s)
            }))
            .collect();
        let tangents = (0..t)
            .map(|k| {
                (0..w[0].len())
                    .map(|d| {
                        if k == 0 || k == t - 1 {
                            return 0.0;
                        }
                        let (a, b) = (h[k - 1], h[k]);
                        let (before, after) = ((w[k][d] - w[k - 1][d]) / a, (w[k + 1][d] - w[k][d]) / b);
                        (b * before + a * after) / (a + b)
                    })
                    .collect()
            })
            .collect();
        Spline { w, times, tangents }
    }

    /// The segment that time `time` falls in.
    fn segment(&self, time: f64) -> usize {
        let last = self.w.len() - 2;
        self.times[1..].partition_point(|&k| k <= time).min(last)
    }

    fn at(&self, time: f64) -> Vec<f64> {
        let i = self.segment(time);
        let h = self.times[i + 1] - self.times[i];
        let s = ((time - self.times[i]) / h).clamp(0.0, 1.0);
        let (h00, h10, h01, h11) = (
            2.0 * s * s * s - 3.0 * s * s + 1.0,
            s * s * s - 2.0 * s * s + s,
            -2.0 * s * s * s + 3.0 * s * s,
            s * s * s - s * s,
        );
        let (w, m) = (self.w, &self.tangents);
        (0..w[0].len()).map(|d| h00 * w[i][d] + h10 * h * m[i][d] + h01 * w[i + 1][d] + h11 * h * m[i + 1][d]).collect()
    }
}

/// [`within_limits`] with the robot at rest before the first sample and after the last (each
/// end sample held one step more): a trajectory that starts or stops may not jump.
pub(crate) fn within_limits_at_rest(x: &[Vec<f64>], dt: f64, vel: &[f64], acc: &[f64]) -> bool {
    x.is_empty() || broken_samples(x, dt, vel, acc).is_empty()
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
    fn the_spline_passes_through_its_knots_and_rests_at_the_ends() {
        let w = vec![vec![0.0], vec![1.0], vec![3.0], vec![4.0]];
        let h = [0.5, 1.0, 0.25];
        let spline = Spline::new(&w, &h);
        let mut time = 0.0;
        for (i, p) in w.iter().enumerate() {
            assert!((spline.at(time)[0] - p[0]).abs() < 1e-12, "knot {i} at {time}: {:?}", spline.at(time));
            time += h.get(i).copied().unwrap_or(0.0);
        }
        let e = 1e-6;
        assert!((spline.at(e)[0] - spline.at(0.0)[0]).abs() < 1e-9);
        assert!((spline.at(1.75 - e)[0] - spline.at(1.75)[0]).abs() < 1e-9);
        // Evenly spaced, the tangents are Catmull-Rom's.
        let even = Spline::new(&w, &[0.5; 3]);
        assert!((even.tangents[1][0] - 0.5 * (3.0 - 0.0) / 0.5).abs() < 1e-12);
    }

    /// Waypoints evenly along a line, 2 m in all, with a velocity limit of 1 m/s and an
    /// acceleration limit of 2 m/s^2: the fastest motion from rest to rest takes 2 + 0.5 s (a
    /// trapezoid). One knot spacing for all would pace every segment by the ramp from rest.
    #[test]
    fn knots_are_spaced_per_segment_and_the_limits_hold() {
        let mut q = crate::planning::fixture::problem(&[0.0; 7]);
        let n = q.n;
        q.record.velocity = vec![1.0; n];
        q.record.acceleration = vec![2.0; n];
        let w: Vec<Vec<f64>> = (0..32).map(|i| vec![2.0 * i as f64 / 31.0; n]).collect();
        q.lower = vec![-10.0; n];
        q.upper = vec![10.0; n];
        let dt = 0.05;
        let x = retime(&q, &w, dt).expect("timed");
        assert!(within_limits_at_rest(&x, dt, &q.record.velocity, &q.record.acceleration));
        assert_eq!((x[0][0], x.last().unwrap()[0]), (0.0, 2.0), "the ends are the waypoints' own");
        let duration = (x.len() - 1) as f64 * dt;
        // Uniform knots would need sqrt(6 * (2 / 31) / 2) = 0.44 s a segment: 13.6 s.
        assert!(duration > 2.5 && duration < 5.0, "{duration} s");
    }
}
