//! Building one artefact: its inputs staged (each upstream entry checked, and rebuilt when the
//! cache finds it damaged), its stage run under the key's lock with panics contained, its output
//! committed.

use super::{ArtefactReport, Ctx, Status, key_now, parts_of, settle_cached};
use crate::engine::cache::{ActionEntry, CacheError, Scratch};
use crate::engine::graph::Node;
use crate::engine::key::Digest;
use crate::engine::stage::{InputArtefact, Job, OutputDir, StageError};
use petgraph::graph::NodeIndex;
use std::time::Instant;

/// Builds artefact `i` unless the cache has it; its inputs are settled.
pub(super) fn build_one(ctx: &Ctx<'_>, i: NodeIndex) -> ArtefactReport {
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
    if let Some(d) = ctx.cache.lookup(&key) {
        return settle_cached(ctx, i, key, d, cached_status);
    }
    // Not cached: build it under the key's lock, unless another process did meanwhile.
    let result = (|| -> Result<Option<ActionEntry>, String> {
        let _lock = ctx.cache.lock_key(&key).map_err(|e| e.to_string())?;
        if ctx.cache.lookup(&key).is_some() {
            return Ok(None);
        }
        let reason =
            ctx.cache.last_build(&a.id).map(|last| parts(ctx, i).diff(&last.parts)).and_then(|d| d.into_iter().next());
        report.reason = Some(reason.unwrap_or_else(|| "not in cache".into()));
        run_stage(ctx, i).map(Some)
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

fn parts(ctx: &Ctx<'_>, i: NodeIndex) -> crate::engine::key::KeyParts {
    parts_of(ctx.graph, ctx.registry, i, |n| ctx.slots[n.index()].digest.get().copied()).expect("inputs are known")
}

/// Runs artefact `i`'s stage on its staged inputs and commits what it wrote. The caller holds
/// the key's lock.
fn run_stage(ctx: &Ctx<'_>, i: NodeIndex) -> Result<ActionEntry, String> {
    let Node::Artefact(a) = ctx.graph.node(i) else { unreachable!("artefacts only") };
    let parts = parts(ctx, i);
    let (inputs, _views) = gather_inputs(ctx, i)?;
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
    Ok(entry)
}

/// The inputs of artefact `i` as the stage sees them. An upstream artefact's files appear under
/// their names in a read-only view (symbolic links to the blobs in a scratch folder), so files
/// that refer to each other by relative path (a URDF and its meshes) resolve. The views live as
/// long as the returned guards.
fn gather_inputs(ctx: &Ctx<'_>, i: NodeIndex) -> Result<(Vec<InputArtefact>, Vec<Scratch>), String> {
    let Node::Artefact(a) = ctx.graph.node(i) else { unreachable!() };
    let mut out = Vec::with_capacity(a.inputs.len());
    let mut views = Vec::new();
    for (role, n) in &a.inputs {
        let digest = *ctx.slots[n.index()].digest.get().expect("input finished");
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
                let (view, files) = sound(ctx, *n, |e| ctx.cache.view(e, &up.id))?;
                views.push(view);
                InputArtefact { role: role.to_string(), label: up.id.clone(), stage: Some(up.kind), digest, files }
            }
        };
        out.push(input);
    }
    Ok((out, views))
}

/// `use_entry` applied to the cached entry of settled artefact `n`. When the cache finds the
/// entry or one of its blobs damaged (missing, unreadable, other bytes than its digest), the
/// entry is evicted and `n` rebuilt first, under its key's lock; the rebuild must give the
/// output digest its consumers were keyed on, else the consumer fails and asks for a new run.
pub(super) fn sound<R>(
    ctx: &Ctx<'_>,
    n: NodeIndex,
    use_entry: impl Fn(&ActionEntry) -> Result<R, CacheError>,
) -> Result<R, String> {
    let Node::Artefact(a) = ctx.graph.node(n) else { unreachable!("artefacts only") };
    let slot = &ctx.slots[n.index()];
    let key = *slot.key.get().expect("a settled artefact has a key");
    let expected = *slot.digest.get().expect("a settled artefact has a digest");
    let attempt = || -> Result<R, CacheError> {
        let entry = checked_entry(ctx, &key, expected)?;
        use_entry(&entry)
    };
    let damage = match attempt() {
        Err(CacheError::Damaged { path, message }) => format!("{}: {message}", path.display()),
        other => return other.map_err(|e| e.to_string()),
    };
    let _lock = ctx.cache.lock_key(&key).map_err(|e| e.to_string())?;
    match attempt() {
        Err(CacheError::Damaged { .. }) => {}
        other => return other.map_err(|e| e.to_string()), // another thread or process repaired it
    }
    ctx.cache.evict(&key).map_err(|e| e.to_string())?;
    let entry =
        run_stage(ctx, n).map_err(|e| format!("rebuilding `{}`, whose cached output was damaged: {e}", a.id))?;
    if entry.output_digest != expected {
        return Err(format!(
            "`{}` was rebuilt because its cached output was damaged ({damage}), and the rebuild differs from \
             what the cache had recorded; run again to rebuild what depends on it",
            a.id
        ));
    }
    ctx.repaired.lock().unwrap_or_else(|p| p.into_inner()).push((n, damage));
    attempt().map_err(|e| e.to_string())
}

/// The entry of `key`, which the index says has output digest `expected`.
fn checked_entry(ctx: &Ctx<'_>, key: &Digest, expected: Digest) -> Result<ActionEntry, CacheError> {
    let entry = ctx.cache.entry(key)?.ok_or_else(|| CacheError::Damaged {
        path: ctx.cache.root().join("ac"),
        message: format!("the action entry of key {} is missing", key.short()),
    })?;
    if entry.output_digest != expected {
        return Err(CacheError::Damaged {
            path: ctx.cache.root().join("index.bin"),
            message: format!("key {} maps to another output than its entry's", key.short()),
        });
    }
    Ok(entry)
}
