//! The planner end to end: `ik` and `trajectories` built by the real binary for summit_franka
//! opening the Sektion cabinet's door and pulling its drawer in the demo's open kitchen, and the
//! result checked independently of the planner's own post-processing: through the AKR URDFs
//! (kinematics), the robot's sphere file and the distance field as written to disk.

use automoma::base::pose::iso_of;
use automoma::geometry::esdf::Esdf;
use automoma::geometry::spheres::SphereSet;
use automoma::model::akr::AkrRecord;
use automoma::model::kinematics::Model;
use automoma::stages::esdf::EsdfHeader;
use nalgebra::{Isometry3, Point3, Translation3};
use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::{python_checks, scratch};

/// The door and the drawer in the demo's open kitchen.
fn door_and_drawer() -> String {
    common::pipeline(
        "planner",
        7,
        &[
            common::SUMMIT_AND_SEKTION,
            common::OPEN_KITCHEN,
            common::DOOR_TASK,
            common::DRAWER_TASK,
            "[ik]\nseeds = 900\nclusters = 6\n[trajopt]\nmax_pairs = 8\nseeds_per_pair = 2\n[render]\nenabled = false\n",
        ],
    )
}

fn run(dir: &Path, cache: &str, jobs: &str) -> serde_json::Value {
    let o = Command::new(env!("CARGO_BIN_EXE_automoma"))
        .args(["run", "p.toml", "--quiet", "--cache", cache, "--jobs", jobs, "--report", "r.json"])
        .current_dir(dir)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("r.json")).unwrap()).unwrap();
    for a in report["artefacts"].as_array().unwrap() {
        assert!(a["status"] == "built" || a["status"] == "cached", "{a}\n{}", String::from_utf8_lossy(&o.stderr));
    }
    report
}

/// An artefact's files, read from the cache.
fn files(dir: &Path, cache: &str, r: &serde_json::Value, id: &str) -> std::collections::BTreeMap<String, PathBuf> {
    let key =
        r["artefacts"].as_array().unwrap().iter().find(|a| a["id"] == id).unwrap_or_else(|| panic!("no {id}"))["key"]
            .as_str()
            .unwrap()
            .to_string();
    // Copied out of the cache: the blobs are read-only and shared.
    let view = dir.join("view").join(&key[..16]);
    common::blobs(&dir.join(cache), &key)
        .into_iter()
        .map(|(name, blob)| {
            let p = view.join(&name);
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::copy(blob, &p).unwrap();
            (name, p)
        })
        .collect()
}

fn json<T: serde::de::DeserializeOwned>(p: &Path) -> T {
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

/// What the planner promises in its own model, at every sample of `xs` (AKR model `m`): the
/// robot's spheres clear the field on disk by the 1 cm margin (the gripper with its slack), every
/// joint is within the AKR's limits, and finite differences respect its velocity and acceleration
/// bounds. (The door and drawer test also runs `common::independent`, which shares none of this.)
fn robot_clear_and_within_limits(
    m: &Model,
    rec: &AkrRecord,
    robot_spheres: &SphereSet,
    field: &Esdf,
    xs: &[Vec<f64>],
    dt: f64,
) {
    // The gripper is every link rigid with the TCP (the same moving joints above it).
    let moving_above = |l: usize| -> Vec<usize> {
        m.path_to(l)
            .into_iter()
            .filter(|&j| !matches!(m.joints[j].source, automoma::model::kinematics::Source::None))
            .collect()
    };
    let tcp = moving_above(m.link(&rec.tcp_link).unwrap());
    for (k, x) in xs.iter().enumerate() {
        let poses = m.fk(x).unwrap();
        for l in &robot_spheres.links {
            let li = m.link(&l.link).unwrap();
            let gripper = moving_above(li) == tcp;
            let need = if gripper { 0.01 - automoma::geometry::collision::GRIPPER_SLACK_M } else { 0.01 } - 1e-6;
            for s in &l.spheres {
                let d = field.sample(&(poses[li] * Point3::new(s[0], s[1], s[2]))).0 - s[3];
                assert!(d >= need, "step {k}: {} sphere clearance {d}", l.link);
            }
        }
        for i in 0..x.len() {
            assert!(x[i] >= rec.lower[i] - 1e-9 && x[i] <= rec.upper[i] + 1e-9);
            if k >= 1 {
                assert!(
                    ((x[i] - xs[k - 1][i]) / dt).abs() <= rec.velocity[i] * (1.0 + 1e-6),
                    "step {k}: joint {i} velocity"
                );
            }
            if k >= 2 {
                assert!(
                    ((x[i] - 2.0 * xs[k - 1][i] + xs[k - 2][i]) / (dt * dt)).abs()
                        <= rec.acceleration[i] * (1.0 + 1e-6),
                    "step {k}: joint {i} acceleration"
                );
            }
        }
    }
}

const PICK: &str = r#"[pipeline]
name = "pick"
seed = 3
output = "out"
[robots.summit_franka]
description = "../../../assets/robots/summit_franka.toml"
[objects.can]
generator = "can"
seed = 1
[scenes.k]
file = "../../../assets/scenes/pick_kitchen.toml"
[[tasks]]
name = "can_to_shelf"
kind = "pick_place"
robot = "summit_franka"
object = "can"
scene = "k"
to = "shelf"
[ik]
seeds = 600
clusters = 4
[trajopt]
max_pairs = 8
seeds_per_pair = 2
[render]
enabled = false
[dataset]
formats = ["parquet", "mcap"]
"#;

#[test]
fn a_can_is_picked_from_the_counter_and_placed_on_the_shelf() {
    let dir = scratch("pick");
    std::fs::write(dir.join("p.toml"), PICK).unwrap();
    let r = run(&dir, "cache", "2");
    let id = "can_to_shelf/summit_franka/can/k/to=shelf";
    let akr = files(&dir, "cache", &r, "akr/summit_franka/can/body");
    let rec: AkrRecord = json(&akr["akr.json"]);
    assert_eq!(rec.object, 0, "a rigid object has no joints");
    let ev = files(&dir, "cache", &r, "esdf/k/can/to=shelf");
    let header: EsdfHeader = json(&ev["esdf.json"]);
    let field = Esdf::from_bytes(header.grid(), &std::fs::read(&ev["esdf.f32"]).unwrap()).unwrap();
    let (start, goal) = (iso_of(&header.placement), iso_of(&header.goal_placement.expect("a goal placement")));
    // The goal stands upright on the shelf board (top 1.1 m, x 0.2..1.0, y 2.7..3.0), away from
    // the counter.
    assert_eq!(header.goal_surface.as_deref(), Some("shelf"));
    let gt = goal.translation.vector;
    assert!((gt.z - 1.1).abs() < 0.003 && gt.x > 0.2 && gt.x < 1.0 && gt.y > 2.7 && gt.y < 3.0, "goal {gt}");
    assert!((goal.rotation * nalgebra::Vector3::z()).z > 0.999, "upright");
    let robot_spheres: SphereSet = json(&files(&dir, "cache", &r, "spheres/robot/summit_franka")["spheres.json"]);
    let tset: automoma::stages::trajectories::TrajectorySet =
        json(&files(&dir, "cache", &r, &format!("trajectories/{id}"))["trajectories.json"]);
    assert!(tset.valid >= 2, "valid {} of {}: {:?}", tset.valid, tset.attempted, tset.rejected);
    // The can's collision mesh, and the scene's solid boxes (all axis-aligned here).
    let can = Model::from_urdf_file(&files(&dir, "cache", &r, "scale_object/can")["object.urdf"]).unwrap();
    let can_mesh = automoma::model::object::merge("body", &can.links[can.root].collisions).unwrap().unwrap();
    let scene = automoma::world::scene::Scene::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenes/pick_kitchen.toml"),
    )
    .unwrap();
    let boxes: Vec<(parry3d::math::Pose, parry3d::shape::Cuboid)> = scene
        .solids
        .iter()
        .filter_map(|s| s.mesh.bounds())
        .filter(|(_, hi)| hi.z > 1e-3)
        .map(|(lo, hi)| {
            let (c, h) = ((lo.coords + hi.coords) / 2.0, (hi.coords - lo.coords) / 2.0);
            (
                parry3d::math::Pose::translation(c.x as f32, c.y as f32, c.z as f32),
                parry3d::shape::Cuboid::new(parry3d::math::Vector::new(h.x as f32, h.y as f32, h.z as f32)),
            )
        })
        .collect();
    let deepest = |at: &Isometry3<f64>| -> f64 {
        let pts: Vec<parry3d::math::Vector> = can_mesh
            .vertices
            .iter()
            .map(|v| at * v)
            .map(|p| parry3d::math::Vector::new(p.x as f32, p.y as f32, p.z as f32))
            .collect();
        let hull = parry3d::shape::ConvexPolyhedron::from_convex_hull(&pts).unwrap();
        boxes
            .iter()
            .filter_map(|(pose, b)| {
                parry3d::query::contact(&parry3d::math::Pose::IDENTITY, &hull, pose, b, 0.0).unwrap()
            })
            .map(|c| -c.dist as f64)
            .fold(0.0, f64::max)
    };
    // The check sees penetration: the can sunk 2 cm into the counter.
    let sunk = deepest(&(Translation3::new(0.0, 0.0, -0.02) * start));
    assert!((sunk - 0.02).abs() < 0.003, "sunk 2 cm reads {sunk}");
    let mut ends = Vec::new();
    for t in &tset.trajectories {
        let held: Vec<Option<usize>> = t.segments.iter().map(|s| s.grasp).collect();
        assert!(matches!(held.as_slice(), [None, Some(g), None] if *g == t.grasp), "approach, carry, place: {held:?}");
        let m = Model::from_urdf_file(&akr[&format!("akr_{}.urdf", t.grasp)]).unwrap();
        let (tcp, tip) = (m.link(&rec.tcp_link).unwrap(), m.link(&rec.tip_link).unwrap());
        let xs = &t.positions;
        let (first, last) = (t.segments[1].first_sample, t.segments[2].first_sample - 1);
        // The hand takes the can where it rests and lets go of it at its goal, standing upright
        // there turned about its axis as the grasp needed (a can's goal yaw is free).
        let at = |k: usize| m.fk(&xs[k]).unwrap();
        let d = start.inverse() * at(first)[tip];
        assert!(d.translation.vector.norm() < 0.01 && d.rotation.angle() < 0.05, "picked: the can is {d} off");
        let end = at(last)[tip];
        let d = goal.inverse() * end;
        let tilt = (end.rotation * nalgebra::Vector3::z()).angle(&nalgebra::Vector3::z());
        assert!(d.translation.vector.norm() < 0.01 && tilt < 0.05, "placed: the can is {d} off, tilted {tilt}");
        ends.push(end);
        // Before and after, the hand stands off by at least 5 cm (the shortest back-off of the
        // search, to its solve's precision: 0.02 mm short of it was seen).
        let off = |a: usize, b: usize| (at(a)[tcp].translation.vector - at(b)[tcp].translation.vector).norm();
        assert!(
            off(0, first) >= 0.049 && off(xs.len() - 1, last) >= 0.049,
            "approach {} m, retreat {} m",
            off(0, first),
            off(xs.len() - 1, last)
        );
        // While held the can's mesh never enters a solid by more than its spheres' fit
        // tolerance (it may graze its support as it lifts off and is set down).
        let mut worst: f64 = 0.0;
        for k in first..=last {
            worst = worst.max(deepest(&at(k)[tip]));
        }
        eprintln!(
            "trajectory of grasp {}: {} samples, the can enters a solid by at most {worst:.4} m",
            t.grasp,
            xs.len()
        );
        assert!(
            worst <= automoma::geometry::collision::CARRIED_TOLERANCE_M + 1e-3,
            "the can enters a solid by {worst} m"
        );
        robot_clear_and_within_limits(&m, &rec, &robot_spheres, &field, xs, tset.dt_s);
    }
    // The dataset's steps: released (grasp -1) at both ends, the can's pose at the start then at
    // the goal; the episode says where it went.
    use arrow_array::{Array, FixedSizeListArray, Float32Array, Int32Array, StringArray};
    let steps =
        automoma::outputs::parquet::read_parquet(&dir.join("out/steps/summit_franka/part-00000.parquet")).unwrap();
    let (mut at_start, mut at_goal) = (0, 0);
    for b in &steps {
        let grasp = b.column_by_name("grasp").unwrap().as_any().downcast_ref::<Int32Array>().unwrap();
        let tipc = b.column_by_name("object_tip_pose").unwrap().as_any().downcast_ref::<FixedSizeListArray>().unwrap();
        for row in 0..b.num_rows() {
            let v = tipc.value(row);
            let v = v.as_any().downcast_ref::<Float32Array>().unwrap();
            let p = nalgebra::Vector3::new(v.value(0) as f64, v.value(1) as f64, v.value(2) as f64);
            if grasp.value(row) < 0 {
                let near = |w: &Isometry3<f64>| (p - w.translation.vector).norm() < 0.01;
                assert!(near(&start) || near(&goal), "row {row}: released away from both placements: {p}");
                if near(&start) { at_start += 1 } else { at_goal += 1 }
            }
        }
    }
    assert!(at_start > 0 && at_goal > 0, "released at the start {at_start}, at the goal {at_goal}");
    let eps = automoma::outputs::parquet::read_parquet(&dir.join("out/episodes.parquet")).unwrap();
    let instr = eps[0].column_by_name("instruction").unwrap().as_any().downcast_ref::<StringArray>().unwrap();
    assert_eq!(instr.value(0), "pick up the can and place it on the shelf");
    // Each episode records the placement its can reached: where the hand let go of it, within
    // 1 cm and 0.05 rad; and some can stands at a goal yaw other than its start's.
    let reached =
        eps[0].column_by_name("object_goal_placement").unwrap().as_any().downcast_ref::<FixedSizeListArray>().unwrap();
    assert_eq!(reached.len(), ends.len());
    let yaw = |p: &Isometry3<f64>| p.rotation.euler_angles().2;
    let mut turned = 0;
    for (k, end) in ends.iter().enumerate() {
        let v = reached.value(k);
        let v: Vec<f64> = v.as_any().downcast_ref::<arrow_array::Float64Array>().unwrap().values().to_vec();
        let d = iso_of(&v.try_into().unwrap()).inverse() * end;
        assert!(d.translation.vector.norm() < 0.01 && d.rotation.angle() < 0.05, "episode {k}: recorded {d} off");
        let turn =
            (yaw(end) - yaw(&start) + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        eprintln!("episode {k}: the can turned {turn:.3} rad from its start yaw");
        turned += usize::from(turn.abs() > 0.1);
    }
    assert!(turned > 0, "every can kept its start yaw: {ends:?}");
    assert_eq!(std::fs::read_dir(dir.join("out/mcap")).unwrap().count(), 1);
    let _ = std::fs::remove_dir_all(&dir);
}

const DISHWASHER: &str = r#"[pipeline]
name = "switch"
seed = 1
output = "out"

[robots.summit_franka]
description = "../../../assets/robots/summit_franka.toml"

[objects.dw]
generator = "dishwasher"
seed = 1

[scenes.k]
generator = "kitchen"
seed = 1
confinement = 0.7
objects = { dw = "floor" }

[[tasks]]
name = "open"
kind = "open"
robot = "summit_franka"
object = "dw"
scene = "k"
joint = "door_joint"
handle = "door_handle_link"
goal = 1.2

[ik]
seeds = 1000
clusters = 8

[trajopt]
max_pairs = 16
seeds_per_pair = 2

[render]
enabled = false

[dataset]
formats = ["parquet", "mcap"]
"#;

/// The cabinet fetch (`common::FETCH_TASK`: open the Sektion's door, take the can inside to the
/// table), rendered and exported in three formats.
fn sequence() -> String {
    common::pipeline(
        "sequence",
        5,
        &[common::SUMMIT_AND_SEKTION, common::CABINET_WITH_CAN, common::FETCH_TASK, SEQUENCE_SETTINGS],
    )
}

/// The cabinet fetch's settings.
const SEQUENCE_SETTINGS: &str = r#"
[ik]
seeds = 600
clusters = 4
# 16 pairs a step, so the renamed run's count within 30 % means something (at 8, about 7
# chains each, one chain either way was 30 %).
[trajopt]
max_pairs = 16
seeds_per_pair = 2
# Every 150th step and the last: at least 4 frames a camera of each sequence (checked below).
[render]
width = 64
height = 48
stride = 150
points = 64
[dataset]
formats = ["parquet", "lerobot", "mcap"]
"#;

#[test]
fn a_cabinet_door_is_opened_then_the_can_inside_is_picked_and_placed() {
    let dir = scratch("sequence");
    std::fs::write(dir.join("p.toml"), sequence()).unwrap();
    let r = run(&dir, "cache", "2");
    let set: automoma::stages::trajectories::TrajectorySet =
        json(&files(&dir, "cache", &r, "trajectories/fetch/summit_franka/k")["trajectories.json"]);
    assert!(set.valid >= 2, "valid {} of {}: {:?}", set.valid, set.attempted, set.rejected);
    // The report counts sequences, not their steps.
    assert_eq!(r["trajectories"]["valid"].as_u64().unwrap() as usize, set.valid);
    assert_eq!(set.joints.last().map(String::as_str), Some("step0/object/door_right_joint"));
    let (door_akr, can_akr) = (
        files(&dir, "cache", &r, "akr/summit_franka/sektion/door_right_nob_link"),
        files(&dir, "cache", &r, "akr/summit_franka/soup_can/body"),
    );
    let recs: [AkrRecord; 2] = [json(&door_akr["akr.json"]), json(&can_akr["akr.json"])];
    let field = |id: &str| -> (EsdfHeader, Esdf) {
        let f = files(&dir, "cache", &r, id);
        let h: EsdfHeader = json(&f["esdf.json"]);
        let e = Esdf::from_bytes(h.grid(), &std::fs::read(&f["esdf.f32"]).unwrap()).unwrap();
        (h, e)
    };
    let fields = [
        field("esdf/k/sektion/door_right_joint/0.0..1.5/with=soup_can"),
        field("esdf/k/soup_can/to=table_top/with=sektion@door_right_joint=1.5"),
    ];
    // The door step's field holds the can where it stands; the pick's holds the door open.
    let sektion = Model::from_urdf_file(&files(&dir, "cache", &r, "scale_object/sektion")["object.urdf"]).unwrap();
    let scene = automoma::world::scene::Scene::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenes/cabinet_pick.toml"),
    )
    .unwrap();
    let door_centre = |q: f64| {
        let mut x = vec![0.0; sektion.dof()];
        let automoma::model::kinematics::Source::Active(qi) =
            sektion.joints[sektion.joint("door_right_joint").unwrap()].source
        else {
            panic!("the door joint moves")
        };
        x[qi] = q;
        scene.placement("sektion").unwrap()
            * sektion.fk(&x).unwrap()[sektion.link("door_right_link").unwrap()]
            * Point3::new(0.0, -0.185, 0.0)
    };
    let (open, closed) = (fields[1].1.sample(&door_centre(1.5)).0, fields[1].1.sample(&door_centre(0.0)).0);
    assert!(open < 0.01 && closed > 0.05, "the pick's field at the open door {open} m, where it was closed {closed} m");
    let can_centre = scene.placement("soup_can").unwrap() * Point3::new(0.0, 0.0, 0.05);
    assert!(fields[0].1.sample(&can_centre).0 < 0.0, "the can is a solid of the door step's field");
    let robot_spheres: SphereSet = json(&files(&dir, "cache", &r, "spheres/robot/summit_franka")["spheres.json"]);
    let (can_start, can_goal) = (iso_of(&fields[1].0.placement), iso_of(&fields[1].0.goal_placement.unwrap()));
    let door_place = iso_of(&fields[0].0.placement);
    let robot = recs[0].base + recs[0].arm;
    for t in &set.trajectories {
        let steps = t.step_per_sample();
        let held = t.grasp_per_sample();
        assert!(
            steps.windows(2).all(|w| w[0] <= w[1]) && steps[0] == 0 && *steps.last().unwrap() == 1,
            "steps in order"
        );
        // Opening holds the door, then lets go; the pick lets go of nothing it does not hold.
        let kinds: Vec<(usize, bool)> = t.segments.iter().map(|s| (s.step, s.grasp.is_some())).collect();
        assert_eq!(
            kinds,
            [(0, true), (0, false), (1, false), (1, true), (1, false)],
            "open, let go, move and approach, carry, retreat"
        );
        // One continuous motion: the robot's velocity and acceleration bounds hold across the
        // junctions of the steps.
        for k in 2..t.positions.len() {
            let (a, b, c) = (&t.positions[k - 2], &t.positions[k - 1], &t.positions[k]);
            for d in 0..robot {
                assert!(
                    ((c[d] - b[d]) / set.dt_s).abs() <= recs[0].velocity[d] * (1.0 + 1e-6),
                    "sample {k}: DoF {d} velocity"
                );
                assert!(
                    ((c[d] - 2.0 * b[d] + a[d]) / (set.dt_s * set.dt_s)).abs()
                        <= recs[0].acceleration[d] * (1.0 + 1e-6),
                    "sample {k}: DoF {d} acceleration"
                );
            }
        }
        for k in 0..2 {
            let samples: Vec<usize> = (0..t.positions.len()).filter(|&s| steps[s] == k).collect();
            let xs: Vec<Vec<f64>> = samples.iter().map(|&s| set.steps[k].project(&t.positions[s])).collect();
            let g = samples.iter().find_map(|&s| held[s]).unwrap();
            let akr = if k == 0 { &door_akr } else { &can_akr };
            let m = Model::from_urdf_file(&akr[&format!("akr_{g}.urdf")]).unwrap();
            let tip = m.link(&recs[k].tip_link).unwrap();
            let held_samples: Vec<usize> = (0..samples.len()).filter(|&i| held[samples[i]].is_some()).collect();
            let (first, last) = (held_samples[0], *held_samples.last().unwrap());
            if k == 0 {
                // The door opens from closed to 1.5 rad with the cabinet standing still, and
                // stays open for the rest of the episode.
                assert!(
                    xs[0][robot].abs() < 1e-9 && (xs[last][robot] - 1.5).abs() < 1e-6,
                    "door {} -> {}",
                    xs[0][robot],
                    xs[last][robot]
                );
                for &i in &held_samples {
                    let d = door_place.inverse() * m.fk(&xs[i]).unwrap()[tip];
                    assert!(
                        d.translation.vector.norm() <= 0.01 && d.rotation.angle() <= 0.05,
                        "sample {}: the cabinet moved {d}",
                        samples[i]
                    );
                }
                assert!(
                    t.positions.iter().skip(samples[last]).all(|x| (x[robot] - 1.5).abs() < 1e-6),
                    "the door stays open"
                );
            } else {
                // The hand takes the can where it stands and sets it down at its goal, upright
                // and turned about its axis as the grasp needs.
                for (i, want) in [(first, &can_start), (last, &can_goal)] {
                    let at = m.fk(&xs[i]).unwrap()[tip];
                    let d = want.inverse() * at;
                    let turn = if i == first {
                        d.rotation.angle()
                    } else {
                        (at.rotation * nalgebra::Vector3::z()).angle(&nalgebra::Vector3::z())
                    };
                    assert!(
                        d.translation.vector.norm() < 0.01 && turn < 0.05,
                        "sample {}: the can is {d} off",
                        samples[i]
                    );
                }
            }
            // Clear of its own step's world (for the pick, the open door is in it).
            robot_clear_and_within_limits(&m, &recs[k], &robot_spheres, &fields[k].1, &xs, set.dt_s);
        }
    }
    // The dataset: each episode is one sequence, its samples labelled with their step; the state
    // is the robot's and the door's.
    use arrow_array::{Array, Int32Array, StringArray};
    let eps = automoma::outputs::parquet::read_parquet(&dir.join("out/episodes.parquet")).unwrap();
    let kinds = eps[0].column_by_name("task_kind").unwrap().as_any().downcast_ref::<StringArray>().unwrap();
    let said = eps[0].column_by_name("instruction").unwrap().as_any().downcast_ref::<StringArray>().unwrap();
    assert_eq!(kinds.len(), set.valid);
    assert!(
        (0..kinds.len()).all(|i| kinds.value(i) == "sequence"
            && said.value(i).contains(", then pick up the soup_can and place it on the table_top")),
        "{}",
        said.value(0)
    );
    let steps =
        automoma::outputs::parquet::read_parquet(&dir.join("out/steps/summit_franka/part-00000.parquet")).unwrap();
    let mut seen = std::collections::BTreeSet::new();
    for b in &steps {
        let (st, gr) = (
            b.column_by_name("step").unwrap().as_any().downcast_ref::<Int32Array>().unwrap(),
            b.column_by_name("grasp").unwrap().as_any().downcast_ref::<Int32Array>().unwrap(),
        );
        seen.extend((0..b.num_rows()).map(|i| (st.value(i), gr.value(i) >= 0)));
    }
    assert_eq!(seen.into_iter().collect::<Vec<_>>(), [(0, false), (0, true), (1, false), (1, true)]);
    let card: serde_json::Value = json(&dir.join("out/dataset.json"));
    assert_eq!(card["groups"][0]["joints"].as_array().unwrap().last().unwrap(), "sektion/door_right_joint");
    // Rendered: the cabinet and the can are drawn by their steps' AKRs, so they move.
    let rec: serde_json::Value = json(&files(&dir, "cache", &r, "render/fetch/summit_franka/k")["render.json"]);
    let segs: Vec<&str> = rec["segments"].as_array().unwrap().iter().map(|s| s["name"].as_str().unwrap()).collect();
    assert!(
        segs.contains(&"soup_can/body") && segs.contains(&"sektion/door_right_link") && segs.contains(&"panda_hand"),
        "{segs:?}"
    );
    assert!(!segs.iter().any(|s| s.starts_with("object/")), "{segs:?}");
    assert!(rec["frames"].as_u64().unwrap() >= 2 * set.valid as u64 * 4, "{}", rec["frames"]);
    // The readers users have read it all: DuckDB, polars, pyarrow, LeRobot's loader, and the
    // MCAP log (one joint state per step, every message decoding).
    assert!(dir.join("out/mcap/summit_franka_sektion_soup_can_k.mcap").is_file());
    python_checks(&dir.join("out"));
    // From an empty cache on one thread: the same sequences, byte for byte.
    let r2 = run(&dir, "cache2", "1");
    let id = "trajectories/fetch/summit_franka/k";
    assert_eq!(
        std::fs::read(&files(&dir, "cache", &r, id)["trajectories.json"]).unwrap(),
        std::fs::read(&files(&dir, "cache2", &r2, id)["trajectories.json"]).unwrap()
    );
    // Renamed (the can `tin`, the scene `pantry`: every seed drawn anew), the sequences found
    // stay within 30% of the original's count.
    let scene = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenes/cabinet_pick.toml"))
        .unwrap()
        .replace("\"soup_can\"", "\"tin\"");
    std::fs::write(dir.join("pantry.toml"), scene).unwrap();
    let renamed = sequence()
        .replace("soup_can", "tin")
        .replace(
            "[scenes.k]\nfile = \"../../../assets/scenes/cabinet_pick.toml\"",
            "[scenes.pantry]\nfile = \"pantry.toml\"",
        )
        .replace("scene = \"k\"", "scene = \"pantry\"")
        .replace("[render]\nwidth = 64\nheight = 48\nstride = 150\npoints = 64", "[render]\nenabled = false")
        .replace("output = \"out\"", "output = \"out-renamed\"");
    assert!(renamed.contains("pantry.toml") && renamed.contains("enabled = false"));
    std::fs::write(dir.join("p.toml"), renamed).unwrap();
    let r3 = run(&dir, "cache", "2");
    let again: automoma::stages::trajectories::TrajectorySet =
        json(&files(&dir, "cache", &r3, "trajectories/fetch/summit_franka/pantry")["trajectories.json"]);
    eprintln!("sequences: {} as named, {} renamed", set.valid, again.valid);
    assert!(
        (again.valid as f64 - set.valid as f64).abs() <= 0.3 * set.valid as f64,
        "renamed: {} sequences against {}: {:?}",
        again.valid,
        set.valid,
        again.rejected
    );
    let _ = std::fs::remove_dir_all(&dir);
}

// Ignored since the exact-geometry certificate (issue 18): the generated dishwasher's bar handle
// sits just under the worktop; only its two straight-on grasps keep the fingers out of the door
// (the other twelve enter it by 2-67 mm), and every trajectory the planner then finds puts the
// hand into `worktop_over_dw` (the planner's 25 mm gripper slack against the field), which the
// certificate rejects (20 of 32 as `exact_penetration`). The switch needs a scene and a planner
// that keep the hand out of the worktop; run with `--ignored` to see where it stands.
#[test]
#[ignore = "no physically valid switch in this scene since the exact certificate: see the comment"]
fn a_dishwasher_door_opens_with_a_grasp_switch() {
    let dir = scratch("switch");
    std::fs::write(dir.join("p.toml"), DISHWASHER).unwrap();
    let r = run(&dir, "cache", "2");
    let ik: serde_json::Value = json(&files(&dir, "cache", &r, "ik/open/summit_franka/dw/k/1.2")["ik.json"]);
    let both = ik["grasps"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|g| {
            !g["start"]["clusters"].as_array().unwrap().is_empty()
                && !g["goal"]["clusters"].as_array().unwrap().is_empty()
        })
        .count();
    assert_eq!(both, 0, "a single grasp reaches start and goal: no switch needed");
    // ... and not because IK lost its solutions: some grasps reach the start, others the goal.
    let reaching = |end: &str| {
        ik["grasps"].as_array().unwrap().iter().filter(|g| !g[end]["clusters"].as_array().unwrap().is_empty()).count()
    };
    assert!(reaching("start") > 0 && reaching("goal") > 0, "start {}, goal {}", reaching("start"), reaching("goal"));
    let akr = files(&dir, "cache", &r, "akr/summit_franka/dw/door_handle_link");
    let rec: AkrRecord = json(&akr["akr.json"]);
    let ev = files(&dir, "cache", &r, "esdf/k/dw/door_joint/0.0..1.2");
    let header: EsdfHeader = json(&ev["esdf.json"]);
    let field = Esdf::from_bytes(header.grid(), &std::fs::read(&ev["esdf.f32"]).unwrap()).unwrap();
    let placement = iso_of(&header.placement);
    let robot_spheres: SphereSet = json(&files(&dir, "cache", &r, "spheres/robot/summit_franka")["spheres.json"]);
    let tset: automoma::stages::trajectories::TrajectorySet =
        json(&files(&dir, "cache", &r, "trajectories/open/summit_franka/dw/k/1.2")["trajectories.json"]);
    assert!(tset.valid >= 1, "no valid switched trajectory: {:?}", tset.rejected);
    let obj = rec.base + rec.arm;
    let model = |g: usize| Model::from_urdf_file(&akr[&format!("akr_{g}.urdf")]).unwrap();
    for t in &tset.trajectories {
        let held: Vec<Option<usize>> = t.segments.iter().map(|s| s.grasp).collect();
        let (g1, g2) = match held.as_slice() {
            [Some(a), None, Some(b)] if a != b => (*a, *b),
            other => panic!("expected grasp, release, other grasp; found {other:?}"),
        };
        let (m1, m2) = (model(g1), model(g2));
        let (released, regrasp) = (t.segments[1].first_sample, t.segments[2].first_sample);
        let xs = &t.positions;
        assert!(xs[0][obj].abs() < 1e-9 && (xs.last().unwrap()[obj] - 1.2).abs() < 1e-9);
        let handle = m1.link(&rec.handle_link).unwrap();
        let (tcp, tip) = (m1.link(&rec.tcp_link).unwrap(), m1.link(&rec.tip_link).unwrap());
        // Held: the dishwasher stays where it stands.
        for (k, x) in xs.iter().enumerate().filter(|(k, _)| *k < released || *k >= regrasp) {
            let m = if k < released { &m1 } else { &m2 };
            let dev = placement.inverse() * m.fk(x).unwrap()[tip];
            assert!(dev.translation.vector.norm() <= 0.01 && dev.rotation.angle() <= 0.05, "step {k}: tip moved {dev}");
        }
        // Released: the door stands still at the switch state while the hand backs off and
        // comes back; the second grasp takes the handle where the first left it.
        let state = t.segments[1].object_state.clone().unwrap();
        let h1 = m1.fk(&xs[released - 1]).unwrap()[handle];
        let h2 = m2.fk(&xs[regrasp]).unwrap()[handle];
        assert!(
            (h1.translation.vector - h2.translation.vector).norm() < 0.01 && h1.rotation.angle_to(&h2.rotation) < 0.05,
            "re-grasped elsewhere: {h1} vs {h2}"
        );
        let mut farthest: f64 = 0.0;
        for x in &xs[released..regrasp] {
            assert!(x[obj..].iter().zip(&state).all(|(a, b)| (a - b).abs() < 1e-12), "the door moved while released");
            let tcp_now = m1.fk(x).unwrap()[tcp];
            farthest = farthest
                .max((tcp_now.translation.vector - m1.fk(&xs[released - 1]).unwrap()[tcp].translation.vector).norm());
        }
        assert!(farthest >= 0.05, "the hand never let go: it moved {farthest} m");
        // Everywhere: the robot clears the scene, limits, velocity and acceleration hold.
        robot_clear_and_within_limits(&m1, &rec, &robot_spheres, &field, xs, tset.dt_s);
    }
    // The dataset says it too: while the hand is off the handle the steps carry grasp -1 and an
    // open gripper, and the door's ground link stays at its placement in every step.
    use arrow_array::{Array, FixedSizeListArray, Float32Array, Int32Array};
    let steps =
        automoma::outputs::parquet::read_parquet(&dir.join("out/steps/summit_franka/part-00000.parquet")).unwrap();
    let (mut released, mut held) = (0, 0);
    for b in &steps {
        let col = |n: &str| b.column_by_name(n).unwrap_or_else(|| panic!("{n}"));
        let grasp = col("grasp").as_any().downcast_ref::<Int32Array>().unwrap();
        let gripper = col("gripper").as_any().downcast_ref::<Float32Array>().unwrap();
        let tip = col("object_tip_pose").as_any().downcast_ref::<FixedSizeListArray>().unwrap();
        for r in 0..b.num_rows() {
            let open = grasp.value(r) < 0;
            assert_eq!(gripper.value(r), if open { 0.0 } else { 1.0 });
            if open {
                released += 1
            } else {
                held += 1
            }
            let v = tip.value(r);
            let v = v.as_any().downcast_ref::<Float32Array>().unwrap();
            let d = (nalgebra::Vector3::new(v.value(0) as f64, v.value(1) as f64, v.value(2) as f64)
                - placement.translation.vector)
                .norm();
            assert!(d < 0.01, "step row {r}: the door's tip is {d} m from its placement");
        }
    }
    assert!(released > 0 && held > 0, "released {released}, held {held}");
    let mcap: Vec<_> = std::fs::read_dir(dir.join("out/mcap")).unwrap().flatten().collect();
    assert_eq!(mcap.len(), 1, "one MCAP file for (robot, object, scene)");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn door_and_drawer_trajectories_are_valid_and_reproducible() {
    let dir = scratch("planner");
    std::fs::write(dir.join("p.toml"), door_and_drawer()).unwrap();
    let r = run(&dir, "cache1", "2");
    let robot_spheres: SphereSet = json(&files(&dir, "cache1", &r, "spheres/robot/summit_franka")["spheres.json"]);

    for (task, joint, handle, goal) in [
        ("door", "door_right_joint", "door_right_nob_link", 1.2),
        ("drawer", "drawer_top_joint", "drawer_handle_top", 0.3),
    ] {
        let akr = files(&dir, "cache1", &r, &format!("akr/summit_franka/sektion/{handle}"));
        let rec: AkrRecord = json(&akr["akr.json"]);
        let ev = files(&dir, "cache1", &r, &format!("esdf/k/sektion/{joint}/0.0..{goal}"));
        let header: EsdfHeader = json(&ev["esdf.json"]);
        let field = Esdf::from_bytes(header.grid(), &std::fs::read(&ev["esdf.f32"]).unwrap()).unwrap();
        let placement = iso_of(&header.placement);
        let tset: serde_json::Value = json(
            &files(&dir, "cache1", &r, &format!("trajectories/{task}/summit_franka/sektion/k/{goal}"))["trajectories.json"],
        );
        let attempted = tset["attempted"].as_u64().unwrap();
        let valid = tset["valid"].as_u64().unwrap();
        assert!(attempted > 0, "{task}: no start/goal pairs");
        // The benchmark measures the success ratio on many pairs; on these few, a third is the floor.
        assert!(valid >= 2 && valid * 3 >= attempted, "{task}: {valid} of {attempted} valid ({})", tset["rejected"]);
        let dt = tset["dt_s"].as_f64().unwrap();
        let obj = rec.base + rec.arm;
        let check = common::sektion_check(joint, handle);
        // The check can fail: the robot standing in the cabinet's place is inside it.
        let mut inside =
            vec![placement.translation.x, placement.translation.y, 0.0, 0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
        inside.resize(obj + 1, 0.0);
        let e = check.trajectory(&[inside], dt).expect_err("a robot inside the cabinet");
        assert!(e.contains("robot vs object"), "{e}");
        // And an arm bent down into its own base collides with it.
        let mut bent = vec![0.0, 0.0, 0.0, 0.0, 1.5, 0.0, -2.356, 0.0, 1.571, 0.785];
        bent.resize(obj + 1, 0.0);
        let e = check.trajectory(&[bent], dt).expect_err("an arm in its base");
        assert!(e.contains("self-collision"), "{e}");
        for t in tset["trajectories"].as_array().unwrap() {
            let g = t["grasp"].as_u64().unwrap() as usize;
            let model = Model::from_urdf_file(&akr[&format!("akr_{g}.urdf")]).unwrap();
            let tip = model.link(&rec.tip_link).unwrap();
            let xs: Vec<Vec<f64>> = serde_json::from_value(t["positions"].clone()).unwrap();
            check.trajectory(&xs, dt).unwrap_or_else(|e| panic!("{task}, grasp {g}: {e}"));
            // The object goes from closed to the goal state.
            assert!(
                xs[0][obj].abs() < 1e-9 && (xs.last().unwrap()[obj] - goal).abs() < 1e-9,
                "{task}: object from {} to {}",
                xs[0][obj],
                xs.last().unwrap()[obj]
            );
            for (k, x) in xs.iter().enumerate() {
                let poses = model.fk(x).unwrap();
                // The cabinet stays where it stands (0.01 m, 0.05 rad).
                let dev = placement.inverse() * poses[tip];
                assert!(
                    dev.translation.vector.norm() <= 0.01 && dev.rotation.angle() <= 0.05,
                    "{task} step {k}: tip moved {dev}"
                );
                // The planner's own promise: every robot sphere clears the scene by the margin
                // (the gripper, which works in contact with the object, by the margin less its
                // slack).
                for l in &robot_spheres.links {
                    let li = model.link(&l.link).unwrap();
                    let gripper = l.link.contains("hand") || l.link.contains("finger");
                    let need =
                        if gripper { 0.01 - automoma::geometry::collision::GRIPPER_SLACK_M } else { 0.01 } - 1e-6;
                    for s in &l.spheres {
                        let c = poses[li] * Point3::new(s[0], s[1], s[2]);
                        let d = field.sample(&c).0 - s[3];
                        assert!(d >= need, "{task} step {k}: {} sphere clearance {d}", l.link);
                    }
                }
                for (i, v) in x.iter().enumerate() {
                    assert!(
                        *v >= rec.lower[i] - 1e-9 && *v <= rec.upper[i] + 1e-9,
                        "{task} step {k}: joint {i} = {v} out of limits"
                    );
                }
                if k >= 1 {
                    for i in 0..x.len() {
                        let v = (x[i] - xs[k - 1][i]) / dt;
                        assert!(v.abs() <= rec.velocity[i] * (1.0 + 1e-6), "{task} step {k}: joint {i} velocity {v}");
                    }
                }
                if k >= 2 {
                    for i in 0..x.len() {
                        let a = (x[i] - 2.0 * xs[k - 1][i] + xs[k - 2][i]) / (dt * dt);
                        assert!(
                            a.abs() <= rec.acceleration[i] * (1.0 + 1e-6),
                            "{task} step {k}: joint {i} acceleration {a}"
                        );
                    }
                }
            }
            // The metrics are what the positions say: the base's path length in the plane, the
            // arm joints' total travel, the duration.
            let base: f64 =
                xs.windows(2).map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt()).sum();
            let arm: f64 = xs
                .windows(2)
                .map(|w| (rec.base..rec.base + rec.arm).map(|d| (w[1][d] - w[0][d]).abs()).sum::<f64>())
                .sum();
            let m = &t["metrics"];
            assert!(
                (m["base_effort_m"].as_f64().unwrap() - base).abs() <= 1e-9 * (1.0 + base),
                "{task}: {m} vs {base} m"
            );
            assert!(
                (m["arm_effort_rad"].as_f64().unwrap() - arm).abs() <= 1e-9 * (1.0 + arm),
                "{task}: {m} vs {arm} rad"
            );
            assert!((m["duration_s"].as_f64().unwrap() - (xs.len() - 1) as f64 * dt).abs() < 1e-9, "{task}: {m}");
        }
    }

    // The planner's gradient (J^T r from its Jacobian rows) is the derivative of its cost, on the
    // door problem at planned waypoints and at perturbed ones (which collide).
    {
        let input = |role: &str, id: &str| common::input_of(role, id, &files(&dir, "cache1", &r, id));
        let problems = automoma::stages::ik::problems_of(
            &input("akr", "akr/summit_franka/sektion/door_right_nob_link"),
            &input("akr_spheres", "spheres/akr/summit_franka/sektion/door_right_nob_link"),
            &input("robot_spheres", "spheres/robot/summit_franka"),
            &input("esdf", "esdf/k/sektion/door_right_joint/0.0..1.2"),
        )
        .unwrap();
        let tset: automoma::stages::trajectories::TrajectorySet =
            json(&files(&dir, "cache1", &r, "trajectories/door/summit_franka/sektion/k/1.2")["trajectories.json"]);
        let t = &tset.trajectories[0];
        let p = &problems[t.grasp];
        let s = automoma::planning::problem::Scales {
            tip_position: 300.0,
            tip_rotation: 100.0,
            collision: 30.0,
            activation: 0.03,
            pair_activation: 0.01,
        };
        let mut rng = automoma::base::rng::Rng::derive(1, 1);
        let (mut posed, mut gn, mut row) =
            (automoma::geometry::collision::Posed::default(), automoma::planning::problem::Gn::new(p.n), Vec::new());
        let (mut checked, mut off) = (0, 0);
        for (k, x0) in t.positions.iter().step_by(7).enumerate() {
            let mut x = x0.clone();
            if k % 2 == 1 {
                for v in x.iter_mut().take(10) {
                    *v += 0.2 * rng.normal();
                }
                p.clamp(&mut x);
            }
            gn.clear();
            p.pose(&x, &mut posed);
            p.accumulate(&posed, &s, &mut gn, 0, 1.0, &mut row);
            assert!((gn.cost - p.cost(&posed, &s)).abs() <= 1e-9 * (1.0 + gn.cost), "accumulate and cost agree");
            for d in 0..p.n {
                let h = 1e-7;
                let (mut a, mut b) = (x.clone(), x.clone());
                a[d] += h;
                b[d] -= h;
                p.pose(&a, &mut posed);
                let ca = p.cost(&posed, &s);
                p.pose(&b, &mut posed);
                let cb = p.cost(&posed, &s);
                // cost = sum r^2, so its derivative is 2 J^T r = 2 g.
                let fd = (ca - cb) / (2.0 * h) / 2.0;
                checked += 1;
                if (fd - gn.g[d]).abs() > 1e-3 * (1.0 + gn.g[d].abs()) {
                    off += 1;
                }
            }
        }
        // A difference quotient that straddles an ESDF cell face or a hinge's kink may differ.
        assert!(off * 50 <= checked, "{off} of {checked} gradient components differ from finite differences");
    }

    // The exact certificate, checked from the files on disk: every trajectory carries one with a
    // clearance >= 0; a thin box planted across a planned path after planning (the spheres never
    // saw it) makes it an exact_penetration naming the box; an L-shaped counter whose notch holds
    // the whole motion (its hull would hold the motion too) leaves it valid.
    {
        let akr = files(&dir, "cache1", &r, "akr/summit_franka/sektion/door_right_nob_link");
        let rec: AkrRecord = json(&akr["akr.json"]);
        let esdf_id = "esdf/k/sektion/door_right_joint/0.0..1.2";
        let obstacles = automoma::stages::trajectories::exact_obstacles(
            &common::input_of("esdf", esdf_id, &files(&dir, "cache1", &r, esdf_id)),
            true,
        )
        .unwrap();
        assert!(!obstacles.is_empty(), "the kitchen's solids");
        let tset: automoma::stages::trajectories::TrajectorySet =
            json(&files(&dir, "cache1", &r, "trajectories/door/summit_franka/sektion/k/1.2")["trajectories.json"]);
        for t in &tset.trajectories {
            let e = t.exact.as_ref().expect("every kept trajectory is certified");
            assert!(e.min_exact_clearance_m >= 0.0, "{e:?}");
        }
        let models: std::collections::BTreeMap<usize, Model> = (0..rec.grasps.len())
            .map(|g| (g, Model::from_urdf_file(&akr[&format!("akr_{g}.urdf")]).unwrap()))
            .collect();
        let m = &models[&0];
        let home = m.fk(&rec.home).unwrap();
        let certify = |extra: Vec<automoma::planning::certify::Obstacle>| {
            let mut all = obstacles.clone();
            all.extend(extra);
            let links = automoma::planning::certify::task_links(m, &rec, false, &rec.skip_links);
            let c = automoma::planning::certify::Certifier::new(links, all, &home).unwrap();
            automoma::planning::certify::certify_trajectory(&c, &models, &tset.trajectories[0]).unwrap()
        };
        assert!(certify(Vec::new()).is_ok(), "the trajectory as planned is certified");
        // A 2 mm plate through panda_link4's origin at the middle sample.
        let t = &tset.trajectories[0];
        let mid = m.fk(&t.positions[t.positions.len() / 2]).unwrap()[m.link("panda_link4").unwrap()];
        let mut plate = automoma::model::mesh::TriMesh::cuboid(
            nalgebra::Vector3::new(0.3, 0.3, 0.002),
            automoma::model::mesh::DEFAULT_RGBA,
        );
        plate.transform(&Isometry3::from_parts(mid.translation, nalgebra::UnitQuaternion::identity()));
        let planted = automoma::geometry::exact::mesh_solids("planted_plate", &plate)
            .unwrap()
            .into_iter()
            .map(|solid| automoma::planning::certify::Obstacle { name: "planted_plate".into(), solid })
            .collect();
        let p = certify(planted).expect_err("the plate is in the arm's way");
        assert!(p.links.contains(&"planted_plate".to_string()), "{p:?}");
        assert_eq!(automoma::planning::certify::REASON, "exact_penetration");
        // Where everything the trajectory moves goes (every link's solids over every sample),
        // and an L-shaped counter around that box's corner, 5 cm clear of it.
        let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        for x in &t.positions {
            let poses = m.fk(x).unwrap();
            for (li, l) in m.links.iter().enumerate() {
                if rec.skip_links.contains(&l.name) {
                    continue;
                }
                for s in automoma::geometry::exact::link_solids(&l.name, &l.collisions).unwrap() {
                    let (a, b) = s.bounds(&poses[li]);
                    for k in 0..3 {
                        lo[k] = lo[k].min(a[k]);
                        hi[k] = hi[k].max(b[k]);
                    }
                }
            }
        }
        let (ax, ay, bx, by, top) = (lo[0] - 0.05, lo[1] - 0.05, hi[0] + 0.05, hi[1] + 0.05, hi[2] + 0.1);
        let outline = [(ax - 0.3, ay - 0.3), (bx, ay - 0.3), (bx, ay), (ax, ay), (ax, by), (ax - 0.3, by)];
        let mut obj = String::new();
        for z in [0.0, top] {
            for (x, y) in outline {
                obj += &format!("v {x} {y} {z}\n");
            }
        }
        // Caps (fans over the L's two convex halves), then the six sides.
        for t in [[1, 2, 3], [1, 3, 4], [1, 4, 5], [1, 5, 6]] {
            obj += &format!("f {} {} {}\nf {} {} {}\n", t[0], t[2], t[1], t[0] + 6, t[1] + 6, t[2] + 6);
        }
        for i in 0..6 {
            let (a, b) = (i + 1, (i + 1) % 6 + 1);
            obj += &format!("f {a} {b} {}\nf {a} {} {}\n", b + 6, b + 6, a + 6);
        }
        std::fs::write(dir.join("counter.obj"), obj).unwrap();
        let counter =
            automoma::model::mesh::TriMesh::load(&dir.join("counter.obj"), nalgebra::Vector3::repeat(1.0)).unwrap();
        let solids = automoma::geometry::exact::mesh_solids("l_counter", &counter).unwrap();
        assert!(solids.len() == 1 && solids[0].is_concave(), "one concave shell");
        let counter =
            solids.into_iter().map(|solid| automoma::planning::certify::Obstacle { name: "l_counter".into(), solid });
        let kept = certify(counter.collect()).expect("the motion stays in the counter's notch");
        assert!(kept.min_exact_clearance_m >= 0.0);
    }

    // The same pipeline from an empty cache on one thread plans the same trajectories, byte
    // for byte.
    let r2 = run(&dir, "cache2", "1");
    for task in [
        "trajectories/door/summit_franka/sektion/k/1.2",
        "trajectories/drawer/summit_franka/sektion/k/0.3",
        "ik/door/summit_franka/sektion/k/1.2",
    ] {
        let a = files(&dir, "cache1", &r, task);
        let b = files(&dir, "cache2", &r2, task);
        for (name, pa) in &a {
            assert_eq!(
                std::fs::read(pa).unwrap(),
                std::fs::read(&b[name]).unwrap(),
                "{task}/{name} differs between --jobs 2 and --jobs 1"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// With several robots, `bench` reports the success matrix: a row per task, a column per robot,
/// and a failed artefact (a robot without a grasp, say) counts as its tasks' failure, not the
/// benchmark's.
#[test]
fn bench_reports_a_matrix_of_robots_by_task() {
    let dir = scratch("bench-matrix");
    let robots = "\n[robots.tiago]\ndescription = \"../../../assets/robots/tiago.toml\"\n";
    let tasks = format!(
        "{}{}",
        common::DOOR_TASK.replace("robot = \"summit_franka\"", "robot = [\"summit_franka\", \"tiago\"]"),
        common::DRAWER_TASK
    );
    let settings =
        "[ik]\nseeds = 400\nclusters = 4\n[trajopt]\nmax_pairs = 4\nseeds_per_pair = 1\n[render]\nenabled = false\n";
    let p =
        common::pipeline("matrix", 5, &[common::SUMMIT_AND_SEKTION, robots, common::OPEN_KITCHEN, &tasks, settings]);
    std::fs::write(dir.join("p.toml"), p).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_automoma"))
        .args(["bench", "p.toml", "--json", "m.json"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    let lines: Vec<&str> = table.lines().collect();
    assert!(
        lines[2].starts_with("task") && lines[2].contains("summit_franka") && lines[2].contains("tiago"),
        "{table}"
    );
    assert!(lines[3].starts_with("door (open)") && lines[4].starts_with("drawer (open)"), "{table}");
    // TIAGo has no drawer task: its cell is empty.
    assert!(lines[4].trim_end().ends_with('-'), "{table}");
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("m.json")).unwrap()).unwrap();
    let cells = m["cells"].as_array().unwrap();
    let names: Vec<(&str, &str)> =
        cells.iter().map(|c| (c["task"].as_str().unwrap(), c["robot"].as_str().unwrap())).collect();
    assert_eq!(names, [("door", "summit_franka"), ("door", "tiago"), ("drawer", "summit_franka")]);
    for c in cells {
        let (attempted, valid) = (c["attempted"].as_u64().unwrap(), c["valid"].as_u64().unwrap());
        assert_eq!(c["units"], 1, "{c}");
        assert!(valid <= attempted, "{c}");
        // Every cell either planned pairs or says which artefact failed and why.
        let failures = c["failures"].as_array().unwrap();
        assert!(attempted > 0 || (c["failed_units"] == 1 && !failures[0][0].as_str().unwrap().is_empty()), "{c}");
        let rejected: u64 = c["rejected"].as_array().unwrap().iter().map(|r| r[1].as_u64().unwrap()).sum();
        assert_eq!(rejected + valid, attempted, "every attempted pair is valid or has a reason: {c}");
    }
    assert!(cells[0]["valid"].as_u64().unwrap() > 0 && cells[2]["valid"].as_u64().unwrap() > 0, "{table}");
    let total: u64 = cells.iter().map(|c| c["valid"].as_u64().unwrap()).sum();
    assert_eq!(m["overall"]["valid"], total);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bench_reports_throughput_per_scene_from_a_fresh_cache() {
    let dir = scratch("bench");
    std::fs::write(dir.join("p.toml"), door_and_drawer()).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_automoma"))
        .args(["bench", "p.toml", "--json", "b.json"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        table.contains("valid/h")
            && table.lines().any(|l| l.starts_with("k "))
            && table.lines().any(|l| l.starts_with("overall")),
        "{table}"
    );
    let b: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("b.json")).unwrap()).unwrap();
    let k = &b["scenes"][0];
    assert_eq!(k["scene"], "k");
    assert_eq!(k["tasks"], 2);
    assert!(k["valid"].as_u64().unwrap() > 0 && k["valid_per_hour"].as_f64().unwrap() > 0.0, "{k}");
    assert!(k["peak_rss_bytes"].as_u64().unwrap() > 1 << 20);
    assert_eq!(b["overall"]["valid"], k["valid"]);
    // Nothing is left behind in the working directory (the bench's cache is its own).
    assert!(!dir.join("cache").exists());
    assert_eq!(b["backend"], "cpu");
    // An unknown backend is a usage error that names the choices.
    let o = Command::new(env!("CARGO_BIN_EXE_automoma"))
        .args(["bench", "p.toml", "--backend", "tpu"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("cpu") && err.contains("gpu") && err.contains("auto"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
