//! `akr/<robot>/<object>/<handle>` (`...@<joint>=<start>` for tasks that start away from zero):
//! one self-contained AKR URDF per grasp the handle affords at the task's start state, and
//! [`AKR_JSON`] ([`AkrRecord`]). Inputs role [`ROBOT`] (the description TOML; its URDFs and meshes
//! are further inputs), [`OBJECT`] (a `scale_object` artefact) and optionally [`GRASPS`] (a grasp
//! file that replaces the generated grasps); parameters `handle` and `state` (`joint`, `value`:
//! the object state the grasps must hold at, the task's start).

use super::scale_object::{GRASPS as RIGID_GRASPS, OBJECT_URDF};
use super::{failed, input, pretty, write_files};
use crate::base::files::Files;
use crate::base::pose::pose7;
use crate::engine::stage::{Job, OutputDir, Stage, StageError, StageKind};
use crate::model::akr::{self, Akr};
use crate::model::kinematics::{Model, Source};
use crate::model::robot::Robot;
use crate::model::urdf::SelfContained;
use crate::world::grasp::{GraspFile, handle_grasps};
use std::sync::Arc;

pub(crate) use crate::model::akr::{AkrRecord, urdf_file};

pub(crate) const KIND: StageKind = StageKind::new("akr");

/// Input role: the robot's description TOML.
pub(crate) const ROBOT: &str = "robot";
/// Input role: the object (a `scale_object` artefact).
pub(crate) const OBJECT: &str = "object";
/// Input role: a grasp file replacing the generated grasps.
pub(crate) const GRASPS: &str = "grasps";

/// The AKR's record: joint order, DoF groups, limits, weights, grasps.
pub(crate) use crate::model::akr::RECORD as AKR_JSON;

pub(crate) fn stage() -> Arc<dyn Stage> {
    Arc::new(AkrStage)
}

/// The object state a task's grasps are generated for.
#[derive(serde::Deserialize)]
struct GraspState {
    joint: String,
    value: f64,
}

struct AkrStage;

impl Stage for AkrStage {
    fn kind(&self) -> StageKind {
        KIND
    }
    fn version(&self) -> u32 {
        // 3: knobs are also grasped end-on. 4: grasps at the task's start state, grasp files.
        4
    }
    fn run(&self, job: &Job<'_>, out: &OutputDir) -> Result<(), StageError> {
        let handle: String = job.param("handle")?;
        let robot = Robot::load(&input(job, ROBOT)?.files[0].1).map_err(failed)?;
        let object_in = input(job, OBJECT)?;
        let full = Model::from_urdf_file(object_in.file(OBJECT_URDF)?).map_err(failed)?;
        let object = akr::object_chain(&full, &handle).map_err(failed)?;
        // The object's state the grasps are made for (the task's start).
        let mut q_full = vec![0.0; full.dof()];
        if let Ok(state) = job.param::<GraspState>("state") {
            let ji = full.joint(&state.joint).map_err(failed)?;
            if let Source::Active(qi) = full.joints[ji].source {
                q_full[qi] = state.value;
            }
        }
        let rigid = object_in.has(RIGID_GRASPS) && full.dof() == 0 && handle == full.links[full.root].name;
        let grasps = match job.inputs_with_role(GRASPS).next() {
            Some(file) => GraspFile::load(&file.files[0].1).and_then(|g| g.at(&full, &handle, &q_full)),
            // A rigid object brings its own grasps (side, top, rim), in its frame.
            None if rigid => {
                Ok(crate::world::rigid::grasps_of(&object_in.read(RIGID_GRASPS)?, &handle).map_err(StageError::Failed)?)
            }
            None => handle_grasps(&full, &handle, &q_full),
        }
        .map_err(|e| failed(format!("{handle}: {e}")))?;
        if grasps.is_empty() {
            return Err(failed(format!("{handle}: no grasp")));
        }
        let q0 = vec![0.0; object.dof()];
        let handle_pose = object.fk(&q0).map_err(failed)?[object.link(&handle).map_err(failed)?];

        // Meshes are copied into the artefact so its URDFs are self-contained.
        let mut files = Files::new();
        let mut meshes = SelfContained::default();
        let mut record = None;
        for (gi, g) in grasps.iter().enumerate() {
            let tcp_in_object = handle_pose * g.tcp_in_handle;
            let akr = Akr::assemble(&robot.planned, &robot.tcp_link, &object, &handle, &tcp_in_object, &q0)
                .map_err(failed)?;
            let urdf = meshes.urdf(&akr.model, &mut files).map_err(failed)?;
            files.put(urdf_file(gi), urdf);
            record.get_or_insert_with(|| akr.record(&robot, &handle)).grasps.push(pose7(&g.tcp_in_handle));
        }
        files.put(AKR_JSON, pretty(&record.expect("at least one grasp"))?);
        write_files(out, &files)
    }
}
