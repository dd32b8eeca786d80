//! An independent check of planned open-task trajectories, from the files on disk and nothing
//! the pipeline computed: the robot description's two URDFs and mount, the object's URDF through
//! its own tree (not the AKR), the scene file's boxes, parsed here with urdf-rs, toml and
//! mesh-loader, posed by forward kinematics written here, and tested with parry3d's point
//! queries.
//!
//! At every sample: no surface point of a robot link lies inside a scene box (the floor: links
//! the arm moves), an object link (the gripper and the held handle excepted) or another robot
//! link (adjacent links and pairs already in contact at home excepted), and no corner, edge or
//! vertex point of those lies inside a robot link; joints within the URDFs' and description's
//! limits, velocities and accelerations (finite differences); the grasp rigid (the handle's pose
//! in the TCP's frame constant within 1 cm and 0.05 rad, the task constraint's tolerance).
//! Surface points are mesh vertices and points at most `SPACING_M` apart along mesh and primitive
//! edges; a point deeper than `DEPTH_M` fails. What it cannot see: two faces crossing with no
//! sampled point of either inside the other deeper than that (shallow edge-on-edge crossings).

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use parry3d::bounding_volume::BoundingVolume;
use parry3d::math::{Pose, Rot3, Vec3};
use parry3d::shape::{Ball, Cuboid, Cylinder, SharedShape, TriMesh, TriMeshFlags};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Deepest a sample point may sit inside another solid, m (the certificate allows 10 µm).
pub const DEPTH_M: f64 = 1e-4;
/// Largest distance between sample points along a primitive's edges, m.
const SPACING_M: f64 = 0.005;

/// One collision element: its shape in its link's frame and the points on its surface.
struct Part {
    link: String,
    origin: Isometry3<f64>,
    shape: SharedShape,
    /// Whether the shape holds its inside (primitives, closed meshes): points can be in it.
    solid: bool,
    points: Vec<Point3<f64>>,
}

/// A URDF tree: joints by child link, collision parts.
struct Tree {
    root: String,
    joints: BTreeMap<String, urdf_rs::Joint>,
    parts: Vec<Part>,
}

fn iso(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

fn pose32(p: &Isometry3<f64>) -> Pose {
    let (t, q) = (p.translation.vector, p.rotation.quaternion());
    Pose::from_parts(
        Vec3::new(t.x as f32, t.y as f32, t.z as f32),
        Rot3::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32),
    )
}

/// Points at most `SPACING_M` apart along the segment a-b, both ends included.
fn along(a: Point3<f64>, b: Point3<f64>, out: &mut Vec<Point3<f64>>) {
    let n = ((b - a).norm() / SPACING_M).ceil().max(1.0) as usize;
    out.extend((0..=n).map(|k| a + (b - a) * (k as f64 / n as f64)));
}

fn box_points(h: Vector3<f64>) -> Vec<Point3<f64>> {
    let mut out = Vec::new();
    for axis in 0..3 {
        for s1 in [-1.0, 1.0] {
            for s2 in [-1.0, 1.0] {
                let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
                let mut a = Point3::origin();
                a[u] = s1 * h[u];
                a[v] = s2 * h[v];
                let mut b = a;
                a[axis] = -h[axis];
                b[axis] = h[axis];
                along(a, b, &mut out);
            }
        }
    }
    out
}

/// Rings at both ends and lines between them, about the z axis.
fn cylinder_points(r: f64, half: f64) -> Vec<Point3<f64>> {
    let n = ((std::f64::consts::TAU * r / SPACING_M).ceil() as usize).max(8);
    let mut out = Vec::new();
    for k in 0..n {
        let t = std::f64::consts::TAU * k as f64 / n as f64;
        let (x, y) = (r * t.cos(), r * t.sin());
        along(Point3::new(x, y, -half), Point3::new(x, y, half), &mut out);
        out.push(Point3::new(0.0, 0.0, half));
        out.push(Point3::new(0.0, 0.0, -half));
    }
    out
}

fn ball_points(r: f64) -> Vec<Point3<f64>> {
    let n = ((4.0 * std::f64::consts::PI * r * r / (SPACING_M * SPACING_M)).ceil() as usize).max(32);
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|k| {
            let z = 1.0 - 2.0 * (k as f64 + 0.5) / n as f64;
            let (s, t) = ((1.0 - z * z).sqrt(), golden * k as f64);
            Point3::new(r * s * t.cos(), r * s * t.sin(), r * z)
        })
        .collect()
}

fn mesh_part(file: &Path, scale: [f64; 3]) -> (SharedShape, bool, Vec<Point3<f64>>) {
    let scene = mesh_loader::Loader::default().load(file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    let (mut vertices, mut triangles) = (Vec::new(), Vec::new());
    for m in &scene.meshes {
        let base = vertices.len() as u32;
        vertices.extend(
            m.vertices
                .iter()
                .map(|v| Point3::new(v[0] as f64 * scale[0], v[1] as f64 * scale[1], v[2] as f64 * scale[2])),
        );
        triangles.extend(m.faces.iter().map(|f| [f[0] + base, f[1] + base, f[2] + base]));
    }
    let v32: Vec<Vec3> = vertices.iter().map(|p| Vec3::new(p.x as f32, p.y as f32, p.z as f32)).collect();
    // Sample points: every vertex, and points along every edge (each edge once, by its ends).
    let mut points = vertices.clone();
    let key = |p: &Point3<f64>| [p.x, p.y, p.z].map(|v| (v * 1e6).round() as i64);
    let mut edges = BTreeSet::new();
    for t in &triangles {
        for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            let (a, b) = (vertices[a as usize], vertices[b as usize]);
            let (ka, kb) = (key(&a), key(&b));
            if edges.insert(if ka <= kb { (ka, kb) } else { (kb, ka) }) && (b - a).norm() > SPACING_M {
                along(a, b, &mut points);
            }
        }
    }
    let flags = TriMeshFlags::MERGE_DUPLICATE_VERTICES | TriMeshFlags::DELETE_DEGENERATE_TRIANGLES;
    // A closed, consistently wound mesh holds its inside (pseudo-normals); an open one is a surface.
    match TriMesh::with_flags(v32.clone(), triangles.clone(), flags | TriMeshFlags::ORIENTED) {
        Ok(m) => (SharedShape::new(m), true, points),
        Err(_) => (SharedShape::new(TriMesh::with_flags(v32, triangles, flags).unwrap()), false, points),
    }
}

impl Tree {
    /// The URDF at `file`, without the links named in `skip`, meshes scaled by `scale`.
    fn load(file: &Path, skip: &[String], scale: f64) -> Tree {
        let robot = urdf_rs::read_file(file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        let dir = file.parent().unwrap();
        let joints: BTreeMap<String, urdf_rs::Joint> =
            robot.joints.iter().map(|j| (j.child.link.clone(), j.clone())).collect();
        let root = robot.links.iter().find(|l| !joints.contains_key(&l.name)).unwrap().name.clone();
        let mut parts = Vec::new();
        for link in robot.links.iter().filter(|l| !skip.contains(&l.name)) {
            for c in &link.collision {
                let o = iso(*c.origin.xyz, *c.origin.rpy);
                let origin = Isometry3::from_parts((o.translation.vector * scale).into(), o.rotation);
                let (shape, solid, points, origin) = match &c.geometry {
                    urdf_rs::Geometry::Box { size } => {
                        let h = Vector3::new(size[0], size[1], size[2]) * (scale / 2.0);
                        let s = SharedShape::new(Cuboid::new(Vec3::new(h.x as f32, h.y as f32, h.z as f32)));
                        (s, true, box_points(h), origin)
                    }
                    urdf_rs::Geometry::Cylinder { radius, length } => {
                        let (r, half) = (radius * scale, length * scale / 2.0);
                        // parry's cylinder stands on y, the URDF's on z.
                        let turn = UnitQuaternion::from_euler_angles(std::f64::consts::FRAC_PI_2, 0.0, 0.0);
                        let pts = cylinder_points(r, half).into_iter().map(|p| turn.inverse() * p).collect();
                        let s = SharedShape::new(Cylinder::new(half as f32, r as f32));
                        (s, true, pts, origin * turn)
                    }
                    urdf_rs::Geometry::Sphere { radius } => (
                        SharedShape::new(Ball::new((radius * scale) as f32)),
                        true,
                        ball_points(radius * scale),
                        origin,
                    ),
                    urdf_rs::Geometry::Mesh { filename, scale: s } => {
                        let s = s.as_ref().map_or([1.0; 3], |v| **v).map(|v| v * scale);
                        let (shape, solid, pts) = mesh_part(&dir.join(filename), s);
                        (shape, solid, pts, origin)
                    }
                    other => panic!("{}: {other:?} is not checked here", link.name),
                };
                parts.push(Part { link: link.name.clone(), origin, shape, solid, points });
            }
        }
        Tree { root, joints, parts }
    }

    /// The joint named `name`.
    fn joint(&self, name: &str) -> &urdf_rs::Joint {
        self.joints.values().find(|j| j.name == name).unwrap_or_else(|| panic!("no joint `{name}`"))
    }

    /// World poses of every link with the root at `root` and joint values `q` (by name; others 0).
    fn fk(&self, root: &Isometry3<f64>, q: &BTreeMap<String, f64>) -> BTreeMap<String, Isometry3<f64>> {
        let mut out = BTreeMap::new();
        out.insert(self.root.clone(), *root);
        let mut todo: Vec<&urdf_rs::Joint> = self.joints.values().collect();
        while !todo.is_empty() {
            let before = todo.len();
            todo.retain(|j| {
                let Some(parent) = out.get(&j.parent.link).copied() else { return true };
                let v = match &j.mimic {
                    Some(m) => {
                        q.get(&m.joint).copied().unwrap_or(0.0) * m.multiplier.unwrap_or(1.0) + m.offset.unwrap_or(0.0)
                    }
                    None => q.get(&j.name).copied().unwrap_or(0.0),
                };
                let axis = Vector3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]);
                let motion = match j.joint_type {
                    urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => Isometry3::from_parts(
                        Translation3::identity(),
                        UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(axis), v),
                    ),
                    urdf_rs::JointType::Prismatic => {
                        Isometry3::from_parts((axis * v).into(), UnitQuaternion::identity())
                    }
                    _ => Isometry3::identity(),
                };
                out.insert(j.child.link.clone(), parent * iso(*j.origin.xyz, *j.origin.rpy) * motion);
                false
            });
            assert!(
                todo.len() < before,
                "joints not connected to `{}`: {:?}",
                self.root,
                todo.iter().map(|j| &j.name).collect::<Vec<_>>()
            );
        }
        out
    }
}

/// A part placed in the world.
struct Placed<'a> {
    part: &'a Part,
    pose: Isometry3<f64>,
    aabb: parry3d::bounding_volume::Aabb,
}

fn place<'a>(part: &'a Part, link_pose: &Isometry3<f64>) -> Placed<'a> {
    let pose = link_pose * part.origin;
    Placed { part, pose, aabb: part.shape.compute_aabb(&pose32(&pose)) }
}

/// The deepest point of `a`'s surface inside `b`, m (0 when none is).
fn depth_in(a: &Placed, b: &Placed) -> f64 {
    if !b.part.solid || !a.aabb.intersects(&b.aabb) {
        return 0.0;
    }
    let into_b = b.pose.inverse() * a.pose;
    let mut deepest = 0.0f64;
    for p in &a.part.points {
        let w = a.pose * p;
        let w32 = Vec3::new(w.x as f32, w.y as f32, w.z as f32);
        if !b.aabb.contains_local_point(w32) {
            continue;
        }
        let l = into_b * p;
        let l32 = Vec3::new(l.x as f32, l.y as f32, l.z as f32);
        if b.part.shape.contains_local_point(l32) {
            let proj = b.part.shape.project_local_point(l32, false);
            deepest = deepest.max(f64::from((proj.point - l32).length()));
        }
    }
    deepest
}

/// Either solid's points in the other, m.
fn overlap(a: &Placed, b: &Placed) -> f64 {
    depth_in(a, b).max(depth_in(b, a))
}

fn f64s(v: &toml::Value, key: &str) -> Vec<f64> {
    v[key].as_array().unwrap_or_else(|| panic!("{key}")).iter().map(|x| x.as_float().unwrap()).collect()
}

fn arr3(v: &[f64]) -> [f64; 3] {
    [v[0], v[1], v[2]]
}

/// The robot as its description states it: base URDF, arm URDF on the mount, planned and fixed
/// joints, limits.
struct Robot {
    base: Tree,
    arm: Tree,
    mount_link: String,
    mount: Isometry3<f64>,
    planned: Vec<String>,
    fixed: BTreeMap<String, f64>,
    tcp: String,
    home: Vec<f64>,
    /// Per DoF (base x, y, yaw, planned joints): lower, upper, velocity, acceleration.
    limits: Vec<[f64; 4]>,
}

impl Robot {
    fn load(description: &Path) -> Robot {
        let text = std::fs::read_to_string(description).unwrap();
        let d: toml::Value = toml::from_str(&text).unwrap();
        let dir = description.parent().unwrap();
        let skip: Vec<String> = d["spheres"]
            .get("skip_links")
            .and_then(|v| v.as_array())
            .map(|a| a.iter().map(|s| s.as_str().unwrap().to_string()).collect())
            .unwrap_or_default();
        let base = Tree::load(&dir.join(d["base"]["urdf"].as_str().unwrap()), &skip, 1.0);
        let arm_file = dir.join(d["arm"]["urdf"].as_str().unwrap());
        let arm = Tree::load(&arm_file, &skip, 1.0);
        let (pl, arm_cfg) = (&d["planning"], &d["arm"]);
        let planned: Vec<String> =
            pl["joints"].as_array().unwrap().iter().map(|s| s.as_str().unwrap().into()).collect();
        let (bv, ba) = (f64s(pl, "base_velocity"), f64s(pl, "base_acceleration"));
        // The planar base has no position limits.
        let mut limits: Vec<[f64; 4]> = (0..3).map(|i| [-f64::INFINITY, f64::INFINITY, bv[i], ba[i]]).collect();
        for name in &planned {
            let j = arm.joint(name);
            limits.push([j.limit.lower, j.limit.upper, j.limit.velocity, pl["acceleration"].as_float().unwrap()]);
        }
        Robot {
            base,
            arm,
            mount_link: arm_cfg["mount_link"].as_str().unwrap().into(),
            mount: iso(arr3(&f64s(arm_cfg, "mount_xyz")), arr3(&f64s(arm_cfg, "mount_rpy"))),
            planned,
            fixed: pl["fixed"].as_table().unwrap().iter().map(|(k, v)| (k.clone(), v.as_float().unwrap())).collect(),
            tcp: pl["tcp_link"].as_str().unwrap().into(),
            home: f64s(pl, "home"),
            limits,
        }
    }

    /// World poses of every link at `x` (base x, y, yaw, then the planned joints).
    fn poses(&self, x: &[f64]) -> BTreeMap<String, Isometry3<f64>> {
        let at = iso([x[0], x[1], 0.0], [0.0, 0.0, x[2]]);
        let mut q = self.fixed.clone();
        q.extend(self.planned.iter().cloned().zip(x[3..].iter().copied()));
        let mut out = self.base.fk(&at, &q);
        let mount = out[&self.mount_link] * self.mount;
        out.extend(self.arm.fk(&mount, &q));
        out
    }

    fn parts(&self) -> impl Iterator<Item = &Part> {
        self.base.parts.iter().chain(&self.arm.parts)
    }

    /// The nearest ancestor of `link` (itself excluded) that has collision parts, across the mount.
    fn parent_with_parts(&self, link: &str) -> Option<String> {
        let has = |l: &str| self.parts().any(|p| p.link == l);
        let mut at = link.to_string();
        loop {
            let up = match self.arm.joints.get(&at).or_else(|| self.base.joints.get(&at)) {
                Some(j) => j.parent.link.clone(),
                None if at == self.arm.root => self.mount_link.clone(),
                None => return None,
            };
            if has(&up) {
                return Some(up);
            }
            at = up;
        }
    }

    /// Links whose moving joints are the TCP's: the gripper.
    fn gripper(&self) -> BTreeSet<String> {
        let moving = |link: &str| {
            let mut out = Vec::new();
            let mut at = link.to_string();
            while let Some(j) = self.arm.joints.get(&at) {
                if self.planned.contains(&j.name) {
                    out.push(j.name.clone());
                }
                at = j.parent.link.clone();
            }
            out
        };
        let tcp = moving(&self.tcp);
        self.arm.parts.iter().map(|p| p.link.clone()).filter(|l| moving(l) == tcp).collect()
    }
}

/// One open task's world: the robot, the object on its placement, the scene's boxes.
pub struct Check {
    robot: Robot,
    object: Tree,
    placement: Isometry3<f64>,
    joint: String,
    /// The object joint's lower, upper limit and velocity, from its URDF.
    joint_limit: [f64; 3],
    handle: String,
    /// Scene boxes in the world frame (`link` is the box's name).
    scene: Vec<Part>,
    gripper: BTreeSet<String>,
    arm_links: BTreeSet<String>,
    /// Robot link pairs not checked: adjacent, or in contact at home.
    excused: BTreeSet<(String, String)>,
}

impl Check {
    /// `object` names the scene file's `[[object]]` placement of the URDF at `object_urdf`.
    pub fn new(
        description: &Path,
        object_urdf: &Path,
        scene_file: &Path,
        object: &str,
        joint: &str,
        handle: &str,
    ) -> Check {
        let robot = Robot::load(description);
        let tree = Tree::load(object_urdf, &[], 1.0);
        let joint_limit = {
            let l = &tree.joint(joint).limit;
            [l.lower, l.upper, l.velocity]
        };
        let scene: toml::Value = toml::from_str(&std::fs::read_to_string(scene_file).unwrap()).unwrap();
        let placed = scene["object"].as_array().unwrap().iter().find(|o| o["name"].as_str() == Some(object)).unwrap();
        let placement = iso(arr3(&f64s(placed, "xyz")), arr3(&f64s(placed, "rpy")));
        let boxes = scene["box"].as_array().unwrap().iter().map(|b| {
            let h = Vector3::from(arr3(&f64s(b, "size"))) / 2.0;
            let rpy = b.get("rpy").map_or([0.0; 3], |_| arr3(&f64s(b, "rpy")));
            Part {
                link: b["name"].as_str().unwrap().into(),
                origin: iso(arr3(&f64s(b, "centre")), rpy),
                shape: SharedShape::new(Cuboid::new(Vec3::new(h.x as f32, h.y as f32, h.z as f32))),
                solid: true,
                points: box_points(h),
            }
        });
        let mut check = Check {
            gripper: robot.gripper(),
            arm_links: robot.arm.parts.iter().map(|p| p.link.clone()).collect(),
            robot,
            object: tree,
            placement,
            joint: joint.into(),
            joint_limit,
            handle: handle.into(),
            scene: boxes.collect(),
            excused: BTreeSet::new(),
        };
        check.excused = check.excused_pairs();
        check
    }

    fn excused_pairs(&self) -> BTreeSet<(String, String)> {
        let r = &self.robot;
        let mut out = BTreeSet::new();
        for p in r.parts() {
            if let Some(up) = r.parent_with_parts(&p.link) {
                out.insert(ordered(&p.link, &up));
            }
        }
        let mut home = vec![0.0; 3];
        home.extend(&r.home);
        let poses = r.poses(&home);
        let placed: Vec<Placed> = r.parts().map(|p| place(p, &poses[&p.link])).collect();
        for (i, a) in placed.iter().enumerate() {
            for b in &placed[i + 1..] {
                if a.part.link != b.part.link && overlap(a, b) > 0.0 {
                    out.insert(ordered(&a.part.link, &b.part.link));
                }
            }
        }
        out
    }

    /// The self-collision pairs this check excuses.
    pub fn excused(&self) -> &BTreeSet<(String, String)> {
        &self.excused
    }

    /// Checks trajectory `xs` (AKR positions: base, planned joints, then the object joint)
    /// sampled every `dt` seconds; the first failure, named.
    pub fn trajectory(&self, xs: &[Vec<f64>], dt: f64) -> Result<(), String> {
        self.limits(xs, dt)?;
        let mut grasp: Option<Isometry3<f64>> = None;
        let s: Vec<Placed> = self.scene.iter().map(|p| place(p, &Isometry3::identity())).collect();
        for (k, x) in xs.iter().enumerate() {
            let robot = self.robot.poses(x);
            let q_object = *x.last().unwrap();
            let object = self.object.fk(&self.placement, &BTreeMap::from([(self.joint.clone(), q_object)]));
            // The grasp holds: the handle's pose in the TCP's frame does not change.
            let held = robot[&self.robot.tcp].inverse() * object[&self.handle];
            let first = *grasp.get_or_insert(held);
            let slip = first.inverse() * held;
            if slip.translation.vector.norm() > 0.01 || slip.rotation.angle() > 0.05 {
                return Err(format!("sample {k}: the handle moved in the hand by {slip}"));
            }
            let r: Vec<Placed> = self.robot.parts().map(|p| place(p, &robot[&p.link])).collect();
            let o: Vec<Placed> = self.object.parts.iter().map(|p| place(p, &object[&p.link])).collect();
            let fail = |what: &str, a: &str, b: &str, d: f64| {
                Err(format!("sample {k}: {what}: `{a}` is {:.2} mm inside `{b}`", d * 1e3))
            };
            for (i, a) in r.iter().enumerate() {
                let la = &a.part.link;
                for b in &s {
                    let floor = b.part.link == "floor";
                    let d = overlap(a, b);
                    if (!floor || self.arm_links.contains(la)) && d > DEPTH_M {
                        return fail("robot vs scene", la, &b.part.link, d);
                    }
                }
                for b in &o {
                    let held = self.gripper.contains(la) && b.part.link == self.handle;
                    let d = overlap(a, b);
                    if !held && d > DEPTH_M {
                        return fail("robot vs object", la, &b.part.link, d);
                    }
                }
                for b in &r[i + 1..] {
                    let lb = &b.part.link;
                    if la == lb || self.excused.contains(&ordered(la, lb)) {
                        continue;
                    }
                    let d = overlap(a, b);
                    if d > DEPTH_M {
                        return fail("self-collision", la, lb, d);
                    }
                }
            }
        }
        Ok(())
    }

    fn limits(&self, xs: &[Vec<f64>], dt: f64) -> Result<(), String> {
        let n = self.robot.limits.len();
        let [lo, hi, vel] = self.joint_limit;
        for (k, x) in xs.iter().enumerate() {
            if x.len() != n + 1 {
                return Err(format!("sample {k}: {} values, the robot and object have {}", x.len(), n + 1));
            }
            let q = x[n];
            if q < lo - 1e-9 || q > hi + 1e-9 {
                return Err(format!("sample {k}: `{}` = {q} outside [{lo}, {hi}]", self.joint));
            }
            if k >= 1 && ((q - xs[k - 1][n]) / dt).abs() > vel * (1.0 + 1e-6) {
                return Err(format!("sample {k}: `{}` faster than {vel}", self.joint));
            }
            for (i, [lo, hi, vel, acc]) in self.robot.limits.iter().copied().enumerate() {
                if x[i] < lo - 1e-9 || x[i] > hi + 1e-9 {
                    return Err(format!("sample {k}: DoF {i} = {} outside [{lo}, {hi}]", x[i]));
                }
                if k >= 1 && ((x[i] - xs[k - 1][i]) / dt).abs() > vel * (1.0 + 1e-6) {
                    return Err(format!("sample {k}: DoF {i} faster than {vel}"));
                }
                if k >= 2 && ((x[i] - 2.0 * xs[k - 1][i] + xs[k - 2][i]) / (dt * dt)).abs() > acc * (1.0 + 1e-6) {
                    return Err(format!("sample {k}: DoF {i} accelerates faster than {acc}"));
                }
            }
        }
        Ok(())
    }
}

fn ordered(a: &str, b: &str) -> (String, String) {
    if a <= b { (a.into(), b.into()) } else { (b.into(), a.into()) }
}
