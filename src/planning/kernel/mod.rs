//! The planner's evaluation kernel: the cost and Gauss-Newton terms of [`Problem`] for a batch
//! of configurations, in f32, sixteen configurations at a time in lock step.
//!
//! What it computes is what [`Problem::cost`] and [`Problem::accumulate`] compute (the tip
//! residual under the problem's constraint, world contacts against the field and the floor with
//! the same culling, sphere pairs), from a different layout:
//! - **the pruned chain** ([`chain`]): only the joints that move, each link folded into the body
//!   of the movable joint above it with its spheres, every joint turned to move about its own z;
//! - **structure of arrays**: a block holds [`LANES`] configurations and every value is a run of
//!   `LANES` lanes (the `crate::model::fk` layout), so each step is a fixed-length lane loop
//!   that vectorises; runtime-dispatched AVX2 and AVX-512 copies of the same code, no FMA, so
//!   all copies give the same bits;
//! - **Jacobian-transpose accumulation by wrenches**: a contact's Jacobian row is `J_b w` where
//!   `w = (p x n, n)` is the contact's wrench at its point `p` with direction `n` and `J_b` the
//!   screw axes of the joints above its body `b`. So each body sums `w w^T` and `w r` (6 x 6 and
//!   6), bodies are summed up the tree, and `H[k][l] = s_k^T W_deeper s_l` for joint `l` above
//!   `k`: the cost of a contact no longer grows with the number of joints.
//! - **positions relative to a centre** near where the robot works (the pose residual's
//!   reference point): the kernel's root sits at minus the centre, so f32 carries positions of a
//!   metre or two rather than of several metres from the world's origin, and moments (`p x n`,
//!   `o x a`) do not cancel large numbers; the field's origin and the floor are shifted to match. A sphere pair joins
//!   two bodies: each sums its own wrench, and the pair's cross term `w_a w_b^T` is summed per
//!   body pair and enters as `J_a C J_b^T` plus its transpose.
//!
//! A frozen link (an object left standing while the robot moves, [`Problem::freeze`]) is a
//! link on the root body like any other world-fixed one.
//!
//! Deliberately absent: finite differences, allocation per block (the scratch is allocated once
//! per call). f32 is for optimisation only: every emitted trajectory is judged by the f64 checks
//! of `crate::planning::postprocess` and `crate::planning::certify`.

mod block;
pub(crate) mod chain;
#[cfg(test)]
mod tests;

use crate::geometry::esdf::Esdf;
use crate::model::fk::LANES;
use crate::planning::problem::{Constraint, Problem, Scales};
use chain::Chain;
use nalgebra::Matrix3;
use std::sync::Arc;

#[derive(Clone, Debug)]
struct KJoint {
    parent: usize,
    /// The parent body to the joint frame: rotation rows, translation.
    rot: [f32; 9],
    trans: [f32; 3],
    prismatic: bool,
    col: usize,
    scale: f32,
    offset: f32,
}

/// A link with spheres, on its body.
#[derive(Clone, Debug)]
struct KLink {
    body: usize,
    first: usize,
    count: usize,
    /// Bounding sphere's centre in the body frame, and its radius.
    bound: [f32; 3],
    radius: f32,
    field: bool,
    floor: bool,
    slack: f32,
}

/// Receives one configuration's terms: index, cost, `g`, `H`.
pub type Terms<'a> = dyn FnMut(usize, f64, &[f64], &[f64]) + 'a;

/// One problem compiled for the kernel.
#[derive(Clone, Debug)]
pub struct Kernel {
    n: usize,
    joints: Vec<KJoint>,
    /// Per body, its joints from the root.
    paths: Vec<Vec<usize>>,
    links: Vec<KLink>,
    /// Sphere centres in their body's frame, and radii.
    spheres: Vec<[f32; 4]>,
    /// Links checked against the field or the floor, and sphere-pair link pairs (into `links`).
    world: Vec<usize>,
    pairs: Vec<(usize, usize)>,
    /// Per pair, its slot in `pair_bodies` (`None` when both links are on one body), and the
    /// distinct body pairs that sphere pairs join.
    pair_slot: Vec<Option<usize>>,
    pair_bodies: Vec<(usize, usize)>,
    /// The pose residual's link: its body, its offset's translation, and `R_offset R_ref^T`.
    target_body: usize,
    target_t: [f32; 3],
    target_q: [f32; 9],
    /// The centre positions are taken from: the target's reference position in the world.
    centre: [f32; 3],
    /// Residual components (0-2 position, 3-5 rotation) the constraint keeps.
    comps: Vec<usize>,
    scales: [f32; 5],
    field: Arc<Esdf>,
    /// The field's origin relative to the centre.
    origin: [f32; 3],
    inv_voxel: f32,
    dims: [usize; 3],
    avx2: bool,
    avx512: bool,
}

fn rows(m: &Matrix3<f64>) -> [f32; 9] {
    [0, 1, 2, 3, 4, 5, 6, 7, 8].map(|k| m[(k / 3, k % 3)] as f32)
}

impl Kernel {
    /// The kernel of `p` under scales `s`; `None` where the kernel does not apply (a field one
    /// voxel thick or of more than 2^32 voxels).
    pub fn new(p: &Problem, s: &Scales) -> Option<Kernel> {
        let grid = &p.world.field.grid;
        let voxels = grid.dims.iter().product::<usize>();
        if grid.dims.iter().any(|&d| d < 2) || p.world.field.dist.len() != voxels || voxels > u32::MAX as usize {
            return None;
        }
        let chain = Chain::new(&p.model);
        let joints = chain
            .joints
            .iter()
            .map(|j| {
                let r = j.pre.rotation.to_rotation_matrix();
                let t = j.pre.translation.vector;
                KJoint {
                    parent: j.parent,
                    rot: rows(r.matrix()),
                    trans: [t.x as f32, t.y as f32, t.z as f32],
                    prismatic: j.prismatic,
                    col: j.col,
                    scale: j.scale as f32,
                    offset: j.offset as f32,
                }
            })
            .collect();
        let tables = p.body.tables();
        let (mut links, mut spheres, mut index) = (Vec::new(), Vec::new(), vec![usize::MAX; tables.links.len()]);
        for (l, &(first, count, flag, bound, radius, slack)) in tables.links.iter().enumerate() {
            if count == 0 {
                continue;
            }
            let (body, off) = &chain.links[l];
            let to_body = |c: nalgebra::Vector3<f64>| off * nalgebra::Point3::from(c);
            let b = to_body(bound);
            index[l] = links.len();
            links.push(KLink {
                body: *body,
                first: spheres.len(),
                count,
                bound: [b.x as f32, b.y as f32, b.z as f32],
                radius: radius as f32,
                field: flag >= 1,
                floor: flag == 2,
                slack: slack as f32,
            });
            for sp in &tables.spheres[first..first + count] {
                let c = to_body(nalgebra::Vector3::new(sp[0], sp[1], sp[2]));
                spheres.push([c.x as f32, c.y as f32, c.z as f32, sp[3] as f32]);
            }
        }
        let world = links.iter().enumerate().filter(|(_, k)| k.field || k.floor).map(|(i, _)| i).collect();
        let pairs: Vec<(usize, usize)> = tables.pairs.iter().map(|&(a, b)| (index[a], index[b])).collect();
        let mut pair_bodies: Vec<(usize, usize)> = Vec::new();
        let pair_slot = pairs
            .iter()
            .map(|&(a, b)| {
                let key = (links[a].body, links[b].body);
                (key.0 != key.1).then(|| {
                    pair_bodies.iter().position(|&k| k == key).unwrap_or_else(|| {
                        pair_bodies.push(key);
                        pair_bodies.len() - 1
                    })
                })
            })
            .collect();
        let (tl, tref) = &p.target;
        let (target_body, off) = &chain.links[*tl];
        let q = off.rotation.to_rotation_matrix().matrix() * tref.rotation.to_rotation_matrix().matrix().transpose();
        let (ot, rt) = (off.translation.vector, tref.translation.vector);
        let comps = match p.constraint {
            Constraint::Fixed => vec![0, 1, 2, 3, 4, 5],
            Constraint::Planar => vec![2, 3, 4],
            Constraint::Free => vec![],
        };
        #[cfg(target_arch = "x86_64")]
        let (avx2, avx512) = (std::is_x86_feature_detected!("avx2"), std::is_x86_feature_detected!("avx512f"));
        #[cfg(not(target_arch = "x86_64"))]
        let (avx2, avx512) = (false, false);
        Some(Kernel {
            n: p.n,
            joints,
            paths: chain.paths,
            links,
            spheres,
            world,
            pairs,
            pair_slot,
            pair_bodies,
            target_body: *target_body,
            target_t: [ot.x as f32, ot.y as f32, ot.z as f32],
            target_q: rows(&q),
            centre: [rt.x as f32, rt.y as f32, rt.z as f32],
            comps,
            scales: [s.tip_position, s.tip_rotation, s.collision, s.activation, s.pair_activation].map(|v| v as f32),
            origin: [0, 1, 2].map(|a| (grid.origin[a] - rt[a]) as f32),
            inv_voxel: (1.0 / grid.voxel) as f32,
            dims: grid.dims,
            field: p.world.field.clone(),
            avx2,
            avx512,
        })
    }

    /// The joints the kernel moves (the pruned chain's length).
    pub fn chain_joints(&self) -> usize {
        self.joints.len()
    }

    /// The same kernel restricted to its portable copy (for the identical-bits check).
    pub fn portable(mut self) -> Kernel {
        self.avx2 = false;
        self.avx512 = false;
        self
    }

    /// Cost of every configuration, in order.
    pub fn costs(&self, configs: &[Vec<f64>]) -> Vec<f64> {
        let mut s = block::Scratch::new(self);
        let mut out = Vec::with_capacity(configs.len());
        for chunk in configs.chunks(LANES) {
            s.load(self, chunk);
            self.run::<false>(&mut s);
            out.extend(s.cost[..chunk.len()].iter().map(|&c| c as f64));
        }
        out
    }

    /// Cost, gradient `g` (n) and Gauss-Newton matrix `H` (n x n, row major) of every
    /// configuration, handed to `f` in order with the configuration's index.
    pub fn terms(&self, configs: &[Vec<f64>], f: &mut Terms<'_>) {
        let n = self.n;
        let mut s = block::Scratch::new(self);
        let (mut g, mut h) = (vec![0.0; n], vec![0.0; n * n]);
        for (b, chunk) in configs.chunks(LANES).enumerate() {
            s.load(self, chunk);
            self.run::<true>(&mut s);
            for lane in 0..chunk.len() {
                g.iter_mut().zip(&s.g).for_each(|(o, v)| *o = v[lane] as f64);
                h.iter_mut().zip(&s.h).for_each(|(o, v)| *o = v[lane] as f64);
                f(b * LANES + lane, s.cost[lane] as f64, &g, &h);
            }
        }
    }

    fn run<const GRAD: bool>(&self, s: &mut block::Scratch) {
        #[cfg(target_arch = "x86_64")]
        {
            if self.avx512 {
                // SAFETY: `avx512` is set only when the running processor supports AVX-512F.
                return unsafe { self.run_avx512::<GRAD>(s) };
            }
            if self.avx2 {
                // SAFETY: `avx2` is set only when the running processor supports AVX2.
                return unsafe { self.run_avx2::<GRAD>(s) };
            }
        }
        self.block::<GRAD>(s)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn run_avx512<const GRAD: bool>(&self, s: &mut block::Scratch) {
        self.block::<GRAD>(s)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn run_avx2<const GRAD: bool>(&self, s: &mut block::Scratch) {
        self.block::<GRAD>(s)
    }
}
