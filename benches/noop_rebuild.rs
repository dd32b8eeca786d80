//! No-op rebuild of a generated pipeline of about 10,000 artefacts: load the TOML, expand the
//! graph, hash the sources (memoised), look up every key, export nothing new.
//!
//! Target (issue 2): under 50 ms on the 2-core machine (ninja's no-op on Chromium: 0.89 s).

use automoma::engine::cache::{Access, Cache};
use automoma::engine::exec::{self, RunOptions, Silent};
use automoma::engine::stage::{Job, OutputDir, Registry, Stage, StageError, StageKind};
use automoma::pipeline::Spec;
use automoma::plan;
use criterion::{Criterion, criterion_group, criterion_main};
use std::sync::Arc;

/// A trivial stage: its output is its parameters, so the first build is quick.
struct Params(StageKind);
impl Stage for Params {
    fn kind(&self) -> StageKind {
        self.0
    }
    fn version(&self) -> u32 {
        1
    }
    fn run(&self, job: &Job<'_>, out: &OutputDir) -> Result<(), StageError> {
        out.write("params.json", serde_json::to_string(job.params).unwrap().as_bytes())
    }
}

fn project(scenes: usize, goals: usize) -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    let p = d.path();
    std::fs::create_dir_all(p.join("pipelines")).unwrap();
    std::fs::create_dir_all(p.join("assets")).unwrap();
    // Small real files: the pipeline's asset preflight reads them (a robot with one joint,
    // objects with joint `j` and link `h`, scenes that place nothing).
    let hinge = |parent: &str, child: &str, name: &str| {
        format!(
            "<link name=\"{parent}\"/><link name=\"{child}\"/><joint name=\"{name}\" type=\"revolute\"><parent link=\"{parent}\"/><child link=\"{child}\"/><axis xyz=\"0 0 1\"/><limit lower=\"0\" upper=\"2\" effort=\"1\" velocity=\"1\"/></joint>"
        )
    };
    std::fs::write(
        p.join("assets/bot.toml"),
        "format = 1\nname = \"bot\"\nurdf = \"bot.urdf\"\n[planning]\njoints = [\"arm\"]\ntcp_link = \"tip\"\nbase_velocity = [0.5, 0.5, 0.5]\nbase_acceleration = [1.0, 1.0, 1.0]\n",
    )
    .unwrap();
    std::fs::write(p.join("assets/bot.urdf"), format!("<robot name=\"bot\">{}</robot>\n", hinge("base", "tip", "arm")))
        .unwrap();
    let mut t = String::from(
        "[pipeline]\nname = \"bench\"\nseed = 1\n\n[robots.bot]\ndescription = \"../assets/bot.toml\"\n\n",
    );
    let objects = 5;
    for o in 0..objects {
        std::fs::write(
            p.join(format!("assets/obj{o}.urdf")),
            format!("<robot name=\"o{o}\">{}</robot>\n", hinge("b", "h", "j")),
        )
        .unwrap();
        t += &format!("[objects.obj{o}]\nurdf = \"../assets/obj{o}.urdf\"\n\n");
    }
    for s in 0..scenes {
        std::fs::write(p.join(format!("assets/k{s}.toml")), format!("format = 1\nname = \"k{s}\"\n")).unwrap();
        t += &format!("[scenes.k{s}]\nfile = \"../assets/k{s}.toml\"\n");
    }
    let objs: Vec<String> = (0..objects).map(|o| format!("\"obj{o}\"")).collect();
    let scs: Vec<String> = (0..scenes).map(|s| format!("\"k{s}\"")).collect();
    let gs: Vec<String> = (0..goals).map(|g| format!("{:.2}", 0.5 + g as f64 * 0.1)).collect();
    t += &format!(
        "\n[[tasks]]\nname = \"open\"\nkind = \"open\"\nrobot = \"bot\"\nobject = [{}]\nscene = [{}]\njoint = \"j\"\nhandle = \"h\"\ngoal = [{}]\n",
        objs.join(", "),
        scs.join(", "),
        gs.join(", ")
    );
    std::fs::write(p.join("pipelines/bench.toml"), t).unwrap();
    d
}

fn noop(c: &mut Criterion) {
    let d = project(50, 10);
    let pipeline = d.path().join("pipelines/bench.toml");
    let cache_dir = d.path().join("cache");
    let mut registry = Registry::empty();
    for k in automoma::stages::registry().kinds() {
        registry.insert(Arc::new(Params(k)));
    }
    let jobs = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let build = || {
        let spec = Spec::load(&pipeline).unwrap();
        let graph = plan::expand(&spec).unwrap();
        let cache = Cache::open(&cache_dir, Access::Build).unwrap();
        let r =
            exec::run(&graph, &registry, &cache, &RunOptions { jobs, export_to: Some(&spec.output) }, &Silent).unwrap();
        (graph.artefact_count(), r.summary)
    };
    let (n, first) = build();
    assert_eq!(first.failed, 0);
    eprintln!("generated pipeline: {n} artefacts, first build {first:?}");
    let (_, again) = build();
    assert_eq!(again.built, 0);

    let t0 = std::time::Instant::now();
    let spec = Spec::load(&pipeline).unwrap();
    let t1 = std::time::Instant::now();
    let graph = plan::expand(&spec).unwrap();
    let t2 = std::time::Instant::now();
    eprintln!("one no-op, broken down: load {:?}, expand {:?}", t1 - t0, t2 - t1);
    drop(graph);

    let mut g = c.benchmark_group("noop_rebuild");
    g.sample_size(30);
    g.bench_function(format!("{n}_artefacts"), |b| {
        b.iter(|| {
            let (_, s) = build();
            assert_eq!(s.built, 0);
        })
    });
    g.bench_function(format!("{n}_artefacts_load_and_expand_only"), |b| {
        b.iter(|| {
            let spec = Spec::load(&pipeline).unwrap();
            plan::expand(&spec).unwrap().artefact_count()
        })
    });
    g.finish();
}

criterion_group!(benches, noop);
criterion_main!(benches);
