//! Kinematic trees loaded from URDF, with forward kinematics and geometric Jacobians.
//!
//! A [`Model`] is a tree of links joined by fixed, revolute, continuous or prismatic joints
//! (mimic joints follow their leader). Joints are stored in *topological order* (every joint after
//! the joint of its parent link) in flat arrays, so forward kinematics is one pass with no
//! pointer chasing, the shape a GPU kernel wants.
//!
//! Conventions and invariants:
//! - Units: metres and radians. Poses are `Isometry3<f64>` mapping a link's frame into the
//!   model's root frame.
//! - URDF semantics: a joint's frame is its child link's frame; `origin` places it in the parent
//!   link's frame, and the motion (rotation about or translation along the unit `axis`, given in
//!   the joint frame) is applied after the origin. `rpy` is roll, pitch, yaw about fixed x, y, z.
//! - The configuration vector `q` holds one value per *active* joint (movable and not a mimic), in
//!   the order of [`Model::active`]; mimic joints take `multiplier * q[leader] + offset`.
//! - Loading checks the tree: exactly one root, no link with two parents, every joint's links
//!   exist, every number finite, every mesh file present. Errors name the file and the element.

use nalgebra::{Isometry3, Matrix6xX, Translation3, Unit, UnitQuaternion, Vector3};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Errors in a robot or object description.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum KinematicsError {
    #[error("{}: cannot read: {source}", file.display())]
    Read { file: PathBuf, source: std::io::Error },
    #[error("{}: not a valid URDF: {message}", file.display())]
    Parse { file: PathBuf, message: String },
    #[error("{}: joint `{joint}` has type `{kind}`; supported: fixed, revolute, continuous, prismatic", file.display())]
    UnsupportedJoint { file: PathBuf, joint: String, kind: String },
    #[error("{}: joint `{joint}` names link `{link}`, which does not exist", file.display())]
    UnknownLink { file: PathBuf, joint: String, link: String },
    #[error("{}: expected exactly one root link, found {}", file.display(), if roots.is_empty() { "none (the links form a loop)".to_string() } else { roots.join(", ") })]
    Roots { file: PathBuf, roots: Vec<String> },
    #[error("{}: link `{link}` has two parent joints (`{first}` and `{second}`): URDFs must be trees", file.display())]
    TwoParents { file: PathBuf, link: String, first: String, second: String },
    #[error("{}: {element}: {field} must be finite, found {value}", file.display())]
    NotFinite { file: PathBuf, element: String, field: &'static str, value: f64 },
    #[error("{}: {element}: {field} = {value}: expected {expected}", file.display())]
    OutOfBounds { file: PathBuf, element: String, field: &'static str, value: f64, expected: &'static str },
    #[error("{}: {found} {what}; at most {max} are supported", file.display())]
    TooMany { file: PathBuf, what: &'static str, found: usize, max: usize },
    #[error("{}: joint `{joint}` has a zero axis", file.display())]
    ZeroAxis { file: PathBuf, joint: String },
    #[error("{}: link `{link}` uses mesh `{mesh}`, which was not found at {}", file.display(), resolved.display())]
    MissingMesh { file: PathBuf, link: String, mesh: String, resolved: PathBuf },
    #[error("{}: joint `{joint}` mimics `{leader}`, which is not a movable joint", file.display())]
    BadMimic { file: PathBuf, joint: String, leader: String },
    #[error("no link `{link}` in `{model}`")]
    NoLink { model: String, link: String },
    #[error("no joint `{joint}` in `{model}`")]
    NoJoint { model: String, joint: String },
    #[error("configuration has {found} values, `{model}` has {expected} active joints")]
    Dof { model: String, expected: usize, found: usize },
}

/// How a joint moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum JointKind {
    Fixed,
    /// Rotation about the axis within limits.
    Revolute,
    /// Rotation about the axis without limits.
    Continuous,
    /// Translation along the axis.
    Prismatic,
}

impl JointKind {
    pub(crate) fn is_movable(self) -> bool {
        self != JointKind::Fixed
    }
    pub(crate) fn urdf_name(self) -> &'static str {
        match self {
            JointKind::Fixed => "fixed",
            JointKind::Revolute => "revolute",
            JointKind::Continuous => "continuous",
            JointKind::Prismatic => "prismatic",
        }
    }
}

/// Where a movable joint's value comes from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Source {
    /// Fixed joints.
    None,
    /// `q[i]`.
    Active(usize),
    /// `multiplier * q[leader] + offset`.
    Mimic { leader: usize, multiplier: f64, offset: f64 },
}

/// A collision or visual shape in its link's frame.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Shape {
    Box {
        size: Vector3<f64>,
    },
    Cylinder {
        radius: f64,
        length: f64,
    },
    Sphere {
        radius: f64,
    },
    Capsule {
        radius: f64,
        length: f64,
    },
    /// A mesh file (resolved, absolute) with a per-axis scale.
    Mesh {
        path: PathBuf,
        scale: Vector3<f64>,
    },
}

#[derive(Clone, Debug, PartialEq)]
pub struct Geometry {
    pub(crate) origin: Isometry3<f64>,
    pub(crate) shape: Shape,
    /// RGBA colour of a visual, if the URDF gives one.
    pub(crate) rgba: Option<[f64; 4]>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Link {
    pub name: String,
    /// Index of the joint whose child this link is; `None` for the root.
    pub(crate) parent_joint: Option<usize>,
    pub visuals: Vec<Geometry>,
    pub collisions: Vec<Geometry>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    pub name: String,
    pub(crate) kind: JointKind,
    pub(crate) parent: usize,
    pub(crate) child: usize,
    pub(crate) origin: Isometry3<f64>,
    /// Unit axis in the joint frame (meaningless for fixed joints).
    pub(crate) axis: Unit<Vector3<f64>>,
    pub lower: f64,
    pub upper: f64,
    /// Velocity limit, rad/s or m/s (0 when the URDF gives none).
    pub(crate) velocity: f64,
    pub source: Source,
}

impl Joint {
    /// The joint's motion for value `v` (rotation about or translation along the axis).
    pub(crate) fn motion(&self, v: f64) -> Isometry3<f64> {
        match self.kind {
            JointKind::Fixed => Isometry3::identity(),
            JointKind::Revolute | JointKind::Continuous => {
                Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&self.axis, v))
            }
            JointKind::Prismatic => {
                Isometry3::from_parts(Translation3::from(self.axis.into_inner() * v), UnitQuaternion::identity())
            }
        }
    }
}

/// A joint as declared, before the tree is checked and ordered.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct JointSpec {
    pub(crate) name: String,
    pub(crate) kind: JointKind,
    pub(crate) parent: usize,
    pub(crate) child: usize,
    pub(crate) origin: Isometry3<f64>,
    pub(crate) axis: Unit<Vector3<f64>>,
    pub(crate) lower: f64,
    pub(crate) upper: f64,
    pub(crate) velocity: f64,
    /// (leader joint name, multiplier, offset).
    pub(crate) mimic: Option<(String, f64, f64)>,
}

/// A kinematic tree.
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    pub(crate) name: String,
    pub links: Vec<Link>,
    /// Joints in topological order.
    pub joints: Vec<Joint>,
    pub root: usize,
    /// Indices (into `joints`) of the active joints, in configuration order.
    pub active: Vec<usize>,
}

pub fn pose_from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

impl Model {
    /// Builds a model from links and joints in any order: checks the tree, orders the joints
    /// topologically and numbers the active joints in that order.
    pub(crate) fn from_specs(
        name: String,
        mut links: Vec<Link>,
        specs: Vec<JointSpec>,
        file: &Path,
    ) -> Result<Model, KinematicsError> {
        let f = || file.to_path_buf();
        for l in &mut links {
            l.parent_joint = None;
        }
        for (ji, r) in specs.iter().enumerate() {
            if let Some(c) = links[r.child].parent_joint {
                return Err(KinematicsError::TwoParents {
                    file: f(),
                    link: links[r.child].name.clone(),
                    first: specs[c].name.clone(),
                    second: r.name.clone(),
                });
            }
            links[r.child].parent_joint = Some(ji);
        }
        let raws = specs;
        let roots: Vec<usize> = (0..links.len()).filter(|&i| links[i].parent_joint.is_none()).collect();
        if roots.len() != 1 {
            return Err(KinematicsError::Roots {
                file: f(),
                roots: roots.iter().map(|&i| links[i].name.clone()).collect(),
            });
        }
        let root = roots[0];
        // Topological order: breadth first from the root, children in declaration order.
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); links.len()];
        for (ji, r) in raws.iter().enumerate() {
            children[r.parent].push(ji);
        }
        let mut order = Vec::with_capacity(raws.len());
        let mut queue = std::collections::VecDeque::from([root]);
        while let Some(l) = queue.pop_front() {
            for &ji in &children[l] {
                order.push(ji);
                queue.push_back(raws[ji].child);
            }
        }
        if order.len() != raws.len() {
            return Err(KinematicsError::Roots { file: f(), roots: Vec::new() });
        }
        let mut new_index = vec![0; raws.len()];
        for (n, &old) in order.iter().enumerate() {
            new_index[old] = n;
        }
        let mut raws: Vec<Option<JointSpec>> = raws.into_iter().map(Some).collect();
        let mut joints: Vec<Joint> = Vec::with_capacity(order.len());
        let mut mimics = Vec::new();
        for &old in &order {
            let r = raws[old].take().expect("each joint once");
            links[r.child].parent_joint = Some(joints.len());
            if let Some(m) = r.mimic.clone() {
                mimics.push((joints.len(), m));
            }
            joints.push(Joint {
                name: r.name,
                kind: r.kind,
                parent: r.parent,
                child: r.child,
                origin: r.origin,
                axis: r.axis,
                lower: r.lower,
                upper: r.upper,
                velocity: r.velocity,
                source: Source::None,
            });
        }
        let _ = new_index;
        let mimic_set: std::collections::HashSet<usize> = mimics.iter().map(|(j, _)| *j).collect();
        let mut active = Vec::new();
        for (ji, j) in joints.iter_mut().enumerate() {
            if j.kind.is_movable() && !mimic_set.contains(&ji) {
                j.source = Source::Active(active.len());
                active.push(ji);
            }
        }
        for (ji, (leader, multiplier, offset)) in mimics {
            let li = joints.iter().position(|j| j.name == leader);
            let Some(Source::Active(q)) = li.map(|li| joints[li].source) else {
                return Err(KinematicsError::BadMimic { file: f(), joint: joints[ji].name.clone(), leader });
            };
            if joints[ji].kind.is_movable() {
                joints[ji].source = Source::Mimic { leader: q, multiplier, offset };
            }
        }
        Ok(Model { name, links, joints, root, active })
    }

    pub fn dof(&self) -> usize {
        self.active.len()
    }

    pub fn link(&self, name: &str) -> Result<usize, KinematicsError> {
        self.links
            .iter()
            .position(|l| l.name == name)
            .ok_or_else(|| KinematicsError::NoLink { model: self.name.clone(), link: name.into() })
    }

    pub fn joint(&self, name: &str) -> Result<usize, KinematicsError> {
        self.joints
            .iter()
            .position(|j| j.name == name)
            .ok_or_else(|| KinematicsError::NoJoint { model: self.name.clone(), joint: name.into() })
    }

    /// Names of the active joints, in configuration order.
    pub fn active_names(&self) -> Vec<&str> {
        self.active.iter().map(|&j| self.joints[j].name.as_str()).collect()
    }

    /// Puts the active joints in the given order; every active joint must be named once.
    pub(crate) fn reorder_active(&mut self, order: &[&str]) -> Result<(), KinematicsError> {
        let new: Vec<usize> = order.iter().map(|n| self.joint(n)).collect::<Result<_, _>>()?;
        let mut remap = HashMap::new();
        for (ni, &j) in new.iter().enumerate() {
            if let Source::Active(old) = self.joints[j].source {
                remap.insert(old, ni);
            }
        }
        if remap.len() != self.active.len() || new.len() != self.active.len() {
            return Err(KinematicsError::Dof {
                model: self.name.clone(),
                expected: self.active.len(),
                found: new.len(),
            });
        }
        for j in &mut self.joints {
            j.source = match j.source {
                Source::Active(i) => Source::Active(remap[&i]),
                Source::Mimic { leader, multiplier, offset } => {
                    Source::Mimic { leader: remap[&leader], multiplier, offset }
                }
                Source::None => Source::None,
            };
        }
        self.active = new;
        Ok(())
    }

    /// The value joint `j` takes in configuration `q`.
    pub(crate) fn joint_value(&self, j: usize, q: &[f64]) -> f64 {
        match self.joints[j].source {
            Source::None => 0.0,
            Source::Active(i) => q[i],
            Source::Mimic { leader, multiplier, offset } => multiplier * q[leader] + offset,
        }
    }

    /// Poses of every link in the root frame (checked: `q` must have `dof()` values).
    pub fn fk(&self, q: &[f64]) -> Result<Vec<Isometry3<f64>>, KinematicsError> {
        if q.len() != self.dof() {
            return Err(KinematicsError::Dof { model: self.name.clone(), expected: self.dof(), found: q.len() });
        }
        Ok(self.fk_unchecked(q))
    }

    /// Poses of every link in the root frame. Panics if `q` is shorter than `dof()`.
    pub fn fk_unchecked(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        let mut poses = vec![Isometry3::identity(); self.links.len()];
        for (ji, j) in self.joints.iter().enumerate() {
            poses[j.child] = poses[j.parent] * j.origin * j.motion(self.joint_value(ji, q));
        }
        poses
    }

    /// The joints from the root down to `link`, in order.
    pub fn path_to(&self, link: usize) -> Vec<usize> {
        let mut path = Vec::new();
        let mut l = link;
        while let Some(j) = self.links[l].parent_joint {
            path.push(j);
            l = self.joints[j].parent;
        }
        path.reverse();
        path
    }

    /// The movable joints (not fixed, driven by a DoF or a mimic) from the root down to `link`:
    /// two links with the same list are rigid with each other.
    pub(crate) fn movable_above(&self, link: usize) -> Vec<usize> {
        let movable = |j: &usize| self.joints[*j].kind != JointKind::Fixed && self.joints[*j].source != Source::None;
        self.path_to(link).into_iter().filter(movable).collect()
    }

    /// Geometric Jacobian of `link`'s origin in the root frame: rows 0-2 linear velocity, rows
    /// 3-5 angular velocity, one column per active joint.
    pub fn jacobian(&self, q: &[f64], link: usize) -> Result<Matrix6xX<f64>, KinematicsError> {
        let poses = self.fk(q)?;
        let mut jac = Matrix6xX::zeros(self.dof());
        let p = poses[link].translation.vector;
        for ji in self.path_to(link) {
            let j = &self.joints[ji];
            let (col, scale) = match j.source {
                Source::None => continue,
                Source::Active(i) => (i, 1.0),
                Source::Mimic { leader, multiplier, .. } => (leader, multiplier),
            };
            // The joint frame after its origin (the axis does not move with its own motion).
            let frame = poses[j.parent] * j.origin;
            let axis = frame.rotation * j.axis.into_inner();
            let (lin, ang) = match j.kind {
                JointKind::Revolute | JointKind::Continuous => (axis.cross(&(p - frame.translation.vector)), axis),
                JointKind::Prismatic => (axis, Vector3::zeros()),
                JointKind::Fixed => continue,
            };
            for r in 0..3 {
                jac[(r, col)] += scale * lin[r];
                jac[(r + 3, col)] += scale * ang[r];
            }
        }
        Ok(jac)
    }

    /// The mid-range configuration (0 for unbounded joints).
    pub fn neutral(&self) -> Vec<f64> {
        self.active
            .iter()
            .map(|&j| {
                let jt = &self.joints[j];
                if jt.lower.is_finite() && jt.upper.is_finite() { 0.5 * (jt.lower + jt.upper) } else { 0.0 }
            })
            .collect()
    }
}

/// Roll, pitch, yaw (URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll)) of a rotation, accurate
/// near pitch = +-pi/2 too (atan2 throughout, no asin).
pub(crate) fn rpy_of(q: &UnitQuaternion<f64>) -> [f64; 3] {
    let m = q.to_rotation_matrix();
    let m = m.matrix();
    let c = m[(0, 0)].hypot(m[(1, 0)]);
    let pitch = (-m[(2, 0)]).atan2(c);
    if c > 1e-10 {
        [m[(2, 1)].atan2(m[(2, 2)]), pitch, m[(1, 0)].atan2(m[(0, 0)])]
    } else {
        // Gimbal lock: only roll - yaw (or roll + yaw) is defined; put it all in yaw.
        [0.0, pitch, (-m[(0, 1)]).atan2(m[(1, 1)])]
    }
}

/// The joint declarations of a model (mimic leaders by name), for editing and rebuilding.
pub(crate) fn specs_of(m: &Model) -> Vec<JointSpec> {
    m.joints
        .iter()
        .map(|j| JointSpec {
            name: j.name.clone(),
            kind: j.kind,
            parent: j.parent,
            child: j.child,
            origin: j.origin,
            axis: j.axis,
            lower: j.lower,
            upper: j.upper,
            velocity: j.velocity,
            mimic: match j.source {
                Source::Mimic { leader, multiplier, offset } => {
                    Some((m.joints[m.active[leader]].name.clone(), multiplier, offset))
                }
                _ => None,
            },
        })
        .collect()
}

/// Turns every movable joint for which `keep` is false into a fixed joint at `values[name]`
/// (0 if absent), folding its motion into the origin.
pub fn freeze(m: &Model, keep: &dyn Fn(&str) -> bool, values: &HashMap<String, f64>) -> Result<Model, KinematicsError> {
    let q: Vec<f64> = m.active.iter().map(|&j| values.get(&m.joints[j].name).copied().unwrap_or(0.0)).collect();
    let mut specs = specs_of(m);
    for (ji, s) in specs.iter_mut().enumerate() {
        if s.kind.is_movable() && !keep(&s.name) {
            s.origin *= m.joints[ji].motion(m.joint_value(ji, &q));
            s.kind = JointKind::Fixed;
            s.mimic = None;
            s.lower = 0.0;
            s.upper = 0.0;
        }
    }
    // A kept mimic whose leader was frozen follows nothing any more: freeze it too.
    let kept: std::collections::HashSet<String> =
        specs.iter().filter(|s| s.kind.is_movable()).map(|s| s.name.clone()).collect();
    for (ji, s) in specs.iter_mut().enumerate() {
        if let Some((leader, ..)) = &s.mimic
            && !kept.contains(leader)
        {
            s.origin *= m.joints[ji].motion(m.joint_value(ji, &q));
            s.kind = JointKind::Fixed;
            s.mimic = None;
        }
    }
    Model::from_specs(m.name.clone(), m.links.clone(), specs, Path::new(&m.name))
}

/// Helpers for this crate's kinematics tests: the shared assets and a seeded sampler.
#[cfg(test)]
pub(crate) mod testing {
    use super::Model;
    use std::path::{Path, PathBuf};

    /// A file under `../shared/assets`.
    pub(crate) fn shared(rel: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/assets").join(rel)
    }

    /// Uniform in [0, 1), from a 64-bit LCG (reproducible, no dependency).
    pub(crate) fn lcg(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64) / ((1u64 << 53) as f64)
    }

    /// A configuration within the joint limits ([-3, 3] for unbounded joints).
    pub(crate) fn random_q(m: &Model, seed: &mut u64) -> Vec<f64> {
        m.active
            .iter()
            .map(|&j| {
                let jt = &m.joints[j];
                let (lo, hi) = if jt.lower.is_finite() && jt.upper.is_finite() && jt.upper > jt.lower {
                    (jt.lower, jt.upper)
                } else {
                    (-3.0, 3.0)
                };
                lo + (hi - lo) * lcg(seed)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::testing::*;
    use super::*;

    #[test]
    fn the_shared_urdfs_load() {
        for (f, dof) in [
            ("franka_panda/panda.urdf", 8),
            ("robotnik_summit_xl/summit_xl.urdf", 4),
            ("pal_tiago/tiago.urdf", 0),
            ("ridgeback_ur5/ridgeback_ur5.urdf", 0),
            ("objects/sektion_cabinet/sektion_cabinet.urdf", 4),
            ("objects/calvin_table_A/calvin_table_A.urdf", 0),
        ] {
            let m = Model::from_urdf_file(&shared(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
            if dof > 0 {
                assert_eq!(m.dof(), dof, "{f}: {:?}", m.active_names());
            }
            assert!(m.dof() > 0, "{f}");
        }
    }

    #[test]
    fn panda_fk_matches_the_known_home_pose() {
        let m = Model::from_urdf_file(&shared("franka_panda/panda.urdf")).unwrap();
        let mut q = vec![0.0; m.dof()];
        // Home configuration of the Panda.
        q[..7].copy_from_slice(&[
            0.0,
            0.0,
            0.0,
            -std::f64::consts::FRAC_PI_2,
            0.0,
            std::f64::consts::FRAC_PI_2,
            std::f64::consts::FRAC_PI_4,
        ]);
        let poses = m.fk(&q).unwrap();
        let flange = poses[m.link("panda_link8").unwrap()].translation.vector;
        // Elbow at -pi/2 lays the forearm horizontal and wrist joint 6 at pi/2 points the flange
        // down. From the Panda's DH table: x = a3 + d5 + a7 = 0.0825 + 0.384 + 0.088,
        // z = d1 + d3 + a4 - d_flange = 0.333 + 0.316 + 0.0825 - 0.107.
        assert!((flange - Vector3::new(0.5545, 0.0, 0.6245)).norm() < 1e-9, "{flange}");
    }

    #[test]
    fn jacobians_match_finite_differences() {
        for f in ["franka_panda/panda.urdf", "objects/sektion_cabinet/sektion_cabinet.urdf", "pal_tiago/tiago.urdf"] {
            let m = Model::from_urdf_file(&shared(f)).unwrap();
            let mut seed = 7;
            for _ in 0..20 {
                let q = random_q(&m, &mut seed);
                let link = (lcg(&mut seed) * m.links.len() as f64) as usize;
                let jac = m.jacobian(&q, link).unwrap();
                let h = 1e-6;
                for c in 0..m.dof() {
                    let (mut qp, mut qm) = (q.clone(), q.clone());
                    qp[c] += h;
                    qm[c] -= h;
                    let (tp, tm) = (m.fk(&qp).unwrap()[link], m.fk(&qm).unwrap()[link]);
                    let dp = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
                    let dr = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
                    for r in 0..3 {
                        assert!(
                            (jac[(r, c)] - dp[r]).abs() < 1e-5,
                            "{f} link {link} col {c}: {} vs {}",
                            jac[(r, c)],
                            dp[r]
                        );
                        assert!((jac[(r + 3, c)] - dr[r]).abs() < 1e-5, "{f} link {link} col {c} angular");
                    }
                }
            }
        }
    }
    #[test]
    fn mimic_joints_follow_their_leader() {
        let body = r#"<link name="a"/><link name="b"/><link name="c"/>
            <joint name="j1" type="prismatic"><parent link="a"/><child link="b"/><axis xyz="1 0 0"/><limit lower="0" upper="1" effort="1" velocity="1"/></joint>
            <joint name="j2" type="prismatic"><parent link="a"/><child link="c"/><axis xyz="0 1 0"/><limit lower="0" upper="1" effort="1" velocity="1"/><mimic joint="j1" multiplier="2" offset="0.1"/></joint>"#;
        let m = Model::from_urdf_str(&format!("<robot name=\"t\">{body}</robot>"), Path::new("/tmp/m.urdf")).unwrap();
        assert_eq!(m.dof(), 1);
        let p = m.fk(&[0.3]).unwrap();
        assert!((p[2].translation.vector - Vector3::new(0.0, 0.7, 0.0)).norm() < 1e-12);
        let jac = m.jacobian(&[0.3], 2).unwrap();
        assert!((jac[(1, 0)] - 2.0).abs() < 1e-12);
        assert!(matches!(m.fk(&[0.1, 0.2]), Err(KinematicsError::Dof { expected: 1, found: 2, .. })));
    }
}
