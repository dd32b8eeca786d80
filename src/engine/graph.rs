//! The artefact DAG: source files and stage instances, joined by declared inputs.
//!
//! Nodes are either [`SourceNode`]s (files on disk, hashed by content) or [`ArtefactNode`]s (one
//! stage instance each). The [`GraphBuilder`] takes inputs *by name* (artefact id or source path)
//! and resolves them in [`GraphBuilder::build`], which is where dangling references and cycles
//! are found and reported with the path of nodes involved.
//!
//! Invariants:
//! - Artefact ids are unique and stable: they are derived from names in the pipeline, never from
//!   positions, so a re-ordered pipeline file keeps its cache.
//! - An artefact's inputs are ordered as declared; the order is part of its key.
//! - A built `Graph` is acyclic; `topo` lists every node after all of its inputs, and its order
//!   depends only on the order nodes were declared in (deterministic).

use crate::engine::key::Params;
use crate::engine::stage::StageKind;
use petgraph::graph::{DiGraph, NodeIndex};
use petgraph::visit::EdgeRef;
use rustc_hash::FxHashMap as HashMap;
use std::fmt::Write as _;
use std::path::PathBuf;

/// Where in the pipeline file a node came from (1-based line and column).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Origin {
    pub line: usize,
    pub column: usize,
}

/// A source file, a leaf of the graph.
#[derive(Clone, Debug)]
pub struct SourceNode {
    /// Human label: the path relative to the project root or the shared assets root.
    pub(crate) label: String,
    /// Absolute, canonical path.
    pub(crate) path: PathBuf,
}

/// One stage instance.
#[derive(Clone, Debug)]
pub struct ArtefactNode {
    /// Stable id, `<stage>/<name...>`.
    pub id: String,
    pub(crate) kind: StageKind,
    /// Canonical parameters (part of the key).
    pub(crate) params: Params,
    /// Ordered inputs: (role, node).
    pub(crate) inputs: Vec<(&'static str, NodeIndex)>,
    /// Whether the executor copies this artefact's files to the pipeline's output directory.
    pub(crate) export: bool,
    pub origin: Option<Origin>,
}

#[derive(Clone, Debug)]
pub enum Node {
    Source(SourceNode),
    Artefact(ArtefactNode),
}

impl Node {
    /// The id of an artefact or the label of a source.
    pub(crate) fn name(&self) -> &str {
        match self {
            Node::Source(s) => &s.label,
            Node::Artefact(a) => &a.id,
        }
    }
}

/// A reference to an input, resolved when the graph is built.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum InputRef {
    /// An artefact by id.
    Artefact(String),
    /// A source file registered with [`GraphBuilder::source`].
    Source(SourceId),
}

/// A registered source file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SourceId(usize);

/// Why a graph could not be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GraphError {
    #[error("{path}: no artefact `{missing}` (needed by input `{role}`)", path = show_path(path))]
    Dangling { path: Vec<String>, role: String, missing: String },
    #[error("cycle: {}", show_path(path))]
    Cycle { path: Vec<String> },
    #[error("artefact `{id}` is declared twice with different parameters or inputs")]
    Duplicate { id: String },
}

fn show_path(p: &[String]) -> String {
    p.join(" -> ")
}

struct Pending {
    id: String,
    kind: StageKind,
    params: Params,
    inputs: Vec<(&'static str, InputRef)>,
    export: bool,
    origin: Option<Origin>,
}

/// Collects declarations in any order and checks them into a [`Graph`].
#[derive(Default)]
pub struct GraphBuilder {
    pending: Vec<Pending>,
    by_id: HashMap<String, usize>,
    sources: Vec<SourceNode>,
    source_by_path: HashMap<PathBuf, usize>,
}

impl GraphBuilder {
    pub fn new() -> GraphBuilder {
        GraphBuilder::default()
    }

    /// Registers a source file (once per path) and returns a reference to it.
    pub fn source(&mut self, label: &str, path: &std::path::Path) -> InputRef {
        if let Some(&i) = self.source_by_path.get(path) {
            return InputRef::Source(SourceId(i));
        }
        let i = self.sources.len();
        self.sources.push(SourceNode { label: label.to_string(), path: path.to_path_buf() });
        self.source_by_path.insert(path.to_path_buf(), i);
        InputRef::Source(SourceId(i))
    }

    /// The label of a source reference or the id of an artefact reference.
    pub(crate) fn label<'s>(&'s self, r: &'s InputRef) -> &'s str {
        match r {
            InputRef::Source(SourceId(i)) => &self.sources[*i].label,
            InputRef::Artefact(id) => id,
        }
    }

    /// Whether an artefact with this id was already declared.
    /// The file of a source reference (`None` for an artefact).
    pub(crate) fn source_path<'s>(&'s self, r: &'s InputRef) -> Option<&'s std::path::Path> {
        match r {
            InputRef::Source(SourceId(i)) => Some(&self.sources[*i].path),
            InputRef::Artefact(_) => None,
        }
    }

    pub(crate) fn contains(&self, id: &str) -> bool {
        self.by_id.contains_key(id)
    }

    /// Declares an artefact. Declaring the same id again is allowed only with identical
    /// parameters and inputs (the expansion dedupes shared artefacts this way).
    pub fn artefact(
        &mut self,
        id: String,
        kind: StageKind,
        params: Params,
        inputs: Vec<(&'static str, InputRef)>,
        export: bool,
        origin: Option<Origin>,
    ) -> Result<(), GraphError> {
        if let Some(&i) = self.by_id.get(&id) {
            let p = &self.pending[i];
            if p.kind == kind && p.params == params && p.inputs == inputs {
                return Ok(());
            }
            return Err(GraphError::Duplicate { id });
        }
        self.by_id.insert(id.clone(), self.pending.len());
        self.pending.push(Pending { id, kind, params, inputs, export, origin });
        Ok(())
    }

    /// Resolves references, adds edges, and checks for dangling inputs and cycles.
    pub fn build(self) -> Result<Graph, GraphError> {
        let GraphBuilder { pending, by_id, sources, .. } = self;
        let mut g: DiGraph<Node, ()> = DiGraph::with_capacity(pending.len() + sources.len(), pending.len() * 4);
        // Artefacts first, in declaration order, then sources, so indices are stable.
        let mut inputs_of = Vec::with_capacity(pending.len());
        for p in pending {
            inputs_of.push(p.inputs);
            g.add_node(Node::Artefact(ArtefactNode {
                id: p.id,
                kind: p.kind,
                params: p.params,
                inputs: Vec::new(),
                export: p.export,
                origin: p.origin,
            }));
        }
        let n_art = inputs_of.len();
        for s in sources {
            g.add_node(Node::Source(s));
        }
        for (pi, inputs) in inputs_of.into_iter().enumerate() {
            let mut resolved = Vec::with_capacity(inputs.len());
            for (role, r) in inputs {
                let n = match r {
                    InputRef::Artefact(id) => match by_id.get(&id) {
                        Some(&j) => NodeIndex::new(j),
                        None => {
                            return Err(GraphError::Dangling {
                                path: vec![g[NodeIndex::new(pi)].name().to_string(), id.clone()],
                                role: role.to_string(),
                                missing: id,
                            });
                        }
                    },
                    InputRef::Source(SourceId(si)) => NodeIndex::new(n_art + si),
                };
                g.add_edge(n, NodeIndex::new(pi), ());
                resolved.push((role, n));
            }
            if let Node::Artefact(a) = &mut g[NodeIndex::new(pi)] {
                a.inputs = resolved;
            }
        }
        let topo = topo_order(&g)
            .map_err(|cycle| GraphError::Cycle { path: cycle.iter().map(|&n| g[n].name().to_string()).collect() })?;
        let by_id = by_id.into_iter().map(|(id, i)| (id, NodeIndex::new(i))).collect();
        Ok(Graph { g, by_id, topo })
    }
}

/// Kahn's algorithm in index order (deterministic); on a cycle, returns one cycle's node path.
fn topo_order(g: &DiGraph<Node, ()>) -> Result<Vec<NodeIndex>, Vec<NodeIndex>> {
    let n = g.node_count();
    let mut indeg: Vec<u32> = vec![0; n];
    for e in g.edge_references() {
        indeg[e.target().index()] += 1;
    }
    let mut ready: std::collections::VecDeque<NodeIndex> = g.node_indices().filter(|i| indeg[i.index()] == 0).collect();
    let mut order = Vec::with_capacity(n);
    while let Some(i) = ready.pop_front() {
        order.push(i);
        let mut outs: Vec<NodeIndex> = g.neighbors(i).collect();
        outs.sort();
        for o in outs {
            indeg[o.index()] -= 1;
            if indeg[o.index()] == 0 {
                ready.push_back(o);
            }
        }
    }
    if order.len() == n {
        return Ok(order);
    }
    // Walk backwards along inputs among the nodes left over until a node repeats: that is a cycle.
    let start = g.node_indices().find(|i| indeg[i.index()] > 0).expect("a node is left");
    let mut seen: HashMap<NodeIndex, usize> = HashMap::default();
    let mut walk = vec![start];
    let mut cur = start;
    loop {
        seen.insert(cur, walk.len() - 1);
        let prev = g
            .neighbors_directed(cur, petgraph::Direction::Incoming)
            .filter(|p| indeg[p.index()] > 0)
            .min()
            .expect("a node left by Kahn's algorithm has an unfinished input");
        if let Some(&at) = seen.get(&prev) {
            let mut cycle: Vec<NodeIndex> = walk[at..].to_vec();
            cycle.reverse(); // input -> consumer order
            cycle.push(cycle[0]);
            return Err(cycle);
        }
        walk.push(prev);
        cur = prev;
    }
}

/// A checked, acyclic artefact graph.
pub struct Graph {
    pub(crate) g: DiGraph<Node, ()>,
    by_id: HashMap<String, NodeIndex>,
    topo: Vec<NodeIndex>,
}

impl Graph {
    pub fn node(&self, i: NodeIndex) -> &Node {
        &self.g[i]
    }

    pub fn find(&self, id: &str) -> Option<NodeIndex> {
        self.by_id.get(id).copied()
    }

    /// Every node, inputs before consumers.
    pub(crate) fn topo(&self) -> &[NodeIndex] {
        &self.topo
    }

    pub fn artefact_count(&self) -> usize {
        self.by_id.len()
    }

    /// Consumers of node `i`.
    pub fn consumers(&self, i: NodeIndex) -> impl Iterator<Item = NodeIndex> + '_ {
        self.g.neighbors(i)
    }

    /// The graph of `roots` and everything they depend on, transitively: the same nodes (ids,
    /// kinds, parameters, so the same keys) in the same relative order, without the rest. What a
    /// shard of a pipeline builds.
    pub fn upstream_of(&self, roots: &[NodeIndex]) -> Graph {
        let n = self.g.node_count();
        let mut keep = vec![false; n];
        let mut stack = roots.to_vec();
        while let Some(i) = stack.pop() {
            if !std::mem::replace(&mut keep[i.index()], true) {
                stack.extend(self.g.neighbors_directed(i, petgraph::Direction::Incoming));
            }
        }
        let mut map = vec![NodeIndex::end(); n];
        let mut g: DiGraph<Node, ()> = DiGraph::new();
        for i in self.g.node_indices().filter(|i| keep[i.index()]) {
            map[i.index()] = g.add_node(self.g[i].clone());
        }
        for e in self.g.edge_references() {
            if keep[e.source().index()] && keep[e.target().index()] {
                g.add_edge(map[e.source().index()], map[e.target().index()], ());
            }
        }
        let mut by_id = HashMap::default();
        for i in g.node_indices() {
            if let Node::Artefact(a) = &mut g[i] {
                for (_, inp) in &mut a.inputs {
                    *inp = map[inp.index()];
                }
                by_id.insert(a.id.clone(), i);
            }
        }
        let topo = self.topo.iter().filter(|i| keep[i.index()]).map(|i| map[i.index()]).collect();
        Graph { g, by_id, topo }
    }

    /// Graphviz text.
    pub(crate) fn to_dot(&self) -> String {
        let mut s = String::from("digraph automoma {\n  rankdir=LR;\n  node [fontname=\"monospace\"];\n");
        for &i in &self.topo {
            let (shape, label) = match &self.g[i] {
                Node::Source(src) => ("note", src.label.clone()),
                Node::Artefact(a) => ("box", a.id.clone()),
            };
            let _ = writeln!(s, "  n{} [shape={shape}, label=\"{}\"];", i.index(), label.replace('"', "\\\""));
        }
        for e in self.g.edge_references() {
            let _ = writeln!(s, "  n{} -> n{};", e.source().index(), e.target().index());
        }
        s.push_str("}\n");
        s
    }

    /// One line per artefact with its inputs, in build order.
    pub(crate) fn to_text(&self) -> String {
        let mut s = String::new();
        for &i in &self.topo {
            if let Node::Artefact(a) = &self.g[i] {
                let _ = writeln!(s, "{}", a.id);
                for (role, inp) in &a.inputs {
                    let _ = writeln!(s, "  <- {role}: {}", self.g[*inp].name());
                }
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn art(b: &mut GraphBuilder, id: &str, inputs: &[&str]) -> Result<(), GraphError> {
        b.artefact(
            id.into(),
            StageKind::new("test_kind"),
            Params::new(json!({}), None),
            inputs.iter().map(|i| ("in", InputRef::Artefact(i.to_string()))).collect(),
            false,
            None,
        )
    }

    #[test]
    fn upstream_of_keeps_the_roots_ancestors_in_order_and_nothing_else() {
        let mut b = GraphBuilder::new();
        for (id, inputs) in
            [("a", &[][..]), ("b", &["a"][..]), ("c", &["a"][..]), ("d", &["b", "c"][..]), ("e", &["c"][..])]
        {
            art(&mut b, id, inputs).unwrap();
        }
        let g = b.build().unwrap();
        let sub = g.upstream_of(&[g.find("e").unwrap()]);
        let names: Vec<&str> = sub.topo().iter().map(|&i| sub.node(i).name()).collect();
        assert_eq!(names, ["a", "c", "e"]);
        assert_eq!(sub.artefact_count(), 3);
        assert!(sub.find("d").is_none() && sub.find("b").is_none());
        let Node::Artefact(e) = sub.node(sub.find("e").unwrap()) else { panic!() };
        assert_eq!(e.inputs.iter().map(|(_, i)| sub.node(*i).name()).collect::<Vec<_>>(), ["c"]);
        assert_eq!(sub.consumers(sub.find("a").unwrap()).map(|i| sub.node(i).name()).collect::<Vec<_>>(), ["c"]);
    }

    #[test]
    fn topo_lists_inputs_first_whatever_the_declaration_order() {
        let mut b = GraphBuilder::new();
        art(&mut b, "c", &["b"]).unwrap();
        art(&mut b, "b", &["a"]).unwrap();
        art(&mut b, "a", &[]).unwrap();
        let g = b.build().unwrap();
        let names: Vec<&str> = g.topo().iter().map(|&i| g.node(i).name()).collect();
        assert_eq!(names, ["a", "b", "c"]);
    }

    #[test]
    fn cycles_are_reported_with_their_path() {
        let mut b = GraphBuilder::new();
        art(&mut b, "x", &[]).unwrap();
        art(&mut b, "a", &["c", "x"]).unwrap();
        art(&mut b, "b", &["a"]).unwrap();
        art(&mut b, "c", &["b"]).unwrap();
        let err = b.build().err().expect("a cycle");
        let GraphError::Cycle { path } = err else { panic!("{err}") };
        assert_eq!(path.first(), path.last());
        let mut inner: Vec<&str> = path[..3].iter().map(String::as_str).collect();
        inner.sort();
        assert_eq!(inner, ["a", "b", "c"]);
    }

    #[test]
    fn dangling_inputs_name_both_ends() {
        let mut b = GraphBuilder::new();
        art(&mut b, "a", &["ghost"]).unwrap();
        let err = b.build().err().unwrap();
        assert_eq!(err.to_string(), "a -> ghost: no artefact `ghost` (needed by input `in`)");
    }

    #[test]
    fn duplicates_must_agree() {
        let mut b = GraphBuilder::new();
        art(&mut b, "a", &[]).unwrap();
        art(&mut b, "a", &[]).unwrap();
        assert!(matches!(art(&mut b, "a", &["a2"]), Err(GraphError::Duplicate { .. })));
    }
}
