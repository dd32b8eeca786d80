//! Shared fixtures for the end-to-end tests: a throw-away project with small real files, and
//! test stages (allowed here, in `tests/` only) that stand in for stages still to land.
#![allow(dead_code)]

pub mod independent;

use automoma::engine::cache::{Access, Cache};
use automoma::engine::exec::{self, Report, RunOptions, Silent};
use automoma::engine::stage::InputArtefact;
use automoma::engine::stage::{Job, OutputDir, Registry, Stage, StageError, StageKind};
use automoma::pipeline::Spec;
use automoma::plan;
use automoma::stages;
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub const PIPELINE: &str = r#"
[pipeline]
name = "fixture"
seed = 7
output = "../out"

[robots.bot]
description = "../assets/bot.toml"

[objects.door]
urdf = "../assets/door.urdf"
scale = 1.0

[objects.drawer]
urdf = "../assets/drawer.urdf"

[scenes.k1]
file = "../assets/k1.toml"
[scenes.k2]
file = "../assets/k2.toml"

[[tasks]]
name = "open"
kind = "open"
robot = "bot"
object = ["door", "drawer"]
scene = ["k1", "k2"]
joint = "hinge"
handle = "handle"
goal = [1.0, 1.5]
"#;

// ---------------------------------------------------------------------------------------------
// The summit_franka + Sektion pipelines of the planner, dataset, GPU and stage tests (and the
// planner bench). Paths are relative to a scratch folder three levels inside the repository.

/// `[robots.summit_franka]`, `[objects.sektion]`.
pub const SUMMIT_AND_SEKTION: &str = r#"
[robots.summit_franka]
description = "../../../assets/robots/summit_franka.toml"

[objects.sektion]
urdf = "../../../../shared/assets/objects/sektion_cabinet/sektion_cabinet.urdf"
"#;

/// The independent check (`independent`) of summit_franka opening the Sektion's `joint` by
/// `handle` in [`OPEN_KITCHEN`], from the files on disk.
pub fn sektion_check(joint: &str, handle: &str) -> independent::Check {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let check = independent::Check::new(
        &root.join("assets/robots/summit_franka.toml"),
        &root.join("../shared/assets/objects/sektion_cabinet/sektion_cabinet.urdf"),
        &root.join("assets/scenes/demo_kitchen_open.toml"),
        "sektion",
        joint,
        handle,
    );
    eprintln!("independent check: {} robot link pairs excused (adjacent or touching at home)", check.excused().len());
    check
}

/// `[scenes.k]`: the demo's open kitchen, a scene file.
pub const OPEN_KITCHEN: &str = r#"
[scenes.k]
file = "../../../assets/scenes/demo_kitchen_open.toml"
"#;

/// Opening the Sektion's right door to 1.2 rad in scene `k`.
pub const DOOR_TASK: &str = r#"
[[tasks]]
name = "door"
kind = "open"
robot = "summit_franka"
object = "sektion"
scene = "k"
joint = "door_right_joint"
handle = "door_right_nob_link"
goal = 1.2
"#;

/// Pulling the Sektion's top drawer out 0.3 m in scene `k`.
pub const DRAWER_TASK: &str = r#"
[[tasks]]
name = "drawer"
kind = "open"
robot = "summit_franka"
object = "sektion"
scene = "k"
joint = "drawer_top_joint"
handle = "drawer_handle_top"
goal = 0.3
"#;

/// `[objects.soup_can]` (a generated can) and `[scenes.k]`: the cabinet scene, the can behind the
/// Sektion's right door.
pub const CABINET_WITH_CAN: &str = r#"
[objects.soup_can]
generator = "can"
seed = 1
[scenes.k]
file = "../../../assets/scenes/cabinet_pick.toml"
"#;

/// The two-step sequence `fetch` in scene `k`: open the Sektion's right door to 1.5 rad, then
/// take the can inside to the table top.
pub const FETCH_TASK: &str = r#"
[[tasks]]
name = "fetch"
kind = "sequence"
robot = "summit_franka"
scene = "k"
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
"#;

/// A pipeline named `name` with `seed`, exported to `out/`, made of `parts` (tables above and the
/// test's own) in order.
pub fn pipeline(name: &str, seed: u64, parts: &[&str]) -> String {
    let mut s = format!("[pipeline]\nname = \"{name}\"\nseed = {seed}\noutput = \"out\"\n");
    for p in parts {
        s.push_str(p);
    }
    s
}

pub struct Project {
    pub dir: tempfile::TempDir,
}

/// A revolute joint `name` from `parent` to `child`, 0 to 2 rad about z.
fn hinge(name: &str, parent: &str, child: &str) -> String {
    format!(
        "<joint name=\"{name}\" type=\"revolute\"><parent link=\"{parent}\"/><child link=\"{child}\"/><axis xyz=\"0 0 1\"/><limit lower=\"0\" upper=\"2\" effort=\"1\" velocity=\"1\"/></joint>"
    )
}

impl Project {
    pub fn new() -> Project {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path();
        for d in ["pipelines", "assets/meshes"] {
            std::fs::create_dir_all(p.join(d)).unwrap();
        }
        // Small real files: every asset passes the pipeline's preflight (a robot with one joint,
        // objects with a `hinge` joint and a `handle` link, scenes that place nothing), and the
        // robot's mesh is an empty STL the real `spheres` stage refuses.
        std::fs::write(
            p.join("assets/bot.toml"),
            "format = 1\nname = \"bot\"\nurdf = \"bot.urdf\"\n\n[planning]\njoints = [\"arm\"]\ntcp_link = \"tip\"\nbase_velocity = [0.5, 0.5, 0.5]\nbase_acceleration = [1.0, 1.0, 1.0]\n",
        )
        .unwrap();
        std::fs::write(
            p.join("assets/bot.urdf"),
            format!("<robot name=\"bot\"><link name=\"base\"><visual><geometry><mesh filename=\"meshes/base.stl\"/></geometry></visual></link><link name=\"tip\"/>{}</robot>\n", hinge("arm", "base", "tip")),
        )
        .unwrap();
        std::fs::write(p.join("assets/meshes/base.stl"), "solid base\nendsolid base\n").unwrap();
        std::fs::write(
            p.join("assets/door.urdf"),
            format!(
                "<robot name=\"door\">\n<!-- a door -->\n<link name=\"frame\"/>\n<link name=\"handle\"/>\n{}\n</robot>\n",
                hinge("hinge", "frame", "handle")
            ),
        )
        .unwrap();
        std::fs::write(
            p.join("assets/drawer.urdf"),
            format!(
                "<robot name=\"drawer\"><link name=\"frame\"/><link name=\"handle\"/>{}</robot>\n",
                hinge("hinge", "frame", "handle")
            ),
        )
        .unwrap();
        std::fs::write(p.join("assets/k1.toml"), "format = 1\nname = \"k1\"\n").unwrap();
        std::fs::write(p.join("assets/k2.toml"), "format = 1\nname = \"k2\"\n").unwrap();
        let proj = Project { dir };
        proj.write_pipeline(PIPELINE);
        proj
    }

    pub fn root(&self) -> &Path {
        self.dir.path()
    }

    pub fn pipeline(&self) -> PathBuf {
        self.root().join("pipelines/p.toml")
    }

    pub fn cache(&self) -> PathBuf {
        self.root().join("cache")
    }

    pub fn output(&self) -> PathBuf {
        self.root().join("out")
    }

    pub fn write_pipeline(&self, text: &str) {
        std::fs::write(self.pipeline(), text).unwrap();
    }

    pub fn edit(&self, rel: &str, from: &str, to: &str) {
        let p = self.root().join(rel);
        let s = std::fs::read_to_string(&p).unwrap();
        assert!(s.contains(from), "{rel} lacks {from:?}");
        std::fs::write(&p, s.replacen(from, to, 1)).unwrap();
    }
}

/// A stand-in stage: writes a JSON summary of its parameters and its inputs' *normalised*
/// contents (XML comments dropped), so a comment edit upstream yields identical bytes (cutoff).
/// A `scale` of 0.123 makes it fail, one of 0.321 panic (an index out of bounds);
/// `AUTOMOMA_TEST_SLEEP_MS` slows it down.
pub struct Echo(pub StageKind);

fn normalise(bytes: &[u8]) -> String {
    let s = String::from_utf8_lossy(bytes);
    let mut out = String::new();
    let mut rest = &s[..];
    while let Some(a) = rest.find("<!--") {
        out.push_str(&rest[..a]);
        match rest[a..].find("-->") {
            Some(b) => rest = &rest[a + b + 3..],
            None => rest = "",
        }
    }
    out.push_str(rest);
    out.lines().filter(|l| !l.trim().is_empty()).collect::<Vec<_>>().join("\n")
}

impl Stage for Echo {
    fn kind(&self) -> StageKind {
        self.0
    }
    fn version(&self) -> u32 {
        1
    }
    fn device_bound(&self) -> bool {
        self.0 == stages::trajectories::KIND
    }
    fn run(&self, job: &Job<'_>, out: &OutputDir) -> Result<(), StageError> {
        if let Some(ms) = std::env::var("AUTOMOMA_TEST_SLEEP_MS").ok().and_then(|v| v.parse().ok()) {
            std::thread::sleep(std::time::Duration::from_millis(ms));
        }
        if job.params.get("scale").and_then(|s| s.as_f64()) == Some(0.123) {
            return Err(StageError::Failed("planted failure for scale 0.123".into()));
        }
        if job.params.get("scale").and_then(|s| s.as_f64()) == Some(0.321) {
            let none: Vec<u8> = job.id.bytes().filter(|_| false).collect();
            let _ = none[job.id.len()];
        }
        let mut inputs = Vec::new();
        for i in job.inputs {
            let mut files = Vec::new();
            for (name, _) in &i.files {
                files.push(serde_json::json!({ "name": name, "text": normalise(&i.read(name)?) }));
            }
            inputs.push(serde_json::json!({ "role": i.role, "label": i.label, "files": files }));
        }
        let doc = serde_json::json!({ "stage": self.0.name(), "id": job.id, "params": job.params, "inputs": inputs });
        let name = if self.0 == stages::dataset::KIND { "dataset.json" } else { "out.json" };
        out.write(name, serde_json::to_string_pretty(&doc).unwrap().as_bytes())?;
        if self.0 == stages::dataset::KIND {
            out.write("episodes/count.txt", format!("{}", job.inputs.len()).as_bytes())?;
        }
        Ok(())
    }
}

pub fn registry() -> Registry {
    let mut r = Registry::empty();
    for k in stages::registry().kinds() {
        r.insert(Arc::new(Echo(k)));
    }
    r
}

/// One in-process run of the project's pipeline.
pub fn run_in(pipeline: &Path, cache_dir: &Path, jobs: usize) -> Report {
    let spec = Spec::load(pipeline).unwrap();
    let graph = plan::expand(&spec).unwrap();
    let cache = Cache::open(cache_dir, Access::Build).unwrap();
    exec::run(&graph, &registry(), &cache, &RunOptions { jobs, export_to: Some(&spec.output) }, &Silent).unwrap()
}

/// The path of the action entry of `key` (hex) in cache folder `cache`.
pub fn entry_path(cache: &Path, key: &str) -> PathBuf {
    cache.join("ac").join(&key[..2]).join(format!("{key}.json"))
}

/// `(name, blob path)` of every output of the artefact with `key`, read from its action entry.
pub fn blobs(cache: &Path, key: &str) -> Vec<(String, PathBuf)> {
    let entry: serde_json::Value = serde_json::from_slice(&std::fs::read(entry_path(cache, key)).unwrap()).unwrap();
    entry["outputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| {
            let d = o["digest"].as_str().unwrap();
            (o["name"].as_str().unwrap().to_string(), cache.join("cas").join(&d[..2]).join(d))
        })
        .collect()
}

/// Every file under `dir`, relative name -> bytes.
pub fn tree(dir: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    let mut out = std::collections::BTreeMap::new();
    fn walk(root: &Path, d: &Path, out: &mut std::collections::BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.insert(p.strip_prefix(root).unwrap().display().to_string(), std::fs::read(&p).unwrap());
            }
        }
    }
    if dir.exists() {
        walk(dir, dir, &mut out);
    }
    out
}

/// A fresh scratch folder under `target/automoma-tests/` (inside the project, so pipelines in it
/// may reference the project's assets and the shared folder by relative paths).
/// Column `name` of batch `b` as array type `T` (a test failure naming it when it is missing or
/// of another type).
pub fn column<'a, T: 'static>(b: &'a arrow_array::RecordBatch, name: &str) -> &'a T {
    b.column_by_name(name)
        .unwrap_or_else(|| panic!("column {name}"))
        .as_any()
        .downcast_ref::<T>()
        .unwrap_or_else(|| panic!("type of {name}"))
}

pub fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("target/automoma-tests")
        .join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// An artefact's files (name to path, as read out of a cache) as a stage input of role `role`.
pub fn input_of(role: &str, id: &str, files: &std::collections::BTreeMap<String, PathBuf>) -> InputArtefact {
    InputArtefact {
        role: role.into(),
        label: id.into(),
        stage: stages::registry().kind(id.split('/').next().unwrap()),
        digest: automoma::engine::key::Digest::of(id.as_bytes()),
        files: files.iter().map(|(n, p)| (n.clone(), p.clone())).collect(),
    }
}

/// A pipeline built in-process with the real stages, and a way to open its artefacts.
pub struct Built {
    pub cache: Cache,
    pub report: Report,
    views: std::cell::RefCell<Vec<automoma::engine::cache::Scratch>>,
}

impl Built {
    /// Expands and builds pipeline `file` into the cache at `cache` with 2 jobs.
    pub fn run(file: &Path, cache: &Path) -> Built {
        Built::run_with(file, cache, &stages::registry())
    }

    /// [`Built::run`] with the stages of `registry`.
    pub fn run_with(file: &Path, cache: &Path, registry: &Registry) -> Built {
        let spec = Spec::load(file).unwrap();
        let graph = plan::expand(&spec).unwrap();
        let cache = Cache::open(cache, Access::Build).unwrap();
        let report = exec::run(&graph, registry, &cache, &RunOptions { jobs: 2, export_to: None }, &Silent).unwrap();
        Built { cache, report, views: Default::default() }
    }

    /// Artefact `id` as a stage would see it as an input of role `role` (valid while `self`
    /// lives).
    pub fn input(&self, role: &str, id: &str) -> InputArtefact {
        let key = self.report.by_id(id).and_then(|a| a.key).unwrap_or_else(|| panic!("{id} not built"));
        let entry = self.cache.entry(&key).unwrap().unwrap();
        let (scratch, files) = self.cache.view(&entry, id).unwrap();
        self.views.borrow_mut().push(scratch);
        let stage = stages::registry().kind(id.split('/').next().unwrap());
        InputArtefact { role: role.into(), label: id.into(), stage, digest: entry.output_digest, files }
    }

    /// The folder holding artefact `id`'s files (valid while `self` lives).
    pub fn dir(&self, id: &str) -> PathBuf {
        let key = self.report.by_id(id).and_then(|a| a.key).unwrap_or_else(|| panic!("{id} not built"));
        let (scratch, f) = self.cache.view(&self.cache.entry(&key).unwrap().unwrap(), id).unwrap();
        let first = &f.iter().find(|(n, _)| !n.contains('/')).unwrap_or(&f[0]);
        // Files sit at their names under the view's root.
        let root = first.1.ancestors().nth(first.0.matches('/').count() + 1).unwrap().to_path_buf();
        self.views.borrow_mut().push(scratch);
        root
    }
}

/// The automoma binary run in `dir` with `args`, its exit status and output collected.
pub fn automoma_in(dir: &Path, args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_automoma")).args(args).current_dir(dir).output().unwrap()
}

/// Whether the optional external checker `name` (`pinocchio`, `python` for the dataset readers,
/// `gpu` for a wgpu adapter) can run. A missing one fails the test that needs it, saying what to
/// install, unless `AUTOMOMA_SKIP` names it (`AUTOMOMA_SKIP=pinocchio,python`, or `all`): a
/// skip is always asked for, never silent.
pub fn external(name: &str, available: bool, install: &str) -> bool {
    if available {
        return true;
    }
    let skip = std::env::var("AUTOMOMA_SKIP").unwrap_or_default();
    let asked = skip.split(',').map(str::trim).any(|s| s == name || s == "all");
    assert!(asked, "the {name} checker is missing: {install}; or set AUTOMOMA_SKIP={name} to skip it");
    eprintln!("skipped the {name} checks (AUTOMOMA_SKIP={skip})");
    false
}

/// Whether python3 can import `modules` (a comma-separated list).
pub fn python_has(modules: &str) -> bool {
    std::process::Command::new("python3")
        .args(["-c", &format!("import {modules}")])
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

/// pinocchio, for the kinematics parity checks.
pub fn pinocchio_available() -> bool {
    external("pinocchio", python_has("pinocchio"), "python3 -m pip install pin")
}

/// A wgpu adapter (Mesa's software ones where there is no GPU), with its name and backend
/// printed; None only when `AUTOMOMA_SKIP` names `gpu`.
pub fn gpu() -> Option<automoma::planning::gpu::Gpu> {
    match automoma::planning::gpu::Gpu::new(true) {
        Ok(g) => {
            eprintln!("adapter: {} (software: {})", g.adapter, g.software);
            Some(g)
        }
        Err(e) => {
            external("gpu", false, &format!("{e}"));
            None
        }
    }
}

/// DuckDB, polars, pyarrow, pandas, HF datasets and mcap on a dataset folder (an external
/// checker: see [`external`]).
pub fn python_checks(rel: &Path) {
    let mods = "duckdb, polars, pyarrow, pandas, mcap, datasets, google.protobuf, PIL, foxglove_schemas_protobuf";
    let install =
        "python3 -m pip install pyarrow duckdb polars pandas mcap protobuf datasets pillow foxglove-schemas-protobuf";
    if !external("python", python_has(mods), install) {
        return;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/dataset_check.py");
    let hf = rel.parent().unwrap().join("hf-cache");
    let o = std::process::Command::new("python3")
        .arg(script)
        .arg(rel)
        .env("HF_HOME", &hf)
        .env("HF_DATASETS_CACHE", &hf)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
}
