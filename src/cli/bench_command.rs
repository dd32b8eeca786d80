//! `automoma bench`: loads the pipeline, opens a fresh cache (unless `--cache` names one), runs
//! the per-scene benchmark ([`super::bench`]) or the robot-by-task matrix ([`super::matrix`]),
//! prints its table and writes its JSON.

use super::bench::{self, BenchError};
use super::{BenchBy, matrix};

fn as_json<T: serde::Serialize>(report: &T) -> Result<String, BenchError> {
    serde_json::to_string_pretty(report).map_err(BenchError::Json)
}

/// `automoma bench`: the benchmark of `pipeline` from a fresh cache (unless `--cache` names one).
pub(super) fn command(
    cli: &super::Cli,
    pipeline: &std::path::Path,
    jobs: Option<usize>,
    json: Option<&std::path::Path>,
    by: Option<BenchBy>,
) -> anyhow::Result<std::process::ExitCode> {
    use super::{load, open_cache, registry_for};
    use crate::engine::cache::Access;
    use anyhow::Context as _;
    use std::process::ExitCode;
    let (spec, _) = load(pipeline)?;
    let (registry, backend) = registry_for(cli, Some(&spec))?;
    // A fresh cache unless one is named, so nothing is a cache hit.
    let scratch = std::env::temp_dir().join(format!("automoma-bench-{}", std::process::id()));
    let dir = cli.cache.clone().unwrap_or_else(|| scratch.clone());
    let cache = open_cache(&dir, Access::Build)?;
    let jobs = super::build::threads(jobs);
    let by = by.unwrap_or(if matrix::has_several_robots(&spec) { BenchBy::Cell } else { BenchBy::Scene });
    let result = match by {
        BenchBy::Scene => {
            bench::run(&spec, &registry, &backend, &cache, jobs).and_then(|r| Ok((bench::table(&r), as_json(&r)?)))
        }
        BenchBy::Cell => {
            matrix::run(&spec, &registry, &backend, &cache, jobs).and_then(|r| Ok((matrix::table(&r), as_json(&r)?)))
        }
    };
    drop(cache);
    if cli.cache.is_none() {
        let _ = std::fs::remove_dir_all(&scratch);
    }
    let (text, report) = result?;
    print!("{text}");
    if let Some(path) = json {
        std::fs::write(path, report).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}
