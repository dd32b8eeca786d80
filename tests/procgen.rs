//! Procedural assets end to end: every generated articulated and rigid object parses with
//! urdf-rs and with pinocchio (an independent parser), has consistent inertials, moves through
//! its joint range without any part passing through another link, and is byte-identical when
//! generated again; user meshes are imported or refused; generated kitchens load back as scenes
//! with placed objects and support surfaces, and rigid objects can be placed on those surfaces.

mod common;

use automoma::model::kinematics::Model;
use automoma::world::procgen::{Family, Params, generate};
use automoma::world::rigid::{Rigid, RigidFamily, RigidParams};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

const SEEDS: u64 = 6;

fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.strip_prefix(dir).unwrap().display().to_string(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

fn write_family(f: Family, seed: u64, dir: &Path) -> automoma::world::procgen::Generated {
    let r = Params::default().resolve(f, seed).unwrap();
    let g = generate(f.name(), &r);
    g.files().write_to(dir).unwrap();
    g
}

/// Mass is positive and the inertia tensor is positive definite and obeys the triangle
/// inequality of principal moments.
fn check_inertial(what: &str, i: &urdf_rs::Inertial) {
    assert!(i.mass.value > 0.0, "{what}: mass {}", i.mass.value);
    let t = &i.inertia;
    let m = nalgebra::Matrix3::new(t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz);
    let e = m.symmetric_eigenvalues();
    assert!(e.iter().all(|x| *x > 0.0), "{what}: inertia not positive definite: {e}");
    let (a, b, c) = (e[0], e[1], e[2]);
    let tol = 1e-9 * (a + b + c);
    assert!(
        a + b >= c - tol && a + c >= b - tol && b + c >= a - tol,
        "{what}: principal moments {e} break the triangle inequality"
    );
}

/// The boxes of each link, as the generator made them, checked against the link's collision
/// OBJ on disk (same corners), as parry shapes in the link's frame.
fn pieces(
    g: &automoma::world::procgen::Generated,
    m: &Model,
) -> Vec<Vec<(parry3d::math::Pose, parry3d::shape::Cuboid)>> {
    let key = |p: &nalgebra::Point3<f64>| [p.x, p.y, p.z].map(|x| (x * 1e6).round() as i64);
    m.links
        .iter()
        .map(|l| {
            let gl = g.links.iter().find(|x| x.name == l.name).expect("every URDF link is a generated link");
            let mesh = automoma::model::object::merge(&l.name, &l.collisions).unwrap().expect("collision mesh");
            let on_disk: std::collections::BTreeSet<[i64; 3]> = mesh.vertices.iter().map(key).collect();
            let mut corners = std::collections::BTreeSet::new();
            for p in &gl.parts {
                for i in 0..8 {
                    let s = nalgebra::Vector3::new(
                        if i & 1 == 0 { -0.5 } else { 0.5 },
                        if i & 2 == 0 { -0.5 } else { 0.5 },
                        if i & 4 == 0 { -0.5 } else { 0.5 },
                    );
                    corners.insert(key(&nalgebra::Point3::from(p.centre + p.size.component_mul(&s))));
                }
            }
            assert_eq!(on_disk, corners, "`{}`: the collision OBJ is not the link's boxes", l.name);
            gl.parts
                .iter()
                .map(|p| {
                    let h = p.size / 2.0;
                    (
                        parry3d::math::Pose::from_translation(parry3d::math::Vector::new(
                            p.centre.x as f32,
                            p.centre.y as f32,
                            p.centre.z as f32,
                        )),
                        parry3d::shape::Cuboid::new(parry3d::math::Vector::new(h.x as f32, h.y as f32, h.z as f32)),
                    )
                })
                .collect()
        })
        .collect()
}

fn pose(iso: &nalgebra::Isometry3<f64>) -> parry3d::math::Pose {
    let t = iso.translation.vector;
    let q = iso.rotation;
    parry3d::math::Pose::from_parts(
        parry3d::math::Vector::new(t.x as f32, t.y as f32, t.z as f32),
        parry3d::math::Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32),
    )
}

/// Sweeps every movable joint through its range (the others at zero) and asserts that no part
/// of a link it moves intersects a part of a link it does not move.
fn check_sweep(what: &str, g: &automoma::world::procgen::Generated, m: &Model) -> usize {
    let shapes = pieces(g, m);
    let mut tests = 0;
    for &j in &m.active {
        let jt = &m.joints[j];
        let moving: Vec<bool> = (0..m.links.len()).map(|l| m.path_to(l).contains(&j)).collect();
        for k in 0..=24 {
            let v = jt.lower + (jt.upper - jt.lower) * k as f64 / 24.0;
            let mut q = vec![0.0; m.dof()];
            let automoma::model::kinematics::Source::Active(qi) = jt.source else { continue };
            q[qi] = v;
            let poses = m.fk(&q).unwrap();
            for (a, sa) in shapes.iter().enumerate().filter(|(a, _)| moving[*a]) {
                for (b, sb) in shapes.iter().enumerate().filter(|(b, _)| !moving[*b]) {
                    for (oa, pa) in sa {
                        for (ob, pb) in sb {
                            tests += 1;
                            let hit = parry3d::query::intersection_test(
                                &(pose(&poses[a]) * *oa),
                                pa,
                                &(pose(&poses[b]) * *ob),
                                pb,
                            )
                            .unwrap()
                            .intersecting;
                            assert!(
                                !hit,
                                "{what}: a part of `{}` passes through a part of `{}` at {} = {v:.3}",
                                m.links[a].name, m.links[b].name, jt.name
                            );
                        }
                    }
                }
            }
        }
    }
    tests
}

/// pinocchio's view of a URDF: (nq, total mass, joint lower limits, upper limits).
fn pinocchio_view(urdf: &Path) -> (usize, f64, Vec<f64>, Vec<f64>) {
    let script = "import sys, json, pinocchio as pin\nm = pin.buildModelFromUrdf(sys.argv[1])\nprint(json.dumps([m.nq, sum(i.mass for i in m.inertias), list(m.lowerPositionLimit), list(m.upperPositionLimit)]))";
    let out = Command::new("python3").args(["-c", script, urdf.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "pinocchio refused {}: {}", urdf.display(), String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn generated_objects_parse_have_inertials_and_swing_clear() {
    let mut checked = 0;
    let pin = common::pinocchio_available();
    for f in Family::ALL {
        for seed in 0..SEEDS {
            let what = format!("{} seed {seed}", f.name());
            let d = tempfile::tempdir().unwrap();
            let g = write_family(f, seed, d.path());
            let urdf = d.path().join("object.urdf");
            // urdf-rs, and every inertial.
            let robot = urdf_rs::read_file(&urdf).unwrap();
            for l in &robot.links {
                check_inertial(&format!("{what} `{}`", l.name), &l.inertial);
            }
            let ours: f64 = robot.links.iter().map(|l| l.inertial.mass.value).sum();
            // automoma's own loader, and the joint sweep.
            let m = Model::from_urdf_file(&urdf).unwrap();
            assert!(m.dof() >= 1, "{what}");
            checked += check_sweep(&what, &g, &m);
            // pinocchio reads the same joints, limits and mass.
            if pin {
                let (nq, mass, lo, hi) = pinocchio_view(&urdf);
                assert_eq!(nq, m.dof(), "{what}");
                assert!((mass - ours).abs() < 1e-9 * ours, "{what}: pinocchio mass {mass} vs {ours}");
                for (i, &j) in m.active.iter().enumerate() {
                    assert!(
                        (lo[i] - m.joints[j].lower).abs() < 1e-12 && (hi[i] - m.joints[j].upper).abs() < 1e-12,
                        "{what}: limits of {}",
                        m.joints[j].name
                    );
                }
            }
            // The handles the record lists exist, on the joints it says.
            let rec: serde_json::Value =
                serde_json::from_slice(&std::fs::read(d.path().join("object.json")).unwrap()).unwrap();
            for h in rec["handles"].as_array().unwrap() {
                m.link(h["link"].as_str().unwrap()).unwrap();
                m.joint(h["joint"].as_str().unwrap()).unwrap();
            }
            assert!(std::fs::read_to_string(d.path().join("SOURCE.txt")).unwrap().contains("no third-party content"));
        }
    }
    assert!(checked > 10_000, "only {checked} part pairs checked");
}

#[test]
fn same_generator_parameters_and_seed_give_identical_files() {
    for f in Family::ALL {
        let (a, b, c) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        write_family(f, 11, a.path());
        write_family(f, 11, b.path());
        write_family(f, 12, c.path());
        let (fa, fb) = (files(a.path()), files(b.path()));
        assert!(fa.len() > 4);
        assert_eq!(fa, fb, "{}", f.name());
        assert_ne!(fa["object.urdf"], files(c.path())["object.urdf"], "{}: another seed, another object", f.name());
    }
    for f in [RigidFamily::Box, RigidFamily::Can, RigidFamily::Bottle, RigidFamily::Mug, RigidFamily::Bowl] {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        for d in [&a, &b] {
            Rigid::generate("r", f, &RigidParams::default(), 5).unwrap().files().write_to(d.path()).unwrap();
        }
        assert_eq!(files(a.path()), files(b.path()), "{}", f.name());
    }
}

#[test]
fn rigid_objects_parse_and_user_meshes_are_checked() {
    let pin = common::pinocchio_available();
    for f in [RigidFamily::Box, RigidFamily::Can, RigidFamily::Bottle, RigidFamily::Mug, RigidFamily::Bowl] {
        let d = tempfile::tempdir().unwrap();
        let r = Rigid::generate("r", f, &RigidParams::default(), 2).unwrap();
        r.files().write_to(d.path()).unwrap();
        let robot = urdf_rs::read_file(d.path().join("object.urdf")).unwrap();
        check_inertial(f.name(), &robot.links[0].inertial);
        if pin {
            let (nq, mass, _, _) = pinocchio_view(&d.path().join("object.urdf"));
            assert_eq!(nq, 0);
            assert!((mass - robot.links[0].inertial.mass.value).abs() < 1e-9);
        }
        let g: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.path().join("grasps.json")).unwrap()).unwrap();
        assert!(!g["grasps"].as_array().unwrap().is_empty(), "{}", f.name());
        // The generated mesh, brought back as a user's mesh, is accepted as watertight (open
        // vessels get no grasp without their rim's geometry, so only closed shapes import whole).
        let obj = d.path().join("meshes/000_body.collision.obj");
        match f {
            RigidFamily::Mug | RigidFamily::Bowl => {
                let m = automoma::model::mesh::TriMesh::load(&obj, nalgebra::Vector3::repeat(1.0)).unwrap();
                assert_eq!(
                    automoma::world::rigid::check_watertight(m, "obj").unwrap().triangles.len(),
                    r.mesh.triangles.len()
                );
            }
            _ => {
                let back = Rigid::from_mesh("again", &obj, 1.0).unwrap_or_else(|e| panic!("{}: {e}", f.name()));
                assert_eq!(back.mesh.triangles.len(), r.mesh.triangles.len());
                assert!(!back.stable.is_empty());
            }
        }
    }
    // An open box is refused, naming the file.
    let d = tempfile::tempdir().unwrap();
    let open = d.path().join("open_box.obj");
    std::fs::write(&open, "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\nf 1 3 2\nf 1 4 3\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n").unwrap();
    let e = Rigid::from_mesh("open", &open, 0.1).unwrap_err().to_string();
    assert!(e.contains("open_box.obj") && e.contains("not watertight"), "{e}");
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A project with a pipeline of generated objects and kitchens; returns (dir, pipeline path).
fn project(pipeline: &str) -> (tempfile::TempDir, PathBuf) {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("main");
    std::fs::create_dir_all(p.join("pipelines")).unwrap();
    std::fs::create_dir_all(p.join("assets")).unwrap();
    std::fs::write(p.join("automoma.project"), "").unwrap();
    // The robot descriptions are copied; ../shared is a link, as beside a clone.
    std::fs::create_dir_all(p.join("assets/robots")).unwrap();
    for r in ["summit_franka.toml", "tiago.toml", "ridgeback_ur5.toml"] {
        std::fs::copy(root().join("assets/robots").join(r), p.join("assets/robots").join(r)).unwrap();
    }
    std::os::unix::fs::symlink(root().join("../shared"), d.path().join("shared")).unwrap();
    let file = p.join("pipelines/p.toml");
    std::fs::write(&file, pipeline).unwrap();
    (d, file)
}

#[test]
fn generated_kitchens_load_back_with_objects_surfaces_and_placements() {
    let (d, file) = project(
        r#"
[pipeline]
name = "kit"
seed = 3

[robots.summit_franka]
description = "../assets/robots/summit_franka.toml"

[objects.sektion]
urdf = "../../shared/assets/objects/sektion_cabinet/sektion_cabinet.urdf"

[objects.dw]
generator = "dishwasher"
seed = 4

[objects.mug]
generator = "mug"
seed = 1
scale = 0.5

[scenes.k]
generator = "kitchen"
count = 3
confinement = [0.0, 1.0]
objects = { sektion = "floor", dw = "floor", mug = "surface" }

[[tasks]]
name = "open"
kind = "open"
robot = "summit_franka"
object = "dw"
scene = "k"
joint = "door_joint"
handle = "door_handle_link"
goal = 0.6

[ik]
seeds = 300
clusters = 4

[trajopt]
max_pairs = 4
seeds_per_pair = 1

[render]
enabled = false

[dataset]
formats = ["parquet"]
fps = 20.0
"#,
    );
    let out = Command::new(env!("CARGO_BIN_EXE_automoma"))
        .args(["status", file.to_str().unwrap(), "--cache"])
        .arg(d.path().join("cache"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let status = String::from_utf8_lossy(&out.stdout).to_string();
    for id in ["generate_scene/k-1", "generate_scene/k-3", "generate_object/dw", "ik/open/summit_franka/dw/k-2/0.6"] {
        assert!(status.contains(id), "status lacks {id}:\n{status}");
    }
    // Build it all, planner included, in-process.
    let built = common::Built::run(&file, &d.path().join("cache"));
    assert_eq!(built.report.summary.failed, 0, "{:?}", built.report.summary);
    let traj: serde_json::Value = serde_json::from_slice(
        &std::fs::read(built.dir("trajectories/open/summit_franka/dw/k-1/0.6").join("tally.json")).unwrap(),
    )
    .unwrap();
    // The tally adds up, and what it counts is there: every valid trajectory in the set opens
    // the dishwasher door (the AKR's last DoF) from closed to 0.6 rad.
    let dir = built.dir("trajectories/open/summit_franka/dw/k-1/0.6");
    let set: automoma::planning::trajectory::TrajectorySet =
        serde_json::from_slice(&std::fs::read(dir.join("trajectories.json")).unwrap()).unwrap();
    let rejected: usize = set.rejected.values().sum();
    assert!(set.valid > 0, "no valid dishwasher trajectory in k-1: {traj}");
    assert_eq!(traj["valid"].as_u64().unwrap() as usize, set.valid, "{traj}");
    assert_eq!((set.trajectories.len(), set.attempted), (set.valid, set.valid + rejected), "{traj}");
    for t in &set.trajectories {
        let (first, last) = (t.positions[0].last().unwrap(), t.positions.last().unwrap().last().unwrap());
        assert!(first.abs() < 1e-9 && (last - 0.6).abs() < 1e-9, "door from {first} to {last}");
        assert!(t.positions.iter().flatten().all(|v| v.is_finite()));
    }
    let mug = automoma::world::rigid::Rigid::generate("mug", RigidFamily::Mug, &RigidParams::default(), 1).unwrap();
    assert_eq!(std::fs::read(built.dir("generate_object/mug").join("object.urdf")).unwrap(), {
        let t = tempfile::tempdir().unwrap();
        mug.files().write_to(t.path()).unwrap();
        std::fs::read(t.path().join("object.urdf")).unwrap()
    });
    // Scaling a rigid object scales its grasps and resting heights.
    let g0: serde_json::Value =
        serde_json::from_slice(&std::fs::read(built.dir("generate_object/mug").join("grasps.json")).unwrap()).unwrap();
    let g1: serde_json::Value =
        serde_json::from_slice(&std::fs::read(built.dir("scale_object/mug").join("grasps.json")).unwrap()).unwrap();
    for (a, b) in g0["grasps"].as_array().unwrap().iter().zip(g1["grasps"].as_array().unwrap()) {
        for i in 0..7 {
            let want = a["pose"][i].as_f64().unwrap() * if i < 3 { 0.5 } else { 1.0 };
            assert!((b["pose"][i].as_f64().unwrap() - want).abs() < 1e-12);
        }
    }
    let s0: Vec<automoma::world::rigid::StablePose> =
        serde_json::from_slice(&std::fs::read(built.dir("generate_object/mug").join("stable.json")).unwrap()).unwrap();
    let s1: Vec<automoma::world::rigid::StablePose> =
        serde_json::from_slice(&std::fs::read(built.dir("scale_object/mug").join("stable.json")).unwrap()).unwrap();
    assert!(
        s0.iter()
            .zip(&s1)
            .all(|(a, b)| (b.z_m - 0.5 * a.z_m).abs() < 1e-12 && (b.area_m2 - 0.25 * a.area_m2).abs() < 1e-12)
    );
    let mut areas = Vec::new();
    for k in 1..=3 {
        let dir = built.dir(&format!("generate_scene/k-{k}"));
        let scene = automoma::world::scene::Scene::load(&dir.join("scene.toml")).unwrap();
        assert_eq!(scene.objects.len(), 3);
        // The mug rests upright on one of the support surfaces.
        let placed_mug = scene.objects.iter().find(|o| o.name == "mug").unwrap();
        let (lo, hi) = placed_mug.solids[0].mesh.bounds().unwrap();
        assert!(
            scene.surfaces.iter().any(|s| (lo.z - s.centre[2]).abs() < 0.002
                && (lo.x - s.centre[0]).abs() <= s.size[0] / 2.0
                && (hi.y - s.centre[1]).abs() <= s.size[1] / 2.0),
            "k-{k}: the mug floats at {lo:?}"
        );
        assert!((placed_mug.pose.rotation * nalgebra::Vector3::z()).z > 0.999, "k-{k}: the mug is not upright");
        for o in &scene.objects {
            assert!(!o.solids.is_empty(), "k-{k}: placed object {} has no geometry", o.name);
        }
        // A task on the dishwasher sees the Sektion as an obstacle, and not itself.
        let except_dw: Vec<&str> = scene.solids_except("dw").map(|s| s.name.as_str()).collect();
        assert!(
            except_dw.iter().any(|n| n.starts_with("sektion/"))
                && except_dw.iter().any(|n| n.starts_with("mug/"))
                && !except_dw.iter().any(|n| n.starts_with("dw/"))
        );
        assert!(!scene.surfaces.is_empty());
        let rec: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("kitchen.json")).unwrap()).unwrap();
        areas.push(rec["metrics"]["free_floor_m2"].as_f64().unwrap());
        for h in rec["metrics"]["handles"].as_array().unwrap() {
            assert!(h["reachable"].as_bool().unwrap(), "k-{k}: {h}");
        }
        // Another mug can be put down on the kitchen's surfaces, clear of every solid.
        let obstacles: Vec<_> = scene.solids_except("").filter_map(|s| s.mesh.bounds()).collect();
        let placed = automoma::world::placement::placements(&mug, &scene.surfaces, &obstacles, 4, k);
        assert_eq!(placed.len(), 4, "k-{k}: {placed:?}");
    }
    assert!(areas.windows(2).all(|w| w[1] < w[0]), "{areas:?}");

    // A second build changes nothing; scaling the Sektion rebuilds it, the kitchens that embed
    // it and what plans in them (the dishwasher's tasks see the Sektion as an obstacle), and
    // the dataset: nothing of the dishwasher's own or the mug's.
    let again = common::Built::run(&file, &d.path().join("cache"));
    assert_eq!(again.report.summary.built, 0);
    let text = std::fs::read_to_string(&file).unwrap();
    std::fs::write(&file, text.replace("sektion_cabinet.urdf\"\n", "sektion_cabinet.urdf\"\nscale = 0.9\n")).unwrap();
    let edited = common::Built::run(&file, &d.path().join("cache"));
    let built: std::collections::BTreeSet<String> = edited
        .report
        .artefacts
        .iter()
        .filter(|a| a.status == automoma::engine::exec::Status::Built)
        .map(|a| a.id.clone())
        .collect();
    let mut expected: std::collections::BTreeSet<String> =
        ["scale_object/sektion".to_string(), "dataset".to_string()].into_iter().collect();
    for k in 1..=3 {
        expected.insert(format!("generate_scene/k-{k}"));
        expected.insert(format!("esdf/k-{k}/dw/door_joint/0.0..0.6"));
        expected.insert(format!("ik/open/summit_franka/dw/k-{k}/0.6"));
        expected.insert(format!("trajectories/open/summit_franka/dw/k-{k}/0.6"));
    }
    assert_eq!(built, expected);
}

/// The benchmark's six kitchens, exactly as `pipelines/benchmark.toml` declares them: the wall
/// cabinet's handle is reachable from collision-free standing floor in each, and the free floor
/// shrinks from kitchen-1 to kitchen-6. The areas are printed (`--nocapture`) for the record.
#[test]
fn the_benchmark_kitchens_keep_the_handle_reachable_and_close_in() {
    let spec = automoma::pipeline::Spec::load(&root().join("pipelines/benchmark.toml")).unwrap();
    let automoma::pipeline::ObjectSource::Generated { generator, params, seed } = &spec.objects["wall_cabinet"].source
    else {
        panic!("the benchmark's cabinet is generated")
    };
    let params: Params = serde_json::from_value(params.clone()).unwrap();
    let r = params.resolve(Family::from_name(generator).unwrap(), *seed).unwrap();
    let d = tempfile::tempdir().unwrap();
    generate("wall_cabinet", &r).files().write_to(d.path()).unwrap();
    let model = Model::from_urdf_file(&d.path().join("object.urdf")).unwrap();
    let mut free = Vec::new();
    for name in &spec.scene_families["kitchen"] {
        let automoma::pipeline::SceneSource::Kitchen { seed, confinement, wall_mount_m, objects } =
            &spec.scenes[name].source
        else {
            panic!()
        };
        let embed =
            objects.iter().map(|(o, m)| automoma::world::kitchen::Embed::of_model(o, *m, &model).unwrap()).collect();
        let k = automoma::world::kitchen::generate(&automoma::world::kitchen::KitchenSpec {
            name: name.clone(),
            seed: *seed,
            confinement: *confinement,
            wall_mount_m: *wall_mount_m,
            embed,
        });
        let m = &k.metrics;
        eprintln!(
            "{name}: confinement {confinement:.1}, room {:.2} x {:.2} m, free floor {:.2} m2, standing {:.2} m2, handle {:?} nearest standing {:.2} m",
            m.room_m[0], m.room_m[1], m.free_floor_m2, m.standing_m2, m.handles[0].xyz, m.handles[0].nearest_standing_m
        );
        assert!(!m.handles.is_empty() && m.handles.iter().all(|h| h.reachable), "{name}: {:?}", m.handles);
        free.push(m.free_floor_m2);
    }
    assert_eq!(free.len(), 6);
    assert!(free.windows(2).all(|w| w[1] < w[0]), "free floor must shrink from kitchen-1 to kitchen-6: {free:?}");
}
