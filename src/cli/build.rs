//! `run` and `release`: build what the cache lacks and export the dataset.

use super::{BadInput, Cli, cache_dir, load, load_shard, open_cache, registry_for};
use crate::engine::cache::Access;
use crate::engine::exec::{self, RunOptions, Status};
use crate::engine::progress::Progress;
use crate::outputs::release;
use crate::plan::Shard;
use anyhow::Context as _;
use std::path::Path;
use std::process::ExitCode;

/// Worker threads: `jobs`, else every core.
pub(super) fn threads(jobs: Option<usize>) -> usize {
    jobs.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1))
}

pub(super) fn run(
    cli: &Cli,
    pipeline: &Path,
    jobs: Option<usize>,
    report: Option<&Path>,
    shard: Option<Shard>,
) -> anyhow::Result<ExitCode> {
    let (spec, graph) = load_shard(pipeline, shard)?;
    let (registry, _) = registry_for(cli, Some(&spec))?;
    let cache = open_cache(&cache_dir(&cli.cache, Some(&spec)), Access::Build)?;
    let progress = Progress::new(cli.quiet);
    // A shard builds no dataset, so it exports nothing (and leaves the output folder alone).
    let export_to = if shard.is_none() { Some(spec.output.as_path()) } else { None };
    let rep = exec::run(&graph, &registry, &cache, &RunOptions { jobs: threads(jobs), export_to }, &progress)?;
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
        let of = shard.map(|s| format!(" shard {s}")).unwrap_or_default();
        eprintln!(
            "{}{of}: {} built, {} cached, {} cutoff, {} failed",
            spec.name, s.built, s.cached, s.cutoff, s.failed
        );
    }
    Ok(if s.failed > 0 { ExitCode::from(1) } else { ExitCode::SUCCESS })
}

pub(super) fn release(cli: &Cli, pipeline: &Path, out: &Path, jobs: Option<usize>) -> anyhow::Result<ExitCode> {
    let (spec, graph) = load(pipeline)?;
    let (registry, _) = registry_for(cli, Some(&spec))?;
    let cache = open_cache(&cache_dir(&cli.cache, Some(&spec)), Access::Build)?;
    let tmp = release::staging(out).map_err(|e| BadInput(e.to_string()))?;
    let jobs = threads(jobs);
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
    // The export listing is the run's bookkeeping, not part of the dataset.
    let _ = std::fs::remove_file(tmp.join(crate::engine::cache::EXPORT_LISTING));
    let from_cache = rep
        .export_digests
        .iter()
        .filter_map(|(p, d)| {
            let rel =
                p.strip_prefix(&tmp).ok()?.components().map(|c| c.as_os_str().to_string_lossy()).collect::<Vec<_>>();
            Some((rel.join("/"), d.to_hex()))
        })
        .collect();
    let m = release::finish(&tmp, out, pipeline, (&spec.name, spec.seed), keys, &from_cache)?;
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
