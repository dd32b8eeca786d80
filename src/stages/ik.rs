//! `ik/<task>`: batched IK at the task's start and goal states for every grasp, clustered
//! ([`IK_JSON`], an [`IkRecord`]). Inputs roles [`AKR`], [`AKR_SPHERES`], [`ROBOT_SPHERES`] and
//! [`ESDF`] (read into one planning problem per grasp by [`problems`]); parameters `joint`,
//! `start`, `goal`, `seed`, for a pick and place `pick_version` (its key only) and optional
//! `goal_yaw` (`"free"` for an axially symmetric object: the goal placement turns about the
//! object's axis as each solution needs, [`GoalYaw`]), settings
//! `[ik]`. Seeds are split evenly over the grasps. For a pick and place (the field has a goal
//! placement) the start is the object where it rests and the goal the object at its placement,
//! with no joint.

use super::akr::{AKR_JSON, AkrRecord, urdf_file};
use super::esdf::read_field;
use super::spheres::{SPHERES_JSON, SphereSet};
use super::{failed, input};
use crate::base::pose::iso_of;
use crate::engine::stage::{InputArtefact, Job, OutputDir, Stage, StageError, StageKind};
use crate::model::kinematics::Model;
use crate::planning::ik::{self, Found, GoalYaw, GraspSolutions, IkConfig};
use crate::planning::problem::Problem;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

pub(crate) const KIND: StageKind = StageKind::new("ik");

/// Input role: the task's `akr` artefact.
pub(crate) const AKR: &str = "akr";
/// Input role: the AKR's spheres.
pub(crate) const AKR_SPHERES: &str = "akr_spheres";
/// Input role: the robot's spheres.
pub(crate) const ROBOT_SPHERES: &str = "robot_spheres";
/// Input role: the task's field.
pub(crate) const ESDF: &str = "esdf";

/// The IK record.
pub(crate) const IK_JSON: &str = "ik.json";

/// `[ik]`: batched inverse kinematics and clustering.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct IkSettings {
    /// Random seeds per state.
    pub(crate) seeds: u32,
    /// Clusters kept per state.
    pub(crate) clusters: u32,
    pub(crate) max_iterations: u32,
    pub(crate) position_tolerance_m: f64,
    pub(crate) rotation_tolerance_rad: f64,
    /// Clearance every accepted solution keeps from obstacles, metres.
    pub(crate) collision_margin_m: f64,
}

impl Default for IkSettings {
    fn default() -> Self {
        IkSettings {
            seeds: 2000,
            clusters: 16,
            max_iterations: 100,
            position_tolerance_m: 0.005,
            rotation_tolerance_rad: 0.05,
            collision_margin_m: 0.01,
        }
    }
}

impl IkSettings {
    pub(crate) fn bounds(&self) -> Vec<super::Bound> {
        use super::Bound;
        vec![
            Bound::new("seeds", self.seeds, 1.0, 100_000.0),
            Bound::new("clusters", self.clusters, 1.0, 1024.0),
            Bound::new("max_iterations", self.max_iterations, 1.0, 10_000.0),
            Bound::new("position_tolerance_m", self.position_tolerance_m, 1e-5, 0.1),
            Bound::new("rotation_tolerance_rad", self.rotation_tolerance_rad, 1e-4, 1.0),
            Bound::new("collision_margin_m", self.collision_margin_m, 0.0, 0.2),
        ]
    }

    /// The solver's settings, with the seeds split evenly over `grasps` grasps.
    pub(crate) fn config(&self, grasps: usize) -> IkConfig {
        IkConfig {
            seeds: (self.seeds as usize).div_ceil(grasps.max(1)),
            clusters: self.clusters as usize,
            max_iterations: self.max_iterations as usize,
            position_tolerance_m: self.position_tolerance_m,
            rotation_tolerance_rad: self.rotation_tolerance_rad,
            margin_m: self.collision_margin_m,
        }
    }
}

/// `ik.json`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct IkRecord {
    pub(crate) joints: Vec<String>,
    pub(crate) joint: String,
    pub(crate) start: f64,
    pub(crate) goal: f64,
    /// Per grasp file: the start and goal solutions.
    pub grasps: Vec<GraspSolutions>,
    /// The `[ik]` settings these were solved with (grasp switching solves more states alike).
    #[serde(default)]
    pub(crate) settings: IkSettings,
}

impl IkRecord {
    /// What the record found, as the planners take it.
    pub(crate) fn found(&self) -> Found<'_> {
        Found { joint: &self.joint, start: self.start, goal: self.goal, grasps: &self.grasps }
    }

    /// Seeds tried and solutions found, start and goal of every grasp together.
    pub(crate) fn solutions(&self) -> (usize, usize) {
        let seeds = self.grasps.iter().map(|g| g.start.attempted + g.goal.attempted).sum();
        let valid = self.grasps.iter().map(|g| g.start.valid + g.goal.valid).sum();
        (seeds, valid)
    }
}

/// Every grasp's planning problem from a planning stage's inputs (roles [`AKR`], [`AKR_SPHERES`],
/// [`ROBOT_SPHERES`], [`ESDF`]).
pub(crate) fn problems(job: &Job<'_>) -> Result<Vec<Problem>, StageError> {
    problems_of(input(job, AKR)?, input(job, AKR_SPHERES)?, input(job, ROBOT_SPHERES)?, input(job, ESDF)?)
}

/// As [`problems`], from the four artefacts themselves.
pub fn problems_of(
    akr: &InputArtefact,
    akr_spheres: &InputArtefact,
    robot_spheres: &InputArtefact,
    esdf: &InputArtefact,
) -> Result<Vec<Problem>, StageError> {
    let record: AkrRecord = serde_json::from_slice(&akr.read(AKR_JSON)?).map_err(failed)?;
    let akr_spheres: SphereSet = serde_json::from_slice(&akr_spheres.read(SPHERES_JSON)?).map_err(failed)?;
    let robot_spheres: SphereSet = serde_json::from_slice(&robot_spheres.read(SPHERES_JSON)?).map_err(failed)?;
    let (header, field) = read_field(esdf)?;
    let field = Arc::new(field);
    let (placement, goal) = (iso_of(&header.placement), header.goal_placement.as_ref().map(iso_of));
    (0..record.grasps.len())
        .map(|g| {
            let model = Model::from_urdf_file(akr.file(&urdf_file(g))?).map_err(failed)?;
            Problem::new(model, record.clone(), g, &akr_spheres, &robot_spheres, field.clone(), (placement, goal))
                .map_err(failed)
        })
        .collect()
}

pub(crate) fn stage() -> Arc<dyn Stage> {
    Arc::new(Ik)
}

struct Ik;

impl Stage for Ik {
    fn kind(&self) -> StageKind {
        KIND
    }
    fn version(&self) -> u32 {
        // 4: the record carries its settings. 5: an arm joint of more than a turn is seeded
        // and its solutions wrapped within one turn of its home (`planning::ik::wrap_turns`).
        // 6: seeds solved in lock step on the f32 kernel (`planning::lm::lm_batch`).
        6
    }
    fn run(&self, job: &Job<'_>, out: &OutputDir) -> Result<(), StageError> {
        let joint: String = job.param("joint")?;
        let (start, goal): (f64, f64) = (job.param("start")?, job.param("goal")?);
        let seed: u64 = job.param("seed")?;
        let settings: IkSettings = job.param("settings")?;
        let problems = problems(job)?;
        let cfg = settings.config(problems.len());
        let goal_yaw = job.param_opt("goal_yaw")?.unwrap_or(GoalYaw::Kept);
        let grasps =
            ik::solve_task(&problems, &cfg, &joint, (start, goal), goal_yaw, seed).map_err(StageError::Failed)?;
        let joints = problems.first().map(|p| p.record.joints.clone()).unwrap_or_default();
        let record = IkRecord { joints, joint, start, goal, grasps, settings };
        out.write(IK_JSON, serde_json::to_string(&record).map_err(failed)?.as_bytes())
    }
}
