//! The dry run: what a run would build and why, without building (`status`, `explain`).

use super::parts_of;
use crate::engine::cache::Cache;
use crate::engine::graph::{Graph, Node};
use crate::engine::key::Digest;
use crate::engine::stage::Registry;
use petgraph::graph::NodeIndex;
use serde::Serialize;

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
            match cache.lookup(&parts.key()).map(|d| (d, cache.looks_sound(&parts.key(), d))) {
                Some((d, Ok(()))) => {
                    digest[i.index()] = Some(d);
                    Plan::Cached
                }
                Some((_, Err(why))) => Plan::Stale { reasons: vec![format!("its cached output is damaged: {why}")] },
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
