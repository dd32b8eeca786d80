//! Every shipped robot on every task kind: for each robot, one small task of each kind (open a
//! generated cabinet door, close it, pull a generated drawer, pick and place a can, and a
//! two-step sequence: open the Sektion's door, take the soup can inside to a side table),
//! planned by the real binary; then the dataset as written is read back and every episode is
//! held to what it records: valid with every check passed, the exact-geometry clearance at or
//! above contact, the tip within its tolerances, and every sample within its AKR's limits.

use arrow_array::{
    Array, BooleanArray, FixedSizeListArray, Float32Array, Float64Array, Int64Array, ListArray, StringArray,
};
use automoma::model::kinematics::Model;
use automoma::outputs::parquet::read_parquet;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

mod common;
use common::{column, scratch};

/// The tasks every robot runs (name, kind) and the pipeline around them.
const TASKS: [(&str, &str); 5] = [
    ("open-door", "open"),
    ("close-door", "close"),
    ("open-drawer", "open"),
    ("pick-can", "pick_place"),
    ("fetch-can", "sequence"),
];

/// `robot`'s pipeline: an open generated kitchen (confinement 0) with a door and a drawer unit,
/// the pick and place's [`TABLES`] and the sequences' cabinet scene.
fn pipeline(robot: &str) -> String {
    format!(
        r#"[pipeline]
name = "robot-{robot}"
seed = 11
output = "out"
[robots.{robot}]
description = "../../../assets/robots/{robot}.toml"
[objects.door]
generator = "cabinet_door"
seed = 1000
[objects.drawers]
generator = "drawer_unit"
seed = 2000
[objects.can]
generator = "can"
seed = 1
[objects.sektion]
urdf = "../../../../shared/assets/objects/sektion_cabinet/sektion_cabinet.urdf"
[objects.soup_can]
generator = "can"
seed = 1
[scenes.kitchen]
generator = "kitchen"
seed = 100
confinement = 0.0
objects = {{ door = "floor", drawers = "floor" }}
[scenes.cabinet]
file = "../../../assets/scenes/cabinet_pick.toml"
[scenes.tables]
file = "tables.toml"
[[tasks]]
name = "open-door"
kind = "open"
robot = "{robot}"
object = "door"
scene = "kitchen"
joint = "door_joint"
handle = "door_handle_link"
goal = 1.2
[[tasks]]
name = "close-door"
kind = "close"
robot = "{robot}"
object = "door"
scene = "kitchen"
joint = "door_joint"
handle = "door_handle_link"
start = 1.2
goal = 0.0
[[tasks]]
name = "open-drawer"
kind = "open"
robot = "{robot}"
object = "drawers"
scene = "kitchen"
joint = "drawer_1_joint"
handle = "drawer_1_handle_link"
goal = 0.25
[[tasks]]
name = "pick-can"
kind = "pick_place"
robot = "{robot}"
object = "can"
scene = "tables"
to = "table_b"
[[tasks]]
name = "fetch-can"
kind = "sequence"
robot = "{robot}"
scene = "cabinet"
[[tasks.steps]]
kind = "open"
object = "sektion"
joint = "door_right_joint"
handle = "door_right_nob_link"
goal = 1.5
[[tasks.steps]]
kind = "pick_place"
object = "soup_can"
to = "table_top"
[ik]
seeds = 600
clusters = 4
[trajopt]
max_pairs = 4
seeds_per_pair = 2
[render]
enabled = false
[dataset]
formats = ["parquet"]
"#
    )
}

/// One episode's row, as far as this test reads it.
struct Episode {
    index: i64,
    task: String,
    kind: String,
    group: String,
    akr_urdf: String,
    length: i64,
}

/// The pick and place's scene: a can on a table 0.72 m high in the open, put on another. A
/// counter's can stands out of ridgeback_ur5's reach: its base, 0.84 m wide, keeps the UR5's
/// shoulder 0.43 m back from a counter's front, and the matrix finds it almost no configuration
/// there (README, "The success matrix").
const TABLES: &str = r#"format = 2
name = "tables"
[[box]]
name = "floor"
centre = [0.0, 0.0, -0.05]
size = [6.0, 6.0, 0.1]
[[box]]
name = "table_a"
centre = [0.0, 1.2, 0.36]
size = [0.6, 0.6, 0.72]
[[box]]
name = "table_b"
centre = [1.5, 0.0, 0.36]
size = [0.6, 0.6, 0.72]
[[object]]
name = "can"
xyz = [0.0, 1.05, 0.721]
rpy = [0.0, 0.0, 0.0]
[[surface]]
name = "table_a_top"
centre = [0.0, 1.2, 0.72]
size = [0.5, 0.5]
[[surface]]
name = "table_b_top"
centre = [1.5, 0.0, 0.72]
size = [0.5, 0.5]
"#;

/// Runs `robot`'s pipeline and holds its dataset to what it records; every task must have valid
/// episodes.
fn every_kind_holds(robot: &str) {
    let dir = scratch(&format!("robot-{robot}"));
    std::fs::write(dir.join("p.toml"), pipeline(robot)).unwrap();
    std::fs::write(dir.join("tables.toml"), TABLES).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_automoma"))
        .args(["run", "p.toml", "--quiet", "--cache", "cache", "--report", "r.json"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("r.json")).unwrap()).unwrap();
    for a in report["artefacts"].as_array().unwrap() {
        assert_eq!(a["status"], "built", "{a}");
    }
    let out = dir.join("out");
    let mut episodes = Vec::new();
    // `[trajopt]`'s default tip tolerances (the pipeline names none).
    let tolerance = (0.01, 0.05);
    for b in read_parquet(&out.join("episodes.parquet")).unwrap() {
        let valid = column::<BooleanArray>(&b, "valid");
        let checks = column::<ListArray>(&b, "checks_passed");
        let exact = column::<Float64Array>(&b, "min_exact_clearance_m");
        let tip =
            (column::<Float64Array>(&b, "max_tip_translation_m"), column::<Float64Array>(&b, "max_tip_rotation_rad"));
        for r in 0..b.num_rows() {
            let e = Episode {
                index: column::<Int64Array>(&b, "episode_index").value(r),
                task: column::<StringArray>(&b, "task").value(r).to_string(),
                kind: column::<StringArray>(&b, "task_kind").value(r).to_string(),
                group: column::<StringArray>(&b, "group").value(r).to_string(),
                akr_urdf: column::<StringArray>(&b, "akr_urdf").value(r).to_string(),
                length: column::<Int64Array>(&b, "length").value(r),
            };
            let passed = checks.value(r);
            let passed: Vec<&str> = passed.as_any().downcast_ref::<StringArray>().unwrap().iter().flatten().collect();
            assert!(valid.value(r), "{robot}: episode {} of {} is not valid", e.index, e.task);
            for want in [
                "joint_limits",
                "tip_deviation",
                "collision",
                "outside_field",
                "velocity_acceleration",
                "collision_between_samples",
                "exact_geometry",
            ] {
                assert!(passed.contains(&want), "{robot}: episode {} lacks {want}: {passed:?}", e.index);
            }
            assert!(exact.value(r) >= 0.0, "{robot}: episode {}: exact clearance {}", e.index, exact.value(r));
            assert!(
                tip.0.value(r) <= tolerance.0 + 1e-9 && tip.1.value(r) <= tolerance.1 + 1e-9,
                "{robot}: episode {}: tip {} m, {} rad",
                e.index,
                tip.0.value(r),
                tip.1.value(r)
            );
            episodes.push(e);
        }
    }
    let mut per_task: BTreeMap<&str, usize> = BTreeMap::new();
    for e in &episodes {
        *per_task.entry(e.task.as_str()).or_default() += 1;
    }
    eprintln!("{robot}: episodes per task {per_task:?}");
    for (task, kind) in TASKS {
        assert!(
            per_task.get(task).copied().unwrap_or(0) > 0,
            "{robot}: no valid {kind} episode ({task}): {per_task:?}"
        );
        assert!(episodes.iter().filter(|e| e.task == task).all(|e| e.kind == kind));
    }
    // Every sample of a one-step task within its AKR's joint limits (a sequence's state changes
    // AKR between its steps).
    let one_step: Vec<&Episode> = episodes.iter().filter(|e| e.kind != "sequence").collect();
    within_limits(&out, &one_step, robot);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The states of `episodes` (one-step tasks), read once per steps group, within the limits of
/// each episode's AKR URDF (its first grasp's: every grasp's AKR has the same joints and limits),
/// and as many as the episode's length.
fn within_limits(out: &Path, episodes: &[&Episode], robot: &str) {
    let mut groups: BTreeMap<&str, Vec<&Episode>> = BTreeMap::new();
    for e in episodes {
        groups.entry(e.group.as_str()).or_default().push(e);
    }
    for (group, members) in groups {
        let limits: BTreeMap<i64, Vec<(f64, f64)>> = members
            .iter()
            .map(|e| {
                let m = Model::from_urdf_file(&out.join(&e.akr_urdf)).unwrap();
                (e.index, m.active.iter().map(|&j| (m.joints[j].lower, m.joints[j].upper)).collect())
            })
            .collect();
        let mut samples: BTreeMap<i64, i64> = BTreeMap::new();
        for f in std::fs::read_dir(out.join("steps").join(group)).unwrap() {
            for b in read_parquet(&f.unwrap().path()).unwrap() {
                let ep = column::<Int64Array>(&b, "episode_index");
                let state = column::<FixedSizeListArray>(&b, "state");
                for r in 0..b.num_rows() {
                    let e = ep.value(r);
                    let Some(limits) = limits.get(&e) else { continue };
                    let v = state.value(r);
                    let x = v.as_any().downcast_ref::<Float32Array>().unwrap();
                    assert_eq!(x.len(), limits.len(), "{robot}: episode {e}: state size");
                    for (i, &(lo, hi)) in limits.iter().enumerate() {
                        // f32 state: within the limit to its precision.
                        let q = f64::from(x.value(i));
                        let slack = 1e-6 * (1.0 + q.abs());
                        assert!(q >= lo - slack && q <= hi + slack, "{robot}: episode {e}: joint {i} at {q}");
                    }
                    *samples.entry(e).or_default() += 1;
                }
            }
        }
        for e in members {
            assert_eq!(samples.get(&e.index).copied(), Some(e.length), "{robot}: episode {}: samples", e.index);
        }
    }
}

#[test]
fn summit_franka_plans_every_task_kind() {
    every_kind_holds("summit_franka");
}

#[test]
fn tiago_plans_every_task_kind() {
    every_kind_holds("tiago");
}

#[test]
fn ridgeback_ur5_plans_every_task_kind() {
    every_kind_holds("ridgeback_ur5");
}
