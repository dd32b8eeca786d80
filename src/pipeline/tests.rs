//! The pipeline file's checks and expansion.

use super::*;

fn project() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(d.path().join("pipelines")).unwrap();
    std::fs::create_dir_all(d.path().join("assets")).unwrap();
    std::fs::write(d.path().join("assets/door.urdf"), "<robot name=\"door\"/>").unwrap();
    std::fs::write(d.path().join("assets/robot.toml"), "").unwrap();
    std::fs::write(d.path().join("assets/scene.toml"), "").unwrap();
    d
}

const GOOD: &str = r#"
[pipeline]
name = "t"
seed = 3

[robots.r]
description = "../assets/robot.toml"

[objects.door]
urdf = "../assets/door.urdf"
scale = 0.8

[objects.small]
from = "door"
scale = 0.5

[scenes.k1]
file = "../assets/scene.toml"
[scenes.k2]
file = "../assets/scene.toml"

[[tasks]]
name = "open"
kind = "open"
robot = "r"
object = ["door", "small"]
scene = ["k1", "k2"]
joint = "hinge"
handle = "handle"
goal = [1.0, 1.5]

[ik]
seeds = 10
"#;

fn parse(d: &tempfile::TempDir, text: &str) -> Result<Spec, PipelineError> {
    Spec::parse(&d.path().join("pipelines/t.toml"), text)
}

#[test]
fn matrix_expands_to_the_cartesian_product() {
    let d = project();
    let s = parse(&d, GOOD).unwrap();
    assert_eq!(s.tasks.len(), 8);
    assert_eq!(s.tasks[0].id, "open/r/door/k1/1.0");
    assert_eq!(s.settings.ik.seeds, 10);
    assert_eq!(s.settings.ik.clusters, IkSettings::default().clusters);
    assert_eq!(s.objects["door"].scale, 0.8);
    let ObjectSource::Urdf(u) = &s.objects["door"].source else { panic!() };
    assert_eq!(u.label, "assets/door.urdf");
}

fn err_at(d: &tempfile::TempDir, text: &str) -> (usize, usize, String) {
    let e = parse(d, text).expect_err("an error");
    let (l, c) = e.location().expect("a place");
    (l, c, e.to_string())
}

const GENERATED: &str = r#"
[pipeline]
name = "g"

[robots.r]
description = "../assets/robot.toml"

[objects.door]
generator = "cabinet_door"
count = 3
seed = 10
params = { hinge = "left" }

[objects.dw]
generator = "dishwasher"

[scenes.kitchen]
generator = "kitchen"
count = 6
confinement = [0.0, 1.0]
objects = { door = "floor", dw = "floor" }

[scenes.plain]
file = "../assets/scene.toml"

[[tasks]]
name = "open"
kind = "open"
robot = "r"
object = "door"
scene = "kitchen"
joint = "door_joint"
handle = "door_handle_link"
goal = 1.0
"#;

#[test]
fn families_expand_and_pair_objects_with_the_scenes_that_embed_them() {
    let d = project();
    let s = parse(&d, GENERATED).unwrap();
    let doors: Vec<&str> = s.objects.keys().filter(|k| k.starts_with("door")).map(String::as_str).collect();
    assert_eq!(doors, ["door-1", "door-2", "door-3"], "a family is its members, not an object of its own");
    let ObjectSource::Generated { generator, seed, params } = &s.objects["door-2"].source else { panic!() };
    assert_eq!((generator.as_str(), *seed), ("cabinet_door", 11));
    assert_eq!(params["hinge"], "left");
    assert_eq!(s.scene_families["kitchen"].len(), 6);
    let SceneSource::Kitchen { confinement, objects, seed, .. } = &s.scenes["kitchen-6"].source else { panic!() };
    assert_eq!((*confinement, *seed), (1.0, 5));
    // Kitchen 6 embeds door member 3 (cyclically) and the one dishwasher.
    assert_eq!(
        objects,
        &vec![
            ("door-3".to_string(), crate::world::kitchen::Mount::Floor),
            ("dw".to_string(), crate::world::kitchen::Mount::Floor)
        ]
    );
    // Each kitchen pairs only with the door member it embeds: 6 tasks, not 18.
    assert_eq!(s.tasks.len(), 6);
    assert_eq!(s.tasks[0].id, "open/r/door-1/kitchen-1/1.0");
    assert_eq!(s.tasks[1].id, "open/r/door-1/kitchen-4/1.0");
    // The whole family can be planned in a file scene too (which may place anything).
    let both = GENERATED.replace("scene = \"kitchen\"", "scene = [\"kitchen\", \"plain\"]");
    assert_eq!(parse(&d, &both).unwrap().tasks.len(), 9);
}

#[test]
fn bad_generated_assets_are_refused_with_a_place() {
    let d = project();
    let cases = [
        ("generator = \"cabinet_door\"", "generator = \"wardrobe\"", "unknown generator `wardrobe`"),
        ("params = { hinge = \"left\" }", "params = { hinge = \"up\" }", "objects.door.params"),
        ("params = { hinge = \"left\" }", "params = { width_m = 9.0 }", "width_m"),
        ("params = { hinge = \"left\" }", "params = { colour = 1 }", "unknown field `colour`"),
        ("count = 3\nseed = 10", "count = 0\nseed = 10", "count: expected 1 to 1000, found 0"),
        ("confinement = [0.0, 1.0]", "confinement = [0.0, 1.5]", "expected values in [0, 1]"),
        (
            "objects = { door = \"floor\", dw = \"floor\" }",
            "objects = { door = \"floor\", fridge = \"floor\" }",
            "no object or object family named `fridge`",
        ),
        (
            "objects = { door = \"floor\", dw = \"floor\" }",
            "objects = { door = \"ceiling\" }",
            "unknown variant `ceiling`",
        ),
        (
            "objects = { door = \"floor\", dw = \"floor\" }",
            "objects = { dw = \"floor\" }",
            "no scene of the task places any of its objects",
        ),
        (
            "[objects.dw]\ngenerator = \"dishwasher\"",
            "[objects.dw]\ngenerator = \"dishwasher\"\nurdf = \"../assets/door.urdf\"",
            "expected exactly one of",
        ),
        (
            "[scenes.plain]\nfile = \"../assets/scene.toml\"",
            "[scenes.plain]\nfile = \"../assets/scene.toml\"\ncount = 2",
            "only a generated scene",
        ),
    ];
    for (from, to, want) in cases {
        assert!(GENERATED.contains(from), "{from}");
        let (line, _, msg) = err_at(&d, &GENERATED.replace(from, to));
        assert!(msg.contains(want), "{to}: {msg}");
        assert!(line > 1, "{to}: {msg}");
    }
}

#[test]
fn unknown_keys_are_errors_with_a_place() {
    let d = project();
    let text = GOOD.replace("seeds = 10", "seeds = 10\nsede = 1");
    let (line, _, msg) = err_at(&d, &text);
    assert_eq!(text.lines().nth(line - 1).unwrap(), "sede = 1");
    assert!(msg.contains("unknown field `sede`"), "{msg}");
}

#[test]
fn wrong_types_name_what_was_expected() {
    let d = project();
    let (_, _, msg) = err_at(&d, &GOOD.replace("scale = 0.8", "scale = \"big\""));
    assert!(msg.contains("t.toml:"), "{msg}");
    assert!(msg.contains("expected"), "{msg}");
}

#[test]
fn dangling_names_and_missing_files_point_at_the_value() {
    let d = project();
    let text = GOOD.replace("scene = [\"k1\", \"k2\"]", "scene = [\"k1\", \"k9\"]");
    let (line, col, msg) = err_at(&d, &text);
    assert!(msg.contains("no scene named `k9` (defined: k1, k2)"), "{msg}");
    assert_eq!(text.lines().nth(line - 1).unwrap(), "scene = [\"k1\", \"k9\"]");
    assert_eq!(col, 9);
    let (_, _, msg) = err_at(&d, &GOOD.replace("assets/door.urdf", "assets/nope.urdf"));
    assert!(msg.contains("objects.door.urdf: file") && msg.contains("not found"), "{msg}");
    let (_, _, msg) = err_at(&d, &GOOD.replace("from = \"door\"", "from = \"ghost\""));
    assert!(msg.contains("no object named `ghost`"), "{msg}");
}

#[test]
fn paths_may_not_escape_the_project() {
    let d = project();
    let outside = tempfile::tempdir().unwrap();
    std::fs::write(outside.path().join("x.urdf"), "").unwrap();
    let rel = format!("../../{}/x.urdf", outside.path().file_name().unwrap().to_string_lossy());
    let (_, _, msg) = err_at(&d, &GOOD.replace("../assets/door.urdf", &rel));
    assert!(msg.contains("outside the project"), "{msg}");
    let (_, _, msg) = err_at(&d, &GOOD.replace("seed = 3", "seed = 3\noutput = \"../../x\""));
    assert!(msg.contains("pipeline.output"), "{msg}");
    let s = parse(&d, &GOOD.replace("seed = 3", "seed = 3\noutput = \"../out/t\"")).unwrap();
    assert_eq!(s.output, s.project_root.join("out/t"));
}

#[test]
fn bad_values_and_duplicates_are_refused() {
    let d = project();
    let (_, _, msg) = err_at(&d, &GOOD.replace("scale = 0.8", "scale = -1.0"));
    assert!(msg.contains("objects.door.scale: expected 0.1 to 10, found -1"), "{msg}");
    let (_, _, msg) = err_at(&d, &GOOD.replace("goal = [1.0, 1.5]", "goal = [1.0, 1.0]"));
    assert!(msg.contains("already defined"), "{msg}");
    let (_, _, msg) = err_at(&d, &GOOD.replace("[ik]\nseeds = 10", "[esdf]\nvoxel_size_m = 0.0"));
    assert!(msg.contains("esdf.voxel_size_m"), "{msg}");
    let (_, _, msg) = err_at(&d, &GOOD.replace("[ik]\nseeds = 10", "[dataset]\nfps = 30.0\n[ik]\nseeds = 10"));
    assert!(msg.contains("dataset.fps: expected 1 / trajopt.dt_s = 20"), "{msg}");
    let (_, _, msg) = err_at(&d, "[pipeline\nname = 1");
    assert!(msg.contains("t.toml:1:"), "{msg}");
}

#[test]
fn pick_place_tasks_need_a_rigid_object_and_a_surface() {
    let d = project();
    let pick = |task: &str| {
        GOOD.replace(
            "[ik]\nseeds = 10",
            &format!("[objects.can]\ngenerator = \"can\"\n\n[[tasks]]\n{task}\n\n[ik]\nseeds = 10"),
        )
    };
    let s = parse(
        &d,
        &pick(
            "kind = \"pick_place\"\nrobot = \"r\"\nobject = \"can\"\nscene = \"k1\"\nto = [\"shelf\", \"table_top\"]",
        ),
    )
    .unwrap();
    let picks: Vec<&Task> = s.tasks.iter().filter(|t| t.kind == TaskKind::PickPlace).collect();
    assert_eq!(
        picks.iter().map(|t| t.id.as_str()).collect::<Vec<_>>(),
        ["pick_place-body/r/can/k1/to=shelf", "pick_place-body/r/can/k1/to=table_top"]
    );
    assert_eq!(
        (picks[0].handle.as_str(), picks[0].joint.as_str(), picks[0].to.as_deref()),
        ("body", "", Some("shelf"))
    );
    let (line, _, msg) = err_at(&d, &pick("kind = \"pick_place\"\nrobot = \"r\"\nobject = \"can\"\nscene = \"k1\""));
    assert!(msg.contains("need `to`") && line > 30, "{line}: {msg}");
    let (_, _, msg) =
        err_at(&d, &pick("kind = \"pick_place\"\nrobot = \"r\"\nobject = \"door\"\nscene = \"k1\"\nto = \"shelf\""));
    assert!(msg.contains("`door` is not a rigid object"), "{msg}");
    let (_, _, msg) = err_at(
        &d,
        &pick("kind = \"pick_place\"\nrobot = \"r\"\nobject = \"can\"\nscene = \"k1\"\nto = \"shelf\"\ngoal = 1.0"),
    );
    assert!(msg.contains("have no `joint`, `start` or `goal`"), "{msg}");
    let (_, _, msg) = err_at(&d, &GOOD.replace("goal = [1.0, 1.5]", "goal = [1.0, 1.5]\nto = \"shelf\""));
    assert!(msg.contains("only `pick_place` tasks have a target surface"), "{msg}");
    let (_, _, msg) = err_at(&d, &GOOD.replace("joint = \"hinge\"\n", ""));
    assert!(msg.contains("`open` tasks need `joint`"), "{msg}");
}

#[test]
fn a_sequence_expands_into_steps_that_see_each_other() {
    let d = project();
    let seq = |steps: &str| {
        GOOD.replace("[ik]\nseeds = 10", &format!("[objects.can]\ngenerator = \"can\"\n\n[[tasks]]\nname = \"fetch\"\nkind = \"sequence\"\nrobot = \"r\"\nscene = [\"k1\", \"k2\"]\n{steps}\n\n[ik]\nseeds = 10"))
    };
    let open =
        "[[tasks.steps]]\nkind = \"open\"\nobject = \"door\"\njoint = \"hinge\"\nhandle = \"handle\"\ngoal = 1.4\n";
    let pick = "[[tasks.steps]]\nkind = \"pick_place\"\nobject = \"can\"\nto = \"shelf\"\n";
    let s = parse(&d, &seq(&format!("{open}{pick}"))).unwrap();
    assert_eq!(s.sequences.iter().map(|q| q.id.as_str()).collect::<Vec<_>>(), ["fetch/r/k1", "fetch/r/k2"]);
    let steps: Vec<&Task> = s.sequences[0].steps.iter().map(|&k| &s.tasks[k]).collect();
    assert_eq!(
        steps.iter().map(|t| t.id.as_str()).collect::<Vec<_>>(),
        ["fetch/r/k1/0-open", "fetch/r/k1/1-pick_place"]
    );
    assert!(steps.iter().all(|t| t.part_of.as_deref() == Some("fetch/r/k1")));
    // The door step finds the can where it rests; the pick finds the door open.
    assert_eq!(steps[0].world, [ObjectState { object: "can".into(), joint: None, state: 0.0 }]);
    assert_eq!(steps[1].world, [ObjectState { object: "door".into(), joint: Some("hinge".into()), state: 1.4 }]);
    assert_eq!(s.tasks.iter().filter(|t| t.part_of.is_none()).count(), 8, "the plain tasks stay as they are");
    let (line, _, msg) = err_at(&d, &seq(&format!("{pick}{open}")));
    assert!(msg.contains("steps[0]: a `pick_place` step must be the sequence's last") && line > 30, "{line}: {msg}");
    let (_, _, msg) = err_at(&d, &seq(open));
    assert!(msg.contains("at least two steps, found 1"), "{msg}");
    let (_, _, msg) = err_at(&d, &seq(&format!("{open}{open}")));
    assert!(msg.contains("steps[1].object: `door` is moved by an earlier step already"), "{msg}");
    let (_, _, msg) = err_at(&d, &seq(&format!("{open}{}", pick.replace("can", "cup"))));
    assert!(msg.contains("steps[1].object: no object named `cup`"), "{msg}");
    let (_, _, msg) = err_at(&d, &seq(&format!("{}{pick}", open.replace("goal = 1.4\n", ""))));
    assert!(msg.contains("steps[0]: `open` steps need `goal`"), "{msg}");
    let (_, _, msg) = err_at(&d, &seq(&format!("object = \"door\"\n{open}{pick}")));
    assert!(msg.contains("names its objects, joints, goals and surfaces per step"), "{msg}");
    let (_, _, msg) = err_at(&d, &GOOD.replace("goal = [1.0, 1.5]", "goal = [1.0, 1.5]\nsteps = []"));
    assert!(msg.contains("only `sequence` tasks have steps"), "{msg}");
}

#[test]
fn one_value_or_many() {
    let d = project();
    let s = parse(
        &d,
        &GOOD.replace("object = [\"door\", \"small\"]", "object = \"door\"").replace("goal = [1.0, 1.5]", "goal = 2"),
    )
    .unwrap();
    assert_eq!(s.tasks.len(), 2);
    assert_eq!(s.tasks[0].goal, 2.0);
    let (_, _, msg) = err_at(&d, &GOOD.replace("goal = [1.0, 1.5]", "goal = []"));
    assert!(msg.contains("empty"), "{msg}");
}
