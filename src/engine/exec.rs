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

use crate::engine::cache::{ActionEntry, Cache, CacheError};
use crate::engine::graph::{Graph, Node};
use crate::engine::key::{Digest, KeyInput, KeyParts, key_of};
use crate::engine::stage::{InputArtefact, Job, OutputDir, Registry, StageError, StageKind};
use petgraph::graph::NodeIndex;
use serde::Serialize;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::Instant;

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

    let mut artefacts = Vec::with_capacity(graph.artefact_count());
    let mut summary = Summary::default();
    let mut exported = Vec::new();
    let mut tallies = std::collections::BTreeMap::new();
    for &i in graph.topo() {
        let Node::Artefact(a) = graph.node(i) else { continue };
        let mut r = ctx.slots[i.index()].report.get().cloned().expect("every artefact is visited");
        if let Some(section) = registry.get(a.kind).and_then(|s| s.tally())
            && r.status != Status::Failed
            && let Some(key) = ctx.slots[i.index()].key.get()
            && let Ok(Some(e)) = cache.entry(key)
            && let Some(o) = e.outputs.iter().find(|o| o.name == crate::engine::stage::TALLY_FILE)
            && let Ok(bytes) = std::fs::read(cache.blob_path(&o.digest))
            && let Ok(v) = serde_json::from_slice::<serde_json::Value>(&bytes)
        {
            crate::engine::stage::add_counts(tallies.entry(section.to_string()).or_insert(serde_json::Value::Null), &v);
        }
        if a.export
            && matches!(r.status, Status::Built | Status::Cached | Status::Cutoff)
            && let Some(dir) = opts.export_to
        {
            let key = ctx.slots[i.index()].key.get().expect("a finished artefact has a key");
            let done = cache.entry(key).and_then(|e| {
                let e = e.ok_or_else(|| CacheError::Corrupt {
                    path: cache.root().to_path_buf(),
                    message: format!("entry {key} vanished"),
                })?;
                cache.materialise(&e, dir)?;
                crate::engine::cache::prune_export(dir, &a.id, &e)?;
                Ok(e)
            });
            match done {
                Ok(e) => exported.extend(e.outputs.iter().map(|o| dir.join(&o.name).display().to_string())),
                Err(err) => {
                    r.status = Status::Failed;
                    r.error = Some(format!("exporting to {}: {err}", dir.display()));
                }
            }
        }
        match r.status {
            Status::Built => summary.built += 1,
            Status::Cached => summary.cached += 1,
            Status::Cutoff => summary.cutoff += 1,
            Status::Failed => summary.failed += 1,
        }
        artefacts.push(r);
    }
    cache.flush()?;
    Ok(Report { artefacts, summary, exported, tallies })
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
            let report = build_one(ctx, i);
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

fn build_one(ctx: &Ctx<'_>, i: NodeIndex) -> ArtefactReport {
    let Node::Artefact(a) = ctx.graph.node(i) else { unreachable!("artefacts only") };
    let mut report = ArtefactReport {
        stage: a.kind.name(),
        id: a.id.clone(),
        key: None,
        status: Status::Failed,
        seconds: 0.0,
        reason: None,
        error: None,
    };
    if let Some((_, failed)) = a.inputs.iter().find(|(_, n)| ctx.slots[n.index()].failed.get().is_some()) {
        report.error = Some(format!("input `{}` failed", ctx.graph.node(*failed).name()));
        return report;
    }
    let slot = |n: NodeIndex| &ctx.slots[n.index()];
    let key = key_now(ctx, a);
    report.key = Some(key);
    let _ = slot(i).key.set(key);
    let any_input_built = a.inputs.iter().any(|(_, n)| slot(*n).built.get() == Some(&true));
    let cached_status = if any_input_built { Status::Cutoff } else { Status::Cached };
    let parts = || parts_of(ctx.graph, ctx.registry, i, |n| slot(n).digest.get().copied()).expect("inputs are known");
    if let Some(d) = ctx.cache.lookup(&key) {
        return settle_cached(ctx, i, key, d, cached_status);
    }
    // Not cached: build it under the key's lock, unless another process did meanwhile.
    let result = (|| -> Result<Option<ActionEntry>, String> {
        let _lock = ctx.cache.lock_key(&key).map_err(|e| e.to_string())?;
        if ctx.cache.lookup(&key).is_some() {
            return Ok(None);
        }
        let parts = parts();
        let reason = ctx.cache.last_build(&a.id).map(|last| parts.diff(&last.parts)).and_then(|d| d.into_iter().next());
        report.reason = Some(reason.unwrap_or_else(|| "not in cache".into()));
        let (inputs, _views) = gather_inputs(ctx, i).map_err(|e| e.to_string())?;
        let stage = ctx.registry.get(a.kind).expect("checked before the run");
        let scratch = ctx.cache.scratch().map_err(|e| e.to_string())?;
        ctx.observer.started(&a.id, a.kind);
        let _device = stage.device_bound().then(|| ctx.device.lock().unwrap_or_else(|p| p.into_inner()));
        let t0 = Instant::now();
        let params = a.params.to_value();
        let job = Job { id: &a.id, params: &params, inputs: &inputs };
        let out = OutputDir::new(scratch.dir.clone());
        crate::engine::contain::run(|| stage.run(&job, &out))?.map_err(|e: StageError| e.to_string())?;
        let seconds = t0.elapsed().as_secs_f64();
        let entry = ctx.cache.commit(&parts, scratch, seconds).map_err(|e| e.to_string())?;
        ctx.cache.record_build(&a.id, &parts).map_err(|e| e.to_string())?;
        Ok(Some(entry))
    })();
    match result {
        Ok(Some(entry)) => {
            let _ = slot(i).digest.set(entry.output_digest);
            let _ = slot(i).built.set(true);
            report.status = Status::Built;
            report.seconds = entry.seconds;
        }
        Ok(None) => {
            let d = ctx.cache.lookup(&key).expect("found under the lock");
            report = settle_cached(ctx, i, key, d, cached_status);
        }
        Err(e) => {
            report.status = Status::Failed;
            report.error = Some(e);
        }
    }
    report
}

/// The inputs of artefact `i` as the stage sees them. An upstream artefact's files appear under
/// their names in a read-only view (symbolic links to the blobs in a scratch folder), so files
/// that refer to each other by relative path (a URDF and its meshes) resolve. The views live as
/// long as the returned guards.
fn gather_inputs(
    ctx: &Ctx<'_>,
    i: NodeIndex,
) -> Result<(Vec<InputArtefact>, Vec<crate::engine::cache::Scratch>), CacheError> {
    let Node::Artefact(a) = ctx.graph.node(i) else { unreachable!() };
    let mut out = Vec::with_capacity(a.inputs.len());
    let mut views = Vec::new();
    for (role, n) in &a.inputs {
        let slot = &ctx.slots[n.index()];
        let digest = *slot.digest.get().expect("input finished");
        let input = match ctx.graph.node(*n) {
            Node::Source(src) => {
                let name = src.path.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
                InputArtefact {
                    role: role.to_string(),
                    label: src.label.clone(),
                    stage: None,
                    digest,
                    files: vec![(name, src.path.clone())],
                }
            }
            Node::Artefact(up) => {
                let key = slot.key.get().expect("input finished");
                let entry = ctx.cache.entry(key)?.ok_or_else(|| CacheError::Corrupt {
                    path: ctx.cache.root().to_path_buf(),
                    message: format!(
                        "action entry {} of `{}` is missing; run `automoma gc` and retry",
                        key.short(),
                        up.id
                    ),
                })?;
                let (view, files) = ctx.cache.view(&entry, &up.id)?;
                views.push(view);
                InputArtefact { role: role.to_string(), label: up.id.clone(), stage: Some(up.kind), digest, files }
            }
        };
        out.push(input);
    }
    Ok((out, views))
}

/// What a dry run says about one artefact.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum Plan {
    /// In the cache under its current key.
    Cached,
    /// Would be built; every reason, most fundamental first.
    Stale { reasons: Vec<String> },
    /// Depends on an input that would be built; may turn out cached (cutoff).
    Pending { reasons: Vec<String> },
    /// A source it needs cannot be read.
    Broken { reason: String },
}

/// One artefact in a dry run.
#[derive(Clone, Debug, Serialize)]
pub struct PlanLine {
    pub(crate) stage: String,
    pub id: String,
    /// The current key, when every input is known.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub key: Option<Digest>,
    #[serde(flatten)]
    pub plan: Plan,
}

/// A dry run: what would be built and why, without building.
pub fn status(graph: &Graph, registry: &Registry, cache: &Cache) -> Vec<PlanLine> {
    let n = graph.g.node_count();
    let mut digest: Vec<Option<Digest>> = vec![None; n];
    let mut broken: Vec<Option<String>> = vec![None; n];
    // Hash sources in parallel; they are independent and the memo makes repeats cheap.
    {
        use rayon::prelude::*;
        let src: Vec<(NodeIndex, Result<Digest, String>)> = graph
            .g
            .node_indices()
            .collect::<Vec<_>>()
            .into_par_iter()
            .filter_map(|i| match graph.node(i) {
                Node::Source(s) => {
                    Some((i, cache.hash_source(&s.path).map_err(|e| format!("source {}: {e}", s.label))))
                }
                Node::Artefact(_) => None,
            })
            .collect();
        for (i, r) in src {
            match r {
                Ok(d) => digest[i.index()] = Some(d),
                Err(e) => broken[i.index()] = Some(e),
            }
        }
    }
    let mut out = Vec::with_capacity(graph.artefact_count());
    for &i in graph.topo() {
        let Node::Artefact(a) = graph.node(i) else { continue };
        let mut key = None;
        let plan = if let Some((_, b)) = a.inputs.iter().find(|(_, n)| broken[n.index()].is_some()) {
            Plan::Broken { reason: broken[b.index()].clone().unwrap_or_default() }
        } else if let Some(parts) = parts_of(graph, registry, i, |n| digest[n.index()]) {
            key = Some(parts.key());
            match cache.lookup(&parts.key()) {
                Some(d) => {
                    digest[i.index()] = Some(d);
                    Plan::Cached
                }
                None => {
                    let reasons = match cache.last_build(&a.id) {
                        Some(last) => {
                            let d = parts.diff(&last.parts);
                            if d.is_empty() { vec!["not in cache (its output was removed)".into()] } else { d }
                        }
                        None => vec!["not in cache".into()],
                    };
                    Plan::Stale { reasons }
                }
            }
        } else {
            let mut reasons: Vec<String> = a
                .inputs
                .iter()
                .filter(|(_, n)| digest[n.index()].is_none())
                .map(|(_, n)| format!("input {} will be rebuilt", graph.node(*n).name()))
                .collect();
            if let Some(last) = cache.last_build(&a.id)
                && let Some(stage) = registry.get(a.kind)
            {
                let mut now = last.parts.clone();
                now.version = stage.version();
                now.params = a.params.to_value();
                now.backend = stage.backend();
                let mut own = now.diff(&last.parts);
                own.append(&mut reasons);
                reasons = own;
            }
            Plan::Pending { reasons }
        };
        if let Plan::Broken { reason } = &plan {
            broken[i.index()] = Some(reason.clone());
        }
        out.push(PlanLine { stage: a.kind.name().into(), id: a.id.clone(), key, plan });
    }
    out
}
