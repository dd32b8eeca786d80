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
pub enum JointKind {
    Fixed,
    /// Rotation about the axis within limits.
    Revolute,
    /// Rotation about the axis without limits.
    Continuous,
    /// Translation along the axis.
    Prismatic,
}

impl JointKind {
    pub fn is_movable(self) -> bool {
        self != JointKind::Fixed
    }
    pub fn urdf_name(self) -> &'static str {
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
pub enum Shape {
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
    pub origin: Isometry3<f64>,
    pub shape: Shape,
    /// RGBA colour of a visual, if the URDF gives one.
    pub rgba: Option<[f64; 4]>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Link {
    pub name: String,
    /// Index of the joint whose child this link is; `None` for the root.
    pub parent_joint: Option<usize>,
    pub visuals: Vec<Geometry>,
    pub collisions: Vec<Geometry>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    pub name: String,
    pub kind: JointKind,
    pub parent: usize,
    pub child: usize,
    pub origin: Isometry3<f64>,
    /// Unit axis in the joint frame (meaningless for fixed joints).
    pub axis: Unit<Vector3<f64>>,
    pub lower: f64,
    pub upper: f64,
    /// Velocity limit, rad/s or m/s (0 when the URDF gives none).
    pub velocity: f64,
    pub source: Source,
}

impl Joint {
    /// The joint's motion for value `v` (rotation about or translation along the axis).
    pub fn motion(&self, v: f64) -> Isometry3<f64> {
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
pub struct JointSpec {
    pub name: String,
    pub kind: JointKind,
    pub parent: usize,
    pub child: usize,
    pub origin: Isometry3<f64>,
    pub axis: Unit<Vector3<f64>>,
    pub lower: f64,
    pub upper: f64,
    pub velocity: f64,
    /// (leader joint name, multiplier, offset).
    pub mimic: Option<(String, f64, f64)>,
}

/// A kinematic tree.
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    pub name: String,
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
    /// Loads a URDF file; mesh paths resolve relative to its folder.
    pub fn from_urdf_file(file: &Path) -> Result<Model, KinematicsError> {
        let text =
            std::fs::read_to_string(file).map_err(|e| KinematicsError::Read { file: file.to_path_buf(), source: e })?;
        Model::from_urdf_str(&text, file)
    }

    /// Parses URDF text as if read from `file`.
    pub fn from_urdf_str(text: &str, file: &Path) -> Result<Model, KinematicsError> {
        // A joint type urdf-rs does not know is a parse error (it names the file); a type it
        // knows but we do not support (planar, floating, spherical) is named below.
        let robot = urdf_rs::read_from_string(text)
            .map_err(|e| KinematicsError::Parse { file: file.to_path_buf(), message: e.to_string() })?;
        let dir = file.parent().unwrap_or(Path::new("."));
        let f = || file.to_path_buf();
        let finite = |element: &str, field: &'static str, vals: &[f64]| -> Result<(), KinematicsError> {
            match vals.iter().find(|v| !v.is_finite()) {
                Some(&value) => {
                    Err(KinematicsError::NotFinite { file: f(), element: element.to_string(), field, value })
                }
                None => Ok(()),
            }
        };
        let mut link_index = HashMap::new();
        let mut links = Vec::with_capacity(robot.links.len());
        for (i, l) in robot.links.iter().enumerate() {
            link_index.insert(l.name.clone(), i);
            let geom = |origin: &urdf_rs::Pose,
                        g: &urdf_rs::Geometry,
                        rgba: Option<[f64; 4]>,
                        what: &str|
             -> Result<Geometry, KinematicsError> {
                let element = format!("link `{}` {what}", l.name);
                finite(&element, "origin", &[origin.xyz.0, origin.rpy.0].concat())?;
                let shape = match g {
                    urdf_rs::Geometry::Box { size } => {
                        finite(&element, "size", &size.0)?;
                        Shape::Box { size: Vector3::from(size.0) }
                    }
                    urdf_rs::Geometry::Cylinder { radius, length } => {
                        finite(&element, "radius/length", &[*radius, *length])?;
                        Shape::Cylinder { radius: *radius, length: *length }
                    }
                    urdf_rs::Geometry::Capsule { radius, length } => {
                        finite(&element, "radius/length", &[*radius, *length])?;
                        Shape::Capsule { radius: *radius, length: *length }
                    }
                    urdf_rs::Geometry::Sphere { radius } => {
                        finite(&element, "radius", &[*radius])?;
                        Shape::Sphere { radius: *radius }
                    }
                    urdf_rs::Geometry::Mesh { filename, scale } => {
                        let raw = filename.strip_prefix("file://").unwrap_or(filename);
                        let resolved = dir.join(raw);
                        if raw.starts_with("package://") || !resolved.is_file() {
                            return Err(KinematicsError::MissingMesh {
                                file: f(),
                                link: l.name.clone(),
                                mesh: filename.clone(),
                                resolved,
                            });
                        }
                        let s = scale.as_ref().map(|s| s.0).unwrap_or([1.0; 3]);
                        finite(&element, "scale", &s)?;
                        Shape::Mesh { path: resolved, scale: Vector3::from(s) }
                    }
                };
                Ok(Geometry { origin: pose_from_xyz_rpy(origin.xyz.0, origin.rpy.0), shape, rgba })
            };
            let mut visuals = Vec::new();
            for v in &l.visual {
                let rgba = v.material.as_ref().and_then(|m| m.color.as_ref()).map(|c| c.rgba.0);
                visuals.push(geom(&v.origin, &v.geometry, rgba, "visual")?);
            }
            let mut collisions = Vec::new();
            for c in &l.collision {
                collisions.push(geom(&c.origin, &c.geometry, None, "collision")?);
            }
            links.push(Link { name: l.name.clone(), parent_joint: None, visuals, collisions });
        }

        let mut specs = Vec::with_capacity(robot.joints.len());
        for j in &robot.joints {
            let kind = match &j.joint_type {
                urdf_rs::JointType::Fixed => JointKind::Fixed,
                urdf_rs::JointType::Revolute => JointKind::Revolute,
                urdf_rs::JointType::Continuous => JointKind::Continuous,
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                other => {
                    return Err(KinematicsError::UnsupportedJoint {
                        file: f(),
                        joint: j.name.clone(),
                        kind: format!("{other:?}").to_lowercase(),
                    });
                }
            };
            let find = |name: &str| {
                link_index.get(name).copied().ok_or_else(|| KinematicsError::UnknownLink {
                    file: f(),
                    joint: j.name.clone(),
                    link: name.to_string(),
                })
            };
            let parent = find(&j.parent.link)?;
            let child = find(&j.child.link)?;
            let element = format!("joint `{}`", j.name);
            finite(&element, "origin", &[j.origin.xyz.0, j.origin.rpy.0].concat())?;
            finite(&element, "axis", &j.axis.xyz.0)?;
            finite(&element, "limit", &[j.limit.lower, j.limit.upper, j.limit.velocity])?;
            let axis = Vector3::from(j.axis.xyz.0);
            let axis = if kind.is_movable() {
                Unit::try_new(axis, 1e-12)
                    .ok_or_else(|| KinematicsError::ZeroAxis { file: f(), joint: j.name.clone() })?
            } else {
                Unit::try_new(axis, 1e-12).unwrap_or(Vector3::x_axis())
            };
            let (lower, upper) = match kind {
                JointKind::Continuous => (f64::NEG_INFINITY, f64::INFINITY),
                JointKind::Fixed => (0.0, 0.0),
                _ => (j.limit.lower, j.limit.upper),
            };
            let mimic =
                j.mimic.as_ref().map(|m| (m.joint.clone(), m.multiplier.unwrap_or(1.0), m.offset.unwrap_or(0.0)));
            specs.push(JointSpec {
                name: j.name.clone(),
                kind,
                parent,
                child,
                origin: pose_from_xyz_rpy(j.origin.xyz.0, j.origin.rpy.0),
                axis,
                lower,
                upper,
                velocity: j.limit.velocity,
                mimic,
            });
        }
        Model::from_specs(robot.name, links, specs, file)
    }

    /// Builds a model from links and joints in any order: checks the tree, orders the joints
    /// topologically and numbers the active joints in that order.
    pub fn from_specs(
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
    pub fn reorder_active(&mut self, order: &[&str]) -> Result<(), KinematicsError> {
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
    pub fn joint_value(&self, j: usize, q: &[f64]) -> f64 {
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

fn fmt3(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x}")).collect::<Vec<_>>().join(" ")
}

/// Roll, pitch, yaw (URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll)) of a rotation, accurate
/// near pitch = +-pi/2 too (atan2 throughout, no asin).
pub fn rpy_of(q: &UnitQuaternion<f64>) -> [f64; 3] {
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

fn origin_xml(o: &Isometry3<f64>) -> String {
    let t = o.translation.vector;
    let [r, p, y] = rpy_of(&o.rotation);
    format!("<origin xyz=\"{}\" rpy=\"{}\"/>", fmt3(&[t.x, t.y, t.z]), fmt3(&[r, p, y]))
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('"', "&quot;").replace('<', "&lt;").replace('>', "&gt;")
}

impl Model {
    /// The model as URDF text. `mesh` maps each mesh file to the `filename` to write (e.g. a
    /// path relative to where the URDF will live). Deterministic: the same model writes the same
    /// bytes. Continuous joints are written as such; joint limits and mimics are kept.
    pub fn to_urdf(&self, mesh: &dyn Fn(&Path) -> String) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(s, "<?xml version=\"1.0\"?>\n<robot name=\"{}\">", xml_escape(&self.name));
        let geom = |s: &mut String, tag: &str, g: &Geometry, n: usize| {
            let _ = writeln!(s, "    <{tag}>\n      {}", origin_xml(&g.origin));
            let shape = match &g.shape {
                Shape::Box { size } => format!("<box size=\"{}\"/>", fmt3(size.as_slice())),
                Shape::Cylinder { radius, length } => format!("<cylinder radius=\"{radius}\" length=\"{length}\"/>"),
                Shape::Sphere { radius } => format!("<sphere radius=\"{radius}\"/>"),
                Shape::Capsule { radius, length } => format!("<capsule radius=\"{radius}\" length=\"{length}\"/>"),
                Shape::Mesh { path, scale } => {
                    format!("<mesh filename=\"{}\" scale=\"{}\"/>", xml_escape(&mesh(path)), fmt3(scale.as_slice()))
                }
            };
            let _ = writeln!(s, "      <geometry>{shape}</geometry>");
            if let Some(c) = g.rgba {
                let _ = writeln!(s, "      <material name=\"m{n}\"><color rgba=\"{}\"/></material>", fmt3(&c));
            }
            let _ = writeln!(s, "    </{tag}>");
        };
        for l in &self.links {
            let _ = writeln!(s, "  <link name=\"{}\">", xml_escape(&l.name));
            for (i, g) in l.visuals.iter().enumerate() {
                geom(&mut s, "visual", g, i);
            }
            for (i, g) in l.collisions.iter().enumerate() {
                geom(&mut s, "collision", g, i);
            }
            let _ = writeln!(s, "  </link>");
        }
        for j in &self.joints {
            let _ = writeln!(s, "  <joint name=\"{}\" type=\"{}\">", xml_escape(&j.name), j.kind.urdf_name());
            let _ = writeln!(
                s,
                "    <parent link=\"{}\"/>\n    <child link=\"{}\"/>",
                xml_escape(&self.links[j.parent].name),
                xml_escape(&self.links[j.child].name)
            );
            let _ = writeln!(s, "    {}", origin_xml(&j.origin));
            if j.kind.is_movable() {
                let _ = writeln!(s, "    <axis xyz=\"{}\"/>", fmt3(j.axis.as_slice()));
                match j.kind {
                    JointKind::Continuous => {
                        let _ = writeln!(s, "    <limit effort=\"0\" velocity=\"{}\"/>", j.velocity);
                    }
                    _ => {
                        let _ = writeln!(
                            s,
                            "    <limit lower=\"{}\" upper=\"{}\" effort=\"0\" velocity=\"{}\"/>",
                            j.lower, j.upper, j.velocity
                        );
                    }
                }
                if let Source::Mimic { leader, multiplier, offset } = j.source {
                    let _ = writeln!(
                        s,
                        "    <mimic joint=\"{}\" multiplier=\"{multiplier}\" offset=\"{offset}\"/>",
                        xml_escape(&self.joints[self.active[leader]].name)
                    );
                }
            }
            let _ = writeln!(s, "  </joint>");
        }
        s.push_str("</robot>\n");
        s
    }
}

/// Helpers for this crate's kinematics tests: the shared assets and a seeded sampler.
#[cfg(test)]
pub(crate) mod testing {
    use super::Model;
    use std::path::{Path, PathBuf};

    /// A file under `../shared/assets`.
    pub fn shared(rel: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/assets").join(rel)
    }

    /// Uniform in [0, 1), from a 64-bit LCG (reproducible, no dependency).
    pub fn lcg(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64) / ((1u64 << 53) as f64)
    }

    /// A configuration within the joint limits ([-3, 3] for unbounded joints).
    pub fn random_q(m: &Model, seed: &mut u64) -> Vec<f64> {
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

    fn urdf(body: &str) -> String {
        format!("<robot name=\"t\">{body}</robot>")
    }

    #[test]
    fn bad_urdfs_name_the_problem() {
        let file = Path::new("/tmp/bad.urdf");
        let err = |body: &str| Model::from_urdf_str(&urdf(body), file).unwrap_err().to_string();
        let two = r#"<link name="a"/><link name="b"/>"#;
        assert!(err(two).contains("exactly one root link, found a, b"), "{}", err(two));
        let ghost = r#"<link name="a"/><joint name="j" type="fixed"><parent link="a"/><child link="ghost"/></joint>"#;
        assert!(err(ghost).contains("joint `j` names link `ghost`"), "{}", err(ghost));
        let mesh = r#"<link name="a"><visual><geometry><mesh filename="nowhere.stl"/></geometry></visual></link>"#;
        assert!(err(mesh).contains("link `a` uses mesh `nowhere.stl`"), "{}", err(mesh));
        let nan = r#"<link name="a"/><link name="b"/><joint name="j" type="revolute"><origin xyz="0 NaN 0"/><parent link="a"/><child link="b"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>"#;
        assert!(err(nan).contains("joint `j`: origin must be finite"), "{}", err(nan));
        let planar = r#"<link name="a"/><link name="b"/><joint name="j" type="planar"><parent link="a"/><child link="b"/></joint>"#;
        assert!(err(planar).contains("joint `j` has type `planar`"), "{}", err(planar));
        let looped = r#"<link name="a"/><link name="b"/><link name="c"/>
            <joint name="j1" type="fixed"><parent link="a"/><child link="b"/></joint>
            <joint name="j2" type="fixed"><parent link="b"/><child link="c"/></joint>
            <joint name="j3" type="fixed"><parent link="c"/><child link="b"/></joint>"#;
        assert!(err(looped).contains("link `b` has two parent joints"), "{}", err(looped));
        let bogus = r#"<link name="a"/><link name="b"/><joint name="j" type="bogus"><parent link="a"/><child link="b"/></joint>"#;
        assert!(err(bogus).contains("bad.urdf"), "{}", err(bogus));
    }

    #[test]
    fn urdf_round_trip_keeps_the_kinematics() {
        for f in ["franka_panda/panda.urdf", "pal_tiago/tiago.urdf", "objects/sektion_cabinet/sektion_cabinet.urdf"] {
            let m = Model::from_urdf_file(&shared(f)).unwrap();
            let text = m.to_urdf(&|p| p.display().to_string());
            let back = Model::from_urdf_str(&text, &shared(f)).unwrap();
            assert_eq!(back.active_names(), m.active_names(), "{f}");
            assert!(text == m.to_urdf(&|p| p.display().to_string()), "{f}: writing is deterministic");
            let mut seed = 1;
            for _ in 0..10 {
                let q = random_q(&m, &mut seed);
                let (a, b) = (m.fk(&q).unwrap(), back.fk(&q).unwrap());
                for (x, y) in a.iter().zip(&b) {
                    let (dt, dr) =
                        ((x.translation.vector - y.translation.vector).norm(), x.rotation.angle_to(&y.rotation));
                    assert!(dt < 1e-12 && dr < 1e-10, "{f}: {dt} m, {dr} rad");
                }
            }
        }
    }

    #[test]
    fn rpy_round_trips_even_at_gimbal_lock() {
        let mut seed = 9;
        for i in 0..200 {
            let mut rpy = [lcg(&mut seed) * 6.0 - 3.0, lcg(&mut seed) * 3.0 - 1.5, lcg(&mut seed) * 6.0 - 3.0];
            if i % 4 == 0 {
                rpy[1] = if i % 8 == 0 { std::f64::consts::FRAC_PI_2 } else { -std::f64::consts::FRAC_PI_2 };
            }
            let q = UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]);
            let [r, p, y] = rpy_of(&q);
            assert!(q.angle_to(&UnitQuaternion::from_euler_angles(r, p, y)) < 1e-12, "{rpy:?}");
        }
    }

    #[test]
    fn mimic_joints_follow_their_leader() {
        let body = r#"<link name="a"/><link name="b"/><link name="c"/>
            <joint name="j1" type="prismatic"><parent link="a"/><child link="b"/><axis xyz="1 0 0"/><limit lower="0" upper="1" effort="1" velocity="1"/></joint>
            <joint name="j2" type="prismatic"><parent link="a"/><child link="c"/><axis xyz="0 1 0"/><limit lower="0" upper="1" effort="1" velocity="1"/><mimic joint="j1" multiplier="2" offset="0.1"/></joint>"#;
        let m = Model::from_urdf_str(&urdf(body), Path::new("/tmp/m.urdf")).unwrap();
        assert_eq!(m.dof(), 1);
        let p = m.fk(&[0.3]).unwrap();
        assert!((p[2].translation.vector - Vector3::new(0.0, 0.7, 0.0)).norm() < 1e-12);
        let jac = m.jacobian(&[0.3], 2).unwrap();
        assert!((jac[(1, 0)] - 2.0).abs() < 1e-12);
        assert!(matches!(m.fk(&[0.1, 0.2]), Err(KinematicsError::Dof { expected: 1, found: 2, .. })));
    }
}
