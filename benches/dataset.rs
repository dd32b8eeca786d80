//! Parquet write throughput of the dataset's steps table, in steps per second on one core
//! (Arrow batch assembly plus zstd Parquet encoding to a file). Target (issue 7): at least
//! 1 M steps/s. The trajectories are synthetic but shaped like the planner's: 11-DoF smooth
//! paths of 500 samples, with end-effector and tip poses.

use automoma::outputs::episodes::Episode;
use automoma::outputs::parquet::write_parquet;
use automoma::outputs::synthetic;
use automoma::outputs::tables::steps_batch;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

const EPISODES: usize = 64;
const STEPS: usize = 500;

fn bench(c: &mut Criterion) {
    let col = synthetic::window(&synthetic::head(1), 0, EPISODES, STEPS, 0);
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
