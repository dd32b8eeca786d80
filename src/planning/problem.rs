//! A planning problem: one AKR (one grasp) in one scene, and the per-configuration cost terms that
//! IK ([`crate::planning::ik`]) and trajectory optimisation ([`crate::planning::trajopt`]) share.
//!
//! State `x = [base x (m), base y (m), base yaw (rad), arm joints, object joints]`, the AKR's
//! configuration order. The task constraint is a pose of the chain's tip (the object's ground
//! link): it must stay at the object's placement in the world ([`Constraint`]).
//!
//! Costs are sums of squared residuals, accumulated as Gauss-Newton terms `H += J^T J`,
//! `g += J^T r` ([`Gn`]), so both solvers are Levenberg-Marquardt on the same residuals:
//! - tip: position error (m) times `tip_position_scale`, rotation error (the rotation vector of
//!   `R_tip R_ref^T`, rad) times `tip_rotation_scale`;
//! - collision: `max(0, activation - clearance)` (m) times `collision_scale` for every contact
//!   of [`crate::geometry::collision::Body::contacts`] (world contacts and sphere pairs have their own
//!   activation distances).
//!
//! Invariants: evaluation is a pure function of `x` (no hidden state), so a batch gives the same
//! answer in any order and on any thread.

use crate::geometry::collision::{Body, BodySpec, Posed, Sphere, World};
use crate::geometry::esdf::Esdf;
use crate::geometry::spheres::SphereSet;
use crate::model::akr::AkrRecord;
use crate::model::kinematics::{JointKind, Model, Source};
use nalgebra::{Isometry3, Vector3};
use std::collections::HashMap;

/// Errors assembling a problem from artefacts.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub(crate) enum ProblemError {
    #[error("{what}: {message}")]
    Input { what: String, message: String },
}

/// How the tip must stay put.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum Constraint {
    /// Articulated objects: the ground link keeps its whole pose.
    Fixed,
    /// Pushing along a surface: height, roll and pitch stay.
    Planar,
    /// Carrying a rigid object: no constraint.
    Free,
}

/// One movable joint of the chain, as Jacobian rows see it.
#[derive(Clone, Debug)]
struct ChainJoint {
    joint: usize,
    col: usize,
    scale: f64,
    revolute: bool,
}

/// Weights of the residuals (see the module doc).
#[derive(Clone, Copy, Debug)]
pub struct Scales {
    pub tip_position: f64,
    pub tip_rotation: f64,
    pub collision: f64,
    /// Clearance to the world (m) below which a contact costs.
    pub activation: f64,
    /// Gap between sphere pairs (m) below which it costs.
    pub pair_activation: f64,
}

impl Scales {
    /// The pose residual alone (rotation weighted 0.3 per metre of position), no collision:
    /// the first stage of IK and of every solve that only places a link.
    pub(crate) const POSE_ONLY: Scales =
        Scales { tip_position: 1.0, tip_rotation: 0.3, collision: 0.0, activation: 0.0, pair_activation: 0.0 };
}

/// Gauss-Newton accumulator for `n` unknowns.
#[derive(Clone, Debug)]
pub struct Gn {
    pub(crate) n: usize,
    pub h: Vec<f64>,
    pub g: Vec<f64>,
    pub cost: f64,
}

impl Gn {
    pub fn new(n: usize) -> Gn {
        Gn { n, h: vec![0.0; n * n], g: vec![0.0; n], cost: 0.0 }
    }
    pub fn clear(&mut self) {
        self.h.iter_mut().for_each(|v| *v = 0.0);
        self.g.iter_mut().for_each(|v| *v = 0.0);
        self.cost = 0.0;
    }
    /// Adds residual `r` with Jacobian row `j` (both already scaled), times `w`.
    #[inline]
    pub(crate) fn add(&mut self, r: f64, j: &[f64], w: f64) {
        let n = self.n;
        self.cost += w * r * r;
        for a in 0..n {
            let ja = j[a];
            if ja == 0.0 {
                continue;
            }
            self.g[a] += w * ja * r;
            let row = &mut self.h[a * n..(a + 1) * n];
            for (h, jb) in row.iter_mut().zip(j) {
                *h += w * ja * jb;
            }
        }
    }
}

/// The residual set of one configuration, reported for checks.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct TipError {
    pub(crate) position_m: f64,
    pub(crate) rotation_rad: f64,
}

/// One AKR in one scene.
#[derive(Clone, Debug)]
pub struct Problem {
    pub(crate) model: Model,
    pub record: AkrRecord,
    /// Index of the grasp (the AKR file) this problem uses.
    pub(crate) grasp: usize,
    pub n: usize,
    pub(crate) lower: Vec<f64>,
    pub(crate) upper: Vec<f64>,
    pub(crate) tip: usize,
    pub(crate) tcp: usize,
    pub(crate) tip_ref: Isometry3<f64>,
    /// A pick and place's goal: the tip's (the carried object's) pose at its placement.
    pub(crate) goal_ref: Option<Isometry3<f64>>,
    /// The link and world pose the pose residual pulls toward: the tip and its reference, or
    /// for IK with the object held still, the TCP and its target (the same constraint, better
    /// conditioned far from the solution).
    pub(crate) target: (usize, Isometry3<f64>),
    pub(crate) constraint: Constraint,
    pub body: Body,
    pub(crate) world: World,
    joints: Vec<ChainJoint>,
    /// For every link, indices into `joints` of the movable joints above it.
    above: Vec<Vec<usize>>,
    /// Object DoF range in `x`.
    pub(crate) object_dofs: std::ops::Range<usize>,
}

/// The position error (m) and rotation vector of `R_t R_r^T` (rad) of pose `t` against `r`.
fn pose_residual(t: &Isometry3<f64>, r: &Isometry3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let dp = t.translation.vector - r.translation.vector;
    let dr = (t.rotation * r.rotation.inverse()).scaled_axis();
    (dp, dr)
}

fn spheres_by_link(model: &Model, set: &SphereSet, keep: &dyn Fn(usize) -> bool) -> Vec<(usize, Vec<Sphere>)> {
    set.links
        .iter()
        .filter_map(|l| {
            let li = model.link(&l.link).ok()?;
            keep(li).then(|| {
                (
                    li,
                    l.spheres.iter().map(|s| Sphere { centre: Vector3::new(s[0], s[1], s[2]), radius: s[3] }).collect(),
                )
            })
        })
        .collect()
}

impl Problem {
    /// Builds the problem for grasp `grasp`: the AKR of that grasp, its record, the AKR's and the
    /// robot's sphere sets, the field, and where the tip must stay (`placement`: the object's root
    /// in the world, and for a pick and place where the carried object ends).
    pub(crate) fn new(
        model: Model,
        record: AkrRecord,
        grasp: usize,
        akr_spheres: &SphereSet,
        robot_spheres: &SphereSet,
        field: std::sync::Arc<Esdf>,
        (placement, goal): (Isometry3<f64>, Option<Isometry3<f64>>),
    ) -> Result<Problem, ProblemError> {
        let input = |what: &str, message: String| ProblemError::Input { what: what.into(), message };
        let n = model.dof();
        if n != record.joints.len() || n != record.base + record.arm + record.object {
            return Err(input("akr.json", format!("{} joints recorded, the AKR URDF has {n}", record.joints.len())));
        }
        let tip = model.link(&record.tip_link).map_err(|e| input("akr", e.to_string()))?;
        let tcp = model.link(&record.tcp_link).map_err(|e| input("akr", e.to_string()))?;
        let mut joints = Vec::new();
        let mut index_of = HashMap::new();
        for (ji, j) in model.joints.iter().enumerate() {
            let (col, scale) = match j.source {
                Source::None => continue,
                Source::Active(i) => (i, 1.0),
                Source::Mimic { leader, multiplier, .. } => (leader, multiplier),
            };
            if j.kind == JointKind::Fixed {
                continue;
            }
            index_of.insert(ji, joints.len());
            joints.push(ChainJoint { joint: ji, col, scale, revolute: j.kind != JointKind::Prismatic });
        }
        let above: Vec<Vec<usize>> = (0..model.links.len())
            .map(|l| model.path_to(l).into_iter().filter_map(|j| index_of.get(&j).copied()).collect())
            .collect();
        let object_dofs = record.base + record.arm..n;
        // An object link is static when it is rigid with the tip (the same movable joints above
        // it); the others move with the task joint.
        let is_object = |l: usize| model.links[l].name.starts_with(crate::model::akr::OBJECT_PREFIX);
        let robot: Vec<bool> = (0..model.links.len()).map(|l| !is_object(l)).collect();
        // A pick and place carries its (rigid) object: every object link moves with the grasp.
        let carrying = goal.is_some();
        let moving: Vec<bool> =
            (0..model.links.len()).map(|l| is_object(l) && (carrying || above[l] != above[tip])).collect();
        let carried: Vec<bool> = (0..model.links.len()).map(|l| carrying && is_object(l)).collect();
        let base_rigid: Vec<bool> =
            (0..model.links.len()).map(|l| robot[l] && above[l].iter().all(|&k| joints[k].col < record.base)).collect();
        // Static object links are in the field; moving ones get spheres.
        let mut spheres = spheres_by_link(&model, akr_spheres, &|l| moving[l]);
        spheres.extend(spheres_by_link(&model, robot_spheres, &|l| robot[l]));
        let robot_pairs = robot_spheres
            .pairs
            .first()
            .map(|p| p.iter().filter_map(|(a, b)| Some((model.link(a).ok()?, model.link(b).ok()?))).collect())
            .unwrap_or_default();
        let ancestors = above.clone();
        let gripper: Vec<bool> = (0..model.links.len()).map(|l| robot[l] && above[l] == above[tcp]).collect();
        let body = Body::new(BodySpec {
            model: &model,
            spheres,
            robot,
            moving,
            carried,
            base_rigid,
            gripper,
            robot_pairs,
            ancestors,
        });
        let lower = record.lower.clone();
        let upper = record.upper.clone();
        let (tip_ref, goal_ref) = (placement, goal);
        Ok(Problem {
            model,
            record,
            grasp,
            n,
            lower,
            upper,
            tip,
            tcp,
            tip_ref,
            goal_ref,
            target: (tip, tip_ref),
            constraint: Constraint::Fixed,
            body,
            world: World { field },
            joints,
            above,
            object_dofs,
        })
    }

    /// Joints of the AKR model, fixed ones included.
    pub fn model_joints(&self) -> usize {
        self.model.joints.len()
    }

    /// The model joints above link `l` that move it (for Jacobian rows), in path order.
    pub(crate) fn movable_joints_above(&self, l: usize) -> Vec<usize> {
        self.above[l].iter().map(|&k| self.joints[k].joint).collect()
    }

    /// Link poses and joint frames at `x`.
    pub fn pose(&self, x: &[f64], out: &mut Posed) {
        let m = &self.model;
        out.poses.resize(m.links.len(), Isometry3::identity());
        out.poses[m.root] = Isometry3::identity();
        for (ji, j) in m.joints.iter().enumerate() {
            out.poses[j.child] = out.poses[j.parent] * j.origin * j.motion(m.joint_value(ji, x));
        }
        self.body.place(&out.poses, &mut out.centres, &mut out.bounds);
        out.axis.clear();
        out.anchor.clear();
        for cj in &self.joints {
            let j = &m.joints[cj.joint];
            let frame = out.poses[j.parent] * j.origin;
            out.axis.push(frame.rotation * j.axis.into_inner());
            out.anchor.push(frame.translation.vector);
        }
    }

    /// Holds the links in `frozen` (link index, world pose) where they are given, whatever `x`
    /// is: the object left standing while the robot moves without it (grasp switching, a
    /// sequence's transitions). The model itself changes: each frozen link's joint is made a
    /// fixed joint from the root whose origin is the link's pose, so every evaluator (the f64
    /// reference, the f32 kernel, the GPU's tables) sees an ordinary model with those links on
    /// the world, and their Jacobian rows are zero: no DoF moves them. The DoFs that moved them
    /// stay in `x` and move nothing. A frozen link with a descendant that is not frozen would
    /// carry it along; [`crate::planning::switch::frozen_at`] freezes a whole object.
    pub(crate) fn freeze(&mut self, frozen: Vec<(usize, Isometry3<f64>)>) {
        let root = self.model.root;
        for (l, pose) in frozen {
            // The root has no joint and sits at the identity; an AKR's root is the virtual
            // base's world link, never an object link.
            let Some(j) = self.model.links[l].parent_joint else { continue };
            let joint = &mut self.model.joints[j];
            joint.parent = root;
            joint.origin = pose;
            joint.kind = JointKind::Fixed;
            self.above[l].clear();
        }
    }

    /// The problem with its tip reference (and pose target) at `tip_ref`, the tip constraint
    /// fixed: IK at a pick and place's goal placement.
    pub(crate) fn at_tip(&self, tip_ref: Isometry3<f64>) -> Problem {
        let mut p = self.clone();
        p.tip_ref = tip_ref;
        p.target = (p.tip, tip_ref);
        p.constraint = Constraint::Fixed;
        p
    }

    /// `row += d(g . p)/dx` for the world point `p` fixed on link `l`.
    #[inline]
    pub(crate) fn point_row(&self, posed: &Posed, l: usize, p: &Vector3<f64>, g: &Vector3<f64>, row: &mut [f64]) {
        for &k in &self.above[l] {
            let cj = &self.joints[k];
            let v = if cj.revolute { posed.axis[k].cross(&(p - posed.anchor[k])) } else { posed.axis[k] };
            row[cj.col] += cj.scale * g.dot(&v);
        }
    }

    /// `row += d(g . theta)/dx` for a small rotation `theta` of link `l`.
    #[inline]
    pub(crate) fn angular_row(&self, posed: &Posed, l: usize, g: &Vector3<f64>, row: &mut [f64]) {
        for &k in &self.above[l] {
            let cj = &self.joints[k];
            if cj.revolute {
                row[cj.col] += cj.scale * g.dot(&posed.axis[k]);
            }
        }
    }

    /// The tip's deviation from its reference (the constraint's components only).
    pub(crate) fn tip_error(&self, posed: &Posed) -> TipError {
        let t = &posed.poses[self.tip];
        let dp = t.translation.vector - self.tip_ref.translation.vector;
        let dr = (t.rotation * self.tip_ref.rotation.inverse()).scaled_axis();
        match self.constraint {
            Constraint::Fixed => TipError { position_m: dp.norm(), rotation_rad: dr.norm() },
            Constraint::Planar => TipError { position_m: dp.z.abs(), rotation_rad: (dr.x * dr.x + dr.y * dr.y).sqrt() },
            Constraint::Free => TipError::default(),
        }
    }

    /// The target link's deviation from its target pose (see [`Problem::target`]).
    pub(crate) fn target_error(&self, posed: &Posed) -> TipError {
        let (dp, dr) = self.tip_residual(posed);
        TipError { position_m: dp.norm(), rotation_rad: dr.norm() }
    }

    /// [`Problem::target_error`] at configuration `x`, from the target link's pose alone (FK
    /// along its path, the same products as [`Problem::pose`], so the same bits).
    pub(crate) fn target_error_at(&self, x: &[f64]) -> TipError {
        let (l, r) = &self.target;
        let t = self.model.path_to(*l).into_iter().fold(Isometry3::identity(), |t, ji| {
            let j = &self.model.joints[ji];
            t * j.origin * j.motion(self.model.joint_value(ji, x))
        });
        let (dp, dr) = pose_residual(&t, r);
        TipError { position_m: dp.norm(), rotation_rad: dr.norm() }
    }

    fn tip_residual(&self, posed: &Posed) -> (Vector3<f64>, Vector3<f64>) {
        let (l, r) = &self.target;
        pose_residual(&posed.poses[*l], r)
    }

    /// Adds this configuration's tip and collision terms to `gn` (columns `offset..offset + n`
    /// of a row of length `gn.n`, times `w`), and returns its cost.
    pub fn accumulate(&self, posed: &Posed, s: &Scales, gn: &mut Gn, offset: usize, w: f64, row: &mut Vec<f64>) {
        row.resize(gn.n, 0.0);
        let (dp, dr) = self.tip_residual(posed);
        let link = self.target.0;
        let tip_p = posed.poses[link].translation.vector;
        let comps: &[usize] = match self.constraint {
            Constraint::Fixed => &[0, 1, 2, 3, 4, 5],
            Constraint::Planar => &[2, 3, 4],
            Constraint::Free => &[],
        };
        for &c in comps {
            row.iter_mut().for_each(|v| *v = 0.0);
            let mut e = Vector3::zeros();
            e[c % 3] = 1.0;
            let sub = &mut row[offset..offset + self.n];
            let r = if c < 3 {
                self.point_row(posed, link, &tip_p, &e, sub);
                sub.iter_mut().for_each(|v| *v *= s.tip_position);
                dp[c] * s.tip_position
            } else {
                self.angular_row(posed, link, &e, sub);
                sub.iter_mut().for_each(|v| *v *= s.tip_rotation);
                dr[c - 3] * s.tip_rotation
            };
            gn.add(r, row, w);
        }
        if s.collision == 0.0 {
            return;
        }
        self.body.contacts(posed, &self.world, s.activation, s.pair_activation, |c| {
            row.iter_mut().for_each(|v| *v = 0.0);
            let sub = &mut row[offset..offset + self.n];
            let (la, pa, ga) = c.a;
            self.point_row(posed, la, &pa, &ga, sub);
            if let Some((lb, pb, gb)) = c.b {
                self.point_row(posed, lb, &pb, &gb, sub);
            }
            // r = activation - clearance: dr/dx = -d(clearance)/dx.
            sub.iter_mut().for_each(|v| *v *= -s.collision);
            let act = if c.b.is_some() { s.pair_activation } else { s.activation };
            gn.add((act - c.clearance) * s.collision, row, w);
        });
    }

    /// Cost of the same terms without derivatives.
    pub fn cost(&self, posed: &Posed, s: &Scales) -> f64 {
        let (dp, dr) = self.tip_residual(posed);
        let mut c = match self.constraint {
            Constraint::Fixed => {
                dp.norm_squared() * s.tip_position.powi(2) + dr.norm_squared() * s.tip_rotation.powi(2)
            }
            Constraint::Planar => {
                dp.z.powi(2) * s.tip_position.powi(2) + (dr.x * dr.x + dr.y * dr.y) * s.tip_rotation.powi(2)
            }
            Constraint::Free => 0.0,
        };
        if s.collision > 0.0 {
            self.body.contacts_value(posed, &self.world, s.activation, s.pair_activation, |k| {
                let act = if k.b.is_some() { s.pair_activation } else { s.activation };
                c += ((act - k.clearance) * s.collision).powi(2)
            });
        }
        c
    }

    /// Clamps `x` into the joint limits.
    pub fn clamp(&self, x: &mut [f64]) {
        for ((v, lo), hi) in x.iter_mut().zip(&self.lower).zip(&self.upper) {
            *v = v.clamp(*lo, *hi);
        }
    }

    /// The TCP's world pose the grasp asks for with the object at `q_object`: where IK aims.
    pub(crate) fn tcp_target(&self, q_object: &[f64]) -> Isometry3<f64> {
        // Put the robot anywhere, the object state as asked: the tip's offset from the TCP is
        // then fixed by the chain, so the TCP target is tip_ref * (tip seen from the TCP)^-1.
        let mut x = self.record.home.clone();
        x[self.object_dofs.clone()].copy_from_slice(q_object);
        let mut p = Posed::default();
        self.pose(&x, &mut p);
        let tip_in_tcp = p.poses[self.tcp].inverse() * p.poses[self.tip];
        self.tip_ref * tip_in_tcp.inverse()
    }
}

#[cfg(test)]
#[path = "problem_tests.rs"]
mod tests;
