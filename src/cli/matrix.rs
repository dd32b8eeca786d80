//! `automoma bench --by cell`: the success matrix of a pipeline, robot by task.
//!
//! A *cell* is one robot and one task name of the pipeline (a sequence is one task name; its
//! steps belong to it). Phases, all on the given cache (normally a fresh one):
//! 1. setup: everything the cells' trajectories need except IK and the trajectories themselves
//!    (objects, kitchens, AKRs, sphere sets and the fields, which cells share: built here so no
//!    cell pays for another's), timed but not counted;
//! 2. per cell, in the pipeline's order: the cell's units (its tasks and sequences, as a shard
//!    counts them) with what they need, on the wall clock with every core in use.
//!
//! A failed artefact (an AKR for which no grasp fits, a field over budget) fails the tasks that
//! need it, never the benchmark: the cell counts them as failed tasks under the reason of the
//! artefact that failed first. Pairs are what the trajectories artefacts attempted; a failed
//! task attempted none, and neither did one whose IK found no configuration at an end (its
//! reason says which), so a cell whose every task is such has a success ratio of 0.

use super::bench::{Refused, peak_rss_bytes, read_json};
use crate::engine::cache::Cache;
use crate::engine::exec::{self, Report, RunOptions, Silent, Status};
use crate::engine::stage::Registry;
use crate::pipeline::Spec;
use crate::stages::{self, ik::IkRecord, trajectories::TrajectorySet};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::time::Instant;

/// Reasons listed per cell in the table (all are in the JSON).
const TOP_REASONS: usize = 3;

/// One cell: a robot on one task of the pipeline.
#[derive(Clone, Debug, Default, Serialize)]
pub(crate) struct CellResult {
    pub(crate) robot: String,
    pub(crate) task: String,
    /// open, close, pick_place or sequence.
    pub(crate) kind: String,
    /// Tasks and sequences of the cell.
    pub(crate) units: usize,
    /// Units whose trajectories artefact failed (see `failures`).
    pub(crate) failed_units: usize,
    /// Start/goal pairs (a sequence: step chains) attempted, and how many gave a valid trajectory.
    pub(crate) attempted: usize,
    pub(crate) valid: usize,
    pub(crate) success_ratio: f64,
    pub(crate) seconds: f64,
    pub(crate) valid_per_hour: f64,
    /// Rejected pairs by the reason of their last try, most frequent first.
    pub(crate) rejected: Vec<(String, usize)>,
    /// Units that planned no pair, by why: the artefact that failed first (`stage: message`),
    /// or the end IK found no configuration for; most frequent first.
    pub(crate) failures: Vec<(String, usize)>,
    pub(crate) ik_seeds: usize,
    pub(crate) ik_valid: usize,
    /// The process's peak resident set size after this cell, bytes.
    pub(crate) peak_rss_bytes: u64,
}

/// The whole matrix.
#[derive(Clone, Debug, Serialize)]
pub(crate) struct MatrixReport {
    pub(crate) pipeline: String,
    pub(crate) backend: String,
    pub(crate) jobs: usize,
    pub(crate) setup_seconds: f64,
    pub(crate) cells: Vec<CellResult>,
    pub(crate) overall: CellResult,
}

/// The pipeline's cells in order of first appearance: (robot, task name, kind) and the ids of
/// their units.
fn cells(spec: &Spec) -> Vec<((String, String, String), Vec<String>)> {
    let mut out: Vec<((String, String, String), Vec<String>)> = Vec::new();
    let tasks = spec.tasks.iter().filter(|t| t.part_of.is_none()).map(|t| (&t.robot, t.name(), t.kind.name(), &t.id));
    let sequences = spec.sequences.iter().map(|s| (&s.robot, s.name(), "sequence", &s.id));
    for (robot, task, kind, id) in tasks.chain(sequences) {
        let cell = (robot.clone(), task.to_string(), kind.to_string());
        match out.iter_mut().find(|(c, _)| *c == cell) {
            Some((_, ids)) => ids.push(id.clone()),
            None => out.push((cell, vec![id.clone()])),
        }
    }
    out
}

/// Whether `spec` has more than one robot: `bench` then reports cells unless told otherwise.
pub(crate) fn has_several_robots(spec: &Spec) -> bool {
    spec.tasks.iter().any(|t| t.robot != spec.tasks[0].robot)
}

/// Sorted most frequent first, then by name (a stable order for the table and the JSON).
fn ranked(m: BTreeMap<String, usize>) -> Vec<(String, usize)> {
    let mut v: Vec<(String, usize)> = m.into_iter().collect();
    v.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
    v
}

/// The first artefact that failed on the way to `id`: `stage: first line of its error`.
fn root_cause(rep: &Report, id: &str) -> String {
    let by_id: HashMap<&str, (&str, &str)> = rep
        .artefacts
        .iter()
        .filter(|a| a.status == Status::Failed)
        .map(|a| (a.id.as_str(), (a.stage, a.error.as_deref().unwrap_or(""))))
        .collect();
    let mut at = id;
    // Bounded: each step goes one artefact upstream, and the graph has no cycles.
    for _ in 0..by_id.len() + 1 {
        let Some(&(stage, error)) = by_id.get(at) else { break };
        match error.strip_prefix("input `").and_then(|s| s.strip_suffix("` failed")) {
            Some(up) if by_id.contains_key(up) => at = up,
            _ => {
                let line = error.lines().next().unwrap_or("");
                let short: String = line.chars().take(160).collect();
                return format!("{stage}: {short}");
            }
        }
    }
    format!("{id}: failed")
}

/// Why task `id` planned no pair although nothing failed: which end IK found no configuration
/// for (no grasp at either end is the same reason as no grasp at the start).
fn no_pairs(cache: &Cache, rep: &Report, id: &str) -> String {
    let rec: Option<IkRecord> = rep
        .by_id(&format!("{}/{id}", stages::ik::KIND.name()))
        .and_then(|a| a.key.as_ref())
        .and_then(|k| read_json(cache, k, stages::ik::IK_JSON));
    let Some(rec) = rec else { return "no start/goal pairs".into() };
    let start = rec.grasps.iter().map(|g| g.start.valid).sum::<usize>();
    let goal = rec.grasps.iter().map(|g| g.goal.valid).sum::<usize>();
    match (start, goal) {
        (0, _) => "ik: no start configuration".into(),
        (_, 0) => "ik: no goal configuration".into(),
        _ => "ik: no grasp with both a start and a goal configuration".into(),
    }
}

impl CellResult {
    fn finish(mut self, rejected: BTreeMap<String, usize>, failures: BTreeMap<String, usize>) -> CellResult {
        self.success_ratio = if self.attempted > 0 { self.valid as f64 / self.attempted as f64 } else { 0.0 };
        self.valid_per_hour = self.valid as f64 / self.seconds.max(1e-12) * 3600.0;
        self.rejected = ranked(rejected);
        self.failures = ranked(failures);
        self.peak_rss_bytes = peak_rss_bytes();
        self
    }
}

/// Runs the matrix of `spec` on `cache`.
pub(crate) fn run(
    spec: &Spec,
    registry: &Registry,
    backend: &str,
    cache: &Cache,
    jobs: usize,
) -> Result<MatrixReport, super::bench::BenchError> {
    let opts = RunOptions { jobs, export_to: None };
    let graph = crate::plan::expand(spec)?;
    let cells = cells(spec);
    let root = |id: &str| graph.find(&format!("{}/{id}", stages::trajectories::KIND.name()));
    let all: Vec<_> = cells.iter().flat_map(|(_, ids)| ids.iter().filter_map(|id| root(id))).collect();
    // Setup: what the trajectories need, with IK and the trajectories refused.
    let mut setup_registry = registry.clone();
    for k in [stages::ik::KIND, stages::trajectories::KIND] {
        setup_registry.insert(std::sync::Arc::new(Refused(k)));
    }
    let t0 = Instant::now();
    exec::run(&graph.upstream_of(&all), &setup_registry, cache, &opts, &Silent)?;
    let setup_seconds = t0.elapsed().as_secs_f64();

    let mut out = Vec::new();
    for ((robot, task, kind), ids) in &cells {
        let roots: Vec<_> = ids.iter().filter_map(|id| root(id)).collect();
        let t = Instant::now();
        let rep = exec::run(&graph.upstream_of(&roots), registry, cache, &opts, &Silent)?;
        let seconds = t.elapsed().as_secs_f64();
        let mut cell = CellResult {
            robot: robot.clone(),
            task: task.clone(),
            kind: kind.clone(),
            units: ids.len(),
            seconds,
            ..CellResult::default()
        };
        let (mut rejected, mut failures) = (BTreeMap::new(), BTreeMap::new());
        for id in ids {
            let name = format!("{}/{id}", stages::trajectories::KIND.name());
            let Some(a) = rep.artefacts.iter().find(|a| a.id == name) else { continue };
            let set: Option<TrajectorySet> = a
                .key
                .as_ref()
                .filter(|_| a.status != Status::Failed)
                .and_then(|k| read_json(cache, k, stages::trajectories::TRAJECTORIES_JSON));
            match set {
                Some(set) if set.attempted == 0 => {
                    *failures.entry(no_pairs(cache, &rep, id)).or_default() += 1;
                }
                Some(set) => {
                    cell.attempted += set.attempted;
                    cell.valid += set.valid;
                    for (r, n) in set.rejected {
                        *rejected.entry(r).or_default() += n;
                    }
                }
                None => {
                    cell.failed_units += 1;
                    *failures.entry(root_cause(&rep, &name)).or_default() += 1;
                }
            }
        }
        for a in rep.artefacts.iter().filter(|a| a.stage == stages::ik::KIND.name()) {
            let rec: Option<IkRecord> = a.key.as_ref().and_then(|k| read_json(cache, k, stages::ik::IK_JSON));
            let (seeds, solutions) = rec.map_or((0, 0), |r| r.solutions());
            cell.ik_seeds += seeds;
            cell.ik_valid += solutions;
        }
        out.push(cell.finish(rejected, failures));
    }
    let mut overall = CellResult { robot: "all".into(), task: "all".into(), kind: "all".into(), ..Default::default() };
    let (mut rejected, mut failures) = (BTreeMap::new(), BTreeMap::new());
    for c in &out {
        overall.units += c.units;
        overall.failed_units += c.failed_units;
        overall.attempted += c.attempted;
        overall.valid += c.valid;
        overall.seconds += c.seconds;
        overall.ik_seeds += c.ik_seeds;
        overall.ik_valid += c.ik_valid;
        for (r, n) in &c.rejected {
            *rejected.entry(r.clone()).or_default() += n;
        }
        for (r, n) in &c.failures {
            *failures.entry(r.clone()).or_default() += n;
        }
    }
    let overall = overall.finish(rejected, failures);
    Ok(MatrixReport {
        pipeline: spec.name.clone(),
        backend: backend.to_string(),
        jobs,
        setup_seconds,
        cells: out,
        overall,
    })
}

/// `valid/attempted (ratio)` with failed units marked, or `-` for an empty cell.
fn cell_text(c: Option<&CellResult>) -> String {
    let Some(c) = c else { return "-".into() };
    let failed = if c.failed_units > 0 { format!(" {}/{} failed", c.failed_units, c.units) } else { String::new() };
    format!("{}/{} {:.0}%{failed}", c.valid, c.attempted, 100.0 * c.success_ratio)
}

/// The matrix as a table for a terminal: task rows by robot columns, then a line per cell with
/// its rate and its most frequent reasons.
pub(crate) fn table(r: &MatrixReport) -> String {
    let mut robots: Vec<&str> = Vec::new();
    let mut tasks: Vec<(&str, &str)> = Vec::new();
    for c in &r.cells {
        if !robots.contains(&c.robot.as_str()) {
            robots.push(&c.robot);
        }
        if !tasks.iter().any(|t| t.0 == c.task) {
            tasks.push((&c.task, &c.kind));
        }
    }
    let mut s = format!(
        "{} on {} thread(s), backend {}; setup (objects, scenes, AKRs, spheres, fields) {:.1} s, not counted\n\n",
        r.pipeline, r.jobs, r.backend, r.setup_seconds
    );
    let task_w = tasks.iter().map(|t| t.0.len() + t.1.len() + 3).max().unwrap_or(4).max(4);
    let mut texts: BTreeMap<(&str, &str), String> = BTreeMap::new();
    for c in &r.cells {
        texts.insert((&c.task, &c.robot), cell_text(Some(c)));
    }
    let col_w = texts.values().map(|t| t.len()).chain(robots.iter().map(|r| r.len())).max().unwrap_or(8);
    let mut line = format!("{:<task_w$}", "task");
    for robot in &robots {
        line.push_str(&format!("  {robot:<col_w$}"));
    }
    s.push_str(line.trim_end());
    s.push('\n');
    for (task, kind) in &tasks {
        let mut line = format!("{:<task_w$}", format!("{task} ({kind})"));
        for robot in &robots {
            let t = texts.get(&(*task, *robot)).map_or("-", |t| t.as_str());
            line.push_str(&format!("  {t:<col_w$}"));
        }
        s.push_str(line.trim_end());
        s.push('\n');
    }
    s.push_str(&format!("\n{:<task_w$}  {}\n\n", "all", cell_text(Some(&r.overall))));
    for c in r.cells.iter().chain(std::iter::once(&r.overall)) {
        s.push_str(&format!(
            "{} / {}: {:.1} s, {:.0} valid/h, IK {}/{}\n",
            c.task, c.robot, c.seconds, c.valid_per_hour, c.ik_valid, c.ik_seeds
        ));
        let reasons = c.failures.iter().map(|(r, n)| (format!("task: {r}"), *n));
        for (reason, n) in reasons.chain(c.rejected.iter().cloned()).filter(|r| r.1 > 0).take(TOP_REASONS) {
            s.push_str(&format!("    {n:>5}  {reason}\n"));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(task: &str, robot: &str, valid: usize, attempted: usize, failed: usize) -> CellResult {
        let mut rejected = BTreeMap::new();
        rejected.insert("collision".to_string(), attempted - valid);
        let mut failures = BTreeMap::new();
        if failed > 0 {
            failures.insert("akr: no grasp".to_string(), failed);
        }
        CellResult {
            robot: robot.into(),
            task: task.into(),
            kind: "open".into(),
            units: 4,
            failed_units: failed,
            attempted,
            valid,
            seconds: 2.0,
            ..Default::default()
        }
        .finish(rejected, failures)
    }

    #[test]
    fn the_matrix_has_a_row_per_task_and_a_column_per_robot() {
        let r = MatrixReport {
            pipeline: "m".into(),
            backend: "cpu".into(),
            jobs: 2,
            setup_seconds: 3.0,
            cells: vec![cell("door", "a", 3, 4, 0), cell("door", "b", 0, 0, 4), cell("drawer", "a", 1, 4, 1)],
            overall: cell("all", "all", 4, 8, 5),
        };
        let t = table(&r);
        let lines: Vec<&str> = t.lines().collect();
        assert!(lines[2].starts_with("task") && lines[2].contains("  a ") && lines[2].ends_with('b'), "{t}");
        assert!(
            lines[3].starts_with("door (open)")
                && lines[3].contains("3/4 75%")
                && lines[3].contains("0/0 0% 4/4 failed")
        );
        // A robot without the task shows `-`.
        assert!(lines[4].starts_with("drawer (open)") && lines[4].trim_end().ends_with('-'), "{t}");
        assert!(t.contains("door / a: 2.0 s, 5400 valid/h"), "{t}");
        assert!(t.contains("    4  task: akr: no grasp"), "{t}");
        assert!(t.contains("    1  collision"), "{t}");
    }

    #[test]
    fn ratios_are_zero_not_nan_for_an_empty_cell() {
        let c = cell("door", "a", 0, 0, 4);
        assert_eq!((c.success_ratio, c.valid_per_hour), (0.0, 0.0));
        assert_eq!(c.failures, vec![("akr: no grasp".to_string(), 4)]);
    }

    #[test]
    fn a_failed_task_is_charged_to_the_artefact_that_failed_first() {
        use crate::engine::exec::ArtefactReport;
        let failed = |stage: &'static str, id: &str, error: &str| ArtefactReport {
            stage,
            id: id.into(),
            key: None,
            status: Status::Failed,
            seconds: 0.0,
            reason: None,
            error: Some(error.into()),
        };
        let rep = Report {
            artefacts: vec![
                failed("akr", "akr/r/o/h", "no grasp fits: every generated grasp enters the object\n(details)"),
                failed("ik", "ik/t", "input `akr/r/o/h` failed"),
                failed("trajectories", "trajectories/t", "input `ik/t` failed"),
                failed("trajectories", "trajectories/u", "input `esdf/gone` failed"),
            ],
            summary: Default::default(),
            exported: vec![],
            export_digests: Default::default(),
            tallies: Default::default(),
        };
        assert_eq!(root_cause(&rep, "trajectories/t"), "akr: no grasp fits: every generated grasp enters the object");
        // An input that is not in the report ends the walk where it is.
        assert_eq!(root_cause(&rep, "trajectories/u"), "trajectories: input `esdf/gone` failed");
    }

    #[test]
    fn reasons_rank_by_count_then_name() {
        let m = BTreeMap::from([("b".to_string(), 2), ("a".to_string(), 2), ("c".to_string(), 5)]);
        assert_eq!(ranked(m), vec![("c".into(), 5), ("a".into(), 2), ("b".into(), 2)]);
    }
}
