//! A planned trajectory as every later stage sees it: samples at the fixed `dt`, the grasp held
//! per stretch, its metrics; and where a sequence step's state sits in a sequence's.

use crate::planning::postprocess::{Metrics, Reason};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A pair's outcome: its trajectory or the reason its last seed failed, and the iterations spent.
pub type Planned = (Result<Trajectory, Reason>, usize);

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
    /// Its exact-geometry certificate (`crate::planning::certify`), once it has passed it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exact: Option<Certificate>,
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
    pub(crate) fn grasp_uses(&self) -> Vec<(usize, usize)> {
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
    pub(crate) fn grasps_used(&self) -> Vec<usize> {
        let mut out = vec![self.grasp];
        for g in self.segments.iter().filter_map(|s| s.grasp) {
            if !out.contains(&g) {
                out.push(g);
            }
        }
        out
    }
}

/// A step's AKR state inside a sequence's: `[robot..., object...]` maps to the sequence's
/// first `robot` DoFs and `object_dofs` DoFs from `object_offset`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct StepLayout {
    pub(crate) robot: usize,
    pub(crate) object_offset: usize,
    pub(crate) object_dofs: usize,
}

/// A sample of a sequence: its step, and the grasp held there (None while released).
pub(crate) type StepLabel = (usize, Option<usize>);

impl StepLayout {
    /// The step's AKR state at a sequence state `x`.
    pub fn project(&self, x: &[f64]) -> Vec<f64> {
        let mut y = x[..self.robot].to_vec();
        y.extend_from_slice(&x[self.object_offset..self.object_offset + self.object_dofs]);
        y
    }

    /// `x` (a sequence state) with the robot and this step's object set from `y` (a state of
    /// the step's AKR).
    pub(crate) fn lift(&self, x: &[f64], y: &[f64]) -> Vec<f64> {
        let mut z = x.to_vec();
        z[..self.robot].copy_from_slice(&y[..self.robot]);
        z[self.object_offset..self.object_offset + self.object_dofs]
            .copy_from_slice(&y[self.robot..self.robot + self.object_dofs]);
        z
    }
}

/// What planning a task (or a grasp switch, or a sequence's join) gave: its valid trajectories,
/// how many start/goal pairs (or chains) it attempted, why the others were rejected (by the
/// reason of their last try) and the solver iterations it spent (a deterministic measure of work).
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct Outcome {
    pub(crate) trajectories: Vec<Trajectory>,
    pub(crate) attempted: usize,
    pub(crate) rejected: BTreeMap<String, usize>,
    pub(crate) iterations: usize,
}

impl Outcome {
    /// The outcome of `attempted` pairs planned into `results`.
    pub(crate) fn of_pairs(attempted: usize, results: Vec<Planned>) -> Outcome {
        let mut out = Outcome { attempted, ..Outcome::default() };
        for (r, spent) in results {
            out.iterations += spent;
            match r {
                Ok(t) => out.trajectories.push(t),
                Err(reason) => *out.rejected.entry(reason.to_string()).or_default() += 1,
            }
        }
        out
    }

    /// Adds what `other` attempted, rejected, spent and found (its trajectories after these).
    pub(crate) fn absorb(&mut self, other: Outcome) {
        self.attempted += other.attempted;
        self.iterations += other.iterations;
        for (r, n) in other.rejected {
            *self.rejected.entry(r).or_default() += n;
        }
        self.trajectories.extend(other.trajectories);
    }
}

/// A task's planned trajectories with what planning them cost: the content of a `trajectories`
/// artefact (`trajectories.json`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TrajectorySet {
    pub joints: Vec<String>,
    pub dt_s: f64,
    /// Start/goal pairs attempted, and those that gave a valid trajectory.
    pub attempted: usize,
    pub valid: usize,
    /// Rejected pairs by the reason of their last seed.
    pub rejected: BTreeMap<String, usize>,
    /// Solver iterations over all pairs and seeds (a deterministic measure of work).
    pub iterations: usize,
    pub trajectories: Vec<Trajectory>,
    /// For a sequence: where each step's AKR state sits in the sequence's (`joints`: the robot's
    /// DoFs, then every step's object DoFs in step order).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub steps: Vec<StepLayout>,
    /// How the trajectories were certified against exact geometry.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub certificate: Option<CertificateRecord>,
}

/// Where an episode comes closest to touching anything, exactly.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Certificate {
    /// Smallest exact clearance over every checked pair, sample and sub-step, m (contact within
    /// the touching tolerance counts as 0).
    pub min_exact_clearance_m: f64,
    /// The pair where it is smallest.
    pub links: [String; 2],
}

/// A pair the certificate does not check, and why.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Excused {
    pub links: [String; 2],
    pub why: String,
}

/// What the exact-geometry certificate of a set checked with (`crate::planning::certify`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct CertificateRecord {
    /// Clearances within this of zero are contact, m.
    pub touch_m: f64,
    /// Between checked points a link moves at most this fraction of its smallest dimension.
    pub step_fraction: f64,
    /// A mesh shell within this of its convex hull is taken as convex, m.
    pub hull_tolerance_m: f64,
    /// Pairs not checked, and why.
    pub excused: Vec<Excused>,
    /// Trajectories rejected for penetrating, by link pair (`a | b`).
    pub penetrations: BTreeMap<String, usize>,
    /// The deepest penetration (m) found of each of those pairs.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub deepest_m: BTreeMap<String, f64>,
}

impl TrajectorySet {
    pub(crate) fn of(joints: Vec<String>, dt_s: f64, o: Outcome, steps: Vec<StepLayout>) -> TrajectorySet {
        let valid = o.trajectories.len();
        let Outcome { trajectories, attempted, rejected, iterations } = o;
        TrajectorySet { joints, dt_s, attempted, valid, rejected, iterations, trajectories, steps, certificate: None }
    }
}
