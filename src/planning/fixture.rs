//! A small problem for the planning modules' unit tests: a planar base, a three-joint arm
//! (lift along z, pitch about y, reach along x) whose TCP is 0.5 m past the reach link, a grasp,
//! and a door hinged 0.3 m from its handle; a planar wall at x = 1.5 m. State: base x, y, yaw,
//! lift, pitch, reach, hinge.

use crate::geometry::esdf::{Esdf, Grid};
use crate::geometry::spheres::{LinkSpheres, SphereSet};
use crate::model::akr::AkrRecord;
use crate::model::kinematics::Model;
use crate::planning::problem::{Problem, Scales};
use nalgebra::Point3;

const AKR: &str = r#"<robot name="akr">
  <link name="akr_world"/><link name="akr_base_x"/><link name="akr_base_y"/>
  <link name="base"/><link name="lift"/><link name="pitch"/><link name="reach"/><link name="tcp"/>
  <link name="object/handle"/><link name="object/ground"/>
  <joint name="base_x" type="prismatic"><parent link="akr_world"/><child link="akr_base_x"/>
    <axis xyz="1 0 0"/><limit lower="-10" upper="10" effort="0" velocity="1"/></joint>
  <joint name="base_y" type="prismatic"><parent link="akr_base_x"/><child link="akr_base_y"/>
    <axis xyz="0 1 0"/><limit lower="-10" upper="10" effort="0" velocity="1"/></joint>
  <joint name="base_yaw" type="revolute"><parent link="akr_base_y"/><child link="base"/>
    <axis xyz="0 0 1"/><limit lower="-6.3" upper="6.3" effort="0" velocity="1"/></joint>
  <joint name="lift_joint" type="prismatic"><parent link="base"/><child link="lift"/>
    <origin xyz="0 0 0.5"/><axis xyz="0 0 1"/><limit lower="-0.3" upper="0.3" effort="0" velocity="1"/></joint>
  <joint name="pitch_joint" type="revolute"><parent link="lift"/><child link="pitch"/>
    <axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="0" velocity="1"/></joint>
  <joint name="reach_joint" type="prismatic"><parent link="pitch"/><child link="reach"/>
    <axis xyz="1 0 0"/><limit lower="-0.3" upper="0.3" effort="0" velocity="1"/></joint>
  <joint name="tcp_joint" type="fixed"><parent link="reach"/><child link="tcp"/><origin xyz="0.5 0 0"/></joint>
  <joint name="grasp" type="fixed"><parent link="tcp"/><child link="object/handle"/></joint>
  <joint name="object/hinge" type="revolute"><parent link="object/handle"/><child link="object/ground"/>
    <origin xyz="0 0.3 0"/><axis xyz="0 0 1"/><limit lower="-1.5" upper="1.5" effort="0" velocity="1"/></joint>
</robot>"#;

/// Lower and upper limits per DoF.
pub(crate) const LOWER: [f64; 7] = [-10.0, -10.0, -6.3, -0.3, -2.0, -0.3, -1.5];
pub(crate) const UPPER: [f64; 7] = [10.0, 10.0, 6.3, 0.3, 2.0, 0.3, 1.5];

/// The planner's scales (trajopt's).
pub(crate) const SCALES: Scales =
    Scales { tip_position: 300.0, tip_rotation: 100.0, collision: 30.0, activation: 0.03, pair_activation: 0.01 };

pub(crate) fn spheres(links: &[(&str, [f64; 4])]) -> SphereSet {
    SphereSet {
        links: links
            .iter()
            .map(|(l, s)| LinkSpheres { link: l.to_string(), spheres: vec![*s], coverage: 1.0 })
            .collect(),
        pairs: vec![Vec::new()],
    }
}

/// The problem with the tip held where it is at `x0`. The reach link has a 5 cm sphere 0.4 m
/// along it, the handle a 2 cm one.
pub(crate) fn problem(x0: &[f64]) -> Problem {
    problem_with(x0, spheres(&[("reach", [0.4, 0.0, 0.0, 0.05])]))
}

/// [`problem`] with collision geometry for the certificate: a 10 cm cube on the reach link,
/// centred where its sphere is.
pub(crate) fn problem_with_solids(x0: &[f64]) -> Problem {
    let cube = r#"<link name="reach"><collision><origin xyz="0.4 0 0"/><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link>"#;
    // The grasp joint under the AKR's own name, which posing a trajectory looks up.
    let urdf =
        AKR.replace(r#"<link name="reach"/>"#, cube).replace(r#"<joint name="grasp""#, r#"<joint name="akr_grasp""#);
    problem_from(&urdf, x0, spheres(&[("reach", [0.4, 0.0, 0.0, 0.05])]))
}

/// [`problem`] with the robot's spheres (and pairs) `robot`.
pub(crate) fn problem_with(x0: &[f64], robot: SphereSet) -> Problem {
    problem_from(AKR, x0, robot)
}

fn problem_from(urdf: &str, x0: &[f64], robot: SphereSet) -> Problem {
    let model = Model::from_urdf_str(urdf, std::path::Path::new("akr.urdf")).unwrap();
    let n = model.dof();
    let record = AkrRecord {
        robot: "bot".into(),
        handle: "handle".into(),
        joints: ["base_x", "base_y", "base_yaw", "lift_joint", "pitch_joint", "reach_joint", "object/hinge"]
            .map(String::from)
            .to_vec(),
        base: 3,
        arm: 3,
        object: 1,
        tcp_link: "tcp".into(),
        handle_link: "object/handle".into(),
        tip_link: "object/ground".into(),
        lower: LOWER.to_vec(),
        upper: UPPER.to_vec(),
        velocity: vec![1.0; n],
        acceleration: vec![1.0; n],
        weights: vec![1.0; n],
        home: vec![0.0; n],
        grasps: vec![[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]],
        skip_links: Vec::new(),
        dropped_grasps: Vec::new(),
    };
    let grid = Grid::covering(Point3::new(-1.0, -1.0, -0.5), Point3::new(2.0, 1.0, 1.5), 0.05);
    let mut bytes = Vec::new();
    for k in 0..grid.dims[2] {
        for j in 0..grid.dims[1] {
            for i in 0..grid.dims[0] {
                bytes.extend(((1.5 - grid.centre(i, j, k).x) as f32).to_le_bytes());
            }
        }
    }
    let field = std::sync::Arc::new(Esdf::from_bytes(grid, &bytes).unwrap());
    let tip = model.link("object/ground").unwrap();
    let placement = model.fk(x0).unwrap()[tip];
    let object = spheres(&[("object/handle", [0.0, 0.0, 0.0, 0.02])]);
    Problem::new(model, record, 0, &object, &robot, field, (placement, None)).unwrap()
}

/// Trajectory settings for the planning tests: `steps` waypoints, at most `iterations`, a 1 cm
/// margin, 50 ms samples, the tip within 1 cm and 0.05 rad.
pub(crate) fn traj_config(steps: usize, iterations: usize) -> crate::planning::trajopt::TrajConfig {
    crate::planning::trajopt::TrajConfig {
        steps,
        iterations,
        margin_m: 0.01,
        dt_s: 0.05,
        max_tip_translation_m: 0.01,
        max_tip_rotation_rad: 0.05,
        evaluator: Default::default(),
        device: None,
    }
}

/// The problem's cost at `x` with scales `s`.
pub(crate) fn cost(p: &Problem, x: &[f64], s: &Scales) -> f64 {
    let mut posed = crate::geometry::collision::Posed::default();
    p.pose(x, &mut posed);
    p.cost(&posed, s)
}
