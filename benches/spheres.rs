//! Sphere fitting for a whole robot (summit_franka's planning model: every link with collision
//! geometry), and self-collision pair selection over 1,000 sampled configurations.
//! Target (issue 4): fitting under 1 s on the 2-core machine.

use automoma::geometry::spheres::{fit_model, flatten, select_pairs};
use automoma::model::robot::Robot;
use automoma::stages::spheres::SpheresSettings;
use criterion::{Criterion, criterion_group, criterion_main};
use std::path::Path;

fn bench(c: &mut Criterion) {
    let r = Robot::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/robots/summit_franka.toml")).unwrap();
    let s = SpheresSettings::default().fit();
    let fits = fit_model(&r.planned, &s, 1).unwrap();
    let spheres = flatten(&fits);
    eprintln!("summit_franka: {} links fitted, {} spheres", fits.len(), spheres.len());
    let mut g = c.benchmark_group("spheres");
    g.sample_size(10);
    g.bench_function("fit_summit_franka", |b| b.iter(|| fit_model(&r.planned, &s, 1).unwrap()));
    g.bench_function("select_pairs_summit_franka_1000", |b| {
        b.iter(|| select_pairs(&r.planned, &spheres, &r.home, 1000, 5))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
