//! The `automoma` command line: argument parsing (clap), one function per command, and the
//! mapping of outcomes to exit codes (0 success, 1 some artefact failed, 2 bad input or usage).
//! The binary's `main` is [`main`]; this is the only module that uses `anyhow`.

use crate::engine::cache::{self, Access, Cache};
use crate::engine::graph::Graph;
use crate::engine::stage::Registry;
use crate::pipeline::Spec;
use crate::plan;
use crate::stages;
use crate::stages::trajectories::Backend;
use clap::{Parser, Subcommand, ValueEnum};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

mod bench;
mod bench_command;
mod build;
mod data;
mod graph;
mod matrix;
mod runtime;
mod slurm;

#[derive(Parser)]
#[command(
    name = "automoma",
    version,
    about = "Whole-body mobile-manipulation trajectory datasets, built as a content-hashed graph"
)]
pub(crate) struct Cli {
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
        /// Build only shard I of N (1-based): a stable 1/N of the tasks and what they need
        /// upstream, without the dataset; a run without `--shard` then builds the dataset.
        #[arg(long, value_name = "I/N")]
        shard: Option<plan::Shard>,
    },
    /// Planning throughput per scene (the paper's Fig. 4), or the success matrix robot by task,
    /// from a fresh cache.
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
        /// A line per scene, or a cell per robot and task (default: cells when the pipeline has
        /// several robots, else scenes).
        #[arg(long, value_enum)]
        by: Option<BenchBy>,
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
    /// Check a release folder against its manifest, or with `--format lerobot` a LeRobot v3.0
    /// dataset (a folder with `meta/info.json`, or a dataset's `lerobot/<group>/` folders)
    /// against the format's rules (exit 1 on any problem).
    Verify {
        dir: PathBuf,
        /// What to check the folder as.
        #[arg(long, value_enum, default_value_t = VerifyFormat::Release)]
        format: VerifyFormat,
    },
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
    /// What would be built, and why, without building; then built / to build per stage (the
    /// progress of a sharded run, read from the shared cache).
    Status {
        pipeline: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
        /// Only the per-stage counts, not a line per artefact.
        #[arg(long)]
        summary: bool,
        /// Only what shard I of N builds.
        #[arg(long, value_name = "I/N")]
        shard: Option<plan::Shard>,
    },
    /// Write (and with `--submit`, submit) a Slurm job array of `--shards` shards over the
    /// cache, and a collect job after it that builds the dataset.
    Slurm(slurm::SlurmArgs),
    /// For each stale artefact (or the one named), every reason it would be rebuilt.
    Explain { pipeline: PathBuf, artefact: Option<String> },
    /// Print the artefact graph.
    Dag {
        pipeline: PathBuf,
        #[arg(long, value_enum, default_value_t = DagFormat::Text)]
        format: DagFormat,
    },
    /// Check the cache: re-hash every blob and read every entry (exit 1 on damage).
    Cache {
        #[command(subcommand)]
        action: CacheAction,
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

#[derive(Subcommand)]
enum CacheAction {
    /// Re-hash every blob against its name and check every action entry (like `nix-store
    /// --verify --check-contents`); the cache is `--cache`, else `cache/` of the project here.
    Verify {
        /// Remove what is damaged (blobs, and the entries that refer to them) so the next run
        /// rebuilds it, and rewrite the index.
        #[arg(long)]
        repair: bool,
    },
}

/// What `automoma verify` checks a folder as.
#[derive(Clone, Copy, PartialEq, ValueEnum)]
pub(crate) enum VerifyFormat {
    /// A release: every file against `manifest.json`.
    Release,
    /// LeRobot v3.0 or v2.1.
    Lerobot,
    /// robomimic HDF5.
    Hdf5,
    /// DP3's zarr store.
    Zarr,
}

#[derive(Clone, Copy, ValueEnum)]
enum BackendArg {
    Cpu,
    Gpu,
    Auto,
}

/// What `automoma bench` reports a line for.
#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum BenchBy {
    /// Each scene's tasks (the paper's Fig. 4).
    Scene,
    /// Each robot and task name: the success matrix.
    Cell,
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
/// Parses the command line, runs the command, and returns its exit code.
pub fn main() -> ExitCode {
    runtime::ensure_runtime_dir();
    let cli = Cli::parse();
    match dispatch(&cli) {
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

fn dispatch(cli: &Cli) -> anyhow::Result<ExitCode> {
    match &cli.command {
        Command::Run { pipeline, jobs, report, shard } => build::run(cli, pipeline, *jobs, report.as_deref(), *shard),
        Command::Bench { pipeline, jobs, json, by } => {
            bench_command::command(cli, pipeline, *jobs, json.as_deref(), *by)
        }
        Command::Release { pipeline, out, jobs } => build::release(cli, pipeline, out, *jobs),
        Command::Verify { dir, format } => data::verify(dir, *format),
        Command::Inspect { dir, json } => data::inspect(dir, *json),
        Command::Render { dir, cameras, out, seed } => data::render(cli, dir, cameras, out.as_deref(), *seed),
        Command::Status { pipeline, json, summary, shard } => graph::status(cli, pipeline, *json, *summary, *shard),
        Command::Slurm(args) => slurm::command(cli, args),
        Command::Explain { pipeline, artefact } => graph::explain(cli, pipeline, artefact.as_deref()),
        Command::Dag { pipeline, format } => graph::dag(pipeline, *format),
        Command::Gc { keep_pipelines, max_size } => graph::gc(cli, keep_pipelines, *max_size),
        Command::Cache { action: CacheAction::Verify { repair } } => graph::verify_cache(cli, *repair),
    }
}

pub(crate) fn load(pipeline: &Path) -> anyhow::Result<(Spec, Graph)> {
    let spec = Spec::load(pipeline).map_err(|e| BadInput(e.to_string()))?;
    let graph = plan::expand(&spec).map_err(|e| BadInput(e.to_string()))?;
    Ok((spec, graph))
}

/// [`load`], restricted to `shard` when one is given.
pub(crate) fn load_shard(pipeline: &Path, shard: Option<plan::Shard>) -> anyhow::Result<(Spec, Graph)> {
    let (spec, graph) = load(pipeline)?;
    let graph = match shard {
        Some(s) => plan::shard(&spec, &graph, s),
        None => graph,
    };
    Ok((spec, graph))
}

pub(crate) fn cache_dir(cli_cache: &Option<PathBuf>, spec: Option<&Spec>) -> PathBuf {
    match (cli_cache, spec) {
        (Some(c), _) => c.clone(),
        (None, Some(s)) => s.project_root.join("cache"),
        (None, None) => PathBuf::from("cache"),
    }
}

pub(crate) fn open_cache(dir: &Path, access: Access) -> anyhow::Result<Cache> {
    Cache::open(dir, access).map_err(|e| match e {
        cache::CacheError::Format { .. } => anyhow::Error::new(BadInput(e.to_string())),
        other => anyhow::Error::new(other),
    })
}

/// The stages, with the planner on the backend the command line or the pipeline asks for.
pub(crate) fn registry_for(cli: &Cli, spec: Option<&Spec>) -> anyhow::Result<(Registry, String)> {
    let chosen = match cli.backend {
        Some(BackendArg::Cpu) => Backend::Cpu,
        Some(BackendArg::Gpu) => Backend::Gpu,
        Some(BackendArg::Auto) => Backend::Auto,
        None => spec.map_or(Backend::Cpu, |s| s.settings.trajopt.backend),
    };
    let gpu = match chosen {
        Backend::Cpu => None,
        Backend::Gpu => {
            Some(crate::planning::gpu::Gpu::new(true).map_err(|e| BadInput(format!("--backend gpu: {e}")))?)
        }
        Backend::Auto => crate::planning::gpu::Gpu::new(false).ok(),
    };
    Ok(match gpu {
        None => (stages::registry(), "cpu".to_string()),
        Some(g) => {
            let name = format!("gpu: {}", g.adapter);
            if !cli.quiet {
                eprintln!("planner backend {name}");
            }
            (stages::registry().with(stages::trajectories::on(std::sync::Arc::new(g))), name)
        }
    })
}
