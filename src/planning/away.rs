//! Where a released hand goes: the back-off from a grasp before the hand moves on, and the
//! approach to one, searched over a few moves rather than tried at one distance.
//!
//! A move is [`Away::Axis`] (back along the gripper's approach axis) or [`Away::Up`] (straight
//! up in the world), tried in the order of [`AWAY`]; the base and the arm both move, the object
//! DoFs are held, and the backed-off configuration must clear the world by the margin. The
//! first move whose configuration and path both hold is taken, so a blocked back-off (a can deep
//! in a cabinet, a mug against the backsplash, a hand under a shelf) is searched around, not a
//! failed pair. Pick and place ([`crate::planning::pick`]) and the transitions of a sequence
//! ([`crate::planning::sequence`]) both use it.
//!
//! Units: metres.

use crate::planning::postprocess::Reason;
use crate::planning::problem::Problem;
use crate::planning::switch::{RETREAT_M, path_along, path_through, tcp_moved};
use crate::planning::trajopt::TrajConfig;
use nalgebra::Translation3;

/// One move away from a grasp (metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum Away {
    /// Back along the gripper's approach axis.
    Axis(f64),
    /// Straight up in the world.
    Up(f64),
}

/// The moves tried, in order of preference: [`RETREAT_M`] back along the approach axis, then
/// shorter, then straight up (a hand that cannot back off sideways).
pub(crate) const AWAY: [Away; 5] =
    [Away::Axis(RETREAT_M), Away::Axis(0.07), Away::Axis(0.05), Away::Up(0.10), Away::Up(0.05)];

/// The configuration with the TCP moved `away` from the grasp at `x` (base and arm), the object
/// standing (`standing` is the problem with the object frozen), clear of the world by `margin`,
/// or None.
fn backed_off(standing: &Problem, x: &[f64], margin: f64, away: Away) -> Option<Vec<f64>> {
    match away {
        Away::Axis(d) => tcp_moved(standing, x, false, Some(margin), &|tcp| tcp * Translation3::new(0.0, 0.0, -d)),
        Away::Up(d) => tcp_moved(standing, x, false, Some(margin), &|tcp| Translation3::new(0.0, 0.0, d) * tcp),
    }
}

/// Fractions of a move at which the hand is also placed on the move's straight line, so a path
/// along the via points follows the line out of the grasp, not the joint-space chord between
/// its ends.
const ALONG: [f64; 3] = [0.25, 0.5, 0.75];

impl Away {
    fn scaled(self, f: f64) -> Away {
        match self {
            Away::Axis(d) => Away::Axis(d * f),
            Away::Up(d) => Away::Up(d * f),
        }
    }
}

/// The configurations along `away` from the grasp at `x` out to the backed-off one (last): each
/// of [`ALONG`] that holds, then the whole move, which must; None when it does not.
fn line_out(standing: &Problem, x: &[f64], margin: f64, away: Away) -> Option<Vec<Vec<f64>>> {
    let far = backed_off(standing, x, margin, away)?;
    let mut line: Vec<Vec<f64>> =
        ALONG.iter().filter_map(|&f| backed_off(standing, x, margin, away.scaled(f))).collect();
    line.push(far);
    Some(line)
}

/// A released path: its samples, its smallest clearance (m), its iterations, and the move taken.
pub(crate) type Released = (Vec<Vec<f64>>, f64, usize, Away);

/// Where a released path goes given its move's line out of the grasp (from just off the grasp
/// to the backed-off configuration, last): a release starts at the grasp and follows it out, an
/// approach follows it back in.
pub(crate) type Via<'a> = dyn Fn(&[Vec<f64>]) -> Vec<Vec<f64>> + 'a;

/// A release's via points: from the grasp at `x` out along `line`.
pub(crate) fn out_from(x: &[f64], line: &[Vec<f64>]) -> Vec<Vec<f64>> {
    std::iter::once(x.to_vec()).chain(line.iter().cloned()).collect()
}

/// An approach's via points: in along `line` to the grasp at `x`.
pub(crate) fn back_to(line: &[Vec<f64>], x: &[f64]) -> Vec<Vec<f64>> {
    line.iter().rev().cloned().chain(std::iter::once(x.to_vec())).collect()
}

/// The first move of [`AWAY`] from the grasp at `x` whose backed-off configuration holds and
/// whose path through `via(line)` (the move's line out of the grasp, [`line_out`]) holds (on
/// `standing`), with that path. Fails with the reason of the most preferred move whose path
/// failed, or None when no move's configuration held at all.
pub(crate) fn first_away(
    standing: &Problem,
    x: &[f64],
    cfg: &TrajConfig,
    via: &Via<'_>,
) -> Result<Released, Option<Reason>> {
    first_away_where(standing, x, cfg, via, &|_| Ok(()))
}

/// Whether a released path may be taken (`Err`: why not).
pub(crate) type Accept<'a> = dyn Fn(&[Vec<f64>]) -> Result<(), Reason> + 'a;

/// [`first_away`], a move taken only when its path also passes `accept` (a sequence's release:
/// the exact geometry, which sees a finger graze what the hand let go where the planner's
/// spheres cannot); a move `accept` refuses gives way to the next.
pub(crate) fn first_away_where(
    standing: &Problem,
    x: &[f64],
    cfg: &TrajConfig,
    via: &Via<'_>,
    accept: &Accept<'_>,
) -> Result<Released, Option<Reason>> {
    let mut why = None;
    for away in AWAY {
        let Some(line) = line_out(standing, x, cfg.margin_m, away) else { continue };
        let via = via(&line);
        // The via points as they are first (the hand on the move's line), optimised only when
        // that fails: the optimiser cannot see the gripper against what it holds or just let
        // go, and its smoothing bent releases a finger's width into a door panel.
        let accepted = |r: Result<_, Reason>| r.and_then(|r: (Vec<Vec<f64>>, f64, usize)| accept(&r.0).map(|()| r));
        let taken = accepted(path_along(standing, &via, cfg)).or_else(|_| accepted(path_through(standing, &via, cfg)));
        match taken {
            Ok((path, clear, it)) => return Ok((path, clear, it, away)),
            Err(r) => {
                why.get_or_insert(r);
            }
        }
    }
    Err(why)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::collision::Posed;
    use crate::planning::fixture::{problem, traj_config};
    use crate::planning::problem::Constraint;

    /// The TCP's world position at `y`.
    fn tcp_at(p: &Problem, y: &[f64]) -> nalgebra::Vector3<f64> {
        let mut posed = Posed::default();
        p.pose(y, &mut posed);
        posed.poses[p.tcp].translation.vector
    }

    /// The fixture at `x` with its tip free (the hand moves, the object stands).
    fn standing(x: &[f64]) -> Problem {
        let mut p = problem(x);
        p.constraint = Constraint::Free;
        p
    }

    #[test]
    fn a_blocked_back_off_is_searched_around() {
        let cfg = traj_config(12, 40);
        // The fixture's approach axis is the world's z at zero pitch and only the lift moves the
        // TCP vertically: with room below, the full back-off along the axis is taken.
        let x = [0.2, -0.1, 0.3, 0.0, 0.0, 0.0, 0.0];
        let p = standing(&x);
        let approach = |line: &[Vec<f64>]| back_to(line, &x);
        let (path, _, _, away) = first_away(&p, &x, &cfg, &approach).expect("room to back off");
        assert_eq!(away, Away::Axis(RETREAT_M));
        assert_eq!(path.last().unwrap(), &x.to_vec(), "the approach ends at the grasp");
        // With the lift at its lower limit, 10, 7 and 5 cm down are out of reach (pitch lowers
        // the TCP only a few cm within the rotation tolerance): the hand comes from above
        // instead, and the path ends at the grasp as before.
        let low = [0.2, -0.1, 0.3, -0.3, 0.0, 0.0, 0.0];
        let p = standing(&low);
        let approach = |line: &[Vec<f64>]| back_to(line, &low);
        let (path, _, _, away) = first_away(&p, &low, &cfg, &approach).expect("the hand can come from above");
        assert_eq!(away, Away::Up(0.10));
        let up = tcp_at(&p, &path[0]) - tcp_at(&p, &low);
        assert!((up - nalgebra::Vector3::new(0.0, 0.0, 0.10)).norm() < 0.005, "{up}");
        // A release leaves the same way, from the grasp.
        let release = |line: &[Vec<f64>]| out_from(&low, line);
        let (path, _, _, away) = first_away(&p, &low, &cfg, &release).unwrap();
        assert_eq!((away, path[0].clone()), (Away::Up(0.10), low.to_vec()));
    }

    #[test]
    fn a_release_follows_its_moves_line_out_of_the_grasp() {
        let cfg = traj_config(12, 40);
        let x = [0.2, -0.1, 0.3, 0.0, 0.0, 0.0, 0.0];
        let p = standing(&x);
        let release = |line: &[Vec<f64>]| out_from(&x, line);
        let (path, _, iterations, away) = first_away(&p, &x, &cfg, &release).expect("room to back off");
        assert_eq!((away, iterations), (Away::Axis(RETREAT_M), 0), "the line itself, not optimised");
        // Every sample's TCP on the straight 10 cm line back along the approach axis, in order.
        let tcp = |y: &[f64]| tcp_at(&p, y);
        let (a, b) = (tcp(&x), tcp(path.last().unwrap()));
        assert!(((b - a).norm() - RETREAT_M).abs() < 2e-3, "{}", (b - a).norm());
        let dir = (b - a).normalize();
        let mut last = 0.0;
        for y in &path {
            let v = tcp(y) - a;
            let along = v.dot(&dir);
            assert!((v - dir * along).norm() < 1e-3, "off the line by {}", (v - dir * along).norm());
            assert!(along >= last - 1e-6, "backwards at {along}");
            last = along;
        }
    }

    #[test]
    fn a_move_its_acceptance_refuses_gives_way_to_the_next() {
        let cfg = traj_config(12, 40);
        let x = [0.2, -0.1, 0.3, 0.0, 0.0, 0.0, 0.0];
        let p = standing(&x);
        let release = |line: &[Vec<f64>]| out_from(&x, line);
        // Refuse any path whose hand ends more than 8 cm from the grasp (the exact geometry's
        // place in a sequence's release): the 10 cm back-off gives way to the 7 cm one.
        let tcp = |y: &[f64]| tcp_at(&p, y);
        let near = |path: &[Vec<f64>]| -> Result<(), Reason> {
            if (tcp(path.last().unwrap()) - tcp(&x)).norm() > 0.08 { Err("too_far") } else { Ok(()) }
        };
        let (_, _, _, away) = first_away_where(&p, &x, &cfg, &release, &near).expect("the 7 cm move");
        assert_eq!(away, Away::Axis(0.07));
        // Refusing every path reports the acceptance's reason.
        let never = |_: &[Vec<f64>]| -> Result<(), Reason> { Err("refused") };
        assert_eq!(first_away_where(&p, &x, &cfg, &release, &never).unwrap_err(), Some("refused"));
    }

    #[test]
    fn a_path_that_fails_for_every_move_reports_why_not_an_ik_miss() {
        let cfg = traj_config(12, 40);
        let x = [0.2, -0.1, 0.3, 0.0, 0.0, 0.0, 0.0];
        let p = standing(&x);
        // Every move's configuration holds, but every path goes on to a base 50 m away, far
        // outside the fixture's field, and fails its checks.
        let far_away = [50.0, -0.1, 0.3, 0.0, 0.0, 0.0, 0.0];
        let via = |line: &[Vec<f64>]| [out_from(&x, line), vec![far_away.to_vec()]].concat();
        let why = first_away(&p, &x, &cfg, &via).expect_err("no path holds");
        assert!(why.is_some(), "the path's reason, not None (an IK miss): {why:?}");
    }
}
