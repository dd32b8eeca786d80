//! `status`, `explain`, `dag`, `gc` and `cache verify`: what the graph and the cache say, without
//! building.

use super::{BadInput, Cli, DagFormat, cache_dir, load, load_shard, open_cache, registry_for};
use crate::engine::cache::{self, Access};
use crate::engine::exec::{self, Plan};
use crate::pipeline::project_root_of;
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

pub(super) fn status(
    cli: &Cli,
    pipeline: &Path,
    json: bool,
    summary: bool,
    shard: Option<crate::plan::Shard>,
) -> anyhow::Result<ExitCode> {
    let (spec, graph) = load_shard(pipeline, shard)?;
    let (registry, _) = registry_for(cli, Some(&spec))?;
    let cache = open_cache(&cache_dir(&cli.cache, Some(&spec)), Access::ReadOnly)?;
    let lines = exec::status(&graph, &registry, &cache);
    let stages = per_stage(&lines);
    if json {
        let v = if summary { serde_json::to_value(&stages)? } else { serde_json::to_value(&lines)? };
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(ExitCode::SUCCESS);
    }
    let mut out = String::new();
    for l in lines.iter().filter(|_| !summary) {
        let (word, why) = match &l.plan {
            Plan::Cached => ("cached ", String::new()),
            Plan::Stale { reasons } => ("build  ", reasons.first().cloned().unwrap_or_default()),
            Plan::Pending { reasons } => ("maybe  ", reasons.first().cloned().unwrap_or_default()),
            Plan::Broken { reason } => ("broken ", reason.clone()),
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
    out.push_str(&format!("{:<16} {:>8} {:>8} {:>8}\n", "stage", "built", "to build", "broken"));
    let mut total = StageCount::default();
    for c in &stages {
        out.push_str(&format!("{:<16} {:>8} {:>8} {:>8}\n", c.stage, c.built, c.to_build, c.broken));
        total.built += c.built;
        total.to_build += c.to_build;
        total.broken += c.broken;
    }
    print!("{out}");
    let of = shard.map(|s| format!(" shard {s}")).unwrap_or_default();
    println!(
        "{}{of}: {} artefacts: {} built (cached), {} to build, {} broken",
        spec.name,
        lines.len(),
        total.built,
        total.to_build,
        total.broken
    );
    Ok(ExitCode::SUCCESS)
}

/// One stage's artefacts in a dry run: in the cache, still to build (stale, or after inputs
/// that are), and broken.
#[derive(Default, serde::Serialize)]
struct StageCount {
    stage: String,
    built: usize,
    to_build: usize,
    broken: usize,
}

/// The dry run's lines counted per stage, in the order stages first appear.
fn per_stage(lines: &[exec::PlanLine]) -> Vec<StageCount> {
    let mut out: Vec<StageCount> = Vec::new();
    for l in lines {
        let k = match out.iter().position(|c| c.stage == l.stage) {
            Some(k) => k,
            None => {
                out.push(StageCount { stage: l.stage.clone(), ..StageCount::default() });
                out.len() - 1
            }
        };
        let c = &mut out[k];
        match l.plan {
            Plan::Cached => c.built += 1,
            Plan::Stale { .. } | Plan::Pending { .. } => c.to_build += 1,
            Plan::Broken { .. } => c.broken += 1,
        }
    }
    out
}

pub(super) fn explain(cli: &Cli, pipeline: &Path, artefact: Option<&str>) -> anyhow::Result<ExitCode> {
    let (spec, graph) = load(pipeline)?;
    let (registry, _) = registry_for(cli, Some(&spec))?;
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

pub(super) fn dag(pipeline: &Path, format: DagFormat) -> anyhow::Result<ExitCode> {
    let (_, graph) = load(pipeline)?;
    match format {
        DagFormat::Dot => print!("{}", graph.to_dot()),
        DagFormat::Text => print!("{}", graph.to_text()),
    }
    Ok(ExitCode::SUCCESS)
}

pub(super) fn gc(cli: &Cli, keep_pipelines: &[PathBuf], max_size: Option<u64>) -> anyhow::Result<ExitCode> {
    let mut dir = cli.cache.clone();
    let mut keep = HashSet::new();
    for p in keep_pipelines {
        let (spec, graph) = load(p)?;
        let (registry, _) = registry_for(cli, Some(&spec))?;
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
    let dir = dir.unwrap_or_else(default_cache);
    if keep_pipelines.is_empty() && max_size.is_none() {
        return Err(BadInput(
            "gc: name --keep-pipelines, --max-size, or both (gc with neither would empty the cache)".into(),
        )
        .into());
    }
    let keep = (!keep_pipelines.is_empty()).then_some(&keep);
    let summary = cache::gc(&dir, keep, max_size)?;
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

/// The cache of the project the current folder is in.
fn default_cache() -> PathBuf {
    project_root_of(&std::env::current_dir().unwrap_or_default().join("x")).join("cache")
}

pub(super) fn verify_cache(cli: &Cli, repair: bool) -> anyhow::Result<ExitCode> {
    let dir = cli.cache.clone().unwrap_or_else(default_cache);
    if !dir.join("FORMAT").is_file() {
        return Err(BadInput(format!("{}: no automoma cache here (pass --cache)", dir.display())).into());
    }
    let rep = cache::verify(&dir, repair)?;
    for line in &rep.damaged {
        eprintln!("damaged: {line}");
    }
    println!(
        "{}: {} entries, {} blobs ({:.1} MB) checked; {} damaged{}",
        dir.display(),
        rep.entries,
        rep.blobs,
        rep.bytes as f64 / 1e6,
        rep.damaged.len(),
        if repair { format!(", {} files removed (the next run rebuilds them)", rep.removed) } else { String::new() }
    );
    Ok(if rep.damaged.is_empty() || repair { ExitCode::SUCCESS } else { ExitCode::from(1) })
}
