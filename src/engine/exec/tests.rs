//! The executor's own invariants on a throw-away stage kind: every artefact runs after its
//! inputs, a failure fails its descendants only and everything else is built and committed, the
//! report is in graph order, and a second run reuses what the first built.

use super::*;
use crate::engine::cache::Access;
use crate::engine::graph::{GraphBuilder, InputRef};
use crate::engine::key::Params;
use crate::engine::stage::{Job, OutputDir, Stage, StageError};
use std::sync::Arc;

const KIND: StageKind = StageKind::new("exec_test");

/// Writes its id and its inputs' bytes; fails when `fail` is set; logs when it ran.
struct Join(Arc<Mutex<Vec<String>>>);

impl Stage for Join {
    fn kind(&self) -> StageKind {
        KIND
    }
    fn version(&self) -> u32 {
        1
    }
    fn run(&self, job: &Job<'_>, out: &OutputDir) -> Result<(), StageError> {
        self.0.lock().unwrap().push(job.id.to_string());
        if job.params.get("fail").and_then(|v| v.as_bool()) == Some(true) {
            return Err(StageError::Failed(format!("{} fails on purpose", job.id)));
        }
        let mut text = job.id.to_string();
        for i in job.inputs {
            for (name, _) in &i.files {
                text.push('|');
                text.push_str(&String::from_utf8_lossy(&i.read(name)?));
            }
        }
        out.write("out.txt", text.as_bytes())
    }
}

/// `s` (a source) -> a -> b -> c, s -> d (fails) -> e, and f on a and d.
fn graph(dir: &Path) -> Graph {
    std::fs::write(dir.join("s.txt"), "source").unwrap();
    let mut b = GraphBuilder::new();
    let s = b.source("s.txt", &dir.join("s.txt"));
    let mut add = |id: &str, fail: bool, inputs: Vec<InputRef>| {
        let params = Params::new(serde_json::json!({ "fail": fail }), None);
        let inputs = inputs.into_iter().map(|i| ("in", i)).collect();
        b.artefact(id.into(), KIND, params, inputs, false, None).unwrap();
        InputRef::Artefact(id.into())
    };
    let a = add("a", false, vec![s.clone()]);
    let bb = add("b", false, vec![a.clone()]);
    add("c", false, vec![bb]);
    let d = add("d", true, vec![s]);
    add("e", false, vec![d.clone()]);
    add("f", false, vec![a, d]);
    b.build().unwrap()
}

#[test]
fn a_failure_fails_its_descendants_only_and_inputs_run_first() {
    let dir = tempfile::tempdir().unwrap();
    let g = graph(dir.path());
    let log = Arc::new(Mutex::new(Vec::new()));
    let reg = Registry::default().with(Arc::new(Join(log.clone())));
    let cache = Cache::open(&dir.path().join("cache"), Access::Build).unwrap();
    let r = run(&g, &reg, &cache, &RunOptions { jobs: 2, export_to: None }, &Silent).unwrap();
    // The report is in the graph's (topological) order.
    let order: Vec<&str> = g
        .topo()
        .iter()
        .filter_map(|&i| match g.node(i) {
            Node::Artefact(a) => Some(a.id.as_str()),
            _ => None,
        })
        .collect();
    assert_eq!(r.artefacts.iter().map(|a| a.id.as_str()).collect::<Vec<_>>(), order);
    let by_id = |id: &str| r.artefacts.iter().find(|a| a.id == id).unwrap();
    use Status::*;
    for (id, want) in [("a", Built), ("b", Built), ("c", Built), ("d", Failed), ("e", Failed), ("f", Failed)] {
        assert_eq!(by_id(id).status, want, "{id}");
    }
    assert!(by_id("d").error.as_deref().unwrap().contains("d fails on purpose"));
    for id in ["e", "f"] {
        assert!(by_id(id).error.as_deref().unwrap().contains("`d`"), "{id}: {:?}", by_id(id).error);
    }
    assert_eq!((r.summary.built, r.summary.failed), (3, 3));
    // Only a, b, c and d ran (e and f never start), each after its inputs.
    let ran = log.lock().unwrap().clone();
    let at = |id: &str| ran.iter().position(|x| x == id).unwrap_or_else(|| panic!("{id} did not run: {ran:?}"));
    assert!(at("a") < at("b") && at("b") < at("c"), "{ran:?}");
    assert_eq!(ran.len(), 4, "{ran:?}");
    // A second run reuses a, b and c and tries d again.
    log.lock().unwrap().clear();
    let again = run(&g, &reg, &cache, &RunOptions { jobs: 1, export_to: None }, &Silent).unwrap();
    assert_eq!((again.summary.cached, again.summary.failed, again.summary.built), (3, 3, 0));
    assert_eq!(log.lock().unwrap().as_slice(), ["d"]);
}
