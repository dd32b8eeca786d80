//! `akr/<robot>/<object>/<handle>` (`...@<joint>=<start>` for tasks that start away from zero):
//! one self-contained AKR URDF per grasp the handle affords at the task's start state, and
//! [`AKR_JSON`] ([`AkrRecord`]). Inputs role [`ROBOT`] (the description TOML; its URDFs and meshes
//! are further inputs), [`OBJECT`] (a `scale_object` artefact) and optionally [`GRASPS`] (a grasp
//! file that replaces the generated grasps); parameters `handle` and `state` (`joint`, `value`:
//! the object state the grasps must hold at, the task's start). A generated grasp whose gripper
//! enters the object at that state is backed off along its approach axis while the handle stays
//! between the fingers ([`FINGERTIP_HOLD_M`] behind their tips), else dropped (and recorded); a
//! rigid object's grasp whose gripper reaches into its support is lifted clear or dropped
//! ([`SUPPORT_CLEAR_M`]).

use super::scale_object::{GRASPS as RIGID_GRASPS, OBJECT_URDF, STABLE};
use super::{failed, input, pretty, write_files};
use crate::base::files::Files;
use crate::base::pose::pose7;
use crate::engine::stage::{Job, OutputDir, Stage, StageError, StageKind, TALLY_FILE};
use crate::geometry::exact::{ExactError, Gripper, GripperContact, Solid, link_solids};
use crate::model::akr::{self, Akr, DroppedGrasp};
use crate::model::kinematics::{Model, Source};
use nalgebra::Isometry3;
use std::collections::BTreeMap;
use crate::model::robot::Robot;
use crate::model::urdf::SelfContained;
use crate::world::grasp::{Grasp, GraspFile, handle_grasps};
use crate::world::rigid::{StablePose, preferred_pose};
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

/// The step by which a generated grasp whose gripper enters the object is backed off, metres.
pub(crate) const BACK_OFF_STEP_M: f64 = 0.005;
/// A backed-off grasp keeps the handle's centre at least this far behind the fingertips, metres
/// (TIAGo's grasping frame sits 10 cm behind its fingertips: at a handle standing 4 cm proud
/// of its door the fingers would enter the door).
pub(crate) const FINGERTIP_HOLD_M: f64 = 0.015;

/// The section of the run report the stage's counts go in: grasps generated and dropped.
pub(crate) const TALLY: &str = "grasps";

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
        // 5: grasps whose gripper enters the object are dropped (exact geometry). 6: or backed
        // off along their approach axis while the fingers still hold the handle. 7: a rigid
        // object's grasps lifted off its support where the gripper reaches into it.
        7
    }
    fn tally(&self) -> Option<&'static str> {
        Some(TALLY)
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
        let gripper = Gripper::of(&robot.planned, &robot.tcp_link, &robot.sphere_skip).map_err(failed)?;
        let clear = Clearing::new(&full, &handle).map_err(failed)?;
        let mut dropped = Vec::new();
        let grasps = match job.inputs_with_role(GRASPS).next() {
            Some(file) => {
                let file = GraspFile::load(&file.files[0].1).map_err(|e| failed(format!("{handle}: {e}")))?;
                check_file(&file, &full, &handle, &q_full, &gripper, &clear)?
            }
            // A rigid object brings its own grasps (side, top, rim), in its frame; each is lifted
            // where this gripper would reach into the object's support.
            None if rigid => {
                let generated = crate::world::rigid::grasps_of(&object_in.read(RIGID_GRASPS)?, &handle)
                    .map_err(StageError::Failed)?;
                let stable: Vec<StablePose> = if object_in.has(STABLE) {
                    serde_json::from_slice(&object_in.read(STABLE)?).map_err(failed)?
                } else {
                    Vec::new()
                };
                let rest = preferred_pose(&stable).map(StablePose::orientation).unwrap_or_default();
                let solids = link_solids(&handle, &full.links[full.root].collisions).map_err(failed)?;
                let resting = Resting::new(&gripper, &solids, rest);
                let mut kept = Vec::new();
                for g in generated {
                    match resting.off_support(g) {
                        Ok(g) => kept.push(g),
                        Err(d) => dropped.push(d),
                    }
                }
                kept
            }
            None => {
                let mut kept = Vec::new();
                let most = gripper.reach_ahead_m() - FINGERTIP_HOLD_M;
                for g in handle_grasps(&full, &handle, &q_full).map_err(|e| failed(format!("{handle}: {e}")))? {
                    match clear.backed_off(&gripper, g.clone(), &q_full, most).map_err(failed)? {
                        Ok(g) => kept.push(g),
                        Err(c) => dropped.push(DroppedGrasp {
                            pose: pose7(&g.tcp_in_handle),
                            gripper_link: c.gripper_link,
                            object_link: c.object_link,
                            depth_m: c.depth_m,
                        }),
                    }
                }
                kept
            }
        };
        if grasps.is_empty() {
            let why = dropped.first().map_or(String::new(), |d| {
                format!(" (every generated grasp enters the object: `{}` in `{}`)", d.gripper_link, d.object_link)
            });
            return Err(failed(format!("{handle}: no grasp{why}")));
        }
        let counts = serde_json::json!({
            "generated": grasps.len() + dropped.len(),
            "dropped": dropped.len(),
            "dropped_by_handle": { format!("{}/{handle}", full.name): dropped.len() },
        });
        out.write(TALLY_FILE, counts.to_string().as_bytes())?;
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
        let mut record = record.expect("at least one grasp");
        record.dropped_grasps = dropped;
        files.put(AKR_JSON, pretty(&record)?);
        write_files(out, &files)
    }
}

/// A rigid grasp's gripper keeps at least this far above the object's support, metres.
pub(crate) const SUPPORT_CLEAR_M: f64 = 0.003;
/// A lifted grasp still holds the object this far below its top, metres.
pub(crate) const LIFT_BELOW_TOP_M: f64 = 0.01;

/// A rigid object resting on its support, as a grasp's gripper must clear it: the frame whose z
/// is up at its resting orientation, and its bottom and top heights in that frame.
struct Resting<'a> {
    gripper: &'a Gripper,
    up: Isometry3<f64>,
    bottom: f64,
    top: f64,
    /// How far ahead of the TCP, along the approach, the fingers hold the object: the point
    /// [`FINGERTIP_HOLD_M`] behind the fingertips, never behind the TCP.
    hold_ahead_m: f64,
}

impl<'a> Resting<'a> {
    /// The object of `solids` (in its frame) resting in orientation `rest`, for `gripper`.
    fn new(gripper: &'a Gripper, solids: &[Solid], rest: nalgebra::UnitQuaternion<f64>) -> Resting<'a> {
        let up = Isometry3::from_parts(Default::default(), rest);
        let bottom = solids.iter().map(|s| s.floor_clearance(&up)).fold(f64::INFINITY, f64::min);
        let top = solids.iter().map(|s| f64::from(s.bounds(&up).1[2])).fold(f64::NEG_INFINITY, f64::max);
        let hold_ahead_m = (gripper.reach_ahead_m() - FINGERTIP_HOLD_M).max(0.0);
        Resting { gripper, up, bottom, top, hold_ahead_m }
    }

    /// `grasp`, or where its gripper's lowest point lies under [`SUPPORT_CLEAR_M`] above the
    /// support (a side grasp low on a can: TIAGo's finger plates reach below its bottom; a rim
    /// grasp: its fingers, 10 cm ahead of its TCP, reach through a mug's floor), the grasp lifted
    /// straight up by the shortfall while the fingers still hold the object
    /// [`LIFT_BELOW_TOP_M`] under its top; else dropped, recorded against the `support`.
    fn off_support(&self, grasp: Grasp) -> Result<Grasp, DroppedGrasp> {
        let tcp = self.up * grasp.tcp_in_handle;
        let Some((low, link)) = self.gripper.lowest(&tcp) else { return Ok(grasp) };
        let short = self.bottom + SUPPORT_CLEAR_M - low;
        if short <= 0.0 || !self.bottom.is_finite() {
            return Ok(grasp);
        }
        let hold = tcp * nalgebra::Point3::new(0.0, 0.0, self.hold_ahead_m);
        if hold.z + short > self.top - LIFT_BELOW_TOP_M {
            return Err(DroppedGrasp {
                pose: pose7(&grasp.tcp_in_handle),
                gripper_link: link.to_string(),
                object_link: "support".into(),
                depth_m: self.bottom - low,
            });
        }
        let lifted = self.up.inverse() * nalgebra::Translation3::new(0.0, 0.0, short) * tcp;
        Ok(Grasp { link: grasp.link, tcp_in_handle: lifted })
    }
}

/// The object's links other than the handle, with their exact solids: what a grasp's gripper
/// must clear.
struct Clearing<'a> {
    object: &'a Model,
    handle: usize,
    links: Vec<(usize, Vec<Solid>)>,
}

impl<'a> Clearing<'a> {
    fn new(object: &'a Model, handle: &str) -> Result<Clearing<'a>, String> {
        let h = object.link(handle).map_err(|e| e.to_string())?;
        let mut links = Vec::new();
        for (l, link) in object.links.iter().enumerate().filter(|(l, _)| *l != h) {
            let s = link_solids(&link.name, &link.collisions).map_err(|e: ExactError| e.to_string())?;
            if !s.is_empty() {
                links.push((l, s));
            }
        }
        Ok(Clearing { object, handle: h, links })
    }

    /// `grasp`, or where the gripper is clear of the object the first of it backed off along
    /// its approach axis by [`BACK_OFF_STEP_M`] steps up to `most` metres (the handle then held
    /// nearer the fingertips); else where the unmoved grasp enters the object.
    fn backed_off(
        &self,
        gripper: &Gripper,
        grasp: Grasp,
        q: &[f64],
        most: f64,
    ) -> Result<Result<Grasp, GripperContact>, String> {
        let Some(first) = self.deepest(gripper, &grasp, q)? else { return Ok(Ok(grasp)) };
        for k in 1.. {
            let d = k as f64 * BACK_OFF_STEP_M;
            if d > most + 1e-9 {
                break;
            }
            let g = Grasp {
                link: grasp.link.clone(),
                tcp_in_handle: grasp.tcp_in_handle * nalgebra::Translation3::new(0.0, 0.0, -d),
            };
            if self.deepest(gripper, &g, q)?.is_none() {
                return Ok(Ok(g));
            }
        }
        Ok(Err(first))
    }

    /// Where `gripper` holding `grasp` enters the object at its configuration `q`, if it does.
    fn deepest(&self, gripper: &Gripper, grasp: &Grasp, q: &[f64]) -> Result<Option<GripperContact>, String> {
        let poses = self.object.fk(q).map_err(|e| e.to_string())?;
        let tcp: Isometry3<f64> = poses[self.handle] * grasp.tcp_in_handle;
        let posed: Vec<(String, Vec<Solid>, Isometry3<f64>)> =
            self.links.iter().map(|(l, s)| (self.object.links[*l].name.clone(), s.clone(), poses[*l])).collect();
        Ok(gripper.deepest(&tcp, &posed))
    }
}

/// The preflight's check of a grasp file (`crate::pipeline`): every grasp of `file` that holds
/// `handle` of `object` (its URDF as given) at `q` keeps `robot`'s gripper clear of the object,
/// as [`check_file`] checks it in the stage.
pub(crate) fn check_grasp_file(
    robot: &Robot,
    object: &Model,
    handle: &str,
    file: &GraspFile,
    q: &[f64],
) -> Result<(), String> {
    let gripper = Gripper::of(&robot.planned, &robot.tcp_link, &robot.sphere_skip).map_err(|e| e.to_string())?;
    let clear = Clearing::new(object, handle)?;
    check_file(file, object, handle, q, &gripper, &clear).map(|_| ()).map_err(|e| match e {
        StageError::Failed(m) => m,
        other => other.to_string(),
    })
}

/// The grasps of a user's grasp `file` that hold `handle` at `q`; an error naming the grasp and
/// the link when one's gripper enters the object (at `q` or anywhere over its joint ranges).
fn check_file(
    file: &GraspFile,
    full: &Model,
    handle: &str,
    q: &[f64],
    gripper: &Gripper,
    clear: &Clearing<'_>,
) -> Result<Vec<Grasp>, StageError> {
    let held = file.holding(full, handle, q).map_err(|e| failed(format!("{handle}: {e}")))?;
    for &i in &held {
        let g = &file.grasps[i];
        for x in range_states(full, q, &g.states) {
            if let Some(c) = clear.deepest(gripper, &g.grasp, &x).map_err(failed)? {
                return Err(failed(format!(
                    "{}: grasp[{i}] of `{handle}` puts the gripper's `{}` {:.1} mm inside the object's link `{}`",
                    file.file.display(),
                    c.gripper_link,
                    c.depth_m * 1e3,
                    c.object_link
                )));
            }
        }
    }
    Ok(held.into_iter().map(|i| file.grasps[i].grasp.clone()).collect())
}

/// Points a grasp valid over joint ranges `states` is checked at: `q` itself, and nine
/// configurations across the ranges (every ranged joint at the same fraction of its range).
fn range_states(object: &Model, q: &[f64], states: &BTreeMap<String, [f64; 2]>) -> Vec<Vec<f64>> {
    let mut out = vec![q.to_vec()];
    let ranged: Vec<(usize, [f64; 2])> = states
        .iter()
        .filter_map(|(j, r)| match object.joint(j).ok().map(|ji| object.joints[ji].source) {
            Some(Source::Active(qi)) => Some((qi, *r)),
            _ => None,
        })
        .collect();
    if ranged.is_empty() {
        return out;
    }
    for k in 0..=8 {
        let u = k as f64 / 8.0;
        let mut x = q.to_vec();
        for (qi, r) in &ranged {
            x[*qi] = r[0] + (r[1] - r[0]) * u;
        }
        out.push(x);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kinematics::testing::shared;
    use crate::world::grasp::FileGrasp;

    /// The Sektion at rest and summit_franka's gripper.
    fn sektion_and_gripper() -> (Model, Vec<f64>, Gripper) {
        let robot = Robot::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/robots/summit_franka.toml"))
            .unwrap();
        let full = Model::from_urdf_file(&shared("objects/sektion_cabinet/sektion_cabinet.urdf")).unwrap();
        let q = vec![0.0; full.dof()];
        (full, q, Gripper::of(&robot.planned, &robot.tcp_link, &robot.sphere_skip).unwrap())
    }

    #[test]
    fn the_demo_drawer_loses_the_grasp_whose_finger_enters_the_drawer_front() {
        let (full, q, gripper) = sektion_and_gripper();
        let clear = Clearing::new(&full, "drawer_handle_top").unwrap();
        let grasps = handle_grasps(&full, "drawer_handle_top", &q).unwrap();
        let verdicts: Vec<Option<GripperContact>> =
            grasps.iter().map(|g| clear.deepest(&gripper, g, &q).unwrap()).collect();
        // Grasp 7 of the demo (22 degrees off the drawer's normal) put the right finger 9 mm
        // into the drawer front; grasps 4 and 5 were clear.
        let seven = verdicts[7].as_ref().expect("grasp 7 enters the object");
        assert_eq!((seven.gripper_link.as_str(), seven.object_link.as_str()), ("panda_rightfinger", "drawer_top"));
        assert!((seven.depth_m - 0.009).abs() < 0.0005, "grasp 7 is {:.2} mm inside", seven.depth_m * 1e3);
        assert!(verdicts[4].is_none() && verdicts[5].is_none(), "{verdicts:?}");
        let dropped: Vec<usize> = (0..grasps.len()).filter(|&i| verdicts[i].is_some()).collect();
        assert!(dropped.len() < grasps.len(), "some grasps stay: dropped {dropped:?} of {}", grasps.len());
    }

    #[test]
    fn a_grasp_file_whose_gripper_enters_the_object_names_the_grasp_and_the_link() {
        let (full, q, gripper) = sektion_and_gripper();
        let clear = Clearing::new(&full, "drawer_handle_top").unwrap();
        // The TCP 3 cm behind the handle, approaching along the drawer's normal: the hand is in
        // the drawer front.
        let g = Grasp {
            link: "drawer_handle_top".into(),
            tcp_in_handle: crate::model::kinematics::pose_from_xyz_rpy([-0.03, 0.0, 0.0], [0.0, std::f64::consts::FRAC_PI_2, 0.0]),
        };
        let c = clear.deepest(&gripper, &g, &q).unwrap().expect("inside the drawer front");
        assert_eq!(c.object_link, "drawer_top", "{c:?}");
        let file = GraspFile {
            file: "g.toml".into(),
            grasps: vec![FileGrasp { grasp: g, states: BTreeMap::new() }],
        };
        let e = check_file(&file, &full, "drawer_handle_top", &q, &gripper, &clear).unwrap_err().to_string();
        assert!(e.contains("g.toml: grasp[0] of `drawer_handle_top`") && e.contains("inside the object's link `drawer_top`"), "{e}");
    }
}
