//! The augmented kinematic representation (AKR): robot and object as one serial chain.
//!
//! Paper, section 3.1 and appendix A.2. The AKR of (robot, object, grasp) is one tree whose
//! configuration is `x = [q_base, q_arm, q_object]`:
//!
//! ```text
//! akr_world ─base_x (prismatic x)─> ─base_y (prismatic y)─> ─base_yaw (revolute z)─> robot root
//!   ... robot ... tcp ─akr_grasp (fixed: T_tcp^handle)─> handle ─(inverted object tree)─> ground
//! ```
//!
//! The object tree is *inverted*: re-rooted at the grasped link, so the object's ground link is
//! the chain's tip and "the door stays on its hinge" becomes a pose constraint on the tip.
//!
//! Invariants:
//! - Inversion preserves motion: with the tip held at the identity, the old root's pose for
//!   joint values `q` is the inverse of the tip's pose in the original tree for the same `q`
//!   (a joint that opened the door with +q still opens it with +q; no sign is flipped in `q`).
//! - Link frames are unchanged by inversion: every original link keeps its frame, so geometry
//!   and branches off the inverted path are carried over untouched. Each inverted joint gets a
//!   dummy link `<joint>__inv` that holds the motion before the fixed offset back to the old
//!   parent frame.
//! - Inside an AKR the object's links and joints are named `object/<name>`, so any robot
//!   combines with any object; the virtual base's joints are `base_x`, `base_y`, `base_yaw`.
//! - Units: metres, radians.

use crate::model::kinematics::{JointKind, JointSpec, KinematicsError, Link, Model, freeze, specs_of};
use crate::model::robot::Robot;
use nalgebra::{Isometry3, Unit, Vector3};
use std::collections::HashMap;
use std::path::Path;

/// Errors while building an AKR.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AkrError {
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    #[error("cannot invert `{model}` through mimic joint `{joint}`: freeze it or its leader first")]
    MimicOnPath { model: String, joint: String },
    #[error("robot and object both have a {what} named `{name}`")]
    NameClash { what: &'static str, name: String },
    #[error("object joint `{joint}` is not on the path from the grasped link `{handle}` to the object's root")]
    NotOnPath { joint: String, handle: String },
}

/// Re-roots `m` at link `tip`: the path from the old root to `tip` is reversed.
pub(crate) fn invert(m: &Model, tip: usize) -> Result<Model, AkrError> {
    let path = m.path_to(tip);
    let on_path: std::collections::HashSet<usize> = path.iter().copied().collect();
    let mut links = m.links.clone();
    let mut specs = Vec::with_capacity(m.joints.len() + path.len());
    let old = specs_of(m);
    for (ji, s) in old.iter().enumerate() {
        if !on_path.contains(&ji) {
            specs.push(s.clone());
        }
    }
    for &ji in path.iter().rev() {
        let s = &old[ji];
        if s.mimic.is_some() {
            return Err(AkrError::MimicOnPath { model: m.name.clone(), joint: s.name.clone() });
        }
        if !s.kind.is_movable() {
            specs.push(JointSpec {
                name: s.name.clone(),
                parent: s.child,
                child: s.parent,
                origin: s.origin.inverse(),
                ..s.clone()
            });
            continue;
        }
        // child -> parent = M(q)^-1 * O^-1 = M_{-axis}(q) * O^-1: the motion about the negated
        // axis into a dummy link, then the fixed offset back to the old parent's frame.
        let dummy = links.len();
        links.push(Link {
            name: format!("{}__inv", s.name),
            parent_joint: None,
            visuals: Vec::new(),
            collisions: Vec::new(),
        });
        specs.push(JointSpec {
            name: s.name.clone(),
            kind: s.kind,
            parent: s.child,
            child: dummy,
            origin: Isometry3::identity(),
            axis: Unit::new_unchecked(-s.axis.into_inner()),
            lower: s.lower,
            upper: s.upper,
            velocity: s.velocity,
            mimic: None,
        });
        specs.push(JointSpec {
            name: format!("{}__inv_offset", s.name),
            kind: JointKind::Fixed,
            parent: dummy,
            child: s.parent,
            origin: s.origin.inverse(),
            axis: Vector3::x_axis(),
            lower: 0.0,
            upper: 0.0,
            velocity: 0.0,
            mimic: None,
        });
    }
    Ok(Model::from_specs(m.name.clone(), links, specs, Path::new(&m.name))?)
}

/// The robot on a virtual planar base: `akr_world -base_x-> akr_base_x -base_y-> akr_base_y
/// -base_yaw-> robot root`, configuration `[x, y, yaw, robot's active joints in order]`.
pub fn mobile_base(robot: &Model) -> Result<Model, KinematicsError> {
    let mut links: Vec<Link> = ["akr_world", "akr_base_x", "akr_base_y"]
        .iter()
        .map(|n| Link { name: n.to_string(), parent_joint: None, visuals: Vec::new(), collisions: Vec::new() })
        .collect();
    let off = links.len();
    links.extend(robot.links.iter().cloned());
    let virt = |name: &str, kind, parent, child, a: Vector3<f64>, lim: f64| JointSpec {
        name: name.into(),
        kind,
        parent,
        child,
        origin: Isometry3::identity(),
        axis: Unit::new_normalize(a),
        lower: -lim,
        upper: lim,
        velocity: 1.0,
        mimic: None,
    };
    let mut specs = vec![
        virt("base_x", JointKind::Prismatic, 0, 1, Vector3::x(), BASE_TRANSLATION_LIMIT),
        virt("base_y", JointKind::Prismatic, 1, 2, Vector3::y(), BASE_TRANSLATION_LIMIT),
        virt("base_yaw", JointKind::Revolute, 2, off + robot.root, Vector3::z(), BASE_YAW_LIMIT),
    ];
    specs.extend(specs_of(robot).into_iter().map(|s| JointSpec { parent: s.parent + off, child: s.child + off, ..s }));
    let mut m = Model::from_specs(format!("{}_mobile", robot.name), links, specs, Path::new(&robot.name))?;
    let order: Vec<&str> = ["base_x", "base_y", "base_yaw"].into_iter().chain(robot.active_names()).collect();
    m.reorder_active(&order)?;
    Ok(m)
}

/// Travel limit of the virtual base's prismatic joints, metres (effectively unbounded).
pub(crate) const BASE_TRANSLATION_LIMIT: f64 = 1e3;

/// Which DoFs of an AKR's configuration are which.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Layout {
    /// Always 3: x (m), y (m), yaw (rad).
    pub(crate) base: usize,
    pub(crate) arm: usize,
    pub(crate) object: usize,
}

/// An assembled AKR.
#[derive(Clone, Debug)]
pub struct Akr {
    pub model: Model,
    pub(crate) layout: Layout,
    /// The robot's tool-centre-point link, the grasped object link and the chain's tip (the
    /// object's ground link), as link indices of `model`.
    pub(crate) tcp: usize,
    pub(crate) handle: usize,
    pub tip: usize,
}

/// Prefix of the object's link and joint names inside an AKR.
pub(crate) const OBJECT_PREFIX: &str = "object/";

/// Yaw limit of the virtual base, radians (a bounded revolute, as in the AutoMoMa code).
pub(crate) const BASE_YAW_LIMIT: f64 = 2.0 * std::f64::consts::PI;

impl Akr {
    /// Assembles robot + grasp + inverted object.
    ///
    /// `robot` must contain only the joints to be planned as active ones (freeze the rest);
    /// `object` likewise only the task's joints. `tcp_in_object` is the gripper's TCP pose in
    /// the object's root frame with the object at `q_object` (its active joints' values).
    pub fn assemble(
        robot: &Model,
        tcp: &str,
        object: &Model,
        handle: &str,
        tcp_in_object: &Isometry3<f64>,
        q_object: &[f64],
    ) -> Result<Akr, AkrError> {
        let tcp_r = robot.link(tcp)?;
        let handle_o = object.link(handle)?;
        // Object names are prefixed so that any robot and any object combine (a mobile base and
        // a desk both call their root `base_link`).
        let mut object = object.clone();
        for l in &mut object.links {
            l.name = format!("{OBJECT_PREFIX}{}", l.name);
        }
        for j in &mut object.joints {
            j.name = format!("{OBJECT_PREFIX}{}", j.name);
        }
        let object = &object;
        for l in &object.links {
            if robot.links.iter().any(|r| r.name == l.name) {
                return Err(AkrError::NameClash { what: "link", name: l.name.clone() });
            }
        }
        for j in &object.joints {
            if robot.joints.iter().any(|r| r.name == j.name) {
                return Err(AkrError::NameClash { what: "joint", name: j.name.clone() });
            }
        }
        let handle_in_object = object.fk(q_object)?[handle_o];
        let grasp = tcp_in_object.inverse() * handle_in_object;
        let inverted = invert(object, handle_o)?;

        let base = mobile_base(robot)?;
        let tcp_b = base.link(&robot.links[tcp_r].name)?;
        let off_o = base.links.len();
        let mut links = base.links.clone();
        links.extend(inverted.links.iter().cloned());
        let mut specs = specs_of(&base);
        specs.push(JointSpec {
            name: GRASP_JOINT.into(),
            kind: JointKind::Fixed,
            parent: tcp_b,
            child: off_o + inverted.root,
            origin: grasp,
            axis: Vector3::x_axis(),
            lower: 0.0,
            upper: 0.0,
            velocity: 0.0,
            mimic: None,
        });
        for s in specs_of(&inverted) {
            specs.push(JointSpec { parent: s.parent + off_o, child: s.child + off_o, ..s });
        }
        let name = format!("akr_{}_{}", robot.name, object.name);
        let mut model = Model::from_specs(name, links, specs, Path::new("akr"))?;
        // Configuration order: base, then the robot's active joints in the robot's order, then
        // the object's in its inverted order.
        let order: Vec<&str> = base.active_names().into_iter().chain(inverted.active_names()).collect();
        model.reorder_active(&order)?;
        let layout = Layout { base: 3, arm: robot.dof(), object: inverted.dof() };
        let tcp = model.link(tcp)?;
        let handle = model.link(&format!("{OBJECT_PREFIX}{handle}"))?;
        let tip = model.link(&object.links[object.root].name)?;
        Ok(Akr { model, layout, tcp, handle, tip })
    }

    /// Pose of the chain's tip (the object's ground link) in the world for configuration `x`.
    #[cfg(test)]
    pub(crate) fn tip_pose(&self, x: &[f64]) -> Result<Isometry3<f64>, KinematicsError> {
        Ok(self.model.fk(x)?[self.tip])
    }
}

/// The object as an AKR holding `handle` sees it: only the joints on the path from its root to
/// the handle move; every other joint is frozen at zero.
pub(crate) fn object_chain(full: &Model, handle: &str) -> Result<Model, KinematicsError> {
    let h = full.link(handle)?;
    let on_path: std::collections::HashSet<String> =
        full.path_to(h).into_iter().map(|j| full.joints[j].name.clone()).collect();
    freeze(full, &|n| on_path.contains(n), &HashMap::new())
}

/// Name of the fixed joint that holds the grasp (TCP to handle) in every AKR.
pub(crate) const GRASP_JOINT: &str = "akr_grasp";

/// The AKR's record beside its URDFs, in an `akr` artefact and in a dataset's assets.
pub(crate) const RECORD: &str = "akr.json";

/// The record of the AKR folder `dir`.
pub(crate) fn load_record(dir: &Path) -> Result<AkrRecord, String> {
    let p = dir.join(RECORD);
    let bytes = std::fs::read(&p).map_err(|e| format!("{}: {e}", p.display()))?;
    serde_json::from_slice(&bytes).map_err(|e| format!("{}: {e}", p.display()))
}

/// The file name of grasp `g`'s AKR URDF (`akr_<g>.urdf`), in an `akr` artefact and in a
/// dataset's assets.
pub(crate) fn urdf_file(g: usize) -> String {
    format!("akr_{g}.urdf")
}

/// The AKR models [`urdf_file`] in `dir` of every grasp `g` in `grasps` (each loaded once).
pub(crate) fn load_models(
    dir: &Path,
    grasps: impl IntoIterator<Item = usize>,
) -> Result<std::collections::BTreeMap<usize, Model>, KinematicsError> {
    let mut models = std::collections::BTreeMap::new();
    for g in grasps {
        if let std::collections::btree_map::Entry::Vacant(v) = models.entry(g) {
            v.insert(Model::from_urdf_file(&dir.join(urdf_file(g)))?);
        }
    }
    Ok(models)
}

/// What `akr.json` records beside the AKR URDFs: joint order, DoF groups, limits, grasps.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct AkrRecord {
    pub robot: String,
    pub handle: String,
    /// Configuration order: base (3), arm, object.
    pub joints: Vec<String>,
    pub base: usize,
    pub arm: usize,
    pub object: usize,
    pub tcp_link: String,
    pub handle_link: String,
    pub tip_link: String,
    /// Per DoF: lower and upper limits (rad or m), velocity (per s) and acceleration (per s^2)
    /// limits, weights.
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    pub velocity: Vec<f64>,
    pub acceleration: Vec<f64>,
    pub weights: Vec<f64>,
    /// Rest configuration: base at the origin, the robot's home, the object at zero.
    pub home: Vec<f64>,
    /// One entry per AKR file `akr_<i>.urdf`: the TCP pose in the handle's frame,
    /// `[x, y, z, qw, qx, qy, qz]` (metres, unit quaternion).
    pub grasps: Vec<[f64; 7]>,
    /// Robot links whose collision geometry neither the spheres nor the exact certificate use
    /// (the description's `spheres.skip_links`: coarse self-collision hulls).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub skip_links: Vec<String>,
    /// Generated grasps left out because the gripper's exact geometry enters the object.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub dropped_grasps: Vec<DroppedGrasp>,
}

/// A generated grasp whose gripper enters a link of the object other than the handle.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct DroppedGrasp {
    /// The TCP pose in the handle's frame, `[x, y, z, qw, qx, qy, qz]`.
    pub pose: [f64; 7],
    pub gripper_link: String,
    pub object_link: String,
    /// How deep the gripper is inside, m.
    pub depth_m: f64,
}

/// Velocity limit given to object joints whose URDF has none (rad/s or m/s).
pub(crate) const DEFAULT_OBJECT_VELOCITY: f64 = 1.0;
/// Acceleration limit of object joints (rad/s^2 or m/s^2).
pub(crate) const DEFAULT_OBJECT_ACCELERATION: f64 = 2.0;

impl Akr {
    /// What `akr.json` records of this AKR for `robot` holding `handle` (with no grasps yet:
    /// the caller adds each grasp's pose).
    pub(crate) fn record(&self, robot: &Robot, handle: &str) -> AkrRecord {
        let m = &self.model;
        let mut velocity = robot.velocity.clone();
        let mut acceleration = robot.acceleration.clone();
        let mut weights = robot.weights.clone();
        for &j in &m.active[self.layout.base + self.layout.arm..] {
            let v = m.joints[j].velocity;
            velocity.push(if v > 0.0 { v } else { DEFAULT_OBJECT_VELOCITY });
            acceleration.push(DEFAULT_OBJECT_ACCELERATION);
            weights.push(1.0);
        }
        AkrRecord {
            robot: robot.name.clone(),
            handle: handle.to_string(),
            joints: m.active_names().iter().map(|s| s.to_string()).collect(),
            base: self.layout.base,
            arm: self.layout.arm,
            object: self.layout.object,
            tcp_link: m.links[self.tcp].name.clone(),
            handle_link: m.links[self.handle].name.clone(),
            tip_link: m.links[self.tip].name.clone(),
            lower: m.active.iter().map(|&j| m.joints[j].lower).collect(),
            upper: m.active.iter().map(|&j| m.joints[j].upper).collect(),
            velocity,
            acceleration,
            weights,
            home: [vec![0.0; 3], robot.home.clone(), vec![0.0; self.layout.object]].concat(),
            grasps: Vec::new(),
            skip_links: robot.sphere_skip.clone(),
            dropped_grasps: Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kinematics::testing::{lcg, random_q as within, shared};

    fn close(a: &Isometry3<f64>, b: &Isometry3<f64>) -> bool {
        (a.translation.vector - b.translation.vector).norm() < 1e-9 && a.rotation.angle_to(&b.rotation) < 1e-9
    }

    /// (object file, task joint, grasped link)
    const CASES: &[(&str, &str, &str)] = &[
        ("objects/sektion_cabinet/sektion_cabinet.urdf", "door_right_joint", "door_right_nob_link"),
        ("objects/sektion_cabinet/sektion_cabinet.urdf", "door_left_joint", "door_left_nob_link"),
        ("objects/sektion_cabinet/sektion_cabinet.urdf", "drawer_top_joint", "drawer_handle_top"),
        ("objects/sektion_cabinet/sektion_cabinet.urdf", "drawer_bottom_joint", "drawer_handle_bottom"),
        ("objects/calvin_table_A/calvin_table_A.urdf", "base__drawer", "drawer_link"),
    ];

    fn object_for(file: &str, joint: &str) -> Model {
        let full = Model::from_urdf_file(&shared(file)).unwrap();
        full.joint(joint).unwrap_or_else(|e| panic!("{e}; joints: {:?}", full.active_names()));
        freeze(&full, &|n| n == joint, &HashMap::new()).unwrap()
    }

    #[test]
    fn inversion_preserves_motion_on_real_objects() {
        for &(file, joint, handle) in CASES {
            let obj = object_for(file, joint);
            let h = obj.link(handle).unwrap();
            let inv = invert(&obj, h).unwrap();
            assert_eq!(inv.links[inv.root].name, handle);
            assert_eq!(inv.active_names(), vec![joint]);
            let ground = inv.link(&obj.links[obj.root].name).unwrap();
            let mut seed = 11;
            for _ in 0..50 {
                let q = within(&obj, &mut seed);
                let fwd = obj.fk(&q).unwrap();
                let back = inv.fk(&q).unwrap();
                // Ground seen from the handle is the inverse of the handle seen from the ground.
                assert!(close(&back[ground], &fwd[h].inverse()), "{file} {joint}");
                // Every original link keeps its frame relative to the handle.
                for (li, l) in obj.links.iter().enumerate() {
                    let nl = inv.link(&l.name).unwrap();
                    assert!(close(&back[nl], &(fwd[h].inverse() * fwd[li])), "{file}: link {}", l.name);
                }
            }
        }
    }

    /// A hand-written object whose grasped link sits two movable joints from the root (a door on
    /// a tilted hinge, a lever handle on the door) with a branch off the path (a second door).
    const LEVER_DOOR: &str = r#"<robot name="lever_door">
      <link name="frame"><collision><geometry><box size="0.05 0.8 1.0"/></geometry></collision></link>
      <link name="door"><collision><origin xyz="0 -0.4 0"/><geometry><box size="0.02 0.8 1.0"/></geometry></collision></link>
      <link name="lever"><collision><origin xyz="0.03 0 0"/><geometry><cylinder radius="0.01" length="0.12"/></geometry></collision></link>
      <link name="other_door"/>
      <joint name="hinge" type="revolute"><parent link="frame"/><child link="door"/>
        <origin xyz="0.03 0.4 0.1" rpy="0.1 -0.05 0.3"/><axis xyz="0.05 0 1"/><limit lower="-1.6" upper="0.2" effort="1" velocity="1"/></joint>
      <joint name="lever_joint" type="revolute"><parent link="door"/><child link="lever"/>
        <origin xyz="0.04 -0.7 0.0" rpy="0 1.5707963 0"/><axis xyz="1 0 0"/><limit lower="-0.8" upper="0.8" effort="1" velocity="1"/></joint>
      <joint name="slide" type="prismatic"><parent link="frame"/><child link="other_door"/>
        <origin xyz="0 -0.5 0"/><axis xyz="0 1 0"/><limit lower="0" upper="0.4" effort="1" velocity="1"/></joint>
    </robot>"#;

    #[test]
    fn inverting_through_two_joints_keeps_motion_and_branches() {
        let m = Model::from_urdf_str(LEVER_DOOR, Path::new("/tmp/lever_door.urdf")).unwrap();
        let lever = m.link("lever").unwrap();
        let inv = invert(&m, lever).unwrap();
        assert_eq!(inv.links[inv.root].name, "lever");
        let mut seed = 21;
        for _ in 0..100 {
            let q = within(&m, &mut seed);
            // Same joint names, same values: the inverted model's configuration is in its own order.
            let qi: Vec<f64> =
                inv.active_names().iter().map(|n| q[m.active_names().iter().position(|x| x == n).unwrap()]).collect();
            let (fwd, back) = (m.fk(&q).unwrap(), inv.fk(&qi).unwrap());
            for (li, l) in m.links.iter().enumerate() {
                let nl = inv.link(&l.name).unwrap();
                assert!(close(&back[nl], &(fwd[lever].inverse() * fwd[li])), "link {}", l.name);
            }
        }
        // Each inverted joint moves the object the way the original did: +q on the hinge turns
        // the frame about the hinge axis the same way relative to the door.
        let base: Vec<f64> = vec![0.0; m.dof()];
        let mut plus = base.clone();
        plus[m.active_names().iter().position(|n| *n == "hinge").unwrap()] = 0.3;
        let rel = |mm: &Model, q: &[f64]| {
            let p = mm.fk(q).unwrap();
            p[mm.link("door").unwrap()].inverse() * p[mm.link("frame").unwrap()]
        };
        let order = |q: &[f64]| -> Vec<f64> {
            inv.active_names().iter().map(|n| q[m.active_names().iter().position(|x| x == n).unwrap()]).collect()
        };
        assert!(close(&rel(&m, &plus), &rel(&inv, &order(&plus))));
        assert!(!close(&rel(&m, &plus), &rel(&m, &base)));
    }

    #[test]
    fn the_akr_tip_matches_the_object_held_at_the_grasp() {
        let panda = Model::from_urdf_file(&shared("franka_panda/panda.urdf")).unwrap();
        let arm =
            freeze(&panda, &|n| n.starts_with("panda_joint"), &HashMap::from([("panda_finger_joint1".into(), 0.04)]))
                .unwrap();
        assert_eq!(arm.dof(), 7);
        for &(file, joint, handle) in CASES {
            let obj = object_for(file, joint);
            let h = obj.link(handle).unwrap();
            let mut seed = 3;
            for trial in 0..20 {
                // A random grasp: the TCP somewhere near the handle, at a random object state.
                let q0 = within(&obj, &mut seed);
                let jitter = nalgebra::Isometry3::new(
                    Vector3::new(lcg(&mut seed) - 0.5, lcg(&mut seed) - 0.5, lcg(&mut seed) - 0.5) * 0.1,
                    Vector3::new(lcg(&mut seed) - 0.5, lcg(&mut seed) - 0.5, lcg(&mut seed) - 0.5) * 3.0,
                );
                let tcp_in_object = obj.fk(&q0).unwrap()[h] * jitter;
                let akr = Akr::assemble(&arm, "panda_hand_tcp", &obj, handle, &tcp_in_object, &q0).unwrap();
                assert_eq!(akr.layout, Layout { base: 3, arm: 7, object: 1 });
                let x = [
                    vec![lcg(&mut seed) * 4.0 - 2.0, lcg(&mut seed) * 4.0 - 2.0, lcg(&mut seed) * 6.0 - 3.0],
                    within(&arm, &mut seed),
                    within(&obj, &mut seed),
                ]
                .concat();
                // Reference: the robot's TCP in the world, the handle rigidly held, the object's
                // ground through the original tree at the same object state.
                let base = Isometry3::new(Vector3::new(x[0], x[1], 0.0), Vector3::new(0.0, 0.0, x[2]));
                let tcp_world = base * arm.fk(&x[3..10]).unwrap()[arm.link("panda_hand_tcp").unwrap()];
                let handle_world = tcp_world * akr.model.joints[akr.model.joint(GRASP_JOINT).unwrap()].origin;
                let ground_world = handle_world * obj.fk(&x[10..]).unwrap()[h].inverse();
                assert!(close(&akr.tip_pose(&x).unwrap(), &ground_world), "{file} {joint} trial {trial}");
            }
        }
    }

    #[test]
    fn the_akr_jacobian_matches_finite_differences() {
        let panda = Model::from_urdf_file(&shared("franka_panda/panda.urdf")).unwrap();
        let arm = freeze(&panda, &|n| n.starts_with("panda_joint"), &HashMap::new()).unwrap();
        let obj = object_for(CASES[0].0, CASES[0].1);
        let h = obj.link(CASES[0].2).unwrap();
        let akr = Akr::assemble(&arm, "panda_hand_tcp", &obj, CASES[0].2, &obj.fk(&[0.0]).unwrap()[h], &[0.0]).unwrap();
        let mut seed = 5;
        let x = within(&akr.model, &mut seed);
        let jac = akr.model.jacobian(&x, akr.tip).unwrap();
        for c in 0..akr.model.dof() {
            let (mut a, mut b) = (x.clone(), x.clone());
            a[c] += 1e-6;
            b[c] -= 1e-6;
            let dp =
                (akr.tip_pose(&a).unwrap().translation.vector - akr.tip_pose(&b).unwrap().translation.vector) / 2e-6;
            for r in 0..3 {
                assert!((jac[(r, c)] - dp[r]).abs() < 1e-5, "col {c}");
            }
        }
    }
}
