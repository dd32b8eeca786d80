//! The pruned planning chain: only the joints that move, every rigid link folded into the body
//! of the nearest movable joint above it, each movable joint turned to move about (or along) its
//! frame's z axis.
//!
//! An AKR has ~45 joints (a virtual base, the arm, fingers, the object's links, many of them
//! fixed or frozen); the planner's configuration moves ~11. Here body 0 is the root and body
//! `k + 1` the frame after movable joint `k`; every link of the model is `(body, offset)`: its
//! pose is the body's pose times a constant. Built in f64 once per problem; [`Chain::fk`] is the
//! f64 scalar reference the blocked f32 kernel (`super::block`) is checked against, and what the
//! pruning test compares with the full model's FK.

use crate::model::kinematics::{JointKind, Model, Source};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};

/// One movable joint of the pruned chain.
#[derive(Clone, Debug)]
pub(crate) struct Joint {
    /// Body the joint hangs from (0 the root, `k + 1` the frame after joint `k`).
    pub(crate) parent: usize,
    /// The parent body's frame to this joint's frame, which moves about or along its z axis.
    pub(crate) pre: Isometry3<f64>,
    pub(crate) prismatic: bool,
    /// Configuration column, multiplier and offset: the joint value is `scale * q[col] + offset`.
    pub(crate) col: usize,
    pub(crate) scale: f64,
    pub(crate) offset: f64,
}

/// A model's movable joints and where each of its links sits on them.
#[derive(Clone, Debug)]
pub(crate) struct Chain {
    pub(crate) joints: Vec<Joint>,
    /// Per model link: its body and the body frame to the link frame.
    pub(crate) links: Vec<(usize, Isometry3<f64>)>,
    /// Per body, the joints from the root to it, root first (body `k + 1` ends with `k`).
    pub(crate) paths: Vec<Vec<usize>>,
}

/// The rotation taking +z onto `axis`.
fn z_onto(axis: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::rotation_between(&Vector3::z(), axis)
        .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI))
}

impl Chain {
    /// The pruned chain of `m`. A joint moves when it has a configuration source and is not
    /// fixed; a joint without a source (a frozen object joint) sits at value 0, as in
    /// [`Model::joint_value`], and folds into its parent like a fixed one.
    pub(crate) fn new(m: &Model) -> Chain {
        let mut links = vec![(0usize, Isometry3::identity()); m.links.len()];
        let mut joints: Vec<Joint> = Vec::new();
        let mut paths: Vec<Vec<usize>> = vec![Vec::new()];
        for j in &m.joints {
            let (body, off) = links[j.parent];
            let source = match j.source {
                Source::None => None,
                Source::Active(i) => Some((i, 1.0, 0.0)),
                Source::Mimic { leader, multiplier, offset } => Some((leader, multiplier, offset)),
            };
            match (j.kind, source) {
                (JointKind::Fixed, _) | (_, None) => links[j.child] = (body, off * j.origin),
                (kind, Some((col, scale, offset))) => {
                    // motion(v) = A * Z(v) * A^-1 with A taking z onto the axis, so the child link
                    // is (parent * off * origin * A) * Z(v) * A^-1: a new body and offset A^-1.
                    let a = z_onto(&j.axis.into_inner());
                    let k = joints.len();
                    joints.push(Joint {
                        parent: body,
                        pre: off * j.origin * Isometry3::from_parts(Default::default(), a),
                        prismatic: kind == JointKind::Prismatic,
                        col,
                        scale,
                        offset,
                    });
                    let mut path = paths[body].clone();
                    path.push(k);
                    paths.push(path);
                    links[j.child] = (k + 1, Isometry3::from_parts(Default::default(), a.inverse()));
                }
            }
        }
        Chain { joints, links, paths }
    }

    /// Bodies: the root and one per movable joint.
    #[cfg(test)]
    pub(crate) fn bodies(&self) -> usize {
        self.joints.len() + 1
    }

    /// World poses of every body at configuration `q` (f64, scalar).
    #[cfg(test)]
    pub(crate) fn fk(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        let mut bodies = vec![Isometry3::identity(); self.bodies()];
        for (k, j) in self.joints.iter().enumerate() {
            let v = j.scale * q[j.col] + j.offset;
            let motion = if j.prismatic {
                Isometry3::translation(0.0, 0.0, v)
            } else {
                Isometry3::from_parts(Default::default(), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), v))
            };
            bodies[k + 1] = bodies[j.parent] * j.pre * motion;
        }
        bodies
    }

    /// World pose of model link `l` given the body poses.
    #[cfg(test)]
    pub(crate) fn link_pose(&self, bodies: &[Isometry3<f64>], l: usize) -> Isometry3<f64> {
        let (b, off) = &self.links[l];
        bodies[*b] * off
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::base::rng::Rng;

    #[test]
    fn every_link_of_the_pruned_chain_sits_where_the_full_models_fk_puts_it() {
        let p = &crate::planning::fixture::problem(&[0.0; 7]);
        let chain = Chain::new(&p.model);
        assert!(chain.joints.len() < p.model.joints.len(), "nothing pruned");
        assert!(chain.joints.len() >= p.n, "every DoF has a joint");
        let mut rng = Rng::derive(7, 0);
        let mut worst: f64 = 0.0;
        for _ in 0..2000 {
            let q: Vec<f64> = (0..p.n).map(|d| rng.uniform(p.lower[d], p.upper[d])).collect();
            let full = p.model.fk(&q).unwrap();
            let bodies = chain.fk(&q);
            for (l, f) in full.iter().enumerate() {
                let c = chain.link_pose(&bodies, l);
                worst = worst.max((c.translation.vector - f.translation.vector).norm());
                worst = worst.max(c.rotation.angle_to(&f.rotation));
            }
        }
        assert!(worst < 1e-9, "pruned FK differs by {worst}");
    }
}
