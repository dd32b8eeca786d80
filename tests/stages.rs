//! The real stages that have landed (`scale_object`, `akr`, `esdf`, `spheres`; the planner's in
//! `tests/planner.rs`), run by the real binary on real assets: what they write, that it loads, and that an edit rebuilds only what it
//! affects.

use automoma::model::akr::AkrRecord;
use automoma::model::kinematics::Model;
use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::scratch;

fn pipeline(scale: f64) -> String {
    format!(
        r#"[pipeline]
name = "stages"
seed = 1
output = "out"

[robots.summit_franka]
description = "../../../assets/robots/summit_franka.toml"

[objects.sektion]
urdf = "../../../../shared/assets/objects/sektion_cabinet/sektion_cabinet.urdf"
scale = {scale:?}

[objects.desk]
urdf = "../../../../shared/assets/objects/calvin_table_A/calvin_table_A.urdf"

[scenes.k]
file = "scene.toml"

{door}
[[tasks]]
name = "slide"
kind = "open"
robot = "summit_franka"
object = "desk"
scene = "k"
joint = "base__slide"
handle = "slide_link"
goal = 0.2

[ik]
seeds = 60
clusters = 2

[trajopt]
max_pairs = 1
seeds_per_pair = 1

[render]
enabled = false
"#,
        door = common::DOOR_TASK
    )
}

fn run(dir: &Path, report: &str) -> serde_json::Value {
    let o = Command::new(env!("CARGO_BIN_EXE_automoma"))
        .args(["run", "p.toml", "--quiet", "--cache", "cache", "--report", report])
        .current_dir(dir)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&std::fs::read(dir.join(report)).unwrap()).unwrap()
}

fn status_of<'a>(r: &'a serde_json::Value, id: &str) -> &'a str {
    r["artefacts"].as_array().unwrap().iter().find(|a| a["id"] == id).unwrap_or_else(|| panic!("no {id}"))["status"]
        .as_str()
        .unwrap()
}

fn files_of(dir: &Path, r: &serde_json::Value, id: &str) -> PathBuf {
    // Materialise an artefact's files from the cache, as a stage would see them.
    let key =
        r["artefacts"].as_array().unwrap().iter().find(|a| a["id"] == id).unwrap()["key"].as_str().unwrap().to_string();
    let entry: serde_json::Value = serde_json::from_slice(
        &std::fs::read(dir.join("cache/ac").join(&key[..2]).join(format!("{key}.json"))).unwrap(),
    )
    .unwrap();
    let view = dir.join("view").join(&key[..16]);
    for o in entry["outputs"].as_array().unwrap() {
        let d = o["digest"].as_str().unwrap();
        let p = view.join(o["name"].as_str().unwrap());
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::copy(dir.join("cache/cas").join(&d[..2]).join(d), &p).unwrap();
    }
    view
}

#[test]
fn scale_object_and_akr_build_real_artefacts_and_rebuild_only_what_an_edit_affects() {
    let dir = scratch("stages");
    std::fs::write(dir.join("p.toml"), pipeline(1.0)).unwrap();
    // The demo kitchen with the desk placed too.
    let kitchen =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenes/demo_kitchen_open.toml"))
            .unwrap();
    std::fs::write(
        dir.join("scene.toml"),
        format!("{kitchen}\n[[object]]\nname = \"desk\"\nxyz = [-1.5, 2.6, 0.0]\nrpy = [0.0, 0.0, 0.0]\n"),
    )
    .unwrap();
    let r = run(&dir, "r1.json");
    for id in [
        "scale_object/sektion",
        "scale_object/desk",
        "akr/summit_franka/sektion/door_right_nob_link",
        "akr/summit_franka/desk/slide_link",
        "spheres/robot/summit_franka",
        "spheres/akr/summit_franka/sektion/door_right_nob_link",
    ] {
        assert_eq!(status_of(&r, id), "built", "{id}");
    }

    let view = files_of(&dir, &r, "akr/summit_franka/sektion/door_right_nob_link");
    let rec: AkrRecord = serde_json::from_slice(&std::fs::read(view.join("akr.json")).unwrap()).unwrap();
    assert_eq!(rec.joints.len(), 11);
    assert_eq!(rec.joints.last().unwrap(), "object/door_right_joint");
    assert_eq!((rec.base, rec.arm, rec.object), (3, 7, 1));
    assert_eq!(rec.tip_link, "object/sektion");
    assert!(!rec.grasps.is_empty());
    for i in 0..rec.grasps.len() {
        let m = Model::from_urdf_file(&view.join(format!("akr_{i}.urdf"))).unwrap();
        assert_eq!(m.active_names(), rec.joints.iter().map(String::as_str).collect::<Vec<_>>());
    }

    // The AKR's spheres cover the robot's and the object's links, with pairs per grasp.
    let sv = files_of(&dir, &r, "spheres/akr/summit_franka/sektion/door_right_nob_link");
    let set: automoma::geometry::spheres::SphereSet =
        serde_json::from_slice(&std::fs::read(sv.join("spheres.json")).unwrap()).unwrap();
    assert!(set.links.iter().any(|l| l.link == "object/door_right_link"));
    assert!(set.links.iter().any(|l| l.link == "panda_hand"));
    assert_eq!(set.pairs.len(), rec.grasps.len());
    assert!(
        set.pairs[0].iter().any(|(a, b)| a.starts_with("object/") != b.starts_with("object/")),
        "object-robot pairs are selected"
    );

    // The scene's distance field around the cabinet: the floor slab is left out (the planner
    // treats the floor as the plane z = 0), the cabinet's carcass is in (it does not move), and
    // the crop contains the door's sweep.
    let id = "esdf/k/sektion/door_right_joint/0.0..1.2";
    assert_eq!(status_of(&r, id), "built");
    let ev = files_of(&dir, &r, id);
    let header: automoma::stages::esdf::EsdfHeader =
        serde_json::from_slice(&std::fs::read(ev.join("esdf.json")).unwrap()).unwrap();
    let field = automoma::geometry::esdf::Esdf::from_bytes(header.grid(), &std::fs::read(ev.join("esdf.f32")).unwrap())
        .unwrap();
    let [lo, hi] = header.object_bounds_m;
    let mid = nalgebra::Point3::new((lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0 - 0.6, 0.0);
    assert!(field.sample(&nalgebra::Point3::new(mid.x, mid.y, -0.05)).0 > 0.1);
    assert!(
        header.static_links.iter().any(|l| l == "sektion")
            && !header.static_links.iter().any(|l| l.starts_with("door_right"))
    );
    // The middle of the (hollow) carcass is near its panels, though 0.3 m from the wall and far
    // from every other solid.
    let carcass = nalgebra::Point3::new((lo[0] + hi[0]) / 2.0, hi[1] - 0.35, (lo[2] + hi[2]) / 2.0);
    assert!(field.sample(&carcass).0 < 0.2, "inside the carcass: {}", field.sample(&carcass).0);

    // A no-op run builds nothing.
    let r2 = run(&dir, "r2.json");
    assert_eq!(r2["summary"]["built"], 0);

    // Scaling the cabinet rebuilds its scale_object and AKR, not the desk's.
    std::fs::write(dir.join("p.toml"), pipeline(0.9)).unwrap();
    let r3 = run(&dir, "r3.json");
    assert_eq!(status_of(&r3, "scale_object/sektion"), "built");
    assert_eq!(status_of(&r3, "akr/summit_franka/sektion/door_right_nob_link"), "built");
    assert_eq!(status_of(&r3, "scale_object/desk"), "cached");
    assert_eq!(status_of(&r3, "akr/summit_franka/desk/slide_link"), "cached");
    // ... and the ESDF around it (the crop follows the object), not the desk's.
    assert_eq!(status_of(&r3, id), "built");
    assert_eq!(status_of(&r3, "esdf/k/desk/base__slide/0.0..0.2"), "cached");
    // Exactly the cabinet's artefacts rebuilt; the robot's spheres and the desk's are kept.
    let built: std::collections::BTreeSet<&str> = r3["artefacts"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|a| a["status"] == "built")
        .map(|a| a["id"].as_str().unwrap())
        .collect();
    let expected: std::collections::BTreeSet<&str> = [
        "scale_object/sektion",
        "akr/summit_franka/sektion/door_right_nob_link",
        "spheres/akr/summit_franka/sektion/door_right_nob_link",
        id,
        "ik/door/summit_franka/sektion/k/1.2",
        "trajectories/door/summit_franka/sektion/k/1.2",
        "dataset",
    ]
    .into_iter()
    .collect();
    assert_eq!(built, expected);
    assert_eq!(status_of(&r3, "spheres/robot/summit_franka"), "cached");

    // The scaled door hinge sits 0.9 times as far from the carcass.
    let v1 = files_of(&dir, &r, "scale_object/sektion");
    let v3 = files_of(&dir, &r3, "scale_object/sektion");
    let (a, b) = (
        Model::from_urdf_file(&v1.join("object.urdf")).unwrap(),
        Model::from_urdf_file(&v3.join("object.urdf")).unwrap(),
    );
    let hinge = |m: &Model| m.fk(&vec![0.0; m.dof()]).unwrap()[m.link("door_right_link").unwrap()].translation.vector;
    assert!((hinge(&a) * 0.9 - hinge(&b)).norm() < 1e-12, "{} vs {}", hinge(&a), hinge(&b));
    let _ = std::fs::remove_dir_all(&dir);
}
