//! Synthetic tasks and episodes shaped like the planner's, for the dataset writer's benchmarks
//! and tests (`benches/dataset.rs`, `benches/dataset_memory.rs`): smooth 11-DoF paths (3 base,
//! 7 arm, 1 object joint) with TCP and tip poses and an exact-geometry certificate, one group
//! per robot `r<k>`. They carry no AKR models, so derivation (`Collected::add`) and the MCAP
//! export, which need them, are not exercised; every other writer is.

use crate::base::rng::Rng;
use crate::model::akr::AkrRecord;
use crate::outputs::episodes::{Collected, Episode, Group, TaskData, TaskParam};
use crate::planning::certify::Certificate;
use crate::planning::postprocess::Metrics;
use crate::planning::trajectory::{Trajectory, TrajectorySet};
use std::collections::BTreeMap;

/// State size: base 3, arm 7, object 1.
pub const DOF: usize = 11;

/// A dataset's head with `robots` groups (`r0`, `r1`, ...), at 20 fps.
pub fn head(robots: usize) -> Collected {
    let mut c = Collected::new("synthetic".into(), 1, 20.0);
    c.groups = (0..robots)
        .map(|k| Group {
            name: format!("r{k}"),
            robot: format!("r{k}"),
            joints: joints(),
            units: vec!["m".into(), "m".into(), "rad".into()]
                .into_iter()
                .chain((3..DOF).map(|_| "rad".into()))
                .collect(),
            base: 3,
            arm: 7,
            object: 1,
        })
        .collect();
    c
}

fn joints() -> Vec<String> {
    (0..DOF).map(|i| format!("j{i}")).collect()
}

/// Task `task`'s parameters: robot `r<task % robots>`.
pub fn param(task: usize, robots: usize) -> TaskParam<'static> {
    let r = format!("r{}", task % robots);
    serde_json::from_value(serde_json::json!({
        "id": format!("t{task}/{r}/o/s/1"), "name": format!("t{task}"), "kind": "open", "robot": r, "object": "o",
        "scene": "s", "joint": "j10", "handle": "h", "start": 0.0, "goal": 1.0,
        "trajectories": format!("trajectories/t{task}"), "render": null, "akr": format!("akr/{r}/o/h"),
        "esdf": "esdf/s", "scaled_object": "scale_object/o", "robot_file": "assets/r.toml", "scene_file": "assets/s.toml" }))
    .expect("a task's parameters")
}

/// A window of `head`'s dataset holding task `task` alone, with `episodes` episodes of `steps`
/// samples each, after `before` episodes.
pub fn window(head: &Collected, task: usize, episodes: usize, steps: usize, before: usize) -> Collected {
    let robots = head.groups.len().max(1);
    let mut rng = Rng::derive(7, task as u64);
    let mut trajectories = Vec::with_capacity(episodes);
    let mut eps = Vec::with_capacity(episodes);
    for k in 0..episodes {
        let mut x: Vec<f64> = (0..DOF).map(|_| rng.uniform(-0.5, 0.5)).collect();
        let v: Vec<f64> = (0..DOF).map(|_| rng.uniform(-0.01, 0.01)).collect();
        let positions: Vec<Vec<f64>> = (0..steps)
            .map(|t| {
                for d in 0..DOF {
                    x[d] += v[d] * (t as f64 * 0.01).sin();
                }
                x.clone()
            })
            .collect();
        let pose = |x: &[f64]| [x[0], x[1], 0.8, 1.0, 0.0, 0.0, x[2] * 0.1];
        eps.push(Episode {
            index: before + k,
            task: 0,
            group: task % robots,
            trajectory: k,
            ee: positions.iter().map(|p| pose(p)).collect(),
            tip: positions.iter().map(|p| [1.0, 2.0, 0.4 + p[10] * 0.01, 1.0, 0.0, 0.0, 0.0]).collect(),
            handle: positions.iter().map(|p| [1.2, 2.0 + p[10] * 0.3, 0.9, 1.0, 0.0, 0.0, 0.0]).collect(),
        });
        let metrics = Metrics { duration_s: (steps - 1) as f64 / head.fps, ..Metrics::default() };
        trajectories.push(Trajectory {
            grasp: 0,
            pair: [0, 0],
            positions,
            metrics,
            segments: Vec::new(),
            parts: Vec::new(),
            exact: Some(Certificate { min_exact_clearance_m: 0.01, links: ["hand".into(), "floor".into()] }),
        });
    }
    let set = TrajectorySet {
        joints: joints(),
        dt_s: 1.0 / head.fps,
        attempted: episodes,
        valid: episodes,
        rejected: BTreeMap::new(),
        iterations: 0,
        trajectories,
        steps: Vec::new(),
        certificate: None,
    };
    let record = AkrRecord {
        robot: format!("r{}", task % robots),
        handle: "h".into(),
        joints: joints(),
        base: 3,
        arm: 7,
        object: 1,
        tcp_link: "tcp".into(),
        handle_link: "h".into(),
        tip_link: "tip".into(),
        lower: vec![-1.0; DOF],
        upper: vec![1.0; DOF],
        velocity: vec![1.0; DOF],
        acceleration: vec![1.0; DOF],
        weights: vec![1.0; DOF],
        home: vec![0.0; DOF],
        grasps: vec![[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]],
        skip_links: Vec::new(),
        dropped_grasps: Vec::new(),
    };
    let t = TaskData {
        param: param(task, robots),
        record,
        akr_dir: ".".into(),
        models: BTreeMap::new(),
        placement: [1.0, 2.0, 0.4, 1.0, 0.0, 0.0, 0.0],
        goal_placement: [1.0, 2.0, 0.4, 1.0, 0.0, 0.0, 0.0],
        set,
        lineage_digest: String::new(),
        scene_path: ".".into(),
        render: None,
        steps: Vec::new(),
    };
    let mut c = Collected::new(head.pipeline.clone(), head.seed, head.fps);
    c.groups = head.groups.clone();
    c.tasks = vec![t];
    c.episodes = eps;
    c.episodes_before = before;
    c
}

/// The windows `windows` as one (their tasks and episodes in order).
pub fn merge(windows: Vec<Collected>) -> Collected {
    let mut it = windows.into_iter();
    let Some(mut all) = it.next() else { return Collected::new("synthetic".into(), 1, 20.0) };
    for mut w in it {
        let offset = all.tasks.len();
        w.episodes.iter_mut().for_each(|e| e.task += offset);
        all.tasks.append(&mut w.tasks);
        all.episodes.append(&mut w.episodes);
    }
    all
}
