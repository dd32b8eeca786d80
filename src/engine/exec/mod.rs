//! The executor: decides what is stale, runs ready artefacts in parallel, and reports.
//!
//! [`run`] walks the graph with a dependency counter per node on a rayon pool of `jobs`
//! threads: a node starts as soon as all of its inputs are known, so independent branches run
//! side by side. For each artefact it computes the key from the stage, version, parameters and
//! the *content digests* of its inputs; a key found in the cache is reused (status `cached`, or
//! `cutoff` when an input was rebuilt this run yet came out byte-identical), otherwise the stage
//! runs under the key's lock and its output is committed. [`status`] is the same walk without
//! running anything, and powers `status` and `explain`.
//!
//! Invariants:
//! - A failing artefact fails its descendants only; everything else still runs and every built
//!   artefact is committed as soon as it finishes, so a killed or failed run keeps its work.
//! - Device-bound stages run one at a time, whatever `jobs` is.
//! - The report lists artefacts in graph order, not completion order, so it is deterministic up
//!   to timings.

use crate::engine::cache::{Cache, CacheError};
use crate::engine::graph::{Graph, Node};
use crate::engine::key::{Digest, KeyInput, KeyParts, key_of};
use crate::engine::stage::{Registry, StageKind};
use petgraph::graph::NodeIndex;
use serde::Serialize;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};

mod build;
mod status;
#[cfg(test)]
mod tests;

pub use status::{Plan, PlanLine, status};

/// What happened to an artefact in a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Built,
    Cached,
    /// Cached although an input was rebuilt in this run: the rebuild stopped here.
    Cutoff,
    Failed,
}

/// One artefact's line in the report.
#[derive(Clone, Debug, Serialize)]
pub struct ArtefactReport {
    pub(crate) stage: &'static str,
    pub id: String,
    /// The key (written as hex); absent when it could not be computed (an input failed).
    pub key: Option<Digest>,
    pub status: Status,
    /// Seconds spent building (0 for cached).
    pub(crate) seconds: f64,
    /// Why it was built.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

#[derive(Clone, Debug, Default, Serialize, PartialEq, Eq)]
pub struct Summary {
    pub built: usize,
    pub cached: usize,
    pub cutoff: usize,
    pub failed: usize,
}

/// The `--report` JSON.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub artefacts: Vec<ArtefactReport>,
    pub summary: Summary,
    /// Files written to the pipeline's output directory.
    pub(crate) exported: Vec<String>,
    /// The digest each exported file has in the cache (what a release records).
    #[serde(skip)]
    pub(crate) export_digests: std::collections::BTreeMap<std::path::PathBuf, Digest>,
    /// Counts that stages tally ([`crate::engine::stage::Stage::tally`]), by section, e.g.
    /// `"trajectories": {"attempted": N, "valid": N, "rejected": {"reason": N}}`.
    #[serde(flatten)]
    pub(crate) tallies: std::collections::BTreeMap<String, serde_json::Value>,
}

impl Report {
    pub fn by_id(&self, id: &str) -> Option<&ArtefactReport> {
        self.artefacts.iter().find(|a| a.id == id)
    }
}

/// Errors that stop a run before it starts.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExecError {
    #[error(transparent)]
    Cache(#[from] CacheError),
    #[error("cannot start {jobs} worker threads: {message}")]
    Pool { jobs: usize, message: String },
    #[error("no implementation registered for stage `{0}`")]
    NoStage(StageKind),
}

/// Progress callbacks; implementations must be cheap and thread-safe.
pub trait Observer: Sync {
    fn begin(&self, _artefacts: usize) {}
    fn started(&self, _id: &str, _stage: StageKind) {}
    fn finished(&self, _report: &ArtefactReport) {}
}

/// An observer that ignores everything.
pub struct Silent;
impl Observer for Silent {}

#[derive(Default)]
struct Slot {
    /// Content digest, once known (source digest or output-manifest digest).
    digest: OnceLock<Digest>,
    key: OnceLock<Digest>,
    built: OnceLock<bool>,
    failed: OnceLock<String>,
    report: OnceLock<ArtefactReport>,
}

/// Options of a run.
pub struct RunOptions<'a> {
    pub jobs: usize,
    /// Where exported artefacts are copied (the pipeline's output directory).
    pub export_to: Option<&'a Path>,
}

struct Ctx<'a> {
    graph: &'a Graph,
    registry: &'a Registry,
    cache: &'a Cache,
    slots: Vec<Slot>,
    pending: Vec<AtomicUsize>,
    device: Mutex<()>,
    observer: &'a dyn Observer,
    /// Artefacts rebuilt because their cached output was damaged, with what was wrong.
    repaired: Mutex<Vec<(NodeIndex, String)>>,
}

/// Builds every artefact of `graph` that is not in the cache.
pub fn run(
    graph: &Graph,
    registry: &Registry,
    cache: &Cache,
    opts: &RunOptions<'_>,
    observer: &dyn Observer,
) -> Result<Report, ExecError> {
    for &i in graph.topo() {
        if let Node::Artefact(a) = graph.node(i)
            && registry.get(a.kind).is_none()
        {
            return Err(ExecError::NoStage(a.kind));
        }
    }
    let n = graph.g.node_count();
    let ctx = Ctx {
        graph,
        registry,
        cache,
        slots: (0..n).map(|_| Slot::default()).collect(),
        pending: graph.g.node_indices().map(|_| AtomicUsize::new(0)).collect(),
        device: Mutex::new(()),
        observer,
        repaired: Mutex::new(Vec::new()),
    };
    observer.begin(graph.artefact_count());
    fast_pass(&ctx);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.jobs.max(1))
        .thread_name(|i| format!("automoma-{i}"))
        .build()
        .map_err(|e| ExecError::Pool { jobs: opts.jobs, message: e.to_string() })?;
    // Whatever the fast pass could not settle runs here, each node as soon as its inputs are done.
    let unsettled =
        |i: NodeIndex| ctx.slots[i.index()].digest.get().is_none() && ctx.slots[i.index()].failed.get().is_none();
    for i in graph.g.node_indices() {
        let waiting = graph.g.neighbors_directed(i, petgraph::Direction::Incoming).filter(|&n| unsettled(n)).count();
        ctx.pending[i.index()].store(waiting, Ordering::Relaxed);
    }
    pool.install(|| {
        rayon::scope(|s| {
            for i in graph.g.node_indices() {
                if unsettled(i) && ctx.pending[i.index()].load(Ordering::Relaxed) == 0 {
                    let c = &ctx;
                    s.spawn(move |s| visit(c, i, s));
                }
            }
        })
    });
    // Tallies and exports read the cache, and rebuild what they find damaged, on the pool.
    let mut report = pool.install(|| collect(&ctx, opts.export_to));
    for (n, damage) in ctx.repaired.into_inner().unwrap_or_else(|p| p.into_inner()) {
        let Node::Artefact(a) = graph.node(n) else { continue };
        if let Some(r) = report.artefacts.iter_mut().find(|r| r.id == a.id && r.status != Status::Failed) {
            r.status = Status::Built;
            r.reason = Some(format!("its cached output was damaged ({damage})"));
        }
    }
    for r in &report.artefacts {
        match r.status {
            Status::Built => report.summary.built += 1,
            Status::Cached => report.summary.cached += 1,
            Status::Cutoff => report.summary.cutoff += 1,
            Status::Failed => report.summary.failed += 1,
        }
    }
    cache.flush()?;
    Ok(report)
}

/// The report of a finished walk: every artefact's line in graph order, the tallies, and the
/// exports written to `export_to`.
fn collect(ctx: &Ctx<'_>, export_to: Option<&Path>) -> Report {
    let (graph, cache) = (ctx.graph, ctx.cache);
    let mut artefacts = Vec::with_capacity(graph.artefact_count());
    let mut exported = Vec::new();
    let mut export_digests = std::collections::BTreeMap::new();
    let mut tallies = std::collections::BTreeMap::new();
    if let Some(dir) = export_to {
        crate::engine::cache::remove_stale_exports(dir);
    }
    for &i in graph.topo() {
        let Node::Artefact(a) = graph.node(i) else { continue };
        let mut r = ctx.slots[i.index()].report.get().cloned().expect("every artefact is visited");
        if let Some(section) = ctx.registry.get(a.kind).and_then(|s| s.tally())
            && r.status != Status::Failed
            && let Ok(Some(bytes)) = build::sound(ctx, i, |e| {
                let tally = e.outputs.iter().find(|o| o.name == crate::engine::stage::TALLY_FILE);
                tally.map(|o| cache.read_blob(o, &a.id)).transpose()
            })
            && let Ok(v) = serde_json::from_slice::<serde_json::Value>(&bytes)
        {
            crate::engine::stage::add_counts(tallies.entry(section.to_string()).or_insert(serde_json::Value::Null), &v);
        }
        if a.export
            && r.status != Status::Failed
            && let Some(dir) = export_to
        {
            let done = build::sound(ctx, i, |e| {
                cache.materialise(e, dir, &a.id)?;
                crate::engine::cache::prune_export(dir, &a.id, e)?;
                Ok(e.outputs.clone())
            });
            match done {
                Ok(outputs) => {
                    for o in outputs {
                        exported.push(dir.join(&o.name).display().to_string());
                        export_digests.insert(dir.join(&o.name), o.digest);
                    }
                }
                Err(err) => {
                    r.status = Status::Failed;
                    r.error = Some(format!("exporting to {}: {err}", dir.display()));
                }
            }
        }
        artefacts.push(r);
    }
    Report { artefacts, summary: Summary::default(), exported, export_digests, tallies }
}

/// Settles artefact `i` as found in the cache under `key` with output digest `d`: its slot,
/// its id's last-build record (written only when it changed), and its report with `status`
/// (cached or cutoff; failed with the error if the record cannot be written).
fn settle_cached(ctx: &Ctx<'_>, i: NodeIndex, key: Digest, d: Digest, status: Status) -> ArtefactReport {
    let Node::Artefact(a) = ctx.graph.node(i) else { unreachable!("artefacts only") };
    let slot = &ctx.slots[i.index()];
    let _ = slot.digest.set(d);
    let _ = slot.built.set(false);
    let mut report = ArtefactReport {
        stage: a.kind.name(),
        id: a.id.clone(),
        key: Some(key),
        status,
        seconds: 0.0,
        reason: None,
        error: None,
    };
    if !ctx.cache.is_recorded(&a.id, &key)
        && let Some(parts) = parts_of(ctx.graph, ctx.registry, i, |n| ctx.slots[n.index()].digest.get().copied())
        && let Err(e) = ctx.cache.record_build(&a.id, &parts)
    {
        report.status = Status::Failed;
        report.error = Some(e.to_string());
    }
    report
}

/// The key of artefact `a`, whose inputs' digests are all known.
fn key_now(ctx: &Ctx<'_>, a: &crate::engine::graph::ArtefactNode) -> Digest {
    let stage = ctx.registry.get(a.kind).expect("checked before the run");
    let backend = stage.backend();
    key_of(
        a.kind.name(),
        stage.version(),
        &a.params,
        a.inputs
            .iter()
            .map(|(_, n)| (ctx.graph.node(*n).name(), ctx.slots[n.index()].digest.get().expect("inputs are known"))),
        backend.as_deref(),
    )
}

/// Settles, without threads or locks, every node whose key is already in the cache: sources are
/// hashed (in parallel), then artefacts are checked in graph order. A no-op run ends here.
fn fast_pass(ctx: &Ctx<'_>) {
    use rayon::prelude::*;
    // Unchanged sources cost one stat each, done in order (parallel stats of one folder contend
    // in the kernel); only files that changed are hashed, in parallel.
    let mut changed: Vec<NodeIndex> = Vec::new();
    for i in ctx.graph.g.node_indices() {
        if let Node::Source(src) = ctx.graph.node(i) {
            match ctx.cache.memoised_source(&src.path) {
                Ok(Some(d)) => {
                    let _ = ctx.slots[i.index()].digest.set(d);
                }
                _ => changed.push(i),
            }
        }
    }
    changed.par_iter().for_each(|&i| {
        if let Node::Source(src) = ctx.graph.node(i) {
            match ctx.cache.hash_source(&src.path) {
                Ok(d) => {
                    let _ = ctx.slots[i.index()].digest.set(d);
                }
                Err(e) => {
                    let _ = ctx.slots[i.index()].failed.set(format!("source {}: {e}", src.label));
                }
            }
        }
    });
    for &i in ctx.graph.topo() {
        let Node::Artefact(a) = ctx.graph.node(i) else { continue };
        let known = a.inputs.iter().all(|(_, n)| ctx.slots[n.index()].digest.get().is_some());
        if !known {
            continue;
        }
        let key = key_now(ctx, a);
        if let Some(d) = ctx.cache.lookup_fast(&key) {
            let slot = &ctx.slots[i.index()];
            let _ = slot.key.set(key);
            let report = settle_cached(ctx, i, key, d, Status::Cached);
            if let Some(e) = &report.error {
                let _ = slot.failed.set(e.clone());
            }
            ctx.observer.finished(&report);
            let _ = slot.report.set(report);
        }
    }
}

fn visit<'s>(ctx: &'s Ctx<'s>, i: NodeIndex, s: &rayon::Scope<'s>) {
    match ctx.graph.node(i) {
        Node::Source(src) => match ctx.cache.hash_source(&src.path) {
            Ok(d) => {
                let _ = ctx.slots[i.index()].digest.set(d);
            }
            Err(e) => {
                let _ = ctx.slots[i.index()].failed.set(format!("source {}: {e}", src.label));
            }
        },
        Node::Artefact(_) => {
            let report = build::build_one(ctx, i);
            if report.status == Status::Failed {
                let _ = ctx.slots[i.index()].failed.set(report.error.clone().unwrap_or_default());
            }
            ctx.observer.finished(&report);
            let _ = ctx.slots[i.index()].report.set(report);
        }
    }
    for c in ctx.graph.consumers(i) {
        if ctx.pending[c.index()].fetch_sub(1, Ordering::AcqRel) == 1 {
            s.spawn(move |s| visit(ctx, c, s));
        }
    }
}

/// Key parts of artefact `i`, given that its inputs' digests are known.
fn parts_of(
    graph: &Graph,
    registry: &Registry,
    i: NodeIndex,
    digest: impl Fn(NodeIndex) -> Option<Digest>,
) -> Option<KeyParts> {
    let Node::Artefact(a) = graph.node(i) else { return None };
    let stage = registry.get(a.kind)?;
    let mut inputs = Vec::with_capacity(a.inputs.len());
    for (_, n) in &a.inputs {
        inputs.push(KeyInput { label: graph.node(*n).name().to_string(), digest: digest(*n)? });
    }
    Some(KeyParts {
        stage: a.kind.name().to_string(),
        version: stage.version(),
        params: a.params.to_value(),
        inputs,
        backend: stage.backend(),
    })
}
