//! URDF in and out: loading checks the tree (exactly one root, no link with two parents, every
//! joint's links exist, every number finite, every mesh file present; planar, floating and
//! spherical joints are refused by name) and errors name the file and the element; writing is
//! deterministic (the same model writes the same bytes).

use crate::base::files::Files;
use crate::model::kinematics::*;
use nalgebra::{Isometry3, Unit, Vector3};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The most links (and so joints) a URDF may have: the largest real robots have a few hundred.
pub(crate) const MAX_LINKS: usize = 1024;

/// The checks of values read from URDF `file`, each error naming the file and the element.
struct Checks<'a> {
    file: &'a Path,
}

impl Checks<'_> {
    fn finite(&self, element: &str, field: &'static str, vals: &[f64]) -> Result<(), KinematicsError> {
        match vals.iter().find(|v| !v.is_finite()) {
            Some(&value) => Err(KinematicsError::NotFinite {
                file: self.file.to_path_buf(),
                element: element.to_string(),
                field,
                value,
            }),
            None => Ok(()),
        }
    }

    fn positive(&self, element: &str, field: &'static str, vals: &[f64]) -> Result<(), KinematicsError> {
        self.finite(element, field, vals)?;
        match vals.iter().find(|v| **v <= 0.0) {
            Some(&value) => Err(KinematicsError::OutOfBounds {
                file: self.file.to_path_buf(),
                element: element.to_string(),
                field,
                value,
                expected: "a size > 0 m",
            }),
            None => Ok(()),
        }
    }

    /// The shape of geometry `g` of `link` (`element` names it in errors); mesh paths resolve
    /// against `dir` and must exist.
    fn shape(&self, dir: &Path, link: &str, element: String, g: &urdf_rs::Geometry) -> Result<Shape, KinematicsError> {
        Ok(match g {
            urdf_rs::Geometry::Box { size } => {
                self.positive(&element, "size", &size.0)?;
                Shape::Box { size: Vector3::from(size.0) }
            }
            urdf_rs::Geometry::Cylinder { radius, length } => {
                self.positive(&element, "radius/length", &[*radius, *length])?;
                Shape::Cylinder { radius: *radius, length: *length }
            }
            urdf_rs::Geometry::Capsule { radius, length } => {
                self.finite(&element, "length", &[*length])?;
                self.positive(&element, "radius", &[*radius])?;
                Shape::Capsule { radius: *radius, length: *length }
            }
            urdf_rs::Geometry::Sphere { radius } => {
                self.positive(&element, "radius", &[*radius])?;
                Shape::Sphere { radius: *radius }
            }
            urdf_rs::Geometry::Mesh { filename, scale } => {
                let raw = filename.strip_prefix("file://").unwrap_or(filename);
                let resolved = dir.join(raw);
                if raw.starts_with("package://") || !resolved.is_file() {
                    return Err(KinematicsError::MissingMesh {
                        file: self.file.to_path_buf(),
                        link: link.to_string(),
                        mesh: filename.clone(),
                        resolved,
                    });
                }
                let s = scale.as_ref().map(|s| s.0).unwrap_or([1.0; 3]);
                self.finite(&element, "scale", &s)?;
                if let Some(&value) = s.iter().find(|v| **v == 0.0 || v.abs() > 1e3) {
                    return Err(KinematicsError::OutOfBounds {
                        file: self.file.to_path_buf(),
                        element,
                        field: "scale",
                        value,
                        expected: "a non-zero factor within [-1000, 1000]",
                    });
                }
                Shape::Mesh { path: resolved, scale: Vector3::from(s) }
            }
        })
    }
}

impl Model {
    /// Loads a URDF file; mesh paths resolve relative to its folder.
    pub fn from_urdf_file(file: &Path) -> Result<Model, KinematicsError> {
        let text =
            std::fs::read_to_string(file).map_err(|e| KinematicsError::Read { file: file.to_path_buf(), source: e })?;
        Model::from_urdf_str(&text, file)
    }

    /// Parses URDF text as if read from `file`.
    pub(crate) fn from_urdf_str(text: &str, file: &Path) -> Result<Model, KinematicsError> {
        // A joint type urdf-rs does not know is a parse error (it names the file); a type it
        // knows but we do not support (planar, floating, spherical) is named below.
        let robot = urdf_rs::read_from_string(text)
            .map_err(|e| KinematicsError::Parse { file: file.to_path_buf(), message: e.to_string() })?;
        let dir = file.parent().unwrap_or(Path::new("."));
        let f = || file.to_path_buf();
        let check = Checks { file };
        let finite = |e: &str, field, vals: &[f64]| check.finite(e, field, vals);
        if robot.links.len() > MAX_LINKS {
            return Err(KinematicsError::TooMany {
                file: f(),
                what: "links",
                found: robot.links.len(),
                max: MAX_LINKS,
            });
        }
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
                let shape = check.shape(dir, &l.name, element, g)?;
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
            if kind == JointKind::Revolute || kind == JointKind::Prismatic {
                if j.limit.lower > j.limit.upper {
                    return Err(KinematicsError::OutOfBounds {
                        file: f(),
                        element,
                        field: "limit lower",
                        value: j.limit.lower,
                        expected: "lower <= upper",
                    });
                }
                if j.limit.velocity < 0.0 {
                    return Err(KinematicsError::OutOfBounds {
                        file: f(),
                        element,
                        field: "limit velocity",
                        value: j.limit.velocity,
                        expected: "a speed >= 0",
                    });
                }
            }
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
}

fn fmt3(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x}")).collect::<Vec<_>>().join(" ")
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

/// URDFs that carry their meshes: every mesh a written model uses is copied once into
/// `meshes/<nnnn>_<file>` (with the material libraries an OBJ names), and the URDF points there.
#[derive(Default)]
pub(crate) struct SelfContained {
    names: HashMap<PathBuf, String>,
}

impl SelfContained {
    /// `m` as URDF text whose meshes are in `files` (copied on first use).
    pub(crate) fn urdf(&mut self, m: &Model, files: &mut Files) -> Result<String, KinematicsError> {
        for l in &m.links {
            for geom in l.visuals.iter().chain(&l.collisions) {
                if let Shape::Mesh { path, .. } = &geom.shape
                    && !self.names.contains_key(path)
                {
                    let file = path.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
                    let name = format!("meshes/{:04}_{file}", self.names.len());
                    let bytes =
                        std::fs::read(path).map_err(|e| KinematicsError::Read { file: path.clone(), source: e })?;
                    // OBJ material libraries travel with their mesh.
                    if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("obj")) {
                        let text = String::from_utf8_lossy(&bytes);
                        for lib in text
                            .lines()
                            .filter_map(|l| l.trim_start().strip_prefix("mtllib"))
                            .flat_map(str::split_whitespace)
                        {
                            let src = path.parent().unwrap_or(Path::new(".")).join(lib);
                            if let Ok(b) = std::fs::read(&src) {
                                files.put(format!("meshes/{lib}"), b);
                            }
                        }
                    }
                    files.put(name.clone(), bytes);
                    self.names.insert(path.clone(), name);
                }
            }
        }
        Ok(m.to_urdf(&|p: &Path| self.names.get(p).cloned().unwrap_or_else(|| p.display().to_string())))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kinematics::testing::*;
    use nalgebra::UnitQuaternion;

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
        let crossed = r#"<link name="a"/><link name="b"/><joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/><limit lower="1.6" upper="0" effort="1" velocity="1"/></joint>"#;
        assert!(err(crossed).contains("joint `j`: limit lower = 1.6: expected lower <= upper"), "{}", err(crossed));
        let negative =
            r#"<link name="a"><collision><geometry><box size="0.1 -0.2 0.1"/></geometry></collision></link>"#;
        assert!(err(negative).contains("link `a` collision: size = -0.2: expected a size > 0 m"), "{}", err(negative));
        let chain: String = (0..=MAX_LINKS)
            .map(|i| {
                let j = if i == 0 {
                    String::new()
                } else {
                    format!(
                        r#"<joint name="j{i}" type="fixed"><parent link="l{}"/><child link="l{i}"/></joint>"#,
                        i - 1
                    )
                };
                format!(r#"<link name="l{i}"/>{j}"#)
            })
            .collect();
        assert!(err(&chain).contains("1025 links; at most 1024"), "{}", err(&chain));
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
}
