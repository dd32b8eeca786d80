//! The blocked f32 kernel against the f64 reference on real problems: summit_franka holding the
//! Sektion door's knob and its top drawer's handle in the demo's open kitchen (the demo's and
//! the benchmark's AKRs). Per grasp with IK solutions, 10,000 configurations near where the
//! planner works: cost, gradient and Gauss-Newton matrix agree to f32 tolerance (but where
//! rounding flips a culling or activation threshold, at most 1 % of them), and the
//! portable copy gives the same bits as the one dispatched here (AVX2 or AVX-512). Then both
//! evaluators plan the same start/goal pairs and every trajectory passes the same f64 checks.

use automoma::base::rng::Rng;
use automoma::geometry::collision::Posed;
use automoma::planning::kernel::Kernel;
use automoma::planning::pair::plan_pair;
use automoma::planning::problem::{Gn, Problem, Scales};
use automoma::planning::trajopt::{Evaluator, TrajConfig};
use automoma::stages::ik::{IkRecord, problems_of};

mod common;
use common::{Built, scratch};

const SCALES: Scales =
    Scales { tip_position: 300.0, tip_rotation: 100.0, collision: 30.0, activation: 0.03, pair_activation: 0.01 };

fn pipeline() -> String {
    common::pipeline(
        "kernel-parity",
        5,
        &[
            common::SUMMIT_AND_SEKTION,
            common::OPEN_KITCHEN,
            common::DOOR_TASK,
            common::DRAWER_TASK,
            "[ik]\nseeds = 300\nclusters = 3\n[trajopt]\nmax_pairs = 3\nseeds_per_pair = 1\n[render]\nenabled = false\n",
        ],
    )
}

/// 10,000 configurations: along every start-goal line, a third of them perturbed (these collide),
/// the rest random perturbations of points on the lines.
fn configs(p: &Problem, starts: &[Vec<f64>], goals: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let mut rng = Rng::derive(9, 9);
    let mut out = Vec::new();
    while out.len() < 10_000 {
        for s in starts {
            for g in goals {
                let u = rng.uniform(0.0, 1.0);
                let mut x: Vec<f64> = s.iter().zip(g).map(|(a, b)| a + (b - a) * u).collect();
                let sigma = [0.0, 0.05, 0.3][out.len() % 3];
                for v in x.iter_mut() {
                    *v += sigma * rng.normal();
                }
                p.clamp(&mut x);
                out.push(x);
            }
        }
    }
    out.truncate(10_000);
    out
}

/// Relative cost and gradient errors per configuration (sorted), and how many H differ.
fn compare(p: &Problem, k: &Kernel, xs: &[Vec<f64>]) -> (Vec<f64>, Vec<f64>, usize, usize) {
    let n = p.n;
    let (mut posed, mut gn, mut row) = (Posed::default(), Gn::new(n), Vec::new());
    let (mut ec, mut eg, mut h_off, mut contacts) = (Vec::new(), Vec::new(), 0, 0);
    let costs = k.costs(xs);
    k.terms(xs, &mut |i, c, g, h| {
        gn.clear();
        p.pose(&xs[i], &mut posed);
        p.accumulate(&posed, &SCALES, &mut gn, 0, 1.0, &mut row);
        let scale = 1.0 + gn.cost.abs();
        ec.push(((c - gn.cost).abs() / scale).max((costs[i] - gn.cost).abs() / scale));
        let gscale = 1.0 + gn.g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let hscale = 1.0 + gn.h.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        eg.push(g.iter().zip(&gn.g).fold(0.0f64, |m, (a, b)| m.max((a - b).abs() / gscale)));
        // H = J^T J counts a contact in full however small its residual, so a clearance within
        // f32 rounding of the activation distance flips it: such configurations are counted.
        if (0..n * n).any(|e| (h[e] - gn.h[e]).abs() / hscale > 1e-3) {
            h_off += 1;
        }
        contacts += usize::from(gn.cost > 1e-3);
    });
    ec.sort_by(f64::total_cmp);
    eg.sort_by(f64::total_cmp);
    (ec, eg, h_off, contacts)
}

#[test]
fn the_kernel_matches_the_f64_reference_on_the_demos_door_and_drawer() {
    let dir = scratch("kernel");
    std::fs::write(dir.join("p.toml"), pipeline()).unwrap();
    let built = Built::run(&dir.join("p.toml"), &dir.join("cache"));
    let mut planned = [0usize; 2];
    for (task, handle, joint, goal) in [
        ("door", "door_right_nob_link", "door_right_joint", "0.0..1.2"),
        ("drawer", "drawer_handle_top", "drawer_top_joint", "0.0..0.3"),
    ] {
        let problems = problems_of(
            &built.input("akr", &format!("akr/summit_franka/sektion/{handle}")),
            &built.input("akr_spheres", &format!("spheres/akr/summit_franka/sektion/{handle}")),
            &built.input("robot_spheres", "spheres/robot/summit_franka"),
            &built.input("esdf", &format!("esdf/k/sektion/{joint}/{goal}")),
        )
        .unwrap();
        let goal_value = goal.split("..").nth(1).unwrap();
        let rec: IkRecord = serde_json::from_slice(
            &built.input("ik", &format!("ik/{task}/summit_franka/sektion/k/{goal_value}")).read("ik.json").unwrap(),
        )
        .unwrap();
        let mut checked = 0;
        for sols in rec.grasps.iter().filter(|g| !g.start.clusters.is_empty() && !g.goal.clusters.is_empty()) {
            let p = &problems[sols.grasp];
            let k = Kernel::new(p, &SCALES).expect("the problem compiles");
            let xs = configs(p, &sols.start.clusters, &sols.goal.clusters);
            let (ec, eg, h_off, contacts) = compare(p, &k, &xs);
            let at = |e: &[f64], q: f64| e[((e.len() - 1) as f64 * q) as usize];
            let (c99, g99) = (at(&ec, 0.99), at(&eg, 0.99));
            eprintln!(
                "{task} grasp {}: {} of {} joints kept; {contacts} of {} with cost; relative cost error median {:.1e}, 99 % {c99:.1e}, max {:.1e}; gradient median {:.1e}, 99 % {g99:.1e}, max {:.1e}; {h_off} H differ",
                sols.grasp,
                k.chain_joints(),
                p.model_joints(),
                xs.len(),
                at(&ec, 0.5),
                at(&ec, 1.0),
                at(&eg, 0.5),
                at(&eg, 1.0),
            );
            assert!(contacts > xs.len() / 4, "the sample exercises the contact terms ({contacts})");
            // f32 has 24 bits; positions are relative to a centre near the robot, so a residual
            // carries about 1e-7 m of rounding before the 300 /m tip scale. Costs within 1e-4 and
            // gradients within 1e-3 of their scale at 99 % of configurations; the rest are
            // configurations where f32 rounding flips a threshold (a link's bound against the
            // activation distance, a contact at it), which moves a whole link's contacts in or
            // out: at most 1 % of them, as for H.
            assert!(c99 < 1e-4, "cost differs by {c99} at the 99th percentile");
            assert!(g99 < 1e-3, "gradient differs by {g99} at the 99th percentile");
            assert!(h_off * 100 <= xs.len(), "{h_off} of {} Gauss-Newton matrices differ", xs.len());
            let bits = |k: &Kernel| {
                let mut out = Vec::new();
                k.terms(&xs[..512], &mut |_, c, g, h| out.extend([c].iter().chain(g).chain(h).map(|v| v.to_bits())));
                out
            };
            assert_eq!(bits(&k), bits(&k.clone().portable()), "the dispatched copy and the portable one differ");
            // Both evaluators plan the lines between clusters; every result passed the f64 checks.
            for ev in [Evaluator::Kernel, Evaluator::Reference] {
                let cfg = TrajConfig { evaluator: ev, ..automoma::stages::trajectories::default_config() };
                for (s, g) in sols.start.clusters.iter().zip(&sols.goal.clusters) {
                    let ok = plan_pair(p, s, g, &cfg, 2, 3).0.is_ok();
                    planned[usize::from(ev == Evaluator::Reference)] += usize::from(ok);
                }
            }
            checked += 1;
        }
        assert!(checked > 0, "{task}: no grasp with IK solutions");
    }
    eprintln!("valid trajectories: kernel {}, f64 reference {}", planned[0], planned[1]);
    assert!(planned[0] > 0 && planned[0] * 10 >= planned[1] * 7, "kernel {planned:?}");
}
