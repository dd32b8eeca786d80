//! The planner's inner loop on the CPU backend, on a real task (summit_franka opens the Sektion
//! door in the demo's open kitchen): per configuration, FK with sphere placement, the cost
//! (tip pose, ESDF lookups, floor, self- and robot-object collision), and the cost with its
//! Gauss-Newton terms (what each LM iteration evaluates), on the CPU and as one batch on the GPU
//! backend's kernel; then one whole trajectory
//! optimisation of a start/goal pair. Configurations are the waypoints of planned trajectories,
//! so they sit where the planner works: near the cabinet, with contacts to evaluate.
//! Rows: the f64 reference (`fk_and_spheres`, `cost`, `cost_and_gauss_newton_terms`), the
//! blocked f32 kernel (`kernel_*`), one trajectory on each.
//! Anchor measured on this machine (issue 6): VAMP's sphere FK plus collision check for the Panda
//! (59 spheres) takes 232 ns per configuration.

use automoma::geometry::collision::Posed;
use automoma::planning::problem::{Gn, Scales};
use automoma::stages::ik::{IkRecord, problems_of};
use automoma::stages::trajectories::read_set;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::path::Path;

#[path = "../tests/common/mod.rs"]
mod common;
use common::Built;

/// The door in the demo's open kitchen.
fn pipeline() -> String {
    common::pipeline(
        "planner-bench",
        3,
        &[
            common::SUMMIT_AND_SEKTION,
            common::OPEN_KITCHEN,
            common::DOOR_TASK,
            "[ik]\nseeds = 600\nclusters = 4\n[trajopt]\nmax_pairs = 8\nseeds_per_pair = 1\n[render]\nenabled = false\n",
        ],
    )
}

fn bench(c: &mut Criterion) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/automoma-bench/planner");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("p.toml"), pipeline()).unwrap();
    let built = Built::run(&dir.join("p.toml"), &dir.join("cache"));
    let problems = problems_of(
        &built.input("akr", "akr/summit_franka/sektion/door_right_nob_link"),
        &built.input("akr_spheres", "spheres/akr/summit_franka/sektion/door_right_nob_link"),
        &built.input("robot_spheres", "spheres/robot/summit_franka"),
        &built.input("esdf", "esdf/k/sektion/door_right_joint/0.0..1.2"),
    )
    .unwrap();
    let set = read_set(&built.input("trajectories", "trajectories/door/summit_franka/sektion/k/1.2")).unwrap();
    assert!(!set.trajectories.is_empty(), "the bench task planned nothing");
    let t0 = &set.trajectories[0];
    let p = &problems[t0.grasp];
    let configs: Vec<Vec<f64>> = set
        .trajectories
        .iter()
        .filter(|t| t.grasp == t0.grasp)
        .flat_map(|t| t.positions.iter().cloned())
        .take(1024)
        .collect();
    let s =
        Scales { tip_position: 300.0, tip_rotation: 100.0, collision: 30.0, activation: 0.03, pair_activation: 0.01 };
    eprintln!(
        "{} configurations; {} spheres, {} link pairs checked",
        configs.len(),
        p.body.sphere_count(),
        p.body.pair_count()
    );

    let mut g = c.benchmark_group("planner_per_configuration");
    g.throughput(Throughput::Elements(configs.len() as u64));
    let mut posed = Posed::default();
    g.bench_function("fk_and_spheres", |b| {
        b.iter(|| {
            for x in &configs {
                p.pose(x, &mut posed);
            }
            posed.centres.len()
        })
    });
    g.bench_function("cost", |b| {
        b.iter(|| {
            configs
                .iter()
                .map(|x| {
                    p.pose(x, &mut posed);
                    p.cost(&posed, &s)
                })
                .sum::<f64>()
        })
    });
    let mut gn = Gn::new(p.n);
    let mut row = Vec::new();
    g.bench_function("cost_and_gauss_newton_terms", |b| {
        b.iter(|| {
            for x in &configs {
                gn.clear();
                p.pose(x, &mut posed);
                p.accumulate(&posed, &s, &mut gn, 0, 1.0, &mut row);
            }
            gn.cost
        })
    });
    // The blocked f32 kernel (pruned chain, 16 lanes) on the same configurations.
    let kernel = automoma::planning::kernel::Kernel::new(p, &s).expect("the door problem compiles");
    eprintln!("kernel: {} chain joints of {} in the AKR", kernel.chain_joints(), p.model_joints());
    g.bench_function("kernel_cost", |b| b.iter(|| kernel.costs(&configs).iter().sum::<f64>()));
    g.bench_function("kernel_cost_and_gauss_newton_terms", |b| {
        b.iter(|| {
            let mut total = 0.0;
            kernel.terms(&configs, &mut |_, c, _, _| total += c);
            total
        })
    });
    // The same evaluation as one batch on the GPU backend's kernel (whatever adapter wgpu
    // finds; on a machine without a GPU, Mesa's software one).
    match automoma::planning::gpu::Gpu::new(true) {
        Ok(gpu) => {
            eprintln!("adapter: {}", gpu.adapter);
            let ev = automoma::planning::gpu::Evaluator::new(&gpu, p, &s).unwrap();
            g.bench_function("gpu_cost_and_gauss_newton_terms_batch", |b| b.iter(|| ev.eval(&configs).unwrap().len()));
        }
        Err(e) => eprintln!("no GPU evaluation: {e}"),
    }
    g.finish();

    // One trajectory optimisation, straight-line seed to post-processed result.
    let ik: IkRecord =
        serde_json::from_slice(&built.input("ik", "ik/door/summit_franka/sektion/k/1.2").read("ik.json").unwrap())
            .unwrap();
    let sols = ik.grasps.iter().find(|s| s.grasp == t0.grasp).unwrap();
    let (start, goal) = (&sols.start.clusters[t0.pair[0]], &sols.goal.clusters[t0.pair[1]]);
    let cfg = automoma::stages::trajectories::default_config();
    let mut g = c.benchmark_group("planner_per_trajectory");
    g.sample_size(20);
    g.bench_function("plan_pair_one_thread", |b| {
        b.iter(|| automoma::planning::pair::plan_pair(p, start, goal, &cfg, 1, 1).1)
    });
    let reference = automoma::planning::trajopt::TrajConfig {
        evaluator: automoma::planning::trajopt::Evaluator::Reference,
        ..cfg.clone()
    };
    g.bench_function("plan_pair_one_thread_f64_reference", |b| {
        b.iter(|| automoma::planning::pair::plan_pair(p, start, goal, &reference, 1, 1).1)
    });
    g.finish();
    drop(built);
}

criterion_group!(benches, bench);
criterion_main!(benches);
