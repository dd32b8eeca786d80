//! Parquet write throughput of the dataset's steps table, in steps per second on one core
//! (Arrow batch assembly plus zstd Parquet encoding to a file). Target (issue 7): at least
//! 1 M steps/s. The trajectories are synthetic but shaped like the planner's: 11-DoF smooth
//! paths of 500 samples, with end-effector and tip poses.

use automoma::base::rng::Rng;
use automoma::model::akr::AkrRecord;
use automoma::outputs::dataset::steps_batch;
use automoma::outputs::episodes::{Collected, Episode, Group, TaskData, TaskParam};
use automoma::outputs::parquet::write_parquet;
use automoma::planning::certify::Certificate;
use automoma::planning::postprocess::Metrics;
use automoma::planning::trajectory::{Trajectory, TrajectorySet};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::collections::BTreeMap;

const EPISODES: usize = 64;
const STEPS: usize = 500;
const N: usize = 11;

fn collected() -> Collected {
    let joints: Vec<String> = (0..N).map(|i| format!("j{i}")).collect();
    let mut rng = Rng::derive(7, 0);
    let mut trajectories = Vec::new();
    let mut episodes = Vec::new();
    for e in 0..EPISODES {
        let mut x = vec![0.0; N];
        let v: Vec<f64> = (0..N).map(|_| rng.uniform(-0.01, 0.01)).collect();
        let positions: Vec<Vec<f64>> = (0..STEPS)
            .map(|t| {
                for d in 0..N {
                    x[d] += v[d] * (t as f64 * 0.01).sin();
                }
                x.clone()
            })
            .collect();
        let pose = |x: &[f64]| [x[0], x[1], 0.8, 1.0, 0.0, 0.0, x[2] * 0.1];
        episodes.push(Episode {
            index: e,
            task: 0,
            group: 0,
            trajectory: e,
            ee: positions.iter().map(|p| pose(p)).collect(),
            tip: positions.iter().map(|_| [1.0, 2.0, 0.4, 1.0, 0.0, 0.0, 0.0]).collect(),
        });
        trajectories.push(Trajectory {
            grasp: 0,
            pair: [0, 0],
            positions,
            metrics: Metrics::default(),
            segments: Vec::new(),
            parts: Vec::new(),
            exact: Some(Certificate { min_exact_clearance_m: 0.01, links: ["hand".into(), "floor".into()] }),
        });
    }
    let record = AkrRecord {
        robot: "r".into(),
        handle: "h".into(),
        joints: joints.clone(),
        base: 3,
        arm: 7,
        object: 1,
        tcp_link: "tcp".into(),
        handle_link: "h".into(),
        tip_link: "tip".into(),
        lower: vec![-1.0; N],
        upper: vec![1.0; N],
        velocity: vec![1.0; N],
        acceleration: vec![1.0; N],
        weights: vec![1.0; N],
        home: vec![0.0; N],
        grasps: vec![[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]],
        skip_links: Vec::new(),
        dropped_grasps: Vec::new(),
    };
    let param: TaskParam = serde_json::from_value(serde_json::json!({
        "id": "t/r/o/s/1", "name": "t", "kind": "open", "robot": "r", "object": "o", "scene": "s", "joint": "j10", "handle": "h",
        "start": 0.0, "goal": 1.0, "trajectories": "trajectories/t", "render": null, "akr": "akr/r/o/h", "esdf": "esdf/s", "scaled_object": "scale_object/o",
        "robot_file": "assets/r.toml", "scene_file": "assets/s.toml" }))
    .unwrap();
    let set = TrajectorySet {
        joints: joints.clone(),
        dt_s: 0.05,
        attempted: EPISODES,
        valid: EPISODES,
        rejected: BTreeMap::new(),
        iterations: 0,
        trajectories,
        steps: Vec::new(),
        certificate: None,
    };
    let task = TaskData {
        steps: Vec::new(),
        param,
        record,
        akr_dir: ".".into(),
        models: BTreeMap::new(),
        placement: [1.0, 2.0, 0.4, 1.0, 0.0, 0.0, 0.0],
        goal_placement: [1.0, 2.0, 0.4, 1.0, 0.0, 0.0, 0.0],
        set,
        lineage_digest: String::new(),
        scene_path: ".".into(),
        render: None,
    };
    Collected {
        pipeline: "bench".into(),
        seed: 1,
        fps: 20.0,
        tasks: vec![task],
        groups: vec![Group {
            name: "r".into(),
            robot: "r".into(),
            joints,
            units: vec!["m".into(); N],
            base: 3,
            arm: 7,
            object: 1,
        }],
        episodes,
    }
}

fn bench(c: &mut Criterion) {
    let col = collected();
    let eps: Vec<&Episode> = col.episodes.iter().collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("steps.parquet");
    let mut g = c.benchmark_group("dataset");
    g.throughput(Throughput::Elements((EPISODES * STEPS) as u64));
    g.sample_size(20);
    g.bench_function("steps_parquet_32k_steps", |b| {
        b.iter(|| {
            let batch = steps_batch(&col, &col.groups[0], &eps);
            write_parquet(&path, &batch, Vec::new(), automoma::stages::dataset::DatasetSettings::default().zstd_level)
                .unwrap()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
