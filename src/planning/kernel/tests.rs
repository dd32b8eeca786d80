//! The kernel against the f64 reference ([`Problem::cost`], [`Problem::accumulate`]) on the
//! planning fixture, and its copies against each other.

use super::Kernel;
use crate::base::rng::Rng;
use crate::geometry::collision::Posed;
use crate::planning::fixture::{SCALES, problem, problem_with, spheres};
use crate::planning::problem::{Gn, Problem, Scales};

/// Reference cost, gradient and Gauss-Newton matrix at `x`.
fn reference(p: &Problem, x: &[f64], s: &Scales) -> (f64, f64, Vec<f64>, Vec<f64>) {
    let (mut posed, mut gn, mut row) = (Posed::default(), Gn::new(p.n), Vec::new());
    p.pose(x, &mut posed);
    p.accumulate(&posed, s, &mut gn, 0, 1.0, &mut row);
    (p.cost(&posed, s), gn.cost, gn.g, gn.h)
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Configurations around the fixture's start, near the wall and the tip's reference.
fn configs(p: &Problem, count: usize) -> Vec<Vec<f64>> {
    let mut rng = Rng::derive(11, 0);
    (0..count)
        .map(|_| {
            let mut x: Vec<f64> = (0..p.n).map(|d| rng.uniform(p.lower[d], p.upper[d]) * 0.1).collect();
            x[0] = rng.uniform(-0.5, 0.9);
            x
        })
        .collect()
}

/// Largest relative differences of cost, gradient and H between the kernel and the reference.
fn worst(p: &Problem, k: &Kernel, xs: &[Vec<f64>], s: &Scales) -> [f64; 3] {
    let costs = k.costs(xs);
    let mut w = [0.0f64; 3];
    k.terms(xs, &mut |i, c, g, h| {
        let (rc, rc2, rg, rh) = reference(p, &xs[i], s);
        assert!((rc - rc2).abs() <= 1e-9 * rc.max(1.0), "the reference's two costs agree");
        let rel = |d: f64, s: f64| d / s.max(1.0);
        w[0] = w[0].max(rel((c - rc).abs(), rc)).max(rel((costs[i] - rc).abs(), rc));
        let dg: Vec<f64> = g.iter().zip(&rg).map(|(a, b)| a - b).collect();
        let dh: Vec<f64> = h.iter().zip(&rh).map(|(a, b)| a - b).collect();
        w[1] = w[1].max(rel(norm(&dg), norm(&rg)));
        w[2] = w[2].max(rel(norm(&dh), norm(&rh)));
    });
    w
}

#[test]
fn the_kernel_gives_the_references_cost_gradient_and_gauss_newton_terms() {
    let mut x0 = vec![0.0; 7];
    x0[0] = 0.5;
    let p = problem(&x0);
    let k = Kernel::new(&p, &SCALES).expect("the fixture compiles");
    assert_eq!(k.chain_joints(), 7, "three base joints, three arm joints, the hinge");
    let xs = configs(&p, 2000);
    // Some configurations touch the wall (contacts), all have tip residuals.
    let touching = xs.iter().filter(|x| reference(&p, x, &SCALES).0 > 1e3).count();
    assert!(touching > 100, "{touching}");
    let [c, g, h] = worst(&p, &k, &xs, &SCALES);
    eprintln!("{touching} of {} touching; worst relative: cost {c:e}, gradient {g:e}, H {h:e}", xs.len());
    // f32 carries 24 bits: positions of a few metres to about 0.3 um, which after the residual
    // scales (300 per metre) and squaring stays within 1e-4 of a cost; gradients and H, sums
    // of many such terms, within 1e-3 of their norms.
    assert!(c < 1e-4 && g < 1e-3 && h < 1e-3, "cost {c:e}, gradient {g:e}, H {h:e}");
}

#[test]
fn sphere_pairs_between_bodies_and_on_one_body_match_the_reference() {
    // Spheres on the base, the pitch link and the reach link; pairs base-reach (two bodies),
    // pitch-reach (two bodies, the reach slides along the pitch link) and reach-tcp (one body).
    let mut robot = spheres(&[
        ("base", [0.3, 0.0, 0.45, 0.15]),
        ("pitch", [0.2, 0.0, 0.0, 0.08]),
        ("reach", [0.4, 0.0, 0.0, 0.05]),
        ("tcp", [-0.1, 0.0, 0.0, 0.05]),
    ]);
    let pair = |a: &str, b: &str| (a.to_string(), b.to_string());
    robot.pairs = vec![vec![pair("base", "reach"), pair("pitch", "reach"), pair("reach", "tcp")]];
    let p = problem_with(&[0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], robot);
    // The three, and the handle (an object link the hinge moves) against the base and pitch.
    assert_eq!(p.body.pair_count(), 5);
    // Collision terms alone (no tip residual to hide them).
    let only = Scales { tip_position: 0.0, tip_rotation: 0.0, ..SCALES };
    let k = Kernel::new(&p, &only).unwrap();
    let xs = configs(&p, 2000);
    let hits = xs.iter().filter(|x| reference(&p, x, &only).0 > 1e-6).count();
    assert!(hits > 200, "{hits} configurations with contacts");
    let [c, g, h] = worst(&p, &k, &xs, &only);
    eprintln!("with pairs, worst relative: cost {c:e}, gradient {g:e}, H {h:e}");
    assert!(c < 1e-4 && g < 1e-3 && h < 1e-3, "cost {c:e}, gradient {g:e}, H {h:e}");
}

#[test]
fn a_problem_with_its_object_frozen_matches_the_reference() {
    // The pairs fixture's handle (an object link the hinge moves) left standing where the hinge
    // held it at 0.4 rad, as grasp switching and a sequence's transitions leave an object: the
    // kernel compiles the frozen links onto the root body and gives the reference's terms.
    let mut robot = spheres(&[("base", [0.3, 0.0, 0.45, 0.15]), ("pitch", [0.2, 0.0, 0.0, 0.08])]);
    robot.pairs = vec![Vec::new()];
    let p = problem_with(&[0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], robot);
    let held = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.4];
    let frozen = crate::planning::switch::frozen_at(&p, &p, &held);
    let k = Kernel::new(&frozen, &SCALES).expect("a frozen problem compiles");
    // The hinge moves nothing now: one joint fewer on the chain.
    assert_eq!(k.chain_joints(), 6);
    let xs = configs(&frozen, 2000);
    let hits = xs.iter().filter(|x| reference(&frozen, x, &SCALES).0 > 1e-6).count();
    assert!(hits > 50, "{hits} configurations with contacts (70 when written)");
    let [c, g, h] = worst(&frozen, &k, &xs, &SCALES);
    eprintln!("frozen, worst relative: cost {c:e}, gradient {g:e}, H {h:e}");
    assert!(c < 1e-4 && g < 1e-3 && h < 1e-3, "cost {c:e}, gradient {g:e}, H {h:e}");
    // The frozen handle stands where the hinge put it, whatever the hinge's DoF says.
    let handle = p.model.link("object/handle").unwrap();
    let (mut a, mut b) = (Posed::default(), Posed::default());
    p.pose(&held, &mut a);
    frozen.pose(&[0.5, 0.0, 0.0, 0.0, 0.0, 0.0, -0.3], &mut b);
    assert_eq!(a.poses[handle], b.poses[handle]);
}

#[test]
fn the_kernels_copies_give_the_same_bits() {
    let p = problem(&[0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let k = Kernel::new(&p, &SCALES).unwrap();
    let xs = configs(&p, 200);
    let collect = |k: &Kernel| {
        let mut out = Vec::new();
        k.terms(&xs, &mut |_, c, g, h| out.extend([c].iter().chain(g).chain(h).map(|v| v.to_bits())));
        out.extend(k.costs(&xs).iter().map(|v| v.to_bits()));
        out
    };
    assert_eq!(collect(&k), collect(&k.clone().portable()));
}

#[test]
fn the_rotation_log_is_right_near_zero_and_near_pi() {
    use nalgebra::{Rotation3, Vector3};
    use std::f64::consts::PI;
    for (axis, angle) in
        [((1.0, 2.0, 3.0), 1e-5), ((0.3, -1.0, 0.2), 1.0), ((1.0, 0.0, 0.0), PI - 2e-3), ((0.2, 0.9, -0.4), PI - 1e-4)]
    {
        let a = Vector3::new(axis.0, axis.1, axis.2).normalize() * angle;
        let r = Rotation3::new(a);
        let m = [0, 1, 2].map(|i| [0, 1, 2].map(|j| r[(i, j)] as f32));
        let v = super::block::log_rotation(&m);
        let d = (Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64) - a).norm();
        assert!(d < 1e-3, "{axis:?} {angle}: {v:?} against {a:?}");
    }
}
