//! `trajectories/<task>`: the task's planned, checked trajectories ([`TRAJECTORIES_JSON`], a
//! [`TrajectorySet`]) and the counts the run report adds up ([`TALLY_FILE`]). Inputs role [`IK`]
//! plus those of [`super::ik::problems`]; parameters `seed`, settings `[trajopt]`, `pick_version`
//! (pick and place) and `tally` (false for a sequence's step: its sequence counts). Planning is
//! `crate::planning::task`'s; grasp switching solves its intermediate states with the IK record's
//! own settings.
//!
//! A sequence's `trajectories/<sequence>` (parameter `steps`: how many) joins its steps'
//! trajectories instead (`crate::planning::sequence`): inputs role [`ROBOT_SPHERES`], then per step
//! in order [`STEP_TRAJECTORIES`], [`STEP_AKR`], [`STEP_AKR_SPHERES`] and [`STEP_ESDF`]; its joint
//! names are `step<k>/<AKR joint>` for the objects' DoFs.
//!
//! With a device ([`on`]) the start/goal pairs are optimised in batches on it, every other
//! optimisation (grasp switching's and a rescue's segments and transitions, pick and place's
//! approach and place, a sequence's join) one at a time on it (`gpu::Run`), and the key carries
//! the device's fingerprint; a failure on the device fails the artefact.

use super::akr::{AKR_JSON, AkrRecord};
use super::esdf::read_obstacles;
use super::ik::{ESDF, IK_JSON, IkRecord, problems, problems_of};
use super::{failed, input};
use crate::engine::stage::{InputArtefact, Job, OutputDir, Stage, StageError, StageKind, TALLY_FILE};
use crate::geometry::exact::mesh_solids;
use crate::planning::certify::{Obstacle, SequenceCertifier, TaskCertifier, certify_sequence, certify_task};
use crate::planning::gpu::{self, Gpu};
use crate::planning::pair::{PairJob, plan_pair};
use crate::planning::sequence::{self, Step};
use crate::planning::task::{TaskSettings, plan_task};
use crate::planning::trajectory::{Planned, StepLayout};
use crate::planning::trajopt::{Evaluator, TrajConfig};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

pub const KIND: StageKind = StageKind::new("trajectories");

/// Input role: the task's IK record.
pub(crate) const IK: &str = "ik";
/// Input role of a sequence: the robot's spheres.
pub(crate) const ROBOT_SPHERES: &str = super::ik::ROBOT_SPHERES;
/// Input roles of a sequence, one each per step in order.
pub(crate) const STEP_TRAJECTORIES: &str = "step_trajectories";
pub(crate) const STEP_AKR: &str = "step_akr";
pub(crate) const STEP_AKR_SPHERES: &str = "step_akr_spheres";
pub(crate) const STEP_ESDF: &str = "step_esdf";

/// The trajectories.
pub(crate) const TRAJECTORIES_JSON: &str = "trajectories.json";

/// The section of the run report the stage's counts go in.
pub(crate) const TALLY: &str = "trajectories";

/// Compute backend for the planner.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum Backend {
    Auto,
    Cpu,
    Gpu,
}

/// Most waypoints one task optimises at once (steps x seeds per pair x pairs).
pub(crate) const MAX_TASK_WAYPOINTS: u64 = 1 << 20;

/// `[trajopt]`: trajectory optimisation and post-processing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct TrajoptSettings {
    /// Waypoints per trajectory (the paper: 32).
    pub(crate) steps: u32,
    /// Noisy straight-line seeds per start/goal pair.
    pub(crate) seeds_per_pair: u32,
    /// Upper bound on start/goal pairs per task.
    pub(crate) max_pairs: u32,
    pub(crate) iterations: u32,
    /// Time step after time-parameterisation, seconds.
    pub(crate) dt_s: f64,
    /// Safety margin to obstacles, metres.
    pub(crate) collision_margin_m: f64,
    /// Post-processing: largest translational deviation of the object tip, metres.
    pub(crate) max_tip_translation_m: f64,
    /// Post-processing: largest rotational deviation of the object tip, radians.
    pub(crate) max_tip_rotation_rad: f64,
    /// The planner's backend when the command line names none. Not a parameter of any
    /// artefact: what ran enters the key as the stage's backend fingerprint instead.
    #[serde(skip_serializing)]
    pub(crate) backend: Backend,
    /// Switch grasps on the way when no single grasp reaches from start to goal, and try a failed
    /// pair again through a switch half-way (paper 4.3; `planning::rescue`).
    pub(crate) grasp_switch: bool,
    /// The CPU backend's evaluation: `kernel` (blocked f32) or `reference` (f64).
    pub(crate) evaluator: Evaluator,
}

impl Default for TrajoptSettings {
    fn default() -> Self {
        TrajoptSettings {
            steps: 32,
            seeds_per_pair: 4,
            max_pairs: 64,
            iterations: 100,
            dt_s: 0.05,
            collision_margin_m: 0.01,
            max_tip_translation_m: 0.01,
            max_tip_rotation_rad: 0.05,
            backend: Backend::Cpu,
            grasp_switch: true,
            evaluator: Evaluator::Kernel,
        }
    }
}

impl TrajoptSettings {
    pub(crate) fn bounds(&self) -> Vec<super::Bound> {
        use super::Bound;
        vec![
            Bound::new("steps", self.steps, 3.0, 512.0),
            Bound::new("seeds_per_pair", self.seeds_per_pair, 1.0, 64.0),
            Bound::new("max_pairs", self.max_pairs, 1.0, 4096.0),
            Bound::new("iterations", self.iterations, 1.0, 10_000.0),
            Bound::new("dt_s", self.dt_s, 0.001, 1.0),
            Bound::new("collision_margin_m", self.collision_margin_m, 0.0, 0.2),
            Bound::new("max_tip_translation_m", self.max_tip_translation_m, 1e-4, 0.5),
            Bound::new("max_tip_rotation_rad", self.max_tip_rotation_rad, 1e-4, 1.0),
        ]
    }

    /// Whether one task's optimisation batch (every waypoint of every seed of every pair) fits
    /// [`MAX_TASK_WAYPOINTS`].
    pub(crate) fn budget(&self) -> Result<(), String> {
        let n = self.steps as u64 * self.seeds_per_pair as u64 * self.max_pairs as u64;
        if n > MAX_TASK_WAYPOINTS {
            return Err(format!(
                "steps x seeds_per_pair x max_pairs = {n} waypoints per task, over the budget of {MAX_TASK_WAYPOINTS}"
            ));
        }
        Ok(())
    }

    /// The optimiser's settings.
    pub(crate) fn config(&self) -> TrajConfig {
        TrajConfig {
            steps: self.steps.max(3) as usize,
            iterations: self.iterations as usize,
            margin_m: self.collision_margin_m,
            dt_s: self.dt_s,
            max_tip_translation_m: self.max_tip_translation_m,
            max_tip_rotation_rad: self.max_tip_rotation_rad,
            evaluator: self.evaluator,
            device: None,
        }
    }
}

pub use crate::planning::trajectory::TrajectorySet;

/// The optimiser's settings under the default `[trajopt]` (the paper's 32 waypoints, 100
/// iterations, a 1 cm margin, 50 ms steps, the tip within 1 cm and 0.05 rad, the kernel).
pub fn default_config() -> TrajConfig {
    TrajoptSettings::default().config()
}

/// The version of a sequence's join (parameter `join_version`): bumping it rebuilds sequences
/// without rebuilding every task's trajectories.
pub(crate) use crate::planning::sequence::VERSION as JOIN_VERSION;
/// The version of pick and place's phases (parameter `pick_version` of pick-and-place tasks):
/// bumping it rebuilds those and the sequences ending in one, nothing else.
pub(crate) use crate::planning::pick::VERSION as PICK_VERSION;

/// The trajectory set of a `trajectories` artefact.
pub fn read_set(input: &InputArtefact) -> Result<TrajectorySet, StageError> {
    serde_json::from_slice(&input.read(TRAJECTORIES_JSON)?).map_err(failed)
}

/// The CPU backend.
pub(crate) fn stage() -> Arc<dyn Stage> {
    Arc::new(Trajectories { gpu: None })
}

/// The stage on the GPU backend `gpu`.
pub fn on(gpu: Arc<Gpu>) -> Arc<dyn Stage> {
    Arc::new(Trajectories { gpu: Some(gpu) })
}

struct Trajectories {
    gpu: Option<Arc<Gpu>>,
}

impl Stage for Trajectories {
    fn kind(&self) -> StageKind {
        KIND
    }
    fn version(&self) -> u32 {
        // 2: grasp switching. 3: the exact-geometry certificate. 4: the f32 kernel. 5: the
        // optimiser stops at a 1e-3 relative decrease (was 1e-4). 6: seeds walked onto the
        // constraint, a goal on another branch replaced by its start's walk (`planning::walk`).
        // 7: knots spaced per segment (`planning::postprocess::retime`). 8: a failed pair
        // tried again through a switch half-way (`planning::rescue`). 9: so is a pair whose
        // trajectory the exact geometry rejects. 10: an object left standing is frozen into the
        // model, so transitions run on the f32 kernel (were f64) and on the device.
        10
    }
    fn device_bound(&self) -> bool {
        self.gpu.is_some()
    }
    fn backend(&self) -> Option<String> {
        self.gpu.as_ref().map(|g| gpu::fingerprint(g))
    }
    fn run(&self, job: &Job<'_>, out: &OutputDir) -> Result<(), StageError> {
        let st: TrajoptSettings = job.param("settings")?;
        let mut cfg = st.config();
        // On a device every optimisation runs there: the batched pairs and the single segments
        // and transitions (switches, rescues, pick and place, a sequence's join) alike.
        let run = self.gpu.as_ref().map(|g| Arc::new(gpu::Run::new(Arc::clone(g))));
        cfg.device = run.clone().map(|r| r as Arc<dyn crate::planning::trajopt::Device>);
        let device_failed = || match run.as_ref().and_then(|r| r.failure()) {
            Some(e) => Err(StageError::Failed(format!("the GPU backend: {e}"))),
            None => Ok(()),
        };
        if let Some(steps) = job.param_opt::<usize>("steps")? {
            // A sequence: its steps' trajectories joined.
            let joined = join_sequence(job, out, steps, &cfg);
            device_failed()?;
            return joined;
        }
        let seed: u64 = job.param("seed")?;
        // A sequence's step tallies nothing; its sequence does.
        let tally = job.param_opt::<bool>("tally")?.unwrap_or(true);
        let ik: IkRecord = serde_json::from_slice(&input(job, IK)?.read(IK_JSON)?).map_err(failed)?;
        let problems = problems(job)?;
        let seeds = st.seeds_per_pair as usize;
        let backend = |jobs: &[PairJob<'_>]| -> Result<Vec<Planned>, String> {
            match &self.gpu {
                None => Ok(jobs.par_iter().map(|j| plan_pair(j.p, j.start, j.goal, &cfg, seeds, j.seed)).collect()),
                Some(gpu) => gpu::plan_pairs_on(gpu, jobs, &cfg, seeds).map_err(|e| e.to_string()),
            }
        };
        let settings = TaskSettings {
            max_pairs: st.max_pairs as usize,
            seeds,
            grasp_switch: st.grasp_switch,
            ik: ik.settings.config(problems.len()),
        };
        let obstacles = exact_obstacles(input(job, ESDF)?, true)?;
        let certifier = TaskCertifier::new(&problems, obstacles).map_err(failed)?;
        let exact = |t: &mut crate::planning::trajectory::Trajectory| certifier.as_ref().is_some_and(|c| c.holds(t));
        let mut outcome = plan_task(&problems, ik.found(), &cfg, &settings, seed, &backend, &exact).map_err(failed)?;
        device_failed()?;
        let record = certify_task(&mut outcome, certifier.as_ref()).map_err(failed)?;
        let mut set = TrajectorySet::of(ik.joints.clone(), cfg.dt_s, outcome, Vec::new());
        set.certificate = Some(record);
        write_set(out, &set, tally)
    }
    fn tally(&self) -> Option<&'static str> {
        Some(TALLY)
    }
}

/// Writes `trajectories.json` and, when `tally`, the counts the run report adds up.
fn write_set(out: &OutputDir, set: &TrajectorySet, tally: bool) -> Result<(), StageError> {
    if tally {
        let pairs = set.certificate.as_ref().map(|c| c.penetrations.clone()).unwrap_or_default();
        let counts = serde_json::json!({
            "attempted": set.attempted,
            "valid": set.valid,
            "rejected": set.rejected,
            "exact_penetration_pairs": pairs,
        });
        out.write(TALLY_FILE, counts.to_string().as_bytes())?;
    }
    out.write(TRAJECTORIES_JSON, serde_json::to_string(set).map_err(failed)?.as_bytes())
}

/// The obstacles of an `esdf` artefact as exact solids (with a sequence's other objects when
/// `others`).
pub fn exact_obstacles(esdf: &InputArtefact, others: bool) -> Result<Vec<Obstacle>, StageError> {
    let mut out = Vec::new();
    for o in read_obstacles(esdf)?.into_iter().filter(|o| others || !o.other) {
        for solid in mesh_solids(&o.name, &o.mesh).map_err(failed)? {
            out.push(Obstacle { name: o.name.clone(), solid });
        }
    }
    Ok(out)
}

/// A sequence's steps joined into one trajectory per chain.
fn join_sequence(job: &Job<'_>, out: &OutputDir, n: usize, cfg: &TrajConfig) -> Result<(), StageError> {
    let role = |r: &'static str| -> Result<Vec<&InputArtefact>, StageError> {
        let v: Vec<_> = job.inputs_with_role(r).collect();
        if v.len() == n {
            Ok(v)
        } else {
            Err(StageError::Param { name: "steps".into(), message: format!("{n} steps but {} `{r}` inputs", v.len()) })
        }
    };
    let (trajs, akrs, spheres, fields) =
        (role(STEP_TRAJECTORIES)?, role(STEP_AKR)?, role(STEP_AKR_SPHERES)?, role(STEP_ESDF)?);
    let robot_spheres = input(job, ROBOT_SPHERES)?;
    let mut steps = Vec::new();
    let mut joints: Vec<String> = Vec::new();
    let (mut vel, mut acc) = (Vec::new(), Vec::new());
    for k in 0..n {
        let record: AkrRecord = serde_json::from_slice(&akrs[k].read(AKR_JSON)?).map_err(failed)?;
        let problems = problems_of(akrs[k], spheres[k], robot_spheres, fields[k])?;
        let set = read_set(trajs[k])?;
        let r = record.base + record.arm;
        if k == 0 {
            joints.extend_from_slice(&record.joints[..r]);
            vel.extend_from_slice(&record.velocity[..r]);
            acc.extend_from_slice(&record.acceleration[..r]);
        } else if record.joints[..r] != joints[..r] {
            return Err(failed(format!(
                "step {k}'s AKR moves other robot joints than step 0's ({:?} against {:?})",
                &record.joints[..r],
                &joints[..r]
            )));
        }
        if (set.dt_s - cfg.dt_s).abs() > 1e-12 {
            return Err(failed(format!("step {k} was timed at {} s, the sequence at {} s", set.dt_s, cfg.dt_s)));
        }
        let layout = StepLayout { robot: r, object_offset: joints.len(), object_dofs: record.object };
        joints.extend(record.joints[r..].iter().map(|j| format!("step{k}/{j}")));
        vel.extend_from_slice(&record.velocity[r..]);
        acc.extend_from_slice(&record.acceleration[r..]);
        steps.push(Step { problems, trajectories: set.trajectories, layout });
    }
    // The scene without the sequence's objects: each step's AKR poses its own. A transition
    // into step k is checked against steps ..=k (later objects stand in the planner's field);
    // the joined trajectories against all of them.
    let obstacles = exact_obstacles(fields[0], false)?;
    let through: Vec<Option<SequenceCertifier>> = (1..=n)
        .map(|k| SequenceCertifier::new(&steps[..k], obstacles.clone()))
        .collect::<Result<_, _>>()
        .map_err(failed)?;
    let holds = |k: usize, x: &[Vec<f64>], l: &[crate::planning::trajectory::StepLabel], part: std::ops::Range<usize>| {
        match through[k].as_ref().map(|c| c.check(x, l, part)) {
            None | Some(Ok(Ok(_))) => Ok(()),
            Some(Ok(Err(_))) => Err(crate::planning::certify::REASON),
            Some(Err(_)) => Err("unposed"),
        }
    };
    let mut outcome = sequence::join(&steps, &vel, &acc, cfg, &holds);
    let record = certify_sequence(&mut outcome, through.last().and_then(|c| c.as_ref())).map_err(failed)?;
    let layouts = steps.into_iter().map(|s| s.layout).collect();
    let mut set = TrajectorySet::of(joints, cfg.dt_s, outcome, layouts);
    set.certificate = Some(record);
    write_set(out, &set, true)
}
