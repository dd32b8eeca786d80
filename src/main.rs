//! The `automoma` command line: parses arguments, calls the library, maps outcomes to exit codes
//! (0 success, 1 some artefact failed, 2 bad input or usage).

use anyhow::Context as _;
use automoma::engine::cache::{self, Access, Cache};
use automoma::engine::exec::{self, Plan, RunOptions, Status};
use automoma::engine::graph::Graph;
use automoma::engine::progress::Progress;
use automoma::engine::stage::Registry;
use automoma::pipeline::{Spec, project_root_of};
use automoma::plan;
use clap::{Parser, Subcommand, ValueEnum};
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "automoma",
    version,
    about = "Whole-body mobile-manipulation trajectory datasets, built as a content-hashed graph"
)]
struct Cli {
    /// Cache directory (default: `cache/` in the pipeline's project).
    #[arg(long, global = true, env = "AUTOMOMA_CACHE")]
    cache: Option<PathBuf>,
    /// No progress bars or per-artefact lines.
    #[arg(long, short, global = true)]
    quiet: bool,
    /// The planner's backend: cpu, gpu (any wgpu adapter, software ones included) or auto (a
    /// real GPU if present, else the CPU). Default: the pipeline's `[trajopt] backend`, else cpu.
    #[arg(long, global = true, value_enum)]
    backend: Option<BackendArg>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Build every artefact of a pipeline that the cache lacks.
    Run {
        pipeline: PathBuf,
        /// Worker threads (default: all cores).
        #[arg(long, short)]
        jobs: Option<usize>,
        /// Write a JSON report of every artefact to this file.
        #[arg(long)]
        report: Option<PathBuf>,
    },
    /// Planning throughput per scene (the paper's Fig. 4), from a fresh cache.
    Bench {
        /// The benchmark pipeline.
        #[arg(default_value = "pipelines/benchmark.toml")]
        pipeline: PathBuf,
        /// Worker threads (default: all cores).
        #[arg(long, short)]
        jobs: Option<usize>,
        /// Also write the results as JSON to this file.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Build a pipeline and write its dataset as a release: every file with its blake3 digest in
    /// `manifest.json`, beside the pipeline file and every artefact key.
    Release {
        pipeline: PathBuf,
        /// The release folder (must not exist, or be empty).
        #[arg(long)]
        out: PathBuf,
        /// Worker threads (default: all cores).
        #[arg(long, short)]
        jobs: Option<usize>,
    },
    /// Check a release folder against its manifest (exit 1 on any difference).
    Verify { dir: PathBuf },
    /// Summarise a dataset or release folder: episodes, steps, robots, objects, scenes,
    /// validity counts, size on disk.
    Inspect {
        dir: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Re-render a finished dataset (or release) by replaying its trajectories with other
    /// cameras: writes renders beside it, leaving the dataset as it is.
    Render {
        dir: PathBuf,
        /// A TOML file with the `[render]` table's keys (`[[cameras]]`, `stride`, `points`, ...).
        #[arg(long)]
        cameras: PathBuf,
        /// Output folder (default: `<DIR>/renders-<cameras file stem>`); must be new or empty.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Seed of the point clouds' sampling.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// What would be built, and why, without building.
    Status {
        pipeline: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// For each stale artefact (or the one named), every reason it would be rebuilt.
    Explain { pipeline: PathBuf, artefact: Option<String> },
    /// Print the artefact graph.
    Dag {
        pipeline: PathBuf,
        #[arg(long, value_enum, default_value_t = DagFormat::Text)]
        format: DagFormat,
    },
    /// Remove cache entries that no listed pipeline reaches (oldest first down to --max-size).
    Gc {
        /// Pipelines whose current artefacts are kept.
        #[arg(long, num_args = 1..)]
        keep_pipelines: Vec<PathBuf>,
        /// Evict until the blob store is at most this many bytes.
        #[arg(long)]
        max_size: Option<u64>,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum BackendArg {
    Cpu,
    Gpu,
    Auto,
}

#[derive(Clone, Copy, ValueEnum)]
enum DagFormat {
    Dot,
    Text,
}

/// An error caused by the user's input: exit code 2.
#[derive(Debug)]
struct BadInput(String);
impl std::fmt::Display for BadInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for BadInput {}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match dispatch(cli) {
        Ok(code) => code,
        Err(e) => {
            if e.downcast_ref::<BadInput>().is_some() {
                eprintln!("error: {e}");
                ExitCode::from(2)
            } else {
                eprintln!("error: {e:#}");
                ExitCode::from(1)
            }
        }
    }
}

fn load(pipeline: &Path) -> anyhow::Result<(Spec, Graph)> {
    let spec = Spec::load(pipeline).map_err(|e| BadInput(e.to_string()))?;
    let graph = plan::expand(&spec).map_err(|e| BadInput(e.to_string()))?;
    Ok((spec, graph))
}

fn cache_dir(cli_cache: &Option<PathBuf>, spec: Option<&Spec>) -> PathBuf {
    match (cli_cache, spec) {
        (Some(c), _) => c.clone(),
        (None, Some(s)) => s.project_root.join("cache"),
        (None, None) => PathBuf::from("cache"),
    }
}

fn open_cache(dir: &Path, access: Access) -> anyhow::Result<Cache> {
    Cache::open(dir, access).map_err(|e| match e {
        cache::CacheError::Format { .. } => anyhow::Error::new(BadInput(e.to_string())),
        other => anyhow::Error::new(other),
    })
}

/// The stages, with the planner on the backend the command line or the pipeline asks for.
fn registry_for(cli: &Cli, spec: Option<&Spec>) -> anyhow::Result<(Registry, String)> {
    use automoma::pipeline::Backend;
    let chosen = match cli.backend {
        Some(BackendArg::Cpu) => Backend::Cpu,
        Some(BackendArg::Gpu) => Backend::Gpu,
        Some(BackendArg::Auto) => Backend::Auto,
        None => spec.map_or(Backend::Cpu, |s| s.settings.trajopt.backend),
    };
    let gpu = match chosen {
        Backend::Cpu => None,
        Backend::Gpu => {
            Some(automoma::planning::gpu::Gpu::new(true).map_err(|e| BadInput(format!("--backend gpu: {e}")))?)
        }
        Backend::Auto => automoma::planning::gpu::Gpu::new(false).ok(),
    };
    Ok(match gpu {
        None => (Registry::builtin(), "cpu".to_string()),
        Some(g) => {
            let name = format!("gpu: {}", g.adapter);
            if !cli.quiet {
                eprintln!("planner backend {name}");
            }
            let stage = automoma::planning::trajopt::TrajectoriesStage::on(std::sync::Arc::new(g));
            (Registry::builtin().with(std::sync::Arc::new(stage)), name)
        }
    })
}

fn dispatch(cli: Cli) -> anyhow::Result<ExitCode> {
    match &cli.command {
        Command::Run { pipeline, jobs, report } => {
            let (spec, graph) = load(pipeline)?;
            let (registry, _) = registry_for(&cli, Some(&spec))?;
            let cache = open_cache(&cache_dir(&cli.cache, Some(&spec)), Access::Build)?;
            let jobs = jobs.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
            let progress = Progress::new(cli.quiet);
            let rep =
                exec::run(&graph, &registry, &cache, &RunOptions { jobs, export_to: Some(&spec.output) }, &progress)?;
            progress.finish();
            if let Some(path) = report {
                let text = serde_json::to_string_pretty(&rep)?;
                std::fs::write(path, text).with_context(|| format!("writing report {}", path.display()))?;
            }
            for a in rep.artefacts.iter().filter(|a| a.status == Status::Failed) {
                // Lead with root causes; descendants only say which input failed.
                if !a.error.as_deref().unwrap_or("").starts_with("input `") {
                    eprintln!("failed: {}: {}", a.id, a.error.as_deref().unwrap_or("unknown error"));
                }
            }
            let s = &rep.summary;
            if !cli.quiet {
                eprintln!(
                    "{}: {} built, {} cached, {} cutoff, {} failed",
                    spec.name, s.built, s.cached, s.cutoff, s.failed
                );
            }
            Ok(if s.failed > 0 { ExitCode::from(1) } else { ExitCode::SUCCESS })
        }
        Command::Bench { pipeline, jobs, json } => {
            let (spec, _) = load(pipeline)?;
            let (registry, backend) = registry_for(&cli, Some(&spec))?;
            // A fresh cache unless one is named, so nothing is a cache hit.
            let scratch = std::env::temp_dir().join(format!("automoma-bench-{}", std::process::id()));
            let dir = cli.cache.clone().unwrap_or_else(|| scratch.clone());
            let cache = open_cache(&dir, Access::Build)?;
            let jobs = jobs.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
            let result = automoma::bench::run(&spec, &registry, &backend, &cache, jobs);
            drop(cache);
            if cli.cache.is_none() {
                let _ = std::fs::remove_dir_all(&scratch);
            }
            let report = result?;
            print!("{}", automoma::bench::table(&report));
            if let Some(path) = json {
                std::fs::write(path, serde_json::to_string_pretty(&report)?)
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Release { pipeline, out, jobs } => {
            use automoma::outputs::release;
            let (spec, graph) = load(pipeline)?;
            let (registry, _) = registry_for(&cli, Some(&spec))?;
            let cache = open_cache(&cache_dir(&cli.cache, Some(&spec)), Access::Build)?;
            let tmp = release::staging(out).map_err(|e| BadInput(e.to_string()))?;
            let jobs = jobs.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
            let progress = Progress::new(cli.quiet);
            let rep = exec::run(&graph, &registry, &cache, &RunOptions { jobs, export_to: Some(&tmp) }, &progress);
            progress.finish();
            let rep = match rep {
                Ok(r) if r.summary.failed == 0 => r,
                other => {
                    let _ = std::fs::remove_dir_all(&tmp);
                    let r = other?;
                    for a in r.artefacts.iter().filter(|a| a.status == Status::Failed) {
                        eprintln!("failed: {}: {}", a.id, a.error.as_deref().unwrap_or("unknown error"));
                    }
                    eprintln!("{}: no release written ({} artefacts failed)", spec.name, r.summary.failed);
                    return Ok(ExitCode::from(1));
                }
            };
            let keys = rep.artefacts.iter().filter_map(|a| Some((a.id.clone(), a.key?.to_hex()))).collect();
            let m = release::finish(&tmp, out, pipeline, &spec.name, spec.seed, keys)?;
            let bytes: u64 = m.files.iter().map(|f| f.bytes).sum();
            if !cli.quiet {
                eprintln!(
                    "{}: released {} files ({:.1} MB) to {}",
                    spec.name,
                    m.files.len(),
                    bytes as f64 / 1e6,
                    out.display()
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Verify { dir } => {
            let (m, problems) = automoma::outputs::release::verify(dir).map_err(|e| BadInput(e.to_string()))?;
            for p in &problems {
                println!("{}: {p}", dir.display());
            }
            if problems.is_empty() {
                println!(
                    "{}: ok, {} files match the manifest ({}, {})",
                    dir.display(),
                    m.files.len(),
                    m.pipeline,
                    m.tool
                );
                Ok(ExitCode::SUCCESS)
            } else {
                println!("{}: {} problems", dir.display(), problems.len());
                Ok(ExitCode::from(1))
            }
        }
        Command::Inspect { dir, json } => {
            let s = automoma::outputs::release::inspect(dir).map_err(|e| BadInput(e.to_string()))?;
            if *json {
                println!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                print!("{}", automoma::outputs::release::summary_text(&s));
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Render { dir, cameras, out, seed } => {
            let text = std::fs::read_to_string(cameras).map_err(|e| BadInput(format!("{}: {e}", cameras.display())))?;
            let settings: automoma::pipeline::RenderSettings = toml::from_str(&text)
                .map_err(|e| BadInput(format!("{}: {}", cameras.display(), e.to_string().trim())))?;
            if settings.cameras.is_empty() || settings.stride == 0 || settings.points == 0 {
                return Err(BadInput(format!(
                    "{}: expected at least one [[cameras]], stride and points at least 1",
                    cameras.display()
                ))
                .into());
            }
            let stem =
                cameras.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "cameras".into());
            let out = out.clone().unwrap_or_else(|| dir.join(format!("renders-{stem}")));
            automoma::outputs::dataset::read_card(dir).map_err(|e| BadInput(e.to_string()))?;
            let gpu = automoma::planning::gpu::Gpu::new(true)?;
            let files = automoma::outputs::dataset::rerender(dir, &settings, *seed, &out, &gpu)?;
            let rows: u64 = files.iter().map(|f| f.rows).sum();
            if !cli.quiet {
                eprintln!(
                    "{}: {rows} images per camera set rendered on {} into {}",
                    dir.display(),
                    gpu.adapter,
                    out.display()
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Status { pipeline, json } => {
            let (spec, graph) = load(pipeline)?;
            let (registry, _) = registry_for(&cli, Some(&spec))?;
            let cache = open_cache(&cache_dir(&cli.cache, Some(&spec)), Access::ReadOnly)?;
            let lines = exec::status(&graph, &registry, &cache);
            if *json {
                println!("{}", serde_json::to_string_pretty(&lines)?);
            } else {
                let mut out = String::new();
                let (mut cached, mut stale, mut pending, mut broken) = (0, 0, 0, 0);
                for l in &lines {
                    let (word, why) = match &l.plan {
                        Plan::Cached => {
                            cached += 1;
                            ("cached ", String::new())
                        }
                        Plan::Stale { reasons } => {
                            stale += 1;
                            ("build  ", reasons.first().cloned().unwrap_or_default())
                        }
                        Plan::Pending { reasons } => {
                            pending += 1;
                            ("maybe  ", reasons.first().cloned().unwrap_or_default())
                        }
                        Plan::Broken { reason } => {
                            broken += 1;
                            ("broken ", reason.clone())
                        }
                    };
                    out.push_str(word);
                    out.push_str(&l.id);
                    if !why.is_empty() {
                        out.push_str("  (");
                        out.push_str(&why);
                        out.push(')');
                    }
                    out.push('\n');
                }
                print!("{out}");
                println!(
                    "{}: {} artefacts: {cached} cached, {stale} to build, {pending} after their inputs, {broken} broken",
                    spec.name,
                    lines.len()
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Explain { pipeline, artefact } => {
            let (spec, graph) = load(pipeline)?;
            let (registry, _) = registry_for(&cli, Some(&spec))?;
            if let Some(id) = artefact
                && graph.find(id).is_none()
            {
                return Err(BadInput(format!("{}: no artefact `{id}` (see `automoma dag`)", pipeline.display())).into());
            }
            let cache = open_cache(&cache_dir(&cli.cache, Some(&spec)), Access::ReadOnly)?;
            let lines = exec::status(&graph, &registry, &cache);
            let mut any = false;
            for l in lines.iter().filter(|l| artefact.as_ref().is_none_or(|a| a == &l.id)) {
                let reasons = match &l.plan {
                    Plan::Cached => {
                        if artefact.is_some() {
                            println!("{}: up to date", l.id);
                        }
                        continue;
                    }
                    Plan::Stale { reasons } | Plan::Pending { reasons } => reasons.clone(),
                    Plan::Broken { reason } => vec![reason.clone()],
                };
                any = true;
                if artefact.is_some() {
                    println!("{}:", l.id);
                    for r in reasons {
                        println!("  {r}");
                    }
                } else {
                    println!("{}: {}", l.id, reasons.first().cloned().unwrap_or_default());
                }
            }
            if !any && artefact.is_none() {
                println!("{}: everything is up to date", spec.name);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Dag { pipeline, format } => {
            let (_, graph) = load(pipeline)?;
            match format {
                DagFormat::Dot => print!("{}", graph.to_dot()),
                DagFormat::Text => print!("{}", graph.to_text()),
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Gc { keep_pipelines, max_size } => {
            let mut dir = cli.cache.clone();
            let mut keep = HashSet::new();
            for p in keep_pipelines {
                let (spec, graph) = load(p)?;
                let (registry, _) = registry_for(&cli, Some(&spec))?;
                let d = cache_dir(&cli.cache, Some(&spec));
                match &dir {
                    None => dir = Some(d.clone()),
                    Some(prev) if cli.cache.is_none() && prev != &d => {
                        return Err(BadInput(format!(
                            "{} uses the cache {}, another listed pipeline uses {}; pass --cache",
                            p.display(),
                            d.display(),
                            prev.display()
                        ))
                        .into());
                    }
                    _ => {}
                }
                let cache = open_cache(&d, Access::ReadOnly)?;
                keep.extend(
                    exec::status(&graph, &registry, &cache)
                        .into_iter()
                        .filter(|l| l.plan == Plan::Cached)
                        .filter_map(|l| l.key),
                );
            }
            let dir = dir.unwrap_or_else(|| {
                project_root_of(&std::env::current_dir().unwrap_or_default().join("x")).join("cache")
            });
            if keep_pipelines.is_empty() && max_size.is_none() {
                return Err(BadInput(
                    "gc: name --keep-pipelines, --max-size, or both (gc with neither would empty the cache)".into(),
                )
                .into());
            }
            let keep = (!keep_pipelines.is_empty()).then_some(&keep);
            let summary = cache::gc(&dir, keep, *max_size)?;
            println!(
                "{}: removed {} entries and {} blobs ({} bytes); {} bytes kept",
                dir.display(),
                summary.entries_removed,
                summary.blobs_removed,
                summary.bytes_removed,
                summary.bytes_kept
            );
            Ok(ExitCode::SUCCESS)
        }
    }
}
