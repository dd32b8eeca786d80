//! The GPU backend's kernel against the CPU backend on a real problem (summit_franka holding the
//! Sektion door's knob in the demo's open kitchen): cost, gradient and Gauss-Newton matrix per
//! configuration agree to f32 tolerance, and both backends plan valid trajectories for the same
//! start/goal pairs; a sequence's join on the GPU backend against the CPU's. Runs on whatever
//! adapter wgpu finds; on a machine
//! without a GPU that is Mesa's software adapter (llvmpipe or lavapipe), which CI provides.

use automoma::engine::stage::{Job, OutputDir, Stage, StageError, StageKind};
use automoma::geometry::collision::Posed;
use automoma::planning::gpu::{Evaluator, plan_pairs_on};
use automoma::planning::pair::{PairJob, plan_pair};
use automoma::planning::problem::{Gn, Scales};
use automoma::planning::task::pairs;
use automoma::planning::trajectory::Planned;
use automoma::stages::ik::{IkRecord, problems_of};
use std::sync::Arc;

mod common;
use common::{Built, scratch};

/// The door in the demo's open kitchen, a few pairs.
fn pipeline() -> String {
    common::pipeline(
        "gpu-parity",
        5,
        &[
            common::SUMMIT_AND_SEKTION,
            common::OPEN_KITCHEN,
            common::DOOR_TASK,
            "[ik]\nseeds = 300\nclusters = 3\n[trajopt]\nmax_pairs = 3\nseeds_per_pair = 1\n[render]\nenabled = false\n",
        ],
    )
}

#[test]
fn gpu_kernel_matches_the_cpu_backend() {
    let Some(gpu) = common::gpu() else { return };
    let dir = scratch("gpu");
    std::fs::write(dir.join("p.toml"), pipeline()).unwrap();
    let built = Built::run(&dir.join("p.toml"), &dir.join("cache"));
    let problems = problems_of(
        &built.input("akr", "akr/summit_franka/sektion/door_right_nob_link"),
        &built.input("akr_spheres", "spheres/akr/summit_franka/sektion/door_right_nob_link"),
        &built.input("robot_spheres", "spheres/robot/summit_franka"),
        &built.input("esdf", "esdf/k/sektion/door_right_joint/0.0..1.2"),
    )
    .unwrap();
    let rec: IkRecord =
        serde_json::from_slice(&built.input("ik", "ik/door/summit_franka/sektion/k/1.2").read("ik.json").unwrap())
            .unwrap();
    let sols = rec
        .grasps
        .iter()
        .find(|g| !g.start.clusters.is_empty() && !g.goal.clusters.is_empty())
        .expect("IK found a grasp with solutions");
    let p = &problems[sols.grasp];
    // Configurations along straight lines between start and goal solutions (near the cabinet,
    // with contacts), plus perturbed ones that collide for sure.
    let mut configs = Vec::new();
    let mut rng = automoma::base::rng::Rng::derive(9, 9);
    for s in &sols.start.clusters {
        for g in &sols.goal.clusters {
            for k in 0..24 {
                let u = k as f64 / 23.0;
                let mut x: Vec<f64> = s.iter().zip(g).map(|(a, b)| a + (b - a) * u).collect();
                if k % 3 == 1 {
                    for v in x.iter_mut().take(10) {
                        *v += 0.3 * rng.normal();
                    }
                    p.clamp(&mut x);
                }
                configs.push(x);
            }
        }
    }
    // The planner's scales (trajopt).
    let s =
        Scales { tip_position: 300.0, tip_rotation: 100.0, collision: 30.0, activation: 0.03, pair_activation: 0.01 };
    let ev = Evaluator::new(&gpu, p, &s).unwrap();
    let got = ev.eval(&configs).unwrap();
    assert_eq!(got.len(), configs.len());
    let n = p.n;
    let (mut posed, mut gn, mut row) = (Posed::default(), Gn::new(n), Vec::new());
    let (mut worst_cost, mut worst_g, mut contacts, mut h_off) = (0.0f64, 0.0f64, 0, 0);
    for (ci, (x, e)) in configs.iter().zip(&got).enumerate() {
        gn.clear();
        p.pose(x, &mut posed);
        p.accumulate(&posed, &s, &mut gn, 0, 1.0, &mut row);
        let scale = 1.0 + gn.cost.abs();
        worst_cost = worst_cost.max((e.cost - gn.cost).abs() / scale);
        let gscale = 1.0 + gn.g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let hscale = 1.0 + gn.h.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut h_ok = true;
        for a in 0..n {
            worst_g = worst_g.max((e.g[a] - gn.g[a]).abs() / gscale);
            for b in 0..n {
                h_ok &= (e.h[a * n + b] - gn.h[a * n + b]).abs() / hscale < 5e-3;
            }
        }
        // H = J^T J counts a contact in full however small its residual, so a clearance within
        // float rounding of the activation distance flips it on one backend: allow a few.
        if !h_ok {
            h_off += 1;
            eprintln!("config {ci}: Gauss-Newton matrices differ (a contact at the activation distance)");
        }
        if gn.cost > 1e-3 {
            contacts += 1;
        }
    }
    eprintln!(
        "{} configurations ({contacts} with cost); worst relative cost error {worst_cost:.2e}, gradient {worst_g:.2e}",
        configs.len()
    );
    assert!(contacts > configs.len() / 4, "the sample exercises the contact terms ({contacts})");
    // Measured on lavapipe and llvmpipe: cost 1.7e-5, gradient 1.1e-3 (relative, f32 against
    // f64). The bounds are about twice and four times that. Configuration 16 has some 440
    // contacts between the chassis and the cabinet: when the kernel updated H per contact the
    // software adapters' loop limit cut that sum short (cost off by 1.0e-4).
    assert!(worst_cost < 3e-5, "cost differs by {worst_cost}");
    assert!(h_off * 20 <= configs.len(), "{h_off} of {} Gauss-Newton matrices differ", configs.len());
    assert!(worst_g < 5e-3, "gradient differs by {worst_g}");

    // Both backends plan the task's start/goal pairs: the GPU's batched optimisation finds valid
    // trajectories too (each checked on the CPU in f64 by the same post-processing), and gives
    // the same ones when run again.
    let cfg = automoma::stages::trajectories::default_config();
    let todo = pairs(&rec.grasps, &p.record.weights, 4);
    let jobs: Vec<PairJob<'_>> = todo
        .iter()
        .enumerate()
        .map(|(k, &(g, i, j))| {
            let sols = rec.grasps.iter().find(|s| s.grasp == g).unwrap();
            PairJob { p: &problems[g], start: &sols.start.clusters[i], goal: &sols.goal.clusters[j], seed: k as u64 }
        })
        .collect();
    let cpu: Vec<_> = jobs.iter().map(|j| plan_pair(j.p, j.start, j.goal, &cfg, 1, j.seed)).collect();
    let on_gpu = plan_pairs_on(&gpu, &jobs, &cfg, 1).unwrap();
    let valid = |r: &[Planned]| r.iter().filter(|(t, _)| t.is_ok()).count();
    eprintln!("pairs {}: valid on the CPU {}, on the GPU {}", jobs.len(), valid(&cpu), valid(&on_gpu));
    // Where both backends find a pair valid, the paths are compared sample by sample (f32
    // against f64 iterations of the same optimiser from the same seed). Retiming may give them
    // different lengths, so each is sampled at 201 points of its own normalised time.
    let at = |path: &[Vec<f64>], u: f64| -> Vec<f64> {
        let t = u * (path.len() - 1) as f64;
        let (k, f) = ((t.floor() as usize).min(path.len() - 2), t - t.floor().min((path.len() - 2) as f64));
        path[k].iter().zip(&path[k + 1]).map(|(a, b)| a + (b - a) * f).collect()
    };
    let mut worst_path = 0.0f64;
    let mut compared = 0;
    for ((c, _), (g, _)) in cpu.iter().zip(&on_gpu) {
        if let (Ok(c), Ok(g)) = (c, g) {
            assert_eq!(c.positions[0], g.positions[0], "the same start");
            assert_eq!(c.positions.last(), g.positions.last(), "the same goal");
            for i in 0..=200 {
                let u = i as f64 / 200.0;
                for (x, y) in at(&c.positions, u).iter().zip(at(&g.positions, u)) {
                    worst_path = worst_path.max((x - y).abs());
                }
            }
            compared += 1;
        }
    }
    eprintln!(
        "{compared} pairs valid on both; lengths {:?}; worst sample difference {worst_path:.3e} (m or rad)",
        cpu.iter()
            .zip(&on_gpu)
            .map(|((c, _), (g, _))| (
                c.as_ref().map(|t| t.positions.len()).ok(),
                g.as_ref().map(|t| t.positions.len()).ok()
            ))
            .collect::<Vec<_>>()
    );
    // Measured on lavapipe: 1.4e-2 over two pairs of the earlier IK; on the pairs of IK on the
    // CPU kernel (2026-12-21), 4.7e-2 against the CPU kernel and 5.5e-2 against the f64
    // reference, over four pairs (the largest sample difference of any joint, one trajectory a
    // few samples longer than the other). The bound is about twice that.
    assert!(compared > 0 && worst_path < 0.1, "{compared} pairs compared, paths differ by {worst_path}");
    // Within a quarter of the CPU's count, at least one either way (f32 may tip a pair).
    let band = (valid(&cpu) / 4).max(1);
    assert!(valid(&cpu) > 0 && valid(&on_gpu) > 0, "both backends plan valid trajectories");
    // Both backends' trajectories through the independent check (exact geometry from the files
    // on disk, limits, the grasp): the planner's output before the pipeline's certificate, so a
    // trajectory may fail it; each backend needs some that pass, in counts within the band.
    let check = common::sektion_check("door_right_joint", "door_right_nob_link");
    let holds = |r: &[Planned], name: &str| {
        r.iter()
            .filter_map(|(t, _)| t.as_ref().ok())
            .filter(|t| {
                let verdict = check.trajectory(&t.positions, cfg.dt_s);
                eprintln!("{name}: grasp {} pair {:?}: {verdict:?}", t.grasp, t.pair);
                verdict.is_ok()
            })
            .count()
    };
    let (exact_cpu, exact_gpu) = (holds(&cpu, "CPU"), holds(&on_gpu, "GPU"));
    assert!(exact_cpu > 0 && exact_gpu > 0, "independently valid: CPU {exact_cpu}, GPU {exact_gpu}");
    assert!(exact_gpu.abs_diff(exact_cpu) <= band, "independently valid: CPU {exact_cpu}, GPU {exact_gpu}");
    assert!(valid(&on_gpu).abs_diff(valid(&cpu)) <= band, "valid: CPU {}, GPU {}", valid(&cpu), valid(&on_gpu));
    let again = plan_pairs_on(&gpu, &jobs, &cfg, 1).unwrap();
    assert_eq!(again, on_gpu, "the GPU backend repeats itself");
    drop(built);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The cabinet fetch's settings (`common::FETCH_TASK`): a few pairs a step, no renders.
const FETCH_SETTINGS: &str = r#"
[ik]
seeds = 400
clusters = 3
[trajopt]
max_pairs = 4
seeds_per_pair = 1
[render]
enabled = false
"#;

/// The planner stage with its steps on the CPU and a sequence's join (the artefacts with a
/// `steps` parameter) on the device: the join's transitions alone go to the software adapter,
/// which keeps the test short. Its backend is the device's, so its keys are its own.
struct JoinOnDevice {
    cpu: Arc<dyn Stage>,
    device: Arc<dyn Stage>,
}

impl Stage for JoinOnDevice {
    fn kind(&self) -> StageKind {
        self.cpu.kind()
    }
    fn version(&self) -> u32 {
        self.cpu.version()
    }
    fn device_bound(&self) -> bool {
        true
    }
    fn backend(&self) -> Option<String> {
        self.device.backend()
    }
    fn run(&self, job: &Job<'_>, out: &OutputDir) -> Result<(), StageError> {
        match job.params.get("steps") {
            Some(_) => self.device.run(job, out),
            None => self.cpu.run(job, out),
        }
    }
    fn tally(&self) -> Option<&'static str> {
        self.cpu.tally()
    }
}

#[test]
fn a_sequence_is_joined_on_the_gpu_backend() {
    let Some(gpu) = common::gpu() else { return };
    let dir = scratch("gpu-join");
    std::fs::write(
        dir.join("p.toml"),
        common::pipeline(
            "gpu-join",
            5,
            &[common::SUMMIT_AND_SEKTION, common::CABINET_WITH_CAN, common::FETCH_TASK, FETCH_SETTINGS],
        ),
    )
    .unwrap();
    let cpu = Built::run(&dir.join("p.toml"), &dir.join("cpu"));
    let stages = automoma::stages::registry();
    let kind = stages.kind("trajectories").expect("the planner stage");
    let cpu_stage = Arc::clone(stages.get(kind).expect("registered"));
    let registry = stages
        .with(Arc::new(JoinOnDevice { cpu: cpu_stage, device: automoma::stages::trajectories::on(Arc::new(gpu)) }));
    let on_device = Built::run_with(&dir.join("p.toml"), &dir.join("gpu"), &registry);
    let id = "trajectories/fetch/summit_franka/k";
    let read = |b: &Built| automoma::stages::trajectories::read_set(&b.input("trajectories", id)).unwrap();
    let (c, g) = (read(&cpu), read(&on_device));
    eprintln!(
        "chains: CPU {} of {} ({:?}), device {} of {} ({:?})",
        c.valid, c.attempted, c.rejected, g.valid, g.attempted, g.rejected
    );
    // The same steps (on the CPU both times) give the same chains to join.
    assert_eq!(c.attempted, g.attempted);
    assert!(g.valid > 0 && g.valid.abs_diff(c.valid) <= 1, "joined: CPU {}, device {}", c.valid, g.valid);
    // Every chain the device joined holds against the exact geometry (the join asks before it
    // takes a transition; the certificate records what it found).
    let cert = g.certificate.as_ref().expect("a certificate");
    assert!(cert.penetrations.is_empty(), "{:?}", cert.penetrations);
    // The transitions ran on the device: f32 on the device and on the CPU's kernel round
    // differently, so a joined path differs in its bits, and only slightly.
    let (mut worst, mut compared, mut differ) = (0.0f64, 0, false);
    for a in &c.trajectories {
        let Some(b) = g.trajectories.iter().find(|b| b.pair == a.pair && b.positions.len() == a.positions.len()) else {
            continue;
        };
        compared += 1;
        differ |= a.positions != b.positions;
        for (x, y) in a.positions.iter().zip(&b.positions) {
            worst = x.iter().zip(y).map(|(u, v)| (u - v).abs()).fold(worst, f64::max);
        }
    }
    eprintln!("{compared} chains of the same length compared; worst sample difference {worst:.3e} (m or rad)");
    assert!(compared > 0 && differ, "{compared} compared; the device's paths differ: {differ}");
    assert!(worst < 0.1, "joined paths differ by {worst}");
    drop((cpu, on_device));
    let _ = std::fs::remove_dir_all(&dir);
}
