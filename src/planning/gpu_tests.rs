//! The GPU backend's unit tests: the kernel's loop bound, wgpu's refusals as errors, a frozen
//! problem (an object left standing) evaluated and optimised on the device.

use super::*;
use crate::planning::fixture::{SCALES, problem_with, spheres, traj_config};
use crate::planning::trajopt::{Evaluator as OnCpu, initial, optimise};

#[test]
fn the_loop_bound_counts_spheres_pairs_and_ancestors() {
    // A mobile manipulator holding a cabinet's handle: 11 DoF, 40 joints, a 136-sphere
    // chassis paired with a 64-sphere cabinet body, a few hundred spheres in all.
    let mut spheres = vec![8; 40];
    spheres[4] = 136;
    spheres[37] = 64;
    let shape = |spheres: Vec<usize>, pairs| Shape {
        dof: 11,
        joints: 40,
        above: (0..spheres.len()).map(|l| l.min(11)).collect(),
        spheres,
        pairs,
    };
    let held = shape(spheres.clone(), vec![(4, 37), (8, 37), (4, 27)]);
    let n = held.loop_iterations();
    // main: 40 + 80 + 133 + 6 * (16 + 11 + 132) + sum over links (4 + 4 s + a + a^2).
    let world: usize = (0..40).map(|l| 4 + 4 * spheres[l] + l.min(11) + l.min(11).pow(2)).sum();
    assert_eq!(n, 40 + 80 + 133 + 954 + world);
    assert!(n < SOFTWARE_LOOP_LIMIT / 4, "{n}");
    // Two 800-sphere links paired: one chunk of one against the other passes the limit.
    let mut big = spheres;
    big[4] = 800;
    big[37] = 800;
    let n = shape(big, vec![(4, 37)]).loop_iterations();
    assert_eq!(n, 200 * 801 + 133 + 22 + 22 + 22 * 22);
    assert!(n > SOFTWARE_LOOP_LIMIT);
}

#[test]
fn what_wgpu_refuses_is_an_error_not_a_panic() {
    let gpu = Gpu::new(true).expect("a wgpu adapter (Mesa's software ones will do)");
    let e = gpu
        .checked("compiling a broken shader", || {
            gpu.device().create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some("broken"),
                source: wgpu::ShaderSource::Wgsl("fn main( {".into()),
            })
        })
        .expect_err("the shader is refused");
    let text = e.to_string();
    assert!(text.contains("compiling a broken shader") && text.contains(&gpu.adapter), "{text}");
    // The device is still usable: a valid shader compiles without error.
    gpu.checked("compiling a shader", || {
        gpu.device().create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("ok"),
            source: wgpu::ShaderSource::Wgsl("@compute @workgroup_size(1) fn main() {}".into()),
        })
    })
    .expect("a valid shader");
}

#[test]
fn a_problem_with_its_object_frozen_is_evaluated_and_optimised_on_the_device() {
    let gpu = Arc::new(Gpu::new(true).expect("a wgpu adapter (Mesa's software ones will do)"));
    // The fixture's handle left standing where the hinge held it at 0.4 rad, as grasp switching
    // and a sequence's transitions leave an object (see `Problem::freeze`).
    let mut robot = spheres(&[("base", [0.3, 0.0, 0.45, 0.15]), ("pitch", [0.2, 0.0, 0.0, 0.08])]);
    robot.pairs = vec![Vec::new()];
    let p = problem_with(&[0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], robot);
    let held = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.4];
    let frozen = crate::planning::switch::frozen_at(&p, &p, &held);
    let mut rng = crate::base::rng::Rng::derive(3, 1);
    let configs: Vec<Vec<f64>> = (0..400)
        .map(|_| {
            let mut x: Vec<f64> = (0..p.n).map(|d| rng.uniform(p.lower[d], p.upper[d]) * 0.1).collect();
            x[0] = rng.uniform(-0.5, 1.2);
            x
        })
        .collect();
    let got = Evaluator::new(&gpu, &frozen, &SCALES).expect("a frozen problem uploads").eval(&configs).unwrap();
    let (mut posed, mut gn, mut row) =
        (crate::geometry::collision::Posed::default(), crate::planning::problem::Gn::new(p.n), Vec::new());
    let (mut worst_cost, mut worst_g, mut touching) = (0.0f64, 0.0f64, 0);
    for (x, e) in configs.iter().zip(&got) {
        gn.clear();
        frozen.pose(x, &mut posed);
        frozen.accumulate(&posed, &SCALES, &mut gn, 0, 1.0, &mut row);
        touching += usize::from(gn.cost > 1e-6);
        worst_cost = worst_cost.max((e.cost - gn.cost).abs() / (1.0 + gn.cost.abs()));
        let gscale = 1.0 + gn.g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (a, b) in e.g.iter().zip(&gn.g) {
            worst_g = worst_g.max((a - b).abs() / gscale);
        }
    }
    eprintln!("{touching} of {} touching; worst relative cost {worst_cost:.2e}, gradient {worst_g:.2e}", configs.len());
    assert!(touching > 20, "the sample exercises the contact terms ({touching})");
    assert!(worst_cost < 3e-5 && worst_g < 5e-3, "cost {worst_cost:e}, gradient {worst_g:e}");

    // A move with the object standing, optimised on the device through the stage's `Run` and on
    // the CPU in f64: the same optimiser from the same line, f32 against f64 terms.
    let cpu = TrajConfig { evaluator: OnCpu::Reference, ..traj_config(16, 100) };
    let run = Arc::new(Run::new(Arc::clone(&gpu)));
    let on_device = TrajConfig { device: Some(run.clone()), ..cpu.clone() };
    let goal = [1.05, 0.3, 0.2, 0.3, -0.2, 0.1, 0.4];
    let line = initial(&frozen, &held, &goal, 16, None);
    let (mut a, mut b) = (line.clone(), line.clone());
    let (ia, ib) = (optimise(&frozen, &mut a, &cpu), optimise(&frozen, &mut b, &on_device));
    assert_eq!(run.failure(), None, "the device evaluated every iteration");
    let moved = a.iter().zip(&line).flat_map(|(x, y)| x.iter().zip(y).map(|(u, v)| (u - v).abs())).fold(0.0, f64::max);
    let apart = a.iter().zip(&b).flat_map(|(x, y)| x.iter().zip(y).map(|(u, v)| (u - v).abs())).fold(0.0, f64::max);
    eprintln!(
        "iterations: CPU {ia}, device {ib}; the optimiser moved the line by {moved:.3e}, the two differ by {apart:.3e}"
    );
    assert!(moved > 1e-3, "the optimisation did something ({moved})");
    // Measured on lavapipe: 8 iterations each, 5.9e-2 moved, 7.4e-7 apart.
    assert!(apart < 1e-4, "the device's path differs by {apart} (the CPU moved {moved})");
}
