//! Hostile input. `the_mutation_corpus_exits_2_naming_file_and_line` keeps every case of issue 19
//! (values that panicked, aborted, hung or were accepted, bad asset files, path escapes) as a
//! regression test run through the real binary: each exits 2 naming the file and line, within
//! 5 s and 500 MB. `mutated_inputs_load_or_are_refused_never_panic` is a standing fuzzer
//! (proptest): it mutates each file a pipeline reads (the pipeline, scene, robot and grasp TOML,
//! an object URDF and a binary STL mesh) and loads the pipeline, which must either succeed and
//! expand or fail with an error at a place in the pipeline file, never panic.

mod common;

use automoma::pipeline::{PipelineError, Spec};
use automoma::plan;
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const PIPELINE: &str = r#"[pipeline]
name = "fuzz"
seed = 3
output = "out"

[robots.r]
description = "robot.toml"

[objects.cab]
urdf = "sektion/sektion_cabinet.urdf"
scale = 1.0
grasps = "grasps.toml"

[objects.unit]
generator = "drawer_unit"
count = 2
seed = 11

[scenes.k]
file = "scene.toml"

[scenes.kitchen]
generator = "kitchen"
count = 2
seed = 7
confinement = [0.2, 0.7]
objects = { unit = "floor" }

[[tasks]]
name = "drawer"
kind = "open"
robot = "r"
object = "cab"
scene = "k"
joint = "drawer_top_joint"
handle = "drawer_handle_top"
start = 0.0
goal = [0.25, 0.3]

[[tasks]]
name = "unit"
kind = "open"
robot = "r"
object = "unit"
scene = "kitchen"
joint = "drawer_1_joint"
handle = "drawer_1_handle_link"
goal = 0.2

[spheres]
voxel_size_m = 0.02
shrink_m = 0.002
tolerance_m = 0.03
max_per_link = 256
self_collision_samples = 1000

[esdf]
voxel_size_m = 0.02
crop_margin_m = 1.5

[ik]
seeds = 100
clusters = 4
max_iterations = 50
position_tolerance_m = 0.005
rotation_tolerance_rad = 0.05
collision_margin_m = 0.01

[trajopt]
steps = 32
seeds_per_pair = 2
max_pairs = 4
iterations = 50
dt_s = 0.05
collision_margin_m = 0.01
max_tip_translation_m = 0.01
max_tip_rotation_rad = 0.05

[render]
width = 64
height = 48
points = 256
stride = 10

[[render.cameras]]
name = "head"
link = "base"
xyz = [0.0, 0.0, 1.2]
rpy = [0.0, 0.85, 0.0]
fov_y_rad = 1.0

[dataset]
fps = 20.0
file_target_mb = 128
zstd_level = 1
"#;

const SCENE: &str = r#"format = 1
name = "fuzz_kitchen"

[[box]]
name = "floor"
centre = [0.0, 0.0, -0.05]
size = [6.0, 6.0, 0.1]

[[mesh]]
name = "crate"
file = "crate.stl"
xyz = [1.5, 0.0, 0.0]
scale = 1.0

[[object]]
name = "cab"
xyz = [0.0, 2.70, 0.386]
rpy = [0.0, 0.0, -1.5707963267948966]

[[surface]]
name = "counter"
centre = [-1.6, 2.7, 0.9]
size = [1.2, 0.6]
"#;

const GRASPS: &str = r#"format = 1
[[grasp]]
link = "drawer_handle_top"
xyz = [0.2935, 0.0055, 0.0092]
rpy = [-1.5848, -0.0061, 1.5593]
[grasp.states]
drawer_top_joint = [0.0, 0.4]
"#;

/// A project under `target/` with the fixture's files; the robot and the Sektion are copies of
/// the real ones (the robot's URDFs stay in the shared assets).
fn project(name: &str) -> PathBuf {
    let dir = common::scratch(name);
    std::fs::write(dir.join("p.toml"), PIPELINE).unwrap();
    std::fs::write(dir.join("scene.toml"), SCENE).unwrap();
    std::fs::write(dir.join("grasps.toml"), GRASPS).unwrap();
    std::fs::write(dir.join("crate.stl"), cube_stl()).unwrap();
    let robot = std::fs::read_to_string(repo().join("assets/robots/summit_franka.toml")).unwrap();
    std::fs::write(dir.join("robot.toml"), robot.replace("../../../shared/", "../../../../shared/")).unwrap();
    let src = repo().join("../shared/assets/objects/sektion_cabinet");
    copy_dir(&src, &dir.join("sektion"));
    dir
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &to.join(e.file_name()));
        } else {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}

/// A 0.3 m cube as binary STL: 80-byte header, triangle count, 50 bytes per triangle.
fn cube_stl() -> Vec<u8> {
    let v = |i: u32| [(i & 1) as f32 * 0.3, (i >> 1 & 1) as f32 * 0.3, (i >> 2 & 1) as f32 * 0.3];
    let faces: [[u32; 3]; 12] = [
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ];
    let mut out = vec![0u8; 80];
    out.extend_from_slice(&12u32.to_le_bytes());
    for f in faces {
        out.extend_from_slice(&[0u8; 12]);
        for i in f {
            for c in v(i) {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        out.extend_from_slice(&[0u8; 2]);
    }
    out
}

fn edit(dir: &Path, rel: &str, from: &str, to: &str) {
    let p = dir.join(rel);
    let s = std::fs::read_to_string(&p).unwrap();
    assert!(s.contains(from), "{rel} lacks {from:?}");
    std::fs::write(&p, s.replacen(from, to, 1)).unwrap();
}

/// One case of the corpus: what it is, and how it damages a fresh project.
struct Case {
    what: &'static str,
    damage: Box<dyn Fn(&Path)>,
}

fn case(what: &'static str, damage: impl Fn(&Path) + 'static) -> Case {
    Case { what, damage: Box::new(damage) }
}

/// `key = old` to `key = new` in the pipeline.
fn set(what: &'static str, from: &'static str, to: &'static str) -> Case {
    case(what, move |d| edit(d, "p.toml", from, to))
}

fn corpus() -> Vec<Case> {
    let urdf = "sektion/sektion_cabinet.urdf";
    vec![
        // Panics (exit 101) before.
        set("drawer goal 1e308", "goal = [0.25, 0.3]", "goal = [1e308]"),
        set("drawer start 1e308", "start = 0.0", "start = 1e308"),
        set("crop_margin_m 1e308", "crop_margin_m = 1.5", "crop_margin_m = 1e308"),
        set("esdf voxel 1e-300", "voxel_size_m = 0.02\ncrop", "voxel_size_m = 1e-300\ncrop"),
        case("URDF limit lower > upper", move |d| {
            let s = std::fs::read_to_string(d.join(urdf)).unwrap();
            let j = s.find("<joint name=\"drawer_top_joint\"").unwrap();
            let i = j + s[j..].find("<limit").unwrap();
            let end = i + s[i..].find("/>").unwrap();
            let t = format!("{}<limit lower=\"1.6\" upper=\"0\" effort=\"1\" velocity=\"1\"{}", &s[..i], &s[end..]);
            std::fs::write(d.join(urdf), t).unwrap();
        }),
        // Aborts (exit 134) before.
        set("drawer goal 1e6", "goal = [0.25, 0.3]", "goal = [1e6]"),
        set("ik seeds 2^32-1", "seeds = 100", "seeds = 4294967295"),
        set("trajopt steps 2^32-1", "steps = 32", "steps = 4294967295"),
        set("self_collision_samples 2^32-1", "self_collision_samples = 1000", "self_collision_samples = 4294967295"),
        set("crop_margin_m 1e6", "crop_margin_m = 1.5", "crop_margin_m = 1e6"),
        // Over 60 s or 3 GB before.
        set("spheres tolerance 1e-9", "tolerance_m = 0.03", "tolerance_m = 1e-9"),
        set("spheres tolerance 100", "tolerance_m = 0.03", "tolerance_m = 100"),
        set("object scale 100", "scale = 1.0", "scale = 100"),
        set("trajopt steps 1e7", "steps = 32", "steps = 10000000"),
        set("crop_margin_m 7", "crop_margin_m = 1.5", "crop_margin_m = 7"),
        set("family count 100000", "count = 2\nseed = 11", "count = 100000\nseed = 11"),
        case("10,000-link fixed chain", move |d| {
            let mut s = String::from("<robot name=\"chain\">\n<link name=\"l0\"/>\n");
            for i in 1..10_000 {
                s.push_str(&format!(
                    "<link name=\"l{i}\"/><joint name=\"j{i}\" type=\"fixed\"><parent link=\"l{}\"/><child link=\"l{i}\"/></joint>\n",
                    i - 1
                ));
            }
            s.push_str("</robot>\n");
            std::fs::write(d.join(urdf), s).unwrap();
        }),
        // Accepted before.
        set("drawer goal 5 m", "goal = [0.25, 0.3]", "goal = [5.0]"),
        set("collision margin nan", "collision_margin_m = 0.01\n\n[trajopt]", "collision_margin_m = nan\n\n[trajopt]"),
        set("collision margin inf", "collision_margin_m = 0.01\nmax_tip", "collision_margin_m = inf\nmax_tip"),
        case("STL header claiming 4.29e9 triangles", |d| {
            let mut b = cube_stl();
            b[80..84].copy_from_slice(&u32::MAX.to_le_bytes());
            std::fs::write(d.join("crate.stl"), b).unwrap();
        }),
        case("negative URDF box size", move |d| {
            edit(
                d,
                urdf,
                "</robot>",
                "<link name=\"bad\"><collision><geometry><box size=\"0.1 -0.2 0.1\"/></geometry></collision></link><joint name=\"bad_joint\" type=\"fixed\"><parent link=\"sektion\"/><child link=\"bad\"/></joint></robot>",
            )
        }),
        set("handle that is not a link", "handle = \"drawer_handle_top\"", "handle = \"drawer_knob\""),
        set("joint that does not exist", "joint = \"drawer_top_joint\"", "joint = \"drawer_joint\""),
        // Bad asset files: exit 1 before.
        case("missing mesh", move |d| {
            std::fs::remove_file(d.join("sektion/meshes/sektion_convexdecomposition0.obj")).unwrap()
        }),
        case("NaN origin", move |d| {
            let s = std::fs::read_to_string(d.join(urdf)).unwrap();
            let j = s.find("<joint name=\"drawer_top_joint\"").unwrap();
            let i = j + s[j..].find("<origin xyz=\"0.0515").unwrap() + "<origin xyz=\"".len();
            std::fs::write(d.join(urdf), format!("{}NaN{}", &s[..i], &s[i + "0.0515".len()..])).unwrap();
        }),
        case("joint loop", move |d| {
            edit(
                d,
                urdf,
                "</robot>",
                "<joint name=\"loop\" type=\"fixed\"><parent link=\"drawer_top\"/><child link=\"sektion\"/></joint></robot>",
            )
        }),
        case("two roots", move |d| edit(d, urdf, "</robot>", "<link name=\"orphan\"/></robot>")),
        case("a .stl that is no mesh", |d| std::fs::write(d.join("crate.stl"), "this is not a mesh\n").unwrap()),
        case("negative scene box", |d| edit(d, "scene.toml", "size = [6.0, 6.0, 0.1]", "size = [6.0, -6.0, 0.1]")),
        case("robot TOML missing keys", |d| edit(d, "robot.toml", "tcp_link = \"panda_hand_tcp\"\n", "")),
        case("grasp file naming a link the object lacks", |d| {
            edit(d, "grasps.toml", "link = \"drawer_handle_top\"", "link = \"knob\"")
        }),
        case("grasp file putting the gripper into the drawer front", |d| {
            edit(d, "grasps.toml", "xyz = [0.2935, 0.0055, 0.0092]", "xyz = [-0.03, 0.0, 0.0]");
            edit(d, "grasps.toml", "rpy = [-1.5848, -0.0061, 1.5593]", "rpy = [0.0, 1.5708, 0.0]");
        }),
        // Video and the policy formats' settings.
        set("video with an odd width", "width = 64\nheight = 48", "width = 63\nheight = 48\nvideo = true"),
        set("video_qp 2^32-1", "stride = 10\n", "stride = 10\nvideo = true\nvideo_qp = 4294967295\n"),
        set("zarr without a cloud at every frame", "fps = 20.0\n", "fps = 20.0\nformats = [\"zarr\"]\n"),
        // Path escapes.
        case("absolute scene mesh outside the roots", |d| {
            let outside = std::env::temp_dir().join(format!("automoma-outside-{}.stl", std::process::id()));
            std::fs::write(&outside, cube_stl()).unwrap();
            edit(d, "scene.toml", "file = \"crate.stl\"", &format!("file = \"{}\"", outside.display()))
        }),
        case("extension-less escape", |d| {
            edit(d, "scene.toml", "file = \"crate.stl\"", "file = \"../../../../../../../../../../etc/hostname\"")
        }),
        set("pipeline name ..", "name = \"fuzz\"", "name = \"..\""),
        case("output through a symlink", |d| {
            std::os::unix::fs::symlink(std::env::temp_dir(), d.join("link")).unwrap();
            edit(d, "p.toml", "output = \"out\"", "output = \"link/out\"")
        }),
    ]
}

/// Runs the binary; its exit code, stderr, wall time and peak resident memory.
#[allow(clippy::zombie_processes)] // wait4 below reaps the child (and reads its rusage)
fn run_measured(args: &[&str], cwd: &Path) -> (Option<i32>, String, Duration, u64) {
    let t = Instant::now();
    let child = Command::new(env!("CARGO_BIN_EXE_automoma"))
        .args(args)
        .current_dir(cwd)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id() as libc::pid_t;
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.unwrap(), &mut err).unwrap();
    let mut status = 0;
    // SAFETY: rusage is plain data; wait4 fills it for our own child.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let r = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
    assert_eq!(r, pid);
    let code = libc::WIFEXITED(status).then(|| libc::WEXITSTATUS(status));
    (code, err, t.elapsed(), usage.ru_maxrss as u64 * 1024)
}

/// Whether an error line names a file and a line: `FILE.toml:LINE:...` (a place in the
/// pipeline) or `FILE: line LINE: ...` (a place in a file the pipeline references).
fn names_file_and_line(l: &str) -> bool {
    let number = |s: &str| s.split(|c: char| !c.is_ascii_digit()).next().is_some_and(|n| !n.is_empty());
    l.match_indices(".toml:").any(|(i, m)| number(&l[i + m.len()..]))
        || l.match_indices(": line ").any(|(i, m)| number(&l[i + m.len()..]))
}

#[test]
fn the_mutation_corpus_exits_2_naming_file_and_line() {
    let base = project("fuzz-base");
    let (code, err, _, _) = run_measured(&["status", "p.toml", "--cache", "cache"], &base);
    assert_eq!(code, Some(0), "the undamaged project loads: {err}");
    let cases = corpus();
    let mut failures = Vec::new();
    for (i, c) in cases.iter().enumerate() {
        let dir = project(&format!("fuzz-case-{i}"));
        (c.damage)(&dir);
        let (code, err, took, rss) = run_measured(&["status", "p.toml", "--cache", "cache"], &dir);
        let placed = err.lines().any(|l| l.starts_with("error: ") && names_file_and_line(l));
        eprintln!(
            "{} (exit {code:?}, {} ms, {} MB): {}",
            c.what,
            took.as_millis(),
            rss >> 20,
            err.lines().next().unwrap_or("")
        );
        if code != Some(2) || !placed || took > Duration::from_secs(5) || rss > 500 << 20 {
            failures.push(format!("{}: exit {code:?}, {:.2} s, {} MB:\n{err}", c.what, took.as_secs_f64(), rss >> 20));
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
    let _ = std::fs::remove_file(std::env::temp_dir().join(format!("automoma-outside-{}.stl", std::process::id())));
    assert!(failures.is_empty(), "{} of {} cases:\n{}", failures.len(), cases.len(), failures.join("\n"));
    let _ = std::fs::remove_dir_all(&base);
}

/// A change to one file: `kind` picks what and `at`, `pick` where and which value.
#[derive(Clone, Debug)]
struct Mutation {
    kind: u8,
    at: u32,
    pick: u32,
    text: String,
}

/// Values that broke loaders before, and ordinary ones.
const VALUES: &[&str] = &[
    "0",
    "-1",
    "1e308",
    "-1e308",
    "nan",
    "inf",
    "-inf",
    "4294967295",
    "18446744073709551615",
    "1e-300",
    "0.5",
    "1e6",
    "100000",
    "-0.0",
    "1.5",
    "2",
    "\"\"",
    "\"..\"",
    "\"/etc/passwd\"",
    "[]",
    "[1e308, 0, 0]",
    "true",
];

/// Byte ranges of the numbers in `s` (digits, with sign, point and exponent).
fn numbers(s: &str) -> Vec<(usize, usize)> {
    let b = s.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts = b[i].is_ascii_digit() && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_'));
        if starts {
            let mut j = i;
            while j < b.len() && (b[j].is_ascii_digit() || b".eE+-".contains(&b[j])) {
                j += 1;
            }
            let from = if i > 0 && b[i - 1] == b'-' { i - 1 } else { i };
            out.push((from, j));
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

/// Applies `m` to text `s` (a number set to a listed or random value, a line deleted or
/// duplicated, the text truncated, or a few characters inserted).
fn mutate_text(s: &str, m: &Mutation) -> String {
    let lines: Vec<&str> = s.lines().collect();
    let line = m.at as usize % lines.len().max(1);
    match m.kind % 6 {
        0 | 1 => {
            let nums = numbers(s);
            if nums.is_empty() {
                return s.to_string();
            }
            let (a, b) = nums[m.at as usize % nums.len()];
            let v = if m.kind.is_multiple_of(6) {
                VALUES[m.pick as usize % VALUES.len()].to_string()
            } else {
                m.text.clone()
            };
            format!("{}{v}{}", &s[..a], &s[b..])
        }
        2 => lines.iter().enumerate().filter(|(i, _)| *i != line).map(|(_, l)| format!("{l}\n")).collect(),
        3 => lines
            .iter()
            .enumerate()
            .flat_map(|(i, l)| if i == line { vec![*l, *l] } else { vec![*l] })
            .map(|l| format!("{l}\n"))
            .collect(),
        4 => {
            let cut = (m.pick as usize) % (s.len() + 1);
            let cut = (0..=cut).rev().find(|c| s.is_char_boundary(*c)).unwrap_or(0);
            s[..cut].to_string()
        }
        _ => {
            let at = (m.pick as usize) % (s.len() + 1);
            let at = (0..=at).rev().find(|c| s.is_char_boundary(*c)).unwrap_or(0);
            format!("{}{}{}", &s[..at], m.text, &s[at..])
        }
    }
}

/// Applies `m` to binary STL bytes (the header's count set, truncated, a byte flipped).
fn mutate_bytes(b: &[u8], m: &Mutation) -> Vec<u8> {
    let mut out = b.to_vec();
    match m.kind % 3 {
        0 => out[80..84].copy_from_slice(&m.pick.to_le_bytes()),
        1 => out.truncate(m.pick as usize % (b.len() + 1)),
        _ => {
            let i = m.pick as usize % out.len();
            out[i] ^= 1 << (m.at % 8);
        }
    }
    out
}

fn mutation() -> impl Strategy<Value = Mutation> {
    (any::<u8>(), any::<u32>(), any::<u32>(), prop_oneof![
        any::<f64>().prop_map(|x| format!("{x}")),
        any::<i64>().prop_map(|x| format!("{x}")),
        "[ -~]{0,8}",
    ])
        .prop_map(|(kind, at, pick, text)| Mutation { kind, at, pick, text })
}

/// Loads the pipeline; Ok(true) if it loads and expands, Ok(false) if it is refused at a place
/// in the pipeline file, Err on anything else (a panic, an error without a place, too slow).
fn load(pipeline: &Path) -> Result<bool, String> {
    let t = Instant::now();
    let r = std::panic::catch_unwind(|| match Spec::load(pipeline) {
        Ok(spec) => plan::expand(&spec).map(|_| true).or(Ok(false)),
        Err(PipelineError::At { file, line, .. }) if file == pipeline && line >= 1 => Ok(false),
        Err(e) => Err(format!("an error without a place in the pipeline: {e}")),
    });
    let took = t.elapsed();
    if took > Duration::from_secs(5) {
        return Err(format!("took {:.1} s", took.as_secs_f64()));
    }
    r.unwrap_or_else(|p| {
        let message = p.downcast_ref::<String>().cloned().or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()));
        Err(format!("panicked: {}", message.unwrap_or_default()))
    })
}

#[test]
fn mutated_inputs_load_or_are_refused_never_panic() {
    let cases: u32 = std::env::var("AUTOMOMA_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(96);
    let dir = project("fuzz-prop");
    let pipeline = dir.join("p.toml");
    let targets = ["p.toml", "scene.toml", "robot.toml", "grasps.toml", "sektion/sektion_cabinet.urdf", "crate.stl"];
    let originals: Vec<Vec<u8>> = targets.iter().map(|t| std::fs::read(dir.join(t)).unwrap()).collect();
    assert_eq!(load(&pipeline), Ok(true), "the undamaged project loads");
    let outcomes: std::cell::RefCell<BTreeMap<String, [u32; 2]>> = Default::default();
    for (ti, target) in targets.iter().enumerate() {
        let mut runner = TestRunner::new(Config { cases, failure_persistence: None, ..Config::default() });
        let result = runner.run(&mutation(), |m| {
            let original = &originals[ti];
            let bytes = if target.ends_with(".stl") {
                mutate_bytes(original, &m)
            } else {
                mutate_text(std::str::from_utf8(original).unwrap(), &m).into_bytes()
            };
            std::fs::write(dir.join(target), &bytes).unwrap();
            let r = load(&pipeline);
            std::fs::write(dir.join(target), original).unwrap();
            let loaded = r.map_err(TestCaseError::fail)?;
            outcomes.borrow_mut().entry(target.to_string()).or_default()[usize::from(!loaded)] += 1;
            Ok(())
        });
        if let Err(e) = result {
            panic!("{target}: {e}");
        }
    }
    // SAFETY: getrusage fills plain data.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) };
    let rss_mb = usage.ru_maxrss as u64 >> 10;
    eprintln!("fuzz outcomes (loaded = exit 0, refused at a place = exit 2), peak {rss_mb} MB:");
    for (t, [ok, refused]) in outcomes.borrow().iter() {
        eprintln!("  {t}: {} cases: {ok} loaded, {refused} refused", ok + refused);
    }
    assert!(rss_mb < 500, "peak {rss_mb} MB");
    let _ = std::fs::remove_dir_all(&dir);
}
