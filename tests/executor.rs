//! End-to-end checks of the build graph: incremental rebuilds, early cutoff, failure isolation,
//! kill-and-resume and concurrent runs on one cache, with stand-in stages from `common`.

mod common;

use automoma::engine::cache::{self, Access, Cache};
use automoma::engine::exec::{self, Plan, Status};
use automoma::engine::graph::Node;
use automoma::pipeline::Spec;
use automoma::plan;
use common::*;
use std::collections::BTreeSet;
use std::process::Command;
use std::time::{Duration, Instant};

fn ids_with(report: &exec::Report, status: Status) -> BTreeSet<String> {
    report.artefacts.iter().filter(|a| a.status == status).map(|a| a.id.clone()).collect()
}

fn descendants_of(pipeline: &std::path::Path, id: &str) -> BTreeSet<String> {
    let spec = Spec::load(pipeline).unwrap();
    let g = plan::expand(&spec).unwrap();
    let mut out = BTreeSet::new();
    let mut stack = vec![g.find(id).unwrap()];
    while let Some(n) = stack.pop() {
        if let Node::Artefact(a) = g.node(n)
            && out.insert(a.id.clone())
        {
            stack.extend(g.consumers(n));
        }
    }
    out
}

#[test]
fn a_noop_run_builds_nothing() {
    let p = Project::new();
    let first = run_in(&p.pipeline(), &p.cache(), 2);
    assert_eq!(first.summary.failed, 0, "{:#?}", first.artefacts);
    assert_eq!(first.summary.built, first.artefacts.len());
    assert!(first.artefacts.len() > 20);
    let second = run_in(&p.pipeline(), &p.cache(), 2);
    assert_eq!(second.summary.built, 0);
    assert_eq!(second.summary.cached, first.artefacts.len());
    assert!(p.output().join("dataset.json").exists());
    assert!(p.output().join("episodes/count.txt").exists());
}

#[test]
fn changing_one_objects_parameter_rebuilds_exactly_its_descendants() {
    let p = Project::new();
    run_in(&p.pipeline(), &p.cache(), 2);
    p.write_pipeline(&PIPELINE.replace("scale = 1.0", "scale = 0.8"));
    let expected = descendants_of(&p.pipeline(), "scale_object/door");
    assert!(expected.contains("dataset") && expected.contains("akr/bot/door/handle"));
    assert!(!expected.iter().any(|id| id.contains("drawer") && !id.starts_with("dataset")));

    let spec = Spec::load(&p.pipeline()).unwrap();
    let graph = plan::expand(&spec).unwrap();
    let cache = Cache::open(&p.cache(), Access::ReadOnly).unwrap();
    let lines = exec::status(&graph, &registry(), &cache);
    let door = lines.iter().find(|l| l.id == "scale_object/door").unwrap();
    assert_eq!(door.plan, Plan::Stale { reasons: vec!["params.scale changed 1.0 -> 0.8".into()] });
    let akr = lines.iter().find(|l| l.id == "akr/bot/door/handle").unwrap();
    assert_eq!(akr.plan, Plan::Pending { reasons: vec!["input scale_object/door will be rebuilt".into()] });
    drop(cache);

    let r = run_in(&p.pipeline(), &p.cache(), 2);
    assert_eq!(ids_with(&r, Status::Built), expected);
    assert_eq!(r.summary.failed, 0);
    assert_eq!(r.summary.built + r.summary.cached + r.summary.cutoff, r.artefacts.len());
    let rebuilt = r.by_id("scale_object/door").unwrap();
    assert_eq!(rebuilt.reason.as_deref(), Some("params.scale changed 1.0 -> 0.8"));
}

#[test]
fn an_edit_that_leaves_the_output_unchanged_stops_propagation() {
    let p = Project::new();
    run_in(&p.pipeline(), &p.cache(), 2);
    p.edit("assets/door.urdf", "<!-- a door -->", "<!-- a door, repainted -->");
    let r = run_in(&p.pipeline(), &p.cache(), 2);
    assert_eq!(ids_with(&r, Status::Built), BTreeSet::from(["scale_object/door".to_string()]));
    let cut = ids_with(&r, Status::Cutoff);
    assert!(cut.contains("akr/bot/door/handle"), "{cut:?}");
    // The dataset ships the scaled object, so it consumes it directly and is cut off too.
    assert!(cut.iter().all(|id| id.contains("door") || id == "dataset"), "{cut:?}");
    assert_eq!(r.by_id("scale_object/door").unwrap().reason.as_deref(), Some("input assets/door.urdf changed"));
}

#[test]
fn source_files_referenced_by_urdfs_are_tracked() {
    let p = Project::new();
    run_in(&p.pipeline(), &p.cache(), 2);
    p.edit("assets/meshes/base.stl", "solid base", "solid base2");
    let r = run_in(&p.pipeline(), &p.cache(), 2);
    let built = ids_with(&r, Status::Built);
    assert!(built.contains("spheres/robot/bot"), "{built:?}");
    assert!(!built.contains("scale_object/door"));
    assert_eq!(r.by_id("spheres/robot/bot").unwrap().reason.as_deref(), Some("input assets/meshes/base.stl changed"));
}

#[test]
fn a_failure_fails_its_descendants_only_and_keeps_the_rest() {
    let p = Project::new();
    p.write_pipeline(&PIPELINE.replace("scale = 1.0", "scale = 0.123"));
    let r = run_in(&p.pipeline(), &p.cache(), 2);
    let failed = ids_with(&r, Status::Failed);
    assert_eq!(failed, descendants_of(&p.pipeline(), "scale_object/door"));
    let root = r.by_id("scale_object/door").unwrap();
    assert!(root.error.as_deref().unwrap().contains("planted failure"));
    assert_eq!(r.by_id("akr/bot/door/handle").unwrap().error.as_deref(), Some("input `scale_object/door` failed"));
    let built = ids_with(&r, Status::Built);
    assert!(built.contains("trajectories/open/bot/drawer/k1/1.0"));
    // Fixing the input builds only what failed.
    p.write_pipeline(PIPELINE);
    let r2 = run_in(&p.pipeline(), &p.cache(), 2);
    assert_eq!(ids_with(&r2, Status::Built), failed);
}

#[test]
fn a_panic_in_a_stage_fails_its_artefact_and_descendants_and_the_rest_is_built() {
    let p = Project::new();
    p.write_pipeline(&PIPELINE.replace("scale = 1.0", "scale = 0.321"));
    let r = run_in(&p.pipeline(), &p.cache(), 2);
    assert_eq!(ids_with(&r, Status::Failed), descendants_of(&p.pipeline(), "scale_object/door"));
    let e = r.by_id("scale_object/door").unwrap().error.clone().unwrap();
    assert!(e.starts_with("panicked at tests/common/mod.rs:") && e.contains("index out of bounds"), "{e}");
    assert!(ids_with(&r, Status::Built).contains("trajectories/open/bot/drawer/k1/1.0"));
    assert_eq!(r.summary.failed, descendants_of(&p.pipeline(), "scale_object/door").len());
    // Nothing of the panic is left in the cache: the fixed pipeline builds only what failed.
    p.write_pipeline(PIPELINE);
    let r2 = run_in(&p.pipeline(), &p.cache(), 2);
    assert_eq!(r2.summary.failed, 0);
    assert_eq!(ids_with(&r2, Status::Built), descendants_of(&p.pipeline(), "scale_object/door"));
}

#[test]
fn outputs_do_not_depend_on_the_thread_count() {
    let p = Project::new();
    let a = run_in(&p.pipeline(), &p.root().join("cache-a"), 1);
    let out_a = tree(&p.output());
    std::fs::remove_dir_all(p.output()).unwrap();
    let b = run_in(&p.pipeline(), &p.root().join("cache-b"), 4);
    assert_eq!(out_a, tree(&p.output()));
    let keys = |r: &exec::Report| r.artefacts.iter().map(|x| (x.id.clone(), x.key)).collect::<Vec<_>>();
    assert_eq!(keys(&a), keys(&b));
}

#[test]
fn a_deleted_output_is_restored_from_the_cache() {
    let p = Project::new();
    run_in(&p.pipeline(), &p.cache(), 2);
    std::fs::remove_file(p.output().join("dataset.json")).unwrap();
    let r = run_in(&p.pipeline(), &p.cache(), 2);
    assert_eq!(r.summary.built, 0);
    assert!(p.output().join("dataset.json").exists());
}

#[test]
fn gc_keeps_what_the_pipeline_reaches() {
    let p = Project::new();
    run_in(&p.pipeline(), &p.cache(), 2);
    p.write_pipeline(&PIPELINE.replace("scale = 1.0", "scale = 0.5"));
    let r = run_in(&p.pipeline(), &p.cache(), 2);
    let rebuilt = r.summary.built;
    let spec = Spec::load(&p.pipeline()).unwrap();
    let graph = plan::expand(&spec).unwrap();
    let keep: std::collections::HashSet<_> = {
        let c = Cache::open(&p.cache(), Access::ReadOnly).unwrap();
        exec::status(&graph, &registry(), &c).into_iter().filter_map(|l| l.key).collect()
    };
    let s = cache::gc(&p.cache(), Some(&keep), None).unwrap();
    assert_eq!(s.entries_removed, rebuilt, "the superseded versions of the rebuilt artefacts go");
    let again = run_in(&p.pipeline(), &p.cache(), 2);
    assert_eq!(again.summary.built, 0);
}

// --- Processes: kill -9 mid-run, and two runs at once. -------------------------------------

/// Entry point for child processes spawned by the tests below; does nothing when run directly.
#[test]
#[ignore = "child process entry point"]
fn child_run() {
    let (Ok(pipeline), Ok(cache)) = (std::env::var("CHILD_PIPELINE"), std::env::var("CHILD_CACHE")) else { return };
    let r = run_in(std::path::Path::new(&pipeline), std::path::Path::new(&cache), 2);
    assert_eq!(r.summary.failed, 0, "{:#?}", r.artefacts);
}

fn child(p: &Project, cache: &std::path::Path, sleep_ms: u32) -> std::process::Child {
    Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child_run", "--ignored", "--nocapture", "--test-threads=1"])
        .env("CHILD_PIPELINE", p.pipeline())
        .env("CHILD_CACHE", cache)
        .env("AUTOMOMA_TEST_SLEEP_MS", sleep_ms.to_string())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap()
}

fn count_entries(cache: &std::path::Path) -> usize {
    let ac = cache.join("ac");
    let Ok(rd) = std::fs::read_dir(&ac) else { return 0 };
    rd.flatten().map(|d| std::fs::read_dir(d.path()).map(|x| x.count()).unwrap_or(0)).sum()
}

#[test]
fn a_run_killed_mid_stage_resumes_to_the_same_outputs() {
    let p = Project::new();
    let reference = {
        let q = Project::new();
        run_in(&q.pipeline(), &q.cache(), 2);
        tree(&q.output())
    };
    let mut c = child(&p, &p.cache(), 60);
    let t0 = Instant::now();
    while count_entries(&p.cache()) < 5 {
        assert!(t0.elapsed() < Duration::from_secs(60), "the child made no progress");
        assert!(c.try_wait().unwrap().is_none(), "the child finished before it could be killed");
        std::thread::sleep(Duration::from_millis(10));
    }
    c.kill().unwrap(); // SIGKILL
    c.wait().unwrap();
    let done_before = count_entries(&p.cache());
    let r = run_in(&p.pipeline(), &p.cache(), 2);
    assert_eq!(r.summary.failed, 0);
    assert!(r.summary.cached + r.summary.cutoff >= done_before, "kept work: {done_before}, {:?}", r.summary);
    assert!(r.summary.built > 0, "the kill came too late to test anything");
    assert_eq!(tree(&p.output()), reference);
    assert_eq!(run_in(&p.pipeline(), &p.cache(), 2).summary.built, 0);
}

#[test]
fn two_concurrent_runs_on_one_cache_both_succeed() {
    let p = Project::new();
    let mut a = child(&p, &p.cache(), 5);
    let mut b = child(&p, &p.cache(), 5);
    assert!(a.wait().unwrap().success());
    assert!(b.wait().unwrap().success());
    let r = run_in(&p.pipeline(), &p.cache(), 2);
    assert_eq!(r.summary.built, 0, "{:?}", r.summary);
    let q = Project::new();
    run_in(&q.pipeline(), &q.cache(), 1);
    assert_eq!(tree(&p.output()), tree(&q.output()));
}

// --- Device-bound stages run one at a time. ---------------------------------------------------

static RUNNING: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
static PEAK: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// A trajectories stand-in that records how many of its instances run at once.
struct Probe {
    device: bool,
}

impl automoma::engine::stage::Stage for Probe {
    fn kind(&self) -> automoma::engine::stage::StageKind {
        automoma::stages::trajectories::KIND
    }
    fn version(&self) -> u32 {
        if self.device { 1 } else { 2 }
    }
    fn device_bound(&self) -> bool {
        self.device
    }
    fn run(
        &self,
        job: &automoma::engine::stage::Job<'_>,
        out: &automoma::engine::stage::OutputDir,
    ) -> Result<(), automoma::engine::stage::StageError> {
        use std::sync::atomic::Ordering::SeqCst;
        let now = RUNNING.fetch_add(1, SeqCst) + 1;
        PEAK.fetch_max(now, SeqCst);
        std::thread::sleep(Duration::from_millis(30));
        RUNNING.fetch_sub(1, SeqCst);
        out.write("out.json", job.id.as_bytes())
    }
}

#[test]
fn device_bound_stages_run_one_at_a_time() {
    use std::sync::atomic::Ordering::SeqCst;
    let peak_with = |device: bool| {
        let p = Project::new();
        let spec = Spec::load(&p.pipeline()).unwrap();
        let graph = plan::expand(&spec).unwrap();
        let cache = Cache::open(&p.cache(), Access::Build).unwrap();
        let reg = registry().with(std::sync::Arc::new(Probe { device }));
        PEAK.store(0, SeqCst);
        let r = exec::run(&graph, &reg, &cache, &exec::RunOptions { jobs: 4, export_to: None }, &exec::Silent).unwrap();
        assert_eq!(r.summary.failed, 0);
        PEAK.load(SeqCst)
    };
    // Both cases in one test: the statics are shared.
    assert_eq!(peak_with(true), 1);
    assert!(peak_with(false) > 1, "without the flag the 8 trajectory artefacts overlap on 4 threads");
}

/// A stage kind the engine has never heard of: a registry and a graph take it by name, and the
/// executor builds it like any other (the engine lists no kinds; `stages/mod.rs` lists
/// automoma's).
#[test]
fn a_new_stage_kind_needs_nothing_of_the_engine() {
    use automoma::engine::graph::{GraphBuilder, InputRef};
    use automoma::engine::key::Params;
    use automoma::engine::stage::{Job, OutputDir, Stage, StageError, StageKind};
    const COUNT: StageKind = StageKind::new("count_bytes");
    struct CountBytes;
    impl Stage for CountBytes {
        fn kind(&self) -> StageKind {
            COUNT
        }
        fn version(&self) -> u32 {
            1
        }
        fn run(&self, job: &Job<'_>, out: &OutputDir) -> Result<(), StageError> {
            let n: usize = job.inputs.iter().map(|i| i.read(&i.files[0].0).map(|b| b.len())).sum::<Result<_, _>>()?;
            out.write("count.txt", n.to_string().as_bytes())
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("a.txt");
    std::fs::write(&src, "twelve bytes").unwrap();
    let mut b = GraphBuilder::new();
    let input = b.source("a.txt", &src);
    b.artefact(
        "count_bytes/a".into(),
        COUNT,
        Params::new(serde_json::json!({}), None),
        vec![("in", input)],
        false,
        None,
    )
    .unwrap();
    b.artefact(
        "count_bytes/of_a".into(),
        COUNT,
        Params::new(serde_json::json!({}), None),
        vec![("in", InputRef::Artefact("count_bytes/a".into()))],
        false,
        None,
    )
    .unwrap();
    let graph = b.build().unwrap();
    let registry = automoma::stages::registry().with(std::sync::Arc::new(CountBytes));
    assert!(registry.kind("count_bytes").is_some() && registry.kind("akr").is_some());
    let cache = Cache::open(&dir.path().join("cache"), Access::Build).unwrap();
    let rep =
        exec::run(&graph, &registry, &cache, &exec::RunOptions { jobs: 2, export_to: None }, &exec::Silent).unwrap();
    assert_eq!(rep.summary.built, 2, "{:?}", rep.artefacts);
    let key = rep.by_id("count_bytes/of_a").and_then(|a| a.key).unwrap();
    let entry = cache.entry(&key).unwrap().unwrap();
    let (_view, files) = cache.view(&entry, "count_bytes/of_a").unwrap();
    assert_eq!(std::fs::read_to_string(&files[0].1).unwrap(), "2", "the first count's output is one byte long");
}
