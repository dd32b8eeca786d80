//! FK and Jacobians of real AKRs against pinocchio, an independent implementation reading the
//! AKR URDF that automoma writes. A missing pinocchio (`pip install pin`) fails the test unless
//! `AUTOMOMA_SKIP=pinocchio` (see `common::external`).

mod common;

use automoma::model::akr::Akr;
use automoma::model::kinematics::Model;
use automoma::model::kinematics::freeze;
use automoma::model::robot::Robot;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn lcg(seed: &mut u64) -> f64 {
    *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    ((*seed >> 11) as f64) / ((1u64 << 53) as f64)
}

fn check(robot: &str, object: &str, joint: &str, handle: &str) {
    let r = Robot::load(&root().join(format!("assets/robots/{robot}.toml"))).unwrap();
    let full = Model::from_urdf_file(&root().join("../shared/assets").join(object)).unwrap();
    let obj = freeze(&full, &|n| n == joint, &HashMap::new()).unwrap();
    let h = obj.link(handle).unwrap();
    let grasp = obj.fk(&[0.0]).unwrap()[h]
        * nalgebra::Isometry3::new(nalgebra::Vector3::new(0.0, 0.0, -0.02), nalgebra::Vector3::new(0.0, 1.2, 0.3));
    let akr = Akr::assemble(&r.planned, &r.tcp_link, &obj, handle, &grasp, &[0.0]).unwrap();
    let m = &akr.model;
    let dir = tempfile::tempdir().unwrap();
    let urdf = dir.path().join("akr.urdf");
    std::fs::write(&urdf, m.to_urdf(&|p: &Path| p.display().to_string())).unwrap();
    let names: Vec<String> = m.active_names().iter().map(|s| s.to_string()).collect();
    let mut seed = 42;
    let mut samples = Vec::new();
    for _ in 0..25 {
        let q: Vec<f64> = m
            .active
            .iter()
            .map(|&j| {
                let jt = &m.joints[j];
                let (lo, hi) = if jt.upper - jt.lower < 10.0 { (jt.lower, jt.upper) } else { (-2.0, 2.0) };
                lo + (hi - lo) * lcg(&mut seed)
            })
            .collect();
        let poses = m.fk(&q).unwrap();
        let mut frames = serde_json::Map::new();
        for (li, l) in m.links.iter().enumerate() {
            let t = poses[li].translation.vector;
            let rot = poses[li].rotation.to_rotation_matrix();
            let rm = rot.matrix();
            let mut v = vec![t.x, t.y, t.z];
            for i in 0..3 {
                for j in 0..3 {
                    v.push(rm[(i, j)]);
                }
            }
            frames.insert(l.name.clone(), serde_json::json!(v));
        }
        let jac = m.jacobian(&q, akr.tip).unwrap();
        let rows: Vec<Vec<f64>> = (0..6).map(|r| (0..m.dof()).map(|c| jac[(r, c)]).collect()).collect();
        let qmap: serde_json::Map<String, serde_json::Value> =
            names.iter().zip(&q).map(|(n, v)| (n.clone(), serde_json::json!(v))).collect();
        samples.push(serde_json::json!({ "q": qmap, "poses": frames, "tip": m.links[akr.tip].name, "jacobian": rows }));
    }
    let json = dir.path().join("samples.json");
    std::fs::write(&json, serde_json::to_vec(&serde_json::json!({ "joints": names, "samples": samples })).unwrap())
        .unwrap();
    let out = Command::new("python3")
        .arg(root().join("tests/python/pinocchio_check.py"))
        .arg(&urdf)
        .arg(&json)
        .output()
        .unwrap();
    let report = String::from_utf8_lossy(&out.stdout);
    eprintln!("{robot} + {object} ({joint}): {report}");
    assert!(out.status.success(), "pinocchio disagrees: {report}\n{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn akr_fk_and_jacobians_match_pinocchio() {
    if !common::pinocchio_available() {
        return;
    }
    check("summit_franka", "objects/sektion_cabinet/sektion_cabinet.urdf", "door_right_joint", "door_right_nob_link");
    check("tiago", "objects/sektion_cabinet/sektion_cabinet.urdf", "drawer_top_joint", "drawer_handle_top");
    check("ridgeback_ur5", "objects/calvin_table_A/calvin_table_A.urdf", "base__drawer", "drawer_link");
}
