//! Robot embodiments: the small TOML in `assets/robots/` that says how to build a robot from its
//! URDF(s) and how to plan with it.
//!
//! Format 1 (paths relative to the TOML file; metres, radians, seconds):
//!
//! ```toml
//! format = 1
//! name = "summit_franka"
//! urdf = "robot.urdf"                 # one URDF, or the two tables below
//! [base]
//! urdf = "base.urdf"
//! [arm]
//! urdf = "arm.urdf"
//! mount_link = "base_link"            # the base link the arm's root is fixed to
//! mount_xyz = [0.2, 0.0, 0.37]
//! mount_rpy = [0.0, 0.0, 0.0]
//! [planning]
//! joints = ["j1", "j2"]               # planned joints, in order, after the virtual base
//! fixed = { finger = 0.04 }           # positions of joints held still (others: 0)
//! tcp_link = "tcp"
//! tcp_xyz = [0.0, 0.0, 0.0]           # optional: the TCP frame in tcp_link's (a link `automoma_tcp`
//! tcp_rpy = [0.0, 0.0, 0.0]           #   is added there), so that +z approaches and +y closes
//! weights = [2, 2, 1, 1, 1]           # per DoF: base x, y, yaw, then each planned joint
//! base_velocity = [0.5, 0.5, 1.0]     # m/s, m/s, rad/s
//! base_acceleration = [1.0, 1.0, 2.0] # m/s^2, m/s^2, rad/s^2
//! acceleration = 5.0                  # planned joints, rad/s^2 or m/s^2 (one value or one each)
//! velocity_scale = 1.0                # multiplies the URDF velocity limits
//! home = [0.0, 0.0]                   # rest configuration of the planned joints (default: mid-range)
//! [spheres]
//! source = "fitted"                   # the only source: spheres are fitted to the collision meshes
//! skip_links = ["link0_sc"]           # links given no spheres (e.g. coarse self-collision hulls)
//! tolerance_m = { finger = 0.01 }     # per link: how far its spheres may stick out (metres),
//!                                     #   replacing the pipeline's [spheres] tolerance_m
//! ```
//!
//! Invariants: every planned joint exists and is movable; the TCP link exists; list lengths
//! match the DoF count; velocity limits are positive (a planned joint whose URDF gives none is
//! an error). Any robot whose description satisfies this loads without code changes.

use crate::model::kinematics::{JointKind, JointSpec, KinematicsError, Model, pose_from_xyz_rpy};
use crate::model::kinematics::{freeze, specs_of};
use serde::Deserialize;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// Errors in a robot description.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RobotError {
    #[error("{}: cannot read: {source}", file.display())]
    Read { file: PathBuf, source: std::io::Error },
    #[error("{}: {message}", file.display())]
    Schema { file: PathBuf, message: String },
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    format: u32,
    name: String,
    urdf: Option<String>,
    base: Option<RawBase>,
    arm: Option<RawArm>,
    planning: RawPlanning,
    #[serde(default)]
    spheres: RawSpheres,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBase {
    urdf: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawArm {
    urdf: String,
    mount_link: String,
    #[serde(default)]
    mount_xyz: [f64; 3],
    #[serde(default)]
    mount_rpy: [f64; 3],
}

/// The link added for a TCP given by `tcp_xyz` / `tcp_rpy`.
pub(crate) const TCP_LINK: &str = "automoma_tcp";

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPlanning {
    joints: Vec<String>,
    #[serde(default)]
    fixed: BTreeMap<String, f64>,
    tcp_link: String,
    tcp_xyz: Option<[f64; 3]>,
    tcp_rpy: Option<[f64; 3]>,
    weights: Option<Vec<f64>>,
    base_velocity: [f64; 3],
    base_acceleration: [f64; 3],
    #[serde(default)]
    acceleration: Option<OneOrList>,
    #[serde(default = "one")]
    velocity_scale: f64,
    /// Rest configuration of the planned joints (default: mid-range).
    home: Option<Vec<f64>>,
}

fn one() -> f64 {
    1.0
}

#[derive(Deserialize)]
#[serde(untagged)]
enum OneOrList {
    One(f64),
    List(Vec<f64>),
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawSpheres {
    source: Option<String>,
    file: Option<String>,
    #[serde(default)]
    skip_links: Vec<String>,
    #[serde(default)]
    tolerance_m: BTreeMap<String, f64>,
}

/// A loaded robot.
#[derive(Clone, Debug)]
pub struct Robot {
    pub(crate) name: String,
    /// The whole robot with every joint movable, as its URDFs describe it.
    pub full: Model,
    /// The robot with only the planned joints active (others frozen at `fixed`), in planning
    /// order.
    pub planned: Model,
    pub tcp_link: String,
    /// Per-DoF weights: 3 base values, then one per planned joint.
    pub(crate) weights: Vec<f64>,
    /// Velocity limits per DoF (base: m/s, m/s, rad/s; joints from the URDF times the scale).
    pub(crate) velocity: Vec<f64>,
    /// Acceleration limits per DoF.
    pub(crate) acceleration: Vec<f64>,
    /// Rest configuration of the planned joints (without the virtual base).
    pub home: Vec<f64>,
    /// Links of `planned` that get no collision spheres.
    pub(crate) sphere_skip: Vec<String>,
    /// Per-link sphere fit tolerances, metres (thin links such as fingers).
    pub(crate) sphere_tolerance: BTreeMap<String, f64>,
}

/// Default acceleration limit of planned joints when the description gives none (rad/s^2).
pub(crate) const DEFAULT_JOINT_ACCELERATION: f64 = 5.0;

impl Robot {
    pub fn load(file: &Path) -> Result<Robot, RobotError> {
        let text =
            std::fs::read_to_string(file).map_err(|e| RobotError::Read { file: file.to_path_buf(), source: e })?;
        let schema = |message: String| RobotError::Schema { file: file.to_path_buf(), message };
        let raw: Raw = toml::from_str(&text).map_err(|e| schema(e.to_string().trim().to_string()))?;
        if raw.format != 1 {
            return Err(schema(format!("format: expected 1, found {}", raw.format)));
        }
        let dir = file.parent().unwrap_or(Path::new("."));
        let full = match (&raw.urdf, &raw.base, &raw.arm) {
            (Some(u), None, None) => Model::from_urdf_file(&dir.join(u))?,
            (None, Some(b), Some(a)) => {
                let base = Model::from_urdf_file(&dir.join(&b.urdf))?;
                let arm = Model::from_urdf_file(&dir.join(&a.urdf))?;
                mount(&base, &arm, &a.mount_link, pose_from_xyz_rpy(a.mount_xyz, a.mount_rpy), &raw.name)
                    .map_err(|m| schema(format!("arm.mount_link: {m}")))?
            }
            _ => return Err(schema("expected either `urdf = \"...\"` or both a [base] and an [arm] table".into())),
        };
        let p = &raw.planning;
        for j in &p.joints {
            let ji = full.joint(j).map_err(|_| {
                schema(format!("planning.joints: no joint `{j}` (movable joints: {})", full.active_names().join(", ")))
            })?;
            if !full.joints[ji].kind.is_movable() {
                return Err(schema(format!("planning.joints: `{j}` is a fixed joint")));
            }
        }
        for j in p.fixed.keys() {
            full.joint(j).map_err(|_| schema(format!("planning.fixed: no joint `{j}`")))?;
        }
        full.link(&p.tcp_link).map_err(|_| schema(format!("planning.tcp_link: no link `{}`", p.tcp_link)))?;
        let planned_set: std::collections::HashSet<&str> = p.joints.iter().map(String::as_str).collect();
        let values: HashMap<String, f64> = p.fixed.iter().map(|(k, v)| (k.clone(), *v)).collect();
        let mut planned = freeze(&full, &|n| planned_set.contains(n), &values)?;
        planned.reorder_active(&p.joints.iter().map(String::as_str).collect::<Vec<_>>())?;
        let mut tcp_link = p.tcp_link.clone();
        if p.tcp_xyz.is_some() || p.tcp_rpy.is_some() {
            // A TCP frame offset from the named link: a fixed child link, appended (the joint
            // list stays topologically ordered).
            let (xyz, rpy) = (p.tcp_xyz.unwrap_or_default(), p.tcp_rpy.unwrap_or_default());
            if !xyz.iter().chain(&rpy).all(|v| v.is_finite()) {
                return Err(schema("planning.tcp_xyz and tcp_rpy: expected finite numbers".into()));
            }
            add_tcp_frame(&mut planned, &p.tcp_link, xyz, rpy)?;
            tcp_link = TCP_LINK.into();
        }
        let dof = 3 + p.joints.len();
        let weights = p.weights.clone().unwrap_or_else(|| vec![1.0; dof]);
        if weights.len() != dof || weights.iter().any(|w| !(w.is_finite() && *w > 0.0)) {
            return Err(schema(format!(
                "planning.weights: expected {dof} positive numbers (3 base + {} joints), found {:?}",
                p.joints.len(),
                weights
            )));
        }
        if !(p.velocity_scale.is_finite() && p.velocity_scale > 0.0) {
            return Err(schema("planning.velocity_scale: expected a positive number".into()));
        }
        let (velocity, acceleration) = limits(p, &full).map_err(schema)?;
        // Spheres are fitted by the `spheres` stage; a description cannot give its own.
        if !matches!(raw.spheres.source.as_deref(), None | Some("fitted")) || raw.spheres.file.is_some() {
            return Err(schema(format!(
                "spheres: expected source = \"fitted\" (or no source) and no file; found source {:?}, file {:?}",
                raw.spheres.source, raw.spheres.file
            )));
        }
        for l in &raw.spheres.skip_links {
            if planned.link(l).is_err() {
                return Err(schema(format!("spheres.skip_links: no link `{l}` in the planning model")));
            }
        }
        for (l, t) in &raw.spheres.tolerance_m {
            if planned.link(l).is_err() {
                return Err(schema(format!("spheres.tolerance_m: no link `{l}` in the planning model")));
            }
            if !(t.is_finite() && *t > 0.0) {
                return Err(schema(format!(
                    "spheres.tolerance_m.{l}: expected a positive number of metres, found {t}"
                )));
            }
        }
        let home = match &p.home {
            Some(h) if h.len() == p.joints.len() && h.iter().all(|x| x.is_finite()) => h.clone(),
            Some(h) => {
                return Err(schema(format!("planning.home: expected {} finite values, found {:?}", p.joints.len(), h)));
            }
            None => planned.neutral(),
        };
        Ok(Robot {
            name: raw.name,
            full,
            planned,
            tcp_link,
            weights,
            velocity,
            acceleration,
            home,
            sphere_skip: raw.spheres.skip_links.clone(),
            sphere_tolerance: raw.spheres.tolerance_m.clone(),
        })
    }

    /// Number of planned DoFs including the virtual base.
    #[cfg(test)]
    pub(crate) fn dof(&self) -> usize {
        3 + self.planned.dof()
    }
}

/// Adds the TCP frame [`TCP_LINK`] at `xyz`, `rpy` in link `parent` as a fixed child link,
/// appended (the joint list stays topologically ordered).
fn add_tcp_frame(planned: &mut Model, parent: &str, xyz: [f64; 3], rpy: [f64; 3]) -> Result<(), KinematicsError> {
    let parent = planned.link(parent)?;
    let child = planned.links.len();
    planned.links.push(crate::model::kinematics::Link {
        name: TCP_LINK.into(),
        parent_joint: Some(planned.joints.len()),
        visuals: Vec::new(),
        collisions: Vec::new(),
    });
    planned.joints.push(crate::model::kinematics::Joint {
        name: format!("{TCP_LINK}_joint"),
        kind: crate::model::kinematics::JointKind::Fixed,
        parent,
        child,
        origin: crate::model::kinematics::pose_from_xyz_rpy(xyz, rpy),
        axis: nalgebra::Vector3::x_axis(),
        lower: 0.0,
        upper: 0.0,
        velocity: 0.0,
        source: crate::model::kinematics::Source::None,
    });
    Ok(())
}

/// Per planned DoF (the base's three, then the joints'), the velocity and acceleration limits.
fn limits(p: &RawPlanning, full: &Model) -> Result<(Vec<f64>, Vec<f64>), String> {
    let mut velocity = p.base_velocity.to_vec();
    for j in &p.joints {
        let v = full.joints[full.joint(j).map_err(|e| e.to_string())?].velocity;
        if v.is_nan() || v <= 0.0 {
            return Err(format!("planning.joints: `{j}` has no positive velocity limit in its URDF"));
        }
        velocity.push(v * p.velocity_scale);
    }
    let mut acceleration = p.base_acceleration.to_vec();
    match &p.acceleration {
        None => acceleration.extend(std::iter::repeat_n(DEFAULT_JOINT_ACCELERATION, p.joints.len())),
        Some(OneOrList::One(a)) => acceleration.extend(std::iter::repeat_n(*a, p.joints.len())),
        Some(OneOrList::List(l)) if l.len() == p.joints.len() => acceleration.extend(l),
        Some(OneOrList::List(l)) => {
            return Err(format!("planning.acceleration: expected 1 or {} values, found {}", p.joints.len(), l.len()));
        }
    }
    if velocity.iter().chain(&acceleration).any(|v| !(v.is_finite() && *v > 0.0)) {
        return Err("planning: velocity and acceleration limits must be positive and finite".into());
    }
    Ok((velocity, acceleration))
}

/// Fixes `arm`'s root to `base`'s link `mount_link` at `mount`.
pub(crate) fn mount(
    base: &Model,
    arm: &Model,
    mount_link: &str,
    mount: nalgebra::Isometry3<f64>,
    name: &str,
) -> Result<Model, String> {
    let at = base.link(mount_link).map_err(|e| e.to_string())?;
    for l in &arm.links {
        if base.links.iter().any(|b| b.name == l.name) {
            return Err(format!("base and arm both have a link `{}`", l.name));
        }
    }
    let off = base.links.len();
    let mut links = base.links.clone();
    links.extend(arm.links.iter().cloned());
    let mut specs = specs_of(base);
    specs.extend(specs_of(arm).into_iter().map(|s| JointSpec { parent: s.parent + off, child: s.child + off, ..s }));
    specs.push(JointSpec {
        name: format!("{mount_link}__to__{}", arm.links[arm.root].name),
        kind: JointKind::Fixed,
        parent: at,
        child: off + arm.root,
        origin: mount,
        axis: nalgebra::Vector3::x_axis(),
        lower: 0.0,
        upper: 0.0,
        velocity: 0.0,
        mimic: None,
    });
    Model::from_specs(name.to_string(), links, specs, Path::new(name)).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn robot(name: &str) -> Robot {
        let f = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/robots").join(format!("{name}.toml"));
        Robot::load(&f).unwrap_or_else(|e| panic!("{name}: {e}"))
    }

    #[test]
    fn tcp_offsets_put_the_approach_on_z() {
        // TIAGo: PAL's grasping frame approaches along its x; automoma's TCP along its z.
        let t = robot("tiago");
        assert_eq!(t.tcp_link, TCP_LINK);
        let q = t.planned.neutral();
        let poses = t.planned.fk(&q).unwrap();
        let (tcp, frame) =
            (poses[t.planned.link(TCP_LINK).unwrap()], poses[t.planned.link("gripper_grasping_frame").unwrap()]);
        assert!((tcp.rotation * nalgebra::Vector3::z() - frame.rotation * nalgebra::Vector3::x()).norm() < 1e-9);
        assert!((tcp.translation.vector - frame.translation.vector).norm() < 1e-12);
        // ridgeback_ur5: 0.15 m out of the tool flange.
        let r = robot("ridgeback_ur5");
        let poses = r.planned.fk(&r.planned.neutral()).unwrap();
        let (tcp, flange) = (poses[r.planned.link(TCP_LINK).unwrap()], poses[r.planned.link("ur_arm_tool0").unwrap()]);
        assert!(((flange.inverse() * tcp).translation.vector - nalgebra::Vector3::new(0.0, 0.0, 0.15)).norm() < 1e-12);
    }

    #[test]
    fn the_shipped_robots_load() {
        let sf = robot("summit_franka");
        assert_eq!(sf.dof(), 10);
        assert_eq!(sf.planned.active_names()[0], "panda_joint1");
        let t = robot("tiago");
        assert_eq!(t.dof(), 3 + 8);
        assert_eq!(t.planned.active_names()[0], "torso_lift_joint");
        let r = robot("ridgeback_ur5");
        assert_eq!(r.dof(), 3 + 6);
        for rb in [&sf, &t, &r] {
            assert_eq!(rb.weights.len(), rb.dof());
            assert_eq!(rb.velocity.len(), rb.dof());
            rb.planned.link(&rb.tcp_link).unwrap();
        }
    }

    #[test]
    fn the_arm_sits_on_its_mount() {
        let sf = robot("summit_franka");
        let q = vec![0.0; sf.planned.dof()];
        let poses = sf.planned.fk(&q).unwrap();
        let base = poses[sf.planned.link("summit_xl_base_link").unwrap()];
        let arm = poses[sf.planned.link("panda_link0").unwrap()];
        let rel = base.inverse() * arm;
        assert!((rel.translation.vector - nalgebra::Vector3::new(0.2, 0.0, 0.37)).norm() < 1e-12);
    }

    #[test]
    fn bad_descriptions_say_what_is_wrong() {
        let d = tempfile::tempdir().unwrap();
        let urdf = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/assets/franka_panda/panda.urdf");
        let write = |body: &str| {
            let f = d.path().join("r.toml");
            std::fs::write(&f, format!("format = 1\nname = \"r\"\nurdf = {:?}\n{body}", urdf.display().to_string()))
                .unwrap();
            Robot::load(&f).unwrap_err().to_string()
        };
        let base = "[planning]\njoints = [\"panda_joint1\"]\ntcp_link = \"panda_hand_tcp\"\nbase_velocity = [1, 1, 1]\nbase_acceleration = [1, 1, 1]\n";
        assert!(write(&base.replace("panda_joint1", "nope")).contains("planning.joints: no joint `nope`"));
        assert!(write(&base.replace("panda_hand_tcp", "nope")).contains("planning.tcp_link: no link `nope`"));
        assert!(write(&format!("{base}weights = [1, 2]\n")).contains("planning.weights: expected 4"));
        assert!(write(&format!("{base}colour = 1\n")).contains("unknown field `colour`"));
        assert!(write(&base.replace("panda_joint1", "panda_joint8")).contains("is a fixed joint"));
    }
}
