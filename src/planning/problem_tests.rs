//! Unit tests of `problem` on the planning test bed (`fixture`).

use super::*;

use crate::planning::fixture::{LOWER, SCALES as S, UPPER, cost, problem};

#[test]
fn the_tip_residual_is_zero_where_the_tip_is_held_and_grows_with_the_base_offset() {
    let x0 = [0.2, -0.1, 0.3, 0.1, 0.4, -0.1, 0.5];
    let p = problem(&x0);
    let tip_only = Scales { collision: 0.0, ..S };
    assert!(cost(&p, &x0, &tip_only) < 1e-18);
    // The base 0.1 m along x moves the whole chain, the tip with it: (0.1 m x 300)^2.
    let mut x = x0;
    x[0] += 0.1;
    assert!((cost(&p, &x, &tip_only) - 900.0).abs() < 1e-9, "{}", cost(&p, &x, &tip_only));
    // Turning the object joint turns the tip about the hinge: rotation and position error.
    let mut x = x0;
    x[6] += 0.1;
    let turned = cost(&p, &x, &tip_only);
    assert!(turned > (0.1f64 * 100.0).powi(2) * (1.0 - 1e-6), "{turned}");
}

#[test]
fn the_gauss_newton_gradient_is_half_the_derivative_of_the_cost_and_h_is_symmetric() {
    // The reach link's sphere (0.4 m along it, 5 cm) at x = 1.46 m, 1 cm into the wall; the
    // link is rigid with the TCP, so with the gripper's slack its clearance is 1.5 cm, inside
    // the 3 cm activation: the collision term is on.
    let x0 = [1.07, 0.0, 0.1, 0.0, 0.2, 0.0, 0.3];
    // The tip held a little off, so both terms are on: (0.015 m x 30)^2 = 0.2 from the wall.
    let p = problem(&[1.07, 0.001, 0.1, 0.0, 0.2, 0.0, 0.3]);
    let (mut posed, mut gn, mut row) = (Posed::default(), Gn::new(p.n), Vec::new());
    p.pose(&x0, &mut posed);
    p.accumulate(&posed, &S, &mut gn, 0, 1.0, &mut row);
    assert!((gn.cost - cost(&p, &x0, &S)).abs() <= 1e-9 * gn.cost, "{} vs {}", gn.cost, cost(&p, &x0, &S));
    let tip_only = cost(&p, &x0, &Scales { collision: 0.0, ..S });
    assert!((gn.cost - tip_only - 0.2).abs() < 0.02, "the wall contact adds to the cost: {} vs {tip_only}", gn.cost);
    for i in 0..p.n {
        let h = 1e-6;
        let (mut a, mut b) = (x0, x0);
        a[i] += h;
        b[i] -= h;
        let fd = (cost(&p, &a, &S) - cost(&p, &b, &S)) / (2.0 * h);
        assert!((fd - 2.0 * gn.g[i]).abs() <= 1e-5 * (1.0 + fd.abs()), "DoF {i}: {fd} vs 2 g = {}", 2.0 * gn.g[i]);
        for j in 0..p.n {
            assert_eq!(gn.h[i * p.n + j], gn.h[j * p.n + i], "H symmetric at ({i}, {j})");
        }
        assert!(gn.h[i * p.n + i] >= 0.0);
    }
}

#[test]
fn clamping_keeps_a_configuration_within_the_limits_and_leaves_one_inside_alone() {
    let p = problem(&[0.0; 7]);
    let mut x = vec![20.0, -20.0, 0.5, 0.4, -3.0, 0.1, 1.0];
    p.clamp(&mut x);
    assert_eq!(x, vec![UPPER[0], LOWER[1], 0.5, UPPER[3], LOWER[4], 0.1, 1.0]);
}

#[test]
fn the_target_error_from_the_targets_path_alone_has_the_full_poses_bits() {
    let p = crate::planning::fixture::problem(&[0.5, 0.0, 0.0, 0.1, 0.2, 0.1, 0.3]);
    let mut rng = crate::base::rng::Rng::derive(5, 0);
    let mut posed = Posed::default();
    for _ in 0..200 {
        let x: Vec<f64> = (0..p.n).map(|d| rng.uniform(p.lower[d], p.upper[d]) * 0.2).collect();
        p.pose(&x, &mut posed);
        assert_eq!(p.target_error_at(&x), p.target_error(&posed));
    }
}
