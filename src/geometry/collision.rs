//! The planner's collision model: an AKR's spheres against the scene's ESDF, the floor plane and
//! each other, as signed clearances with gradients.
//!
//! Units: metres. A *clearance* is the signed gap between a sphere's surface and what it may
//! touch (negative when they overlap); its gradient is with respect to the sphere's centre.
//!
//! What is checked (and what is deliberately not):
//! - robot spheres against the field ([`crate::geometry::esdf`]), which holds the scene and the object's
//!   static links (the gripper with [`GRIPPER_SLACK_M`] of slack);
//! - robot spheres on links that the arm moves against the floor plane z = 0; links rigid on the
//!   mobile base are not (the base stands on the floor; floor slabs are not in the field);
//! - robot-robot link pairs chosen by the `spheres` stage for the robot alone;
//! - every robot link against every moving object link (those the task joint moves), except pairs
//!   that are rigid with respect to each other (the gripper and the grasped handle: their gap is a
//!   property of the grasp, not of the motion);
//! - a *carried* object (pick and place: the rigid object rides on the grasp) against the field
//!   and the floor like a robot link, with [`RESTING_SLACK_M`] of slack where it rests on its
//!   support and [`CARRIED_SLACK_M`] in flight ([`Body::in_flight`]);
//! - not: articulated object links against the field or each other (an object's own
//!   articulation is taken as valid in its placement).
//!
//! Culling: each link has a bounding sphere of its spheres; a link (or link pair) whose bound
//! clears by more than the activation distance contributes nothing, which is exact for the
//! hinge costs built on top (they are zero beyond the activation distance).

use crate::geometry::esdf::Esdf;
use crate::model::kinematics::Model;
use nalgebra::{Isometry3, Point3, Vector3};

/// Poses of every link at one configuration, with the world axis and anchor of every movable
/// joint (what Jacobian rows need).
#[derive(Clone, Debug, Default)]
pub struct Posed {
    pub(crate) poses: Vec<Isometry3<f64>>,
    /// World centres of the body's spheres and of each link's bounding sphere.
    pub centres: Vec<Vector3<f64>>,
    pub(crate) bounds: Vec<Vector3<f64>>,
    /// World axis and anchor of every movable joint of the chain (`crate::planning::problem`).
    pub(crate) axis: Vec<Vector3<f64>>,
    pub(crate) anchor: Vec<Vector3<f64>>,
}

/// Slack (m) on the gripper's clearance to the field: a parallel gripper works in contact with
/// the object, and its fitted spheres stand out of the fingers by up to the fitting tolerance.
pub const GRIPPER_SLACK_M: f64 = 0.025;

/// Sphere-fit tolerance (m) of a carried object's links: it flies close to surfaces, so its
/// spheres may stand out of its mesh by at most this much (the `spheres` stage's
/// `carried_tolerance_m`).
pub const CARRIED_TOLERANCE_M: f64 = 0.005;
/// Slack (m) on a carried object's clearance to the field in flight: the default 1 cm margin
/// plus [`CARRIED_TOLERANCE_M`], so under the default margin the object's *mesh* may touch a
/// solid (its spheres sink by at most the tolerance they stand out by) and never enter one.
pub(crate) const CARRIED_SLACK_M: f64 = 0.01 + CARRIED_TOLERANCE_M;
/// Slack (m) on a carried object's clearance while it rests on, lifts off or is set down on its
/// support: [`CARRIED_SLACK_M`] plus the field's error at a surface (up to about one voxel of
/// the default 2 cm field; 1.3 cm was seen at a counter top).
pub(crate) const RESTING_SLACK_M: f64 = CARRIED_SLACK_M + 0.02;

/// One sphere, centre in its link's frame.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Sphere {
    pub(crate) centre: Vector3<f64>,
    pub(crate) radius: f64,
}

/// Smallest clearances of one configuration, metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Clearance {
    /// To the field and the floor.
    pub(crate) world: f64,
    /// Between sphere pairs (self-collision and robot-object).
    pub(crate) pairs: f64,
    /// Whether a robot sphere is outside the field's box (where the field knows nothing).
    pub(crate) outside: bool,
}

impl Clearance {
    /// Clear by `margin` of the world, not overlapping itself, inside the field.
    pub(crate) fn ok(&self, margin: f64) -> bool {
        self.world >= margin && self.pairs >= 0.0 && !self.outside
    }
}

/// A contact candidate: a clearance and where it acts.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Contact {
    pub(crate) clearance: f64,
    /// Link `a`, the world point on it (the sphere centre) and d(clearance)/d(point).
    pub(crate) a: (usize, Vector3<f64>, Vector3<f64>),
    /// For sphere pairs, the same for the second link.
    pub(crate) b: Option<(usize, Vector3<f64>, Vector3<f64>)>,
}

#[derive(Clone, Debug, Default)]
struct LinkSet {
    spheres: Vec<Sphere>,
    /// Bounding sphere in the link frame.
    bound: (Vector3<f64>, f64),
    /// Index of this link's first sphere in [`Posed::centres`].
    offset: usize,
}

/// The spheres of one AKR and which of them are checked against what.
#[derive(Clone, Debug)]
pub struct Body {
    links: Vec<LinkSet>,
    /// Links checked against the field: link, whether the floor counts, slack (m) added to its
    /// clearances.
    world: Vec<(usize, bool, f64)>,
    pairs: Vec<(usize, usize)>,
    /// Carried object links (among `world`).
    carried: Vec<usize>,
}

/// One link of [`Body::tables`]: first sphere, sphere count, world flag, bound centre, bound
/// radius, slack.
pub(crate) type LinkRow = (usize, usize, u32, Vector3<f64>, f64, f64);

/// [`Body::tables`].
pub(crate) struct BodyTables {
    pub(crate) links: Vec<LinkRow>,
    pub(crate) spheres: Vec<[f64; 4]>,
    pub(crate) pairs: Vec<(usize, usize)>,
}

/// The scene as the planner sees it.
#[derive(Clone, Debug)]
pub(crate) struct World {
    pub(crate) field: std::sync::Arc<Esdf>,
}

impl World {
    /// Whether `p` lies inside the field's box.
    pub(crate) fn contains(&self, p: &Point3<f64>) -> bool {
        let g = &self.field.grid;
        let hi = g.max();
        (0..3).all(|a| p[a] >= g.origin[a] && p[a] <= hi[a])
    }
}

/// How links are classified when a [`Body`] is built.
pub(crate) struct BodySpec<'a> {
    pub(crate) model: &'a Model,
    /// Spheres per link index.
    pub(crate) spheres: Vec<(usize, Vec<Sphere>)>,
    /// Robot links (the rest are object links).
    pub(crate) robot: Vec<bool>,
    /// Object links the task joint moves.
    pub(crate) moving: Vec<bool>,
    /// Object links carried by the grasp (checked against the field and floor too, with
    /// [`RESTING_SLACK_M`]).
    pub(crate) carried: Vec<bool>,
    /// Robot links rigid on the mobile base (no arm joint between them and the base).
    pub(crate) base_rigid: Vec<bool>,
    /// Robot links rigid with the TCP (the gripper).
    pub(crate) gripper: Vec<bool>,
    /// Robot-robot pairs to check.
    pub(crate) robot_pairs: Vec<(usize, usize)>,
    /// For every link, the set of movable joints above it (rigidity test).
    pub(crate) ancestors: Vec<Vec<usize>>,
}

impl Body {
    pub(crate) fn new(spec: BodySpec<'_>) -> Body {
        let n = spec.model.links.len();
        let mut links = vec![LinkSet::default(); n];
        for (l, s) in spec.spheres {
            if s.is_empty() {
                continue;
            }
            let c = s.iter().map(|x| x.centre).sum::<Vector3<f64>>() / s.len() as f64;
            let r = s.iter().map(|x| (x.centre - c).norm() + x.radius).fold(0.0, f64::max);
            links[l] = LinkSet { spheres: s, bound: (c, r), offset: 0 };
        }
        let mut offset = 0;
        for l in &mut links {
            l.offset = offset;
            offset += l.spheres.len();
        }
        let has = |l: usize| !links[l].spheres.is_empty();
        let mut world: Vec<(usize, bool, f64)> = (0..n)
            .filter(|&l| spec.robot[l] && has(l))
            .map(|l| (l, !spec.base_rigid[l], if spec.gripper[l] { GRIPPER_SLACK_M } else { 0.0 }))
            .collect();
        let carried: Vec<usize> = (0..n).filter(|&l| spec.carried[l] && has(l)).collect();
        world.extend(carried.iter().map(|&l| (l, true, RESTING_SLACK_M)));
        let mut pairs: Vec<(usize, usize)> =
            spec.robot_pairs.iter().copied().filter(|&(a, b)| has(a) && has(b)).collect();
        for a in (0..n).filter(|&l| spec.robot[l] && has(l)) {
            for b in (0..n).filter(|&l| !spec.robot[l] && spec.moving[l] && has(l)) {
                if spec.ancestors[a] != spec.ancestors[b] {
                    pairs.push((a, b));
                }
            }
        }
        Body { links, world, pairs, carried }
    }

    /// The body with its carried links' slack at [`CARRIED_SLACK_M`]: the object off its
    /// support, in flight.
    pub(crate) fn in_flight(&self) -> Body {
        let mut b = self.clone();
        for w in &mut b.world {
            if b.carried.contains(&w.0) {
                w.2 = CARRIED_SLACK_M;
            }
        }
        b
    }

    /// The body as flat tables (what the GPU backend uploads): per link `(first sphere, sphere
    /// count, world flag (0 none, 1 field, 2 field and floor), bound centre, bound radius,
    /// slack)`, every sphere `[x, y, z, r]` in its link's frame in link order, and the pairs.
    pub(crate) fn tables(&self) -> BodyTables {
        let links = self
            .links
            .iter()
            .enumerate()
            .map(|(l, set)| {
                let (flag, slack) =
                    self.world.iter().find(|w| w.0 == l).map_or((0, 0.0), |w| (if w.1 { 2 } else { 1 }, w.2));
                (set.offset, set.spheres.len(), flag, set.bound.0, set.bound.1, slack)
            })
            .collect();
        let spheres = self
            .links
            .iter()
            .flat_map(|l| l.spheres.iter().map(|s| [s.centre.x, s.centre.y, s.centre.z, s.radius]))
            .collect();
        BodyTables { links, spheres, pairs: self.pairs.clone() }
    }

    pub fn sphere_count(&self) -> usize {
        self.links.iter().map(|l| l.spheres.len()).sum()
    }

    pub fn pair_count(&self) -> usize {
        self.pairs.len()
    }

    /// Calls `f` for every clearance to the world below `activation` and every sphere-pair gap
    /// below `pair_activation` (metres) at configuration `posed`.
    pub(crate) fn contacts(
        &self,
        posed: &Posed,
        world: &World,
        activation: f64,
        pair_activation: f64,
        f: impl FnMut(Contact),
    ) {
        self.contacts_impl::<true>(posed, world, activation, pair_activation, f)
    }

    /// As [`Body::contacts`], with the gradients of world contacts left zero (cheaper).
    pub(crate) fn contacts_value(
        &self,
        posed: &Posed,
        world: &World,
        activation: f64,
        pair_activation: f64,
        f: impl FnMut(Contact),
    ) {
        self.contacts_impl::<false>(posed, world, activation, pair_activation, f)
    }

    fn contacts_impl<const GRAD: bool>(
        &self,
        posed: &Posed,
        world: &World,
        activation: f64,
        pair_activation: f64,
        mut f: impl FnMut(Contact),
    ) {
        debug_assert_eq!(posed.centres.len(), self.sphere_count(), "posed without this body's spheres");
        for &(l, floor, slack) in &self.world {
            let set = &self.links[l];
            let bc = posed.bounds[l];
            let bd = world.field.value(&Point3::from(bc)) + slack;
            let check_field = bd - set.bound.1 <= activation;
            let check_floor = floor && bc.z - set.bound.1 <= activation;
            if !check_field && !check_floor {
                continue;
            }
            for (s, c) in set.spheres.iter().zip(&posed.centres[set.offset..]) {
                if check_field {
                    let pc = Point3::from(*c);
                    let (d, g) =
                        if GRAD { world.field.sample(&pc) } else { (world.field.value(&pc), Vector3::zeros()) };
                    let d = d + slack;
                    if d - s.radius < activation {
                        f(Contact { clearance: d - s.radius, a: (l, *c, g), b: None });
                    }
                }
                if check_floor && c.z - s.radius < activation {
                    f(Contact { clearance: c.z - s.radius, a: (l, *c, Vector3::z()), b: None });
                }
            }
        }
        let activation = pair_activation;
        for &(la, lb) in &self.pairs {
            let (sa, sb) = (&self.links[la], &self.links[lb]);
            let (ba, bb) = (posed.bounds[la], posed.bounds[lb]);
            if (ba - bb).norm() - sa.bound.1 - sb.bound.1 > activation {
                continue;
            }
            let cb = &posed.centres[sb.offset..sb.offset + sb.spheres.len()];
            for (s, ca) in sa.spheres.iter().zip(&posed.centres[sa.offset..]) {
                if (ca - bb).norm() - s.radius - sb.bound.1 > activation {
                    continue;
                }
                for (t, c2) in sb.spheres.iter().zip(cb) {
                    let d = ca - c2;
                    let dist = d.norm();
                    let gap = dist - s.radius - t.radius;
                    if gap < activation {
                        let g = if dist > 1e-12 { d / dist } else { Vector3::z() };
                        f(Contact { clearance: gap, a: (la, *ca, g), b: Some((lb, *c2, -g)) });
                    }
                }
            }
        }
    }

    /// World positions of every sphere centre and every link's bound centre at link poses
    /// `poses` (what [`Body::contacts`] reads from a [`Posed`]).
    pub(crate) fn place(
        &self,
        poses: &[nalgebra::Isometry3<f64>],
        centres: &mut Vec<Vector3<f64>>,
        bounds: &mut Vec<Vector3<f64>>,
    ) {
        centres.clear();
        bounds.clear();
        for (l, set) in self.links.iter().enumerate() {
            let p = &poses[l];
            if set.spheres.is_empty() {
                bounds.push(p.translation.vector);
                continue;
            }
            // One quaternion-to-matrix conversion per link, then 9 multiply-adds per sphere.
            let r = p.rotation.to_rotation_matrix();
            let (r, t) = (r.matrix(), p.translation.vector);
            for s in &set.spheres {
                centres.push(r * s.centre + t);
            }
            bounds.push(r * set.bound.0 + t);
        }
    }

    /// The smallest clearances (metres) at `posed`, looking no further than `horizon`.
    pub(crate) fn clearance(&self, posed: &Posed, world: &World, horizon: f64) -> Clearance {
        let (mut w, mut p) = (horizon, horizon);
        self.contacts_value(posed, world, horizon, horizon, |c| {
            if c.b.is_some() {
                p = p.min(c.clearance);
            } else {
                w = w.min(c.clearance);
            }
        });
        let mut outside = false;
        for &(l, _, _) in &self.world {
            let set = &self.links[l];
            for c in &posed.centres[set.offset..set.offset + set.spheres.len()] {
                outside |= !world.contains(&Point3::from(*c));
            }
        }
        Clearance { world: w, pairs: p, outside }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::esdf::Grid;
    use crate::model::mesh::{DEFAULT_RGBA, TriMesh};
    use std::sync::Arc;

    /// Four links: 0 the base, 1 an arm link, 2 a gripper link rigid with 1, 3 an object link
    /// on a joint of its own. Only the link count matters to [`Body`].
    fn model() -> Model {
        let text = r#"<robot name="t"><link name="base"/><link name="arm"/><link name="hand"/><link name="door"/>
            <joint name="a" type="prismatic"><parent link="base"/><child link="arm"/><axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
            <joint name="h" type="fixed"><parent link="arm"/><child link="hand"/></joint>
            <joint name="d" type="revolute"><parent link="base"/><child link="door"/><axis xyz="0 0 1"/><limit lower="0" upper="1" effort="1" velocity="1"/></joint>
            </robot>"#;
        Model::from_urdf_str(text, std::path::Path::new("/t.urdf")).unwrap()
    }

    /// A wall whose face is the plane x = 1 (from x = 1 to 1.2), in a field over [-1, 2] x [-1, 1] x [-0.5, 1.5].
    fn world() -> World {
        let mut wall = TriMesh::cuboid(Vector3::new(0.2, 2.0, 2.0), DEFAULT_RGBA);
        wall.transform(&Isometry3::translation(1.1, 0.0, 0.5));
        let grid = Grid::covering(Point3::new(-1.0, -1.0, -0.5), Point3::new(2.0, 1.0, 1.5), 0.02);
        World { field: Arc::new(Esdf::build(&[&wall], grid)) }
    }

    fn sphere(r: f64) -> Vec<Sphere> {
        vec![Sphere { centre: Vector3::zeros(), radius: r }]
    }

    /// The body of [`model`] with `spheres` by link, the door's movable ancestors `door_joints`.
    fn body_with(spheres: Vec<(usize, Vec<Sphere>)>, door_joints: Vec<usize>) -> Body {
        let m = model();
        Body::new(BodySpec {
            model: &m,
            spheres,
            robot: vec![true, true, true, false],
            moving: vec![false, false, false, true],
            carried: vec![false; 4],
            base_rigid: vec![true, false, false, false],
            gripper: vec![false, false, true, false],
            robot_pairs: vec![],
            ancestors: vec![vec![], vec![0], vec![0], door_joints],
        })
    }

    /// Arm, hand and door spheres; the door on a joint of its own.
    fn body() -> Body {
        body_with(vec![(1, sphere(0.1)), (2, sphere(0.05)), (3, sphere(0.1))], vec![2])
    }

    /// Link poses: the arm at `arm`, the hand at `hand`, the door at `door` (translations).
    fn posed(b: &Body, arm: [f64; 3], hand: [f64; 3], door: [f64; 3]) -> Posed {
        let poses: Vec<Isometry3<f64>> =
            [[0.0; 3], arm, hand, door].iter().map(|t| Isometry3::translation(t[0], t[1], t[2])).collect();
        let mut p = Posed::default();
        b.place(&poses, &mut p.centres, &mut p.bounds);
        p.poses = poses;
        p
    }

    fn contacts(b: &Body, p: &Posed, w: &World) -> Vec<Contact> {
        let mut out = Vec::new();
        b.contacts(p, w, 10.0, 10.0, |c| out.push(c));
        out
    }

    #[test]
    fn a_sphere_before_a_wall_clears_it_by_the_gap_and_its_gradient_points_away() {
        let (b, w) = (body(), world());
        let p = posed(&b, [0.5, 0.0, 0.5], [-0.5, 0.0, 0.5], [-0.5, 0.8, 0.5]);
        let arm: Vec<Contact> = contacts(&b, &p, &w).into_iter().filter(|c| c.a.0 == 1 && c.b.is_none()).collect();
        // The field and the floor: 1.0 - 0.5 - 0.1 = 0.4 m to the wall, 0.5 - 0.1 = 0.4 m above the floor.
        let field = arm.iter().find(|c| c.a.2.x.abs() > 0.5).unwrap();
        assert!((field.clearance - 0.4).abs() < 0.02, "{}", field.clearance);
        assert!(
            field.a.2.x < -0.9 && field.a.2.norm() < 1.1,
            "the gradient points away from the wall: {:?}",
            field.a.2
        );
        let floor = arm.iter().find(|c| c.a.2 == Vector3::z()).unwrap();
        assert!((floor.clearance - 0.4).abs() < 1e-12);
        // Nearer the wall, less clearance; through it, negative.
        let near = posed(&b, [0.85, 0.0, 0.5], [-0.5, 0.0, 0.5], [-0.5, 0.8, 0.5]);
        assert!((b.clearance(&near, &w, 1.0).world - 0.05).abs() < 0.02);
        let inside = posed(&b, [1.05, 0.0, 0.5], [-0.5, 0.0, 0.5], [-0.5, 0.8, 0.5]);
        assert!(b.clearance(&inside, &w, 1.0).world < -0.1);
        assert!(!b.clearance(&inside, &w, 1.0).ok(0.0));
    }

    #[test]
    fn the_gripper_gets_its_slack_and_the_base_no_floor() {
        let (b, w) = (body(), world());
        let p = posed(&b, [0.0, 0.0, 0.5], [0.5, 0.0, 0.5], [-0.5, 0.8, 0.5]);
        let hand = contacts(&b, &p, &w).into_iter().find(|c| c.a.0 == 2 && c.a.2.x.abs() > 0.5).unwrap();
        // 1.0 - 0.5 - 0.05 = 0.45 m, plus the gripper's slack.
        assert!((hand.clearance - (0.45 + GRIPPER_SLACK_M)).abs() < 0.02, "{}", hand.clearance);
        // The base link has no spheres; a sphere on a base-rigid link would skip the floor.
        assert!(contacts(&b, &p, &w).iter().all(|c| c.a.0 != 0));
    }

    #[test]
    fn robot_and_moving_object_spheres_are_paired_with_opposite_gradients() {
        let (b, w) = (body(), world());
        // Arm at x = 0, door 0.3 m along +y: gap 0.3 - 0.1 - 0.1 = 0.1 m.
        let p = posed(&b, [0.0, 0.0, 0.5], [-0.5, -0.5, 0.5], [0.0, 0.3, 0.5]);
        let pairs: Vec<Contact> = contacts(&b, &p, &w).into_iter().filter(|c| c.b.is_some()).collect();
        let arm_door = pairs.iter().find(|c| c.a.0 == 1 && c.b.unwrap().0 == 3).unwrap();
        assert!((arm_door.clearance - 0.1).abs() < 1e-12);
        assert!((arm_door.a.2 - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12, "a moves away from b");
        assert!((arm_door.b.unwrap().2 + arm_door.a.2).norm() < 1e-12);
        assert!((b.clearance(&p, &w, 1.0).pairs - 0.1).abs() < 1e-12, "the smallest gap: {pairs:?}");
        // Overlap is negative, and fails `ok`.
        let hit = posed(&b, [0.0, 0.0, 0.5], [-0.5, -0.5, 0.5], [0.0, 0.15, 0.5]);
        let c = b.clearance(&hit, &w, 1.0);
        assert!((c.pairs + 0.05).abs() < 1e-12 && !c.ok(0.0));
    }

    #[test]
    fn links_rigid_with_each_other_are_not_paired() {
        // The door on the same joints as the hand (a grasped handle): no pair.
        let b = body_with(vec![(2, sphere(0.05)), (3, sphere(0.1))], vec![0]);
        assert_eq!(b.pair_count(), 0);
        assert_eq!(body().pair_count(), 2, "arm-door and hand-door");
    }

    #[test]
    fn a_sphere_outside_the_field_is_flagged() {
        let (b, w) = (body(), world());
        let p = posed(&b, [0.0, 0.0, 0.5], [-0.5, 0.0, 0.5], [-0.5, 0.8, 0.5]);
        assert!(!b.clearance(&p, &w, 1.0).outside);
        let out = posed(&b, [0.0, 5.0, 0.5], [-0.5, 0.0, 0.5], [-0.5, 0.8, 0.5]);
        assert!(b.clearance(&out, &w, 1.0).outside);
    }
}
