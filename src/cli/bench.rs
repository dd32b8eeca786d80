//! `automoma bench`: planning throughput of a pipeline, scene by scene, as the paper's Fig. 4.
//!
//! Phases, all on the given cache (normally a fresh one, so nothing is a cache hit):
//! 1. setup: everything but the planning stages (scaled objects, AKRs, sphere sets), timed
//!    but not counted as planning;
//! 2. per scene, in the pipeline's scene order: the scene's tasks alone (field, IK,
//!    trajectories), timed on the wall clock with every core in use.
//!
//! Per scene it reports valid trajectories per second and per hour (valid / wall seconds of the
//! scene's phase), the success ratio (valid / attempted start-goal pairs), mean and standard
//! deviation of base translational effort (m) and arm rotational effort (rad) over the valid
//! trajectories, IK solutions per second, and the process's peak resident memory so far.
//! Renders and the dataset are not part of the measurement.

use crate::engine::cache::Cache;
use crate::engine::exec::{self, RunOptions, Silent, Status};
use crate::engine::stage::{Job, OutputDir, Registry, Stage, StageError, StageKind};
use crate::pipeline::Spec;
use crate::stages::{self, ik::IkRecord, trajectories::TrajectorySet};
use serde::Serialize;
use std::time::Instant;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub(crate) enum BenchError {
    #[error(transparent)]
    Plan(#[from] crate::plan::PlanError),
    #[error(transparent)]
    Exec(#[from] crate::engine::exec::ExecError),
    #[error("{id}: {message}")]
    Failed { id: String, message: String },
    #[error("writing the report as JSON: {0}")]
    Json(serde_json::Error),
}

/// Mean and standard deviation.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub(crate) struct Stat {
    pub(crate) mean: f64,
    pub(crate) std: f64,
}

impl Stat {
    fn of(v: &[f64]) -> Stat {
        if v.is_empty() {
            return Stat::default();
        }
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / v.len() as f64;
        Stat { mean, std: var.sqrt() }
    }
}

/// One scene's line.
#[derive(Clone, Debug, Serialize)]
pub(crate) struct SceneResult {
    pub(crate) scene: String,
    pub(crate) tasks: usize,
    pub(crate) attempted: usize,
    pub(crate) valid: usize,
    pub(crate) seconds: f64,
    pub(crate) valid_per_second: f64,
    pub(crate) valid_per_hour: f64,
    pub(crate) success_ratio: f64,
    pub(crate) base_effort_m: Stat,
    pub(crate) arm_effort_rad: Stat,
    pub(crate) ik_seeds: usize,
    pub(crate) ik_valid: usize,
    pub(crate) ik_solutions_per_second: f64,
    /// The process's peak resident set size after this scene, bytes.
    pub(crate) peak_rss_bytes: u64,
}

impl SceneResult {
    /// The derived rates and statistics from what a scene's (or the whole run's) planning did.
    #[allow(clippy::too_many_arguments)]
    fn new(
        scene: &str,
        tasks: usize,
        attempted: usize,
        valid: usize,
        seconds: f64,
        base: &[f64],
        arm: &[f64],
        ik: (usize, usize, f64),
    ) -> SceneResult {
        let (ik_seeds, ik_valid, ik_seconds) = ik;
        let per_second = valid as f64 / seconds.max(1e-12);
        SceneResult {
            scene: scene.to_string(),
            tasks,
            attempted,
            valid,
            seconds,
            valid_per_second: per_second,
            valid_per_hour: per_second * 3600.0,
            success_ratio: if attempted > 0 { valid as f64 / attempted as f64 } else { 0.0 },
            base_effort_m: Stat::of(base),
            arm_effort_rad: Stat::of(arm),
            ik_seeds,
            ik_valid,
            ik_solutions_per_second: if ik_seconds > 0.0 { ik_valid as f64 / ik_seconds } else { 0.0 },
            peak_rss_bytes: peak_rss_bytes(),
        }
    }
}

/// The whole benchmark.
#[derive(Clone, Debug, Serialize)]
pub(crate) struct BenchReport {
    pub(crate) pipeline: String,
    pub(crate) backend: String,
    pub(crate) jobs: usize,
    pub(crate) setup_seconds: f64,
    pub(crate) scenes: Vec<SceneResult>,
    pub(crate) overall: SceneResult,
}

/// Peak resident set size of this process (bytes; 0 where /proc is absent).
pub(crate) fn peak_rss_bytes() -> u64 {
    let Ok(s) = std::fs::read_to_string("/proc/self/status") else { return 0 };
    s.lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.split_whitespace().next()?.parse::<u64>().ok())
        .map_or(0, |kb| kb * 1024)
}

/// Output `name` of the artefact built under `key`, read as JSON (None if absent or unreadable).
pub(super) fn read_json<T: serde::de::DeserializeOwned>(
    cache: &Cache,
    key: &crate::engine::key::Digest,
    name: &str,
) -> Option<T> {
    let e = cache.entry(key).ok()??;
    let o = e.outputs.iter().find(|o| o.name == name)?;
    serde_json::from_slice(&std::fs::read(cache.blob_path(&o.digest)).ok()?).ok()
}

/// A planning stage refused while the setup artefacts are built: it fails, and the rest is built.
pub(super) struct Refused(pub(super) StageKind);

impl Stage for Refused {
    fn kind(&self) -> StageKind {
        self.0
    }
    fn version(&self) -> u32 {
        0
    }
    fn run(&self, _: &Job<'_>, _: &OutputDir) -> Result<(), StageError> {
        Err(StageError::Failed("not built during the benchmark's setup".into()))
    }
}

/// Runs the benchmark of `spec` on `cache` with `jobs` threads; `backend` names the planner's
/// backend in the report (`registry` holds it).
pub(crate) fn run(
    spec: &Spec,
    registry: &Registry,
    backend: &str,
    cache: &Cache,
    jobs: usize,
) -> Result<BenchReport, BenchError> {
    let opts = RunOptions { jobs, export_to: None };
    let planning =
        [stages::esdf::KIND, stages::ik::KIND, stages::trajectories::KIND, stages::render::KIND, stages::dataset::KIND];
    // Setup: the full graph with the planning stages refused (they fail; the rest is built).
    let mut setup_registry = registry.clone();
    for k in planning {
        setup_registry.insert(std::sync::Arc::new(Refused(k)));
    }
    let t0 = Instant::now();
    let graph = crate::plan::expand(spec)?;
    let rep = exec::run(&graph, &setup_registry, cache, &opts, &Silent)?;
    if let Some(a) =
        rep.artefacts.iter().find(|a| a.status == Status::Failed && !planning.iter().any(|k| k.name() == a.stage))
    {
        return Err(BenchError::Failed { id: a.id.clone(), message: a.error.clone().unwrap_or_default() });
    }
    let setup_seconds = t0.elapsed().as_secs_f64();

    let mut scenes = Vec::new();
    let (mut all_base, mut all_arm, mut all_ik_seconds) = (Vec::new(), Vec::new(), 0.0);
    let mut order: Vec<&str> = Vec::new();
    for t in &spec.tasks {
        if !order.contains(&t.scene.as_str()) {
            order.push(&t.scene);
        }
    }
    for scene in order {
        let mut sub = spec.clone();
        sub.tasks.retain(|t| t.scene == scene);
        sub.settings.render.enabled = false;
        let graph = crate::plan::expand(&sub)?;
        let t = Instant::now();
        let rep = exec::run(&graph, registry, cache, &opts, &Silent)?;
        let seconds = t.elapsed().as_secs_f64();
        if let Some(a) =
            rep.artefacts.iter().find(|a| a.status == Status::Failed && a.stage != stages::dataset::KIND.name())
        {
            return Err(BenchError::Failed { id: a.id.clone(), message: a.error.clone().unwrap_or_default() });
        }
        let (mut attempted, mut valid, mut ik_seeds, mut ik_valid, mut ik_seconds) = (0, 0, 0, 0, 0.0);
        let (mut base, mut arm) = (Vec::new(), Vec::new());
        for a in &rep.artefacts {
            let Some(key) = &a.key else { continue };
            match a.stage {
                s if s == stages::trajectories::KIND.name() => {
                    let set: TrajectorySet =
                        read_json(cache, key, stages::trajectories::TRAJECTORIES_JSON).ok_or_else(|| {
                            BenchError::Failed { id: a.id.clone(), message: "unreadable trajectories.json".into() }
                        })?;
                    attempted += set.attempted;
                    valid += set.valid;
                    for t in &set.trajectories {
                        base.push(t.metrics.base_effort_m);
                        arm.push(t.metrics.arm_effort_rad);
                    }
                }
                s if s == stages::ik::KIND.name() => {
                    let rec: IkRecord = read_json(cache, key, stages::ik::IK_JSON)
                        .ok_or_else(|| BenchError::Failed { id: a.id.clone(), message: "unreadable ik.json".into() })?;
                    let (seeds, solutions) = rec.solutions();
                    ik_seeds += seeds;
                    ik_valid += solutions;
                    ik_seconds += a.seconds;
                }
                _ => {}
            }
        }
        scenes.push(SceneResult::new(
            scene,
            sub.tasks.len(),
            attempted,
            valid,
            seconds,
            &base,
            &arm,
            (ik_seeds, ik_valid, ik_seconds),
        ));
        all_ik_seconds += ik_seconds;
        all_base.extend(base);
        all_arm.extend(arm);
    }
    let attempted = scenes.iter().map(|s| s.attempted).sum();
    let valid = scenes.iter().map(|s| s.valid).sum();
    let seconds = scenes.iter().map(|s| s.seconds).sum();
    let ik = (scenes.iter().map(|s| s.ik_seeds).sum(), scenes.iter().map(|s| s.ik_valid).sum(), all_ik_seconds);
    let overall = SceneResult::new("overall", spec.tasks.len(), attempted, valid, seconds, &all_base, &all_arm, ik);
    Ok(BenchReport { pipeline: spec.name.clone(), backend: backend.to_string(), jobs, setup_seconds, scenes, overall })
}

/// The report as a table for a terminal.
pub(crate) fn table(r: &BenchReport) -> String {
    let mut s = format!(
        "{} on {} thread(s), backend {}; setup (objects, AKRs, spheres) {:.1} s, not counted\n\n",
        r.pipeline, r.jobs, r.backend, r.setup_seconds
    );
    s.push_str("scene        valid/attempted  success  seconds  valid/s  valid/h   base effort m    arm effort rad   IK sol/s  peak RSS\n");
    for x in r.scenes.iter().chain(std::iter::once(&r.overall)) {
        s.push_str(&format!(
            "{:<12} {:>7}/{:<8} {:>6.1}%  {:>7.1}  {:>7.2}  {:>7.0}   {:>5.2} ± {:<5.2}    {:>5.2} ± {:<5.2}    {:>7.0}  {:>5.0} MB\n",
            x.scene,
            x.valid,
            x.attempted,
            100.0 * x.success_ratio,
            x.seconds,
            x.valid_per_second,
            x.valid_per_hour,
            x.base_effort_m.mean,
            x.base_effort_m.std,
            x.arm_effort_rad.mean,
            x.arm_effort_rad.std,
            x.ik_solutions_per_second,
            x.peak_rss_bytes as f64 / 1e6
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_and_statistics_follow_from_the_counts() {
        let r = SceneResult::new("k", 2, 40, 30, 12.0, &[1.0, 3.0], &[2.0, 2.0, 2.0, 6.0], (1000, 250, 0.5));
        assert_eq!((r.valid_per_second, r.valid_per_hour), (2.5, 9000.0));
        assert_eq!(r.success_ratio, 0.75);
        assert_eq!(r.base_effort_m, Stat { mean: 2.0, std: 1.0 });
        assert_eq!(r.arm_effort_rad, Stat { mean: 3.0, std: 3f64.sqrt() });
        assert_eq!(r.ik_solutions_per_second, 500.0);
        // Nothing attempted, nothing timed: zeros, not NaN or infinity.
        let z = SceneResult::new("k", 0, 0, 0, 0.0, &[], &[], (0, 0, 0.0));
        assert_eq!((z.success_ratio, z.valid_per_hour, z.ik_solutions_per_second), (0.0, 0.0, 0.0));
        assert_eq!(z.base_effort_m, Stat::default());
    }

    #[test]
    fn the_table_has_a_line_per_scene_and_one_overall() {
        let s = |name: &str| SceneResult::new(name, 1, 4, 3, 2.0, &[0.5], &[1.0], (10, 5, 1.0));
        let r = BenchReport {
            pipeline: "b".into(),
            backend: "cpu".into(),
            jobs: 2,
            setup_seconds: 1.5,
            scenes: vec![s("k-1"), s("k-2")],
            overall: s("overall"),
        };
        let t = table(&r);
        let lines: Vec<&str> = t.lines().collect();
        assert!(lines[0].contains("b on 2 thread(s), backend cpu; setup (objects, AKRs, spheres) 1.5 s"));
        assert_eq!(lines.iter().filter(|l| l.contains("      3/4 ")).count(), 3, "{t}");
        assert!(lines.last().unwrap().starts_with("overall") && lines.last().unwrap().contains(" 75.0%"), "{t}");
        assert!(lines.iter().any(|l| l.starts_with("k-2 ") && l.contains("5400")), "{t}");
    }
}
