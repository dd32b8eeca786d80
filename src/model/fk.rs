//! Batched forward kinematics, Jacobians and sphere positions: the planner's inner loop.
//!
//! A [`Model`] compiles into a [`BatchFk`]: one flat record per joint in topological order
//! (parent link, child link, origin rotation and translation, axis, kind, configuration index),
//! no pointers, the same layout a GPU kernel reads. Batches are blocked (array of structures of
//! arrays): configurations go in blocks of [`LANES`]; within a block every value is a run of
//! `LANES` lanes, so each kernel step works on fixed-size lane arrays that vectorise, and a
//! block's whole pose set (links x 12 x LANES) stays in the L1 cache.
//!
//! Layouts (rotation rows then translation, metres and radians), for configuration
//! `i = b * LANES + lane`:
//! - configurations: `q[(b * dof + d) * LANES + lane]` ([`BatchFk::pack`] builds it);
//! - link poses: `poses[((b * links + l) * 12 + k) * LANES + lane]`, `k` = r00 r01 r02 r10 r11
//!   r12 r20 r21 r22 tx ty tz, in the model's root frame;
//! - sphere centres: `out[((b * spheres + s) * 3 + c) * LANES + lane]`.
//!
//! f32 uses a polynomial sine/cosine (max error below 3e-7 within +-2 pi, 2e-6 within +-50 rad,
//! so positions agree with the f64 path to a few micrometres); f64 uses the standard library.

use crate::model::kinematics::{JointKind, Model, Source};
use rayon::prelude::*;

/// Floating-point types the batch kernels run in.
pub trait Real:
    Copy
    + Send
    + Sync
    + Default
    + PartialOrd
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Neg<Output = Self>
    + 'static
{
    fn from_f64(x: f64) -> Self;
    fn to_f64(self) -> f64;
    fn sin_cos_fast(self) -> (Self, Self);
}

impl Real for f64 {
    fn from_f64(x: f64) -> Self {
        x
    }
    fn to_f64(self) -> f64 {
        self
    }
    fn sin_cos_fast(self) -> (f64, f64) {
        self.sin_cos()
    }
}

impl Real for f32 {
    fn from_f64(x: f64) -> Self {
        x as f32
    }
    fn to_f64(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn sin_cos_fast(self) -> (f32, f32) {
        // Reduce to r in [-pi/4, pi/4] around the nearest multiple of pi/2 (two-constant
        // Cody-Waite), then minimax polynomials; branch-free so it vectorises.
        const TWO_OVER_PI: f32 = std::f32::consts::FRAC_2_PI;
        const PIO2_HI: f32 = 1.570_796_4;
        const PIO2_LO: f32 = -4.371_139e-8;
        // Round to nearest by adding and subtracting 1.5 * 2^23 (plain SSE2, no libm call).
        const MAGIC: f32 = 12_582_912.0;
        let k = (self * TWO_OVER_PI + MAGIC) - MAGIC;
        let r = (self - k * PIO2_HI) - k * PIO2_LO;
        let r2 = r * r;
        let s = r + r * r2 * (-1.666_665_5e-1 + r2 * (8.332_161e-3 + r2 * -1.951_529_6e-4));
        let c = 1.0 - 0.5 * r2 + r2 * r2 * (4.166_664_6e-2 + r2 * (-1.388_731_6e-3 + r2 * 2.443_315_7e-5));
        // Quadrant selection without branches: odd quadrants swap (s, c) -> (c, -s), quadrants 2
        // and 3 negate both.
        let qi = k as i32;
        let odd = (qi & 1) as f32;
        let sign = 1.0 - 2.0 * ((qi >> 1) & 1) as f32;
        (sign * (s + odd * (c - s)), sign * (c - odd * (s + c)))
    }
}

#[derive(Clone, Debug)]
struct Row<T> {
    parent: usize,
    child: usize,
    rot: [T; 9],
    trans: [T; 3],
    axis: [T; 3],
    kind: JointKind,
    /// Configuration index, multiplier and offset (a plain active joint: multiplier 1, offset 0).
    src: Option<(usize, T, T)>,
    /// The axis is exactly +z (a cheaper rotation).
    z_axis: bool,
    /// The origin's rotation is exactly the identity.
    identity_rot: bool,
}

/// A model compiled for batched evaluation.
#[derive(Clone, Debug)]
pub struct BatchFk<T> {
    rows: Vec<Row<T>>,
    links: usize,
    root: usize,
    dof: usize,
    /// For each link, the joints from the root to it (indices into `rows`).
    paths: Vec<Vec<usize>>,
    /// Whether the AVX2 and AVX-512 copies of the kernel may run here.
    avx2: bool,
    avx512: bool,
}

/// Configurations per block: the lanes that one pass of the kernels processes together.
pub const LANES: usize = 16;

impl<T: Real> BatchFk<T> {
    pub fn new(m: &Model) -> BatchFk<T> {
        let rows = m
            .joints
            .iter()
            .map(|j| {
                let r = j.origin.rotation.to_rotation_matrix();
                let r = r.matrix();
                let t = j.origin.translation.vector;
                Row {
                    parent: j.parent,
                    child: j.child,
                    rot: [
                        r[(0, 0)],
                        r[(0, 1)],
                        r[(0, 2)],
                        r[(1, 0)],
                        r[(1, 1)],
                        r[(1, 2)],
                        r[(2, 0)],
                        r[(2, 1)],
                        r[(2, 2)],
                    ]
                    .map(T::from_f64),
                    trans: [t.x, t.y, t.z].map(T::from_f64),
                    axis: [j.axis.x, j.axis.y, j.axis.z].map(T::from_f64),
                    kind: j.kind,
                    src: match j.source {
                        Source::None => None,
                        Source::Active(i) => Some((i, T::from_f64(1.0), T::from_f64(0.0))),
                        Source::Mimic { leader, multiplier, offset } => {
                            Some((leader, T::from_f64(multiplier), T::from_f64(offset)))
                        }
                    },
                    z_axis: j.axis.x == 0.0 && j.axis.y == 0.0 && j.axis.z == 1.0,
                    identity_rot: j.origin.rotation == nalgebra::UnitQuaternion::identity(),
                }
            })
            .collect();
        let paths = (0..m.links.len()).map(|l| m.path_to(l)).collect();
        #[cfg(target_arch = "x86_64")]
        let avx2 = std::is_x86_feature_detected!("avx2");
        #[cfg(target_arch = "x86_64")]
        let avx512 = std::is_x86_feature_detected!("avx512f");
        #[cfg(not(target_arch = "x86_64"))]
        let (avx2, avx512) = (false, false);
        BatchFk { rows, links: m.links.len(), root: m.root, dof: m.dof(), paths, avx2, avx512 }
    }

    /// Blocks needed for `n` configurations.
    pub fn blocks(n: usize) -> usize {
        n.div_ceil(LANES)
    }

    /// Length of a blocked configuration buffer for `n` configurations.
    pub(crate) fn q_len(&self, n: usize) -> usize {
        Self::blocks(n) * self.dof * LANES
    }

    /// Length of a blocked pose buffer for `n` configurations.
    pub fn pose_len(&self, n: usize) -> usize {
        Self::blocks(n) * self.links * 12 * LANES
    }

    /// Packs configurations given one after another (`q[i * dof + d]`) into blocks; the last
    /// block is padded with copies of the last configuration.
    pub fn pack(&self, q: &[T]) -> Vec<T> {
        let n = q.len() / self.dof.max(1);
        let mut out = vec![T::default(); self.q_len(n)];
        for b in 0..Self::blocks(n) {
            for lane in 0..LANES {
                let i = (b * LANES + lane).min(n.saturating_sub(1));
                for d in 0..self.dof {
                    out[(b * self.dof + d) * LANES + lane] = q[i * self.dof + d];
                }
            }
        }
        out
    }

    /// Value `k` (see the module doc) of link `l`'s pose for configuration `i`.
    #[inline]
    #[cfg(test)]
    pub(crate) fn pose_value(&self, poses: &[T], i: usize, l: usize, k: usize) -> T {
        let (b, lane) = (i / LANES, i % LANES);
        poses[((b * self.links + l) * 12 + k) * LANES + lane]
    }

    /// Poses of every link for every configuration of the blocked buffer `q` (see [`pack`]).
    ///
    /// [`pack`]: BatchFk::pack
    pub fn fk(&self, q: &[T], poses: &mut [T]) {
        let nb = q.len() / (self.dof * LANES).max(1);
        assert_eq!(q.len(), nb * self.dof * LANES, "q must be whole blocks");
        assert_eq!(poses.len(), nb * self.links * 12 * LANES, "poses must match q's blocks");
        let per = self.links * 12 * LANES;
        for (b, block) in poses.chunks_exact_mut(per).enumerate() {
            self.fk_block(&q[b * self.dof * LANES..(b + 1) * self.dof * LANES], block);
        }
    }

    /// One block: `q` is `[dof][LANES]`, `poses` is `[links][12][LANES]`. Runs a copy compiled
    /// for AVX2 where the processor has it (same arithmetic, so the same bits).
    #[inline]
    fn fk_block(&self, q: &[T], poses: &mut [T]) {
        #[cfg(target_arch = "x86_64")]
        {
            if self.avx512 {
                // SAFETY: `avx512` is set only when the running processor supports AVX-512F.
                return unsafe { self.fk_block_avx512(q, poses) };
            }
            if self.avx2 {
                // SAFETY: `avx2` is set only when the running processor supports AVX2.
                return unsafe { self.fk_block_avx2(q, poses) };
            }
        }
        self.fk_block_portable(q, poses)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    fn fk_block_avx512(&self, q: &[T], poses: &mut [T]) {
        self.fk_block_portable(q, poses)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn fk_block_avx2(&self, q: &[T], poses: &mut [T]) {
        self.fk_block_portable(q, poses)
    }

    #[inline(always)]
    fn fk_block_portable(&self, q: &[T], poses: &mut [T]) {
        let (zero, one) = (T::from_f64(0.0), T::from_f64(1.0));
        let root = &mut poses[self.root * 12 * LANES..(self.root + 1) * 12 * LANES];
        for k in 0..12 {
            let v = if k == 0 || k == 4 || k == 8 { one } else { zero };
            root[k * LANES..(k + 1) * LANES].iter_mut().for_each(|x| *x = v);
        }
        for row in &self.rows {
            let o = row.rot;
            let t0 = row.trans;
            // The joint's local transform, lane-wise: local[k][lane], k as in the pose layout.
            let mut local = [[zero; LANES]; 12];
            for k in 0..9 {
                local[k] = [o[k]; LANES];
            }
            for k in 0..3 {
                local[9 + k] = [t0[k]; LANES];
            }
            match (row.kind, row.src) {
                (JointKind::Revolute | JointKind::Continuous, Some((qi, mul, off))) => {
                    let [ax, ay, az] = row.axis;
                    let qs = &q[qi * LANES..(qi + 1) * LANES];
                    let mut sn = [zero; LANES];
                    let mut cs = [zero; LANES];
                    for lane in 0..LANES {
                        (sn[lane], cs[lane]) = (qs[lane] * mul + off).sin_cos_fast();
                    }
                    if row.z_axis {
                        // Axis +z (most URDF joints): origin * Rz = columns (o0 c + o1 s, o1 c - o0 s, o2).
                        for r in 0..3 {
                            for lane in 0..LANES {
                                local[r * 3][lane] = o[r * 3] * cs[lane] + o[r * 3 + 1] * sn[lane];
                                local[r * 3 + 1][lane] = o[r * 3 + 1] * cs[lane] - o[r * 3] * sn[lane];
                            }
                        }
                    } else {
                        // Rodrigues: R = c I + s [a]x + (1 - c) a a^T, then origin * R.
                        let mut m: [[T; LANES]; 9] = [[zero; LANES]; 9];
                        for lane in 0..LANES {
                            let (s, c) = (sn[lane], cs[lane]);
                            let t = one - c;
                            m[0][lane] = c + t * ax * ax;
                            m[1][lane] = t * ax * ay - s * az;
                            m[2][lane] = t * ax * az + s * ay;
                            m[3][lane] = t * ax * ay + s * az;
                            m[4][lane] = c + t * ay * ay;
                            m[5][lane] = t * ay * az - s * ax;
                            m[6][lane] = t * ax * az - s * ay;
                            m[7][lane] = t * ay * az + s * ax;
                            m[8][lane] = c + t * az * az;
                        }
                        for r in 0..3 {
                            for c in 0..3 {
                                for lane in 0..LANES {
                                    local[r * 3 + c][lane] = o[r * 3] * m[c][lane]
                                        + o[r * 3 + 1] * m[3 + c][lane]
                                        + o[r * 3 + 2] * m[6 + c][lane];
                                }
                            }
                        }
                    }
                }
                (JointKind::Prismatic, Some((qi, mul, off))) => {
                    let d = [0, 1, 2]
                        .map(|r| o[r * 3] * row.axis[0] + o[r * 3 + 1] * row.axis[1] + o[r * 3 + 2] * row.axis[2]);
                    let qs = &q[qi * LANES..(qi + 1) * LANES];
                    for r in 0..3 {
                        for lane in 0..LANES {
                            local[9 + r][lane] = t0[r] + d[r] * (qs[lane] * mul + off);
                        }
                    }
                }
                _ if row.identity_rot => {
                    // A fixed joint that only translates: the rotation is copied.
                    let (parent, child) = pair(poses, row.parent, row.child);
                    translate(parent, child, &t0);
                    continue;
                }
                _ => {}
            }
            let (parent, child) = pair(poses, row.parent, row.child);
            compose(parent, child, &local);
        }
    }

    /// Poses of every link for one configuration (`q` has `dof` values): `poses[l]` holds the 12
    /// values of link `l` (rotation rows, then translation). Scalar, no allocation.
    pub fn fk_single(&self, q: &[T], poses: &mut [[T; 12]]) {
        assert_eq!(q.len(), self.dof);
        assert_eq!(poses.len(), self.links);
        let (zero, one) = (T::from_f64(0.0), T::from_f64(1.0));
        poses[self.root] = [one, zero, zero, zero, one, zero, zero, zero, one, zero, zero, zero];
        for row in &self.rows {
            let o = row.rot;
            let mut r = o;
            let mut t = row.trans;
            match (row.kind, row.src) {
                (JointKind::Revolute | JointKind::Continuous, Some((qi, mul, off))) => {
                    let (s, c) = (q[qi] * mul + off).sin_cos_fast();
                    if row.z_axis {
                        for k in 0..3 {
                            r[k * 3] = o[k * 3] * c + o[k * 3 + 1] * s;
                            r[k * 3 + 1] = o[k * 3 + 1] * c - o[k * 3] * s;
                        }
                    } else {
                        let [ax, ay, az] = row.axis;
                        let u = one - c;
                        let m = [
                            c + u * ax * ax,
                            u * ax * ay - s * az,
                            u * ax * az + s * ay,
                            u * ax * ay + s * az,
                            c + u * ay * ay,
                            u * ay * az - s * ax,
                            u * ax * az - s * ay,
                            u * ay * az + s * ax,
                            c + u * az * az,
                        ];
                        for a in 0..3 {
                            for b in 0..3 {
                                r[a * 3 + b] = o[a * 3] * m[b] + o[a * 3 + 1] * m[3 + b] + o[a * 3 + 2] * m[6 + b];
                            }
                        }
                    }
                }
                (JointKind::Prismatic, Some((qi, mul, off))) => {
                    let v = q[qi] * mul + off;
                    for k in 0..3 {
                        t[k] = t[k]
                            + (o[k * 3] * row.axis[0] + o[k * 3 + 1] * row.axis[1] + o[k * 3 + 2] * row.axis[2]) * v;
                    }
                }
                _ => {}
            }
            let p = poses[row.parent];
            let mut out = [zero; 12];
            for a in 0..3 {
                for b in 0..3 {
                    out[a * 3 + b] = p[a * 3] * r[b] + p[a * 3 + 1] * r[3 + b] + p[a * 3 + 2] * r[6 + b];
                }
                out[9 + a] = p[a * 3] * t[0] + p[a * 3 + 1] * t[1] + p[a * 3 + 2] * t[2] + p[9 + a];
            }
            poses[row.child] = out;
        }
    }

    /// Geometric Jacobians of link `link` for poses that [`fk`](BatchFk::fk) computed:
    /// `jac[((b * 6 + row) * dof + d) * LANES + lane]`, rows 0-2 linear, 3-5 angular.
    pub fn jacobian(&self, poses: &[T], link: usize, jac: &mut [T]) {
        let nb = poses.len() / (self.links * 12 * LANES);
        assert_eq!(jac.len(), nb * 6 * self.dof * LANES, "jac must hold 6 * dof values per configuration");
        jac.iter_mut().for_each(|x| *x = T::from_f64(0.0));
        for b in 0..nb {
            let pose = |l: usize, k: usize, lane: usize| poses[((b * self.links + l) * 12 + k) * LANES + lane];
            for &ji in &self.paths[link] {
                let row = &self.rows[ji];
                let Some((d, mul, _)) = row.src else { continue };
                for lane in 0..LANES {
                    // The child's rotation maps the axis like the joint frame does (the axis is
                    // invariant under its own motion); a revolute joint keeps the frame's origin.
                    let a = [0, 1, 2].map(|r| {
                        pose(row.child, r * 3, lane) * row.axis[0]
                            + pose(row.child, r * 3 + 1, lane) * row.axis[1]
                            + pose(row.child, r * 3 + 2, lane) * row.axis[2]
                    });
                    let (lin, ang) = match row.kind {
                        JointKind::Prismatic => (a, [T::from_f64(0.0); 3]),
                        _ => {
                            let p = [0, 1, 2].map(|r| pose(link, 9 + r, lane) - pose(row.child, 9 + r, lane));
                            ([a[1] * p[2] - a[2] * p[1], a[2] * p[0] - a[0] * p[2], a[0] * p[1] - a[1] * p[0]], a)
                        }
                    };
                    for r in 0..3 {
                        let at = |r6: usize| ((b * 6 + r6) * self.dof + d) * LANES + lane;
                        jac[at(r)] = jac[at(r)] + mul * lin[r];
                        jac[at(r + 3)] = jac[at(r + 3)] + mul * ang[r];
                    }
                }
            }
        }
    }

    /// World centres of spheres given as (link, centre in the link frame):
    /// `out[((b * spheres + s) * 3 + c) * LANES + lane]`.
    #[cfg(test)]
    pub(crate) fn sphere_centres(&self, poses: &[T], spheres: &[(usize, [T; 3])], out: &mut [T]) {
        let nb = poses.len() / (self.links * 12 * LANES);
        assert_eq!(out.len(), nb * spheres.len() * 3 * LANES);
        for b in 0..nb {
            for (s, (l, c)) in spheres.iter().enumerate() {
                let base = (b * self.links + l) * 12 * LANES;
                for r in 0..3 {
                    for lane in 0..LANES {
                        let v = |k: usize| poses[base + k * LANES + lane];
                        out[((b * spheres.len() + s) * 3 + r) * LANES + lane] =
                            v(r * 3) * c[0] + v(r * 3 + 1) * c[1] + v(r * 3 + 2) * c[2] + v(9 + r);
                    }
                }
            }
        }
    }

    /// Poses of every link for many configurations given one after another (`q[i * dof + d]`),
    /// blocks spread over the rayon pool; returns `[i][link][12]`.
    pub fn fk_many(&self, q: &[T]) -> Vec<T> {
        let n = q.len() / self.dof.max(1);
        assert_eq!(q.len(), n * self.dof);
        let packed = self.pack(q);
        let mut poses = vec![T::default(); self.pose_len(n)];
        let per = self.links * 12 * LANES;
        poses.par_chunks_mut(per).zip(packed.par_chunks(self.dof * LANES)).for_each(|(p, qb)| self.fk_block(qb, p));
        let mut out = vec![T::default(); n * self.links * 12];
        let row = self.links * 12;
        out.par_chunks_mut(row * LANES).zip(poses.par_chunks(per)).for_each(|(o, block)| {
            for (lane, cfg) in o.chunks_mut(row).enumerate() {
                for (lk, v) in cfg.iter_mut().enumerate() {
                    *v = block[lk * LANES + lane];
                }
            }
        });
        out
    }
}

/// The pose blocks of a parent and a child link (distinct) of one block.
#[inline(always)]
fn pair<T>(poses: &mut [T], p: usize, c: usize) -> (&[T; 12 * LANES], &mut [T; 12 * LANES]) {
    let w = 12 * LANES;
    let (parent, child) = if p < c {
        let (a, b) = poses.split_at_mut(c * w);
        (&a[p * w..(p + 1) * w], &mut b[..w])
    } else {
        let (a, b) = poses.split_at_mut(p * w);
        (&b[..w], &mut a[c * w..(c + 1) * w])
    };
    (parent.try_into().expect("a pose block"), child.try_into().expect("a pose block"))
}

/// `child = parent * Translation(t)` for the lanes of one block.
#[inline(always)]
fn translate<T: Real>(parent: &[T; 12 * LANES], child: &mut [T; 12 * LANES], t: &[T; 3]) {
    let mut rows = [[T::default(); LANES]; 12];
    for (k, r) in rows.iter_mut().enumerate() {
        r.copy_from_slice(&parent[k * LANES..(k + 1) * LANES]);
    }
    let mut out = rows;
    for r in 0..3 {
        for lane in 0..LANES {
            out[9 + r][lane] = rows[r * 3][lane] * t[0]
                + rows[r * 3 + 1][lane] * t[1]
                + rows[r * 3 + 2][lane] * t[2]
                + rows[9 + r][lane];
        }
    }
    for (k, r) in out.iter().enumerate() {
        child[k * LANES..(k + 1) * LANES].copy_from_slice(r);
    }
}

/// `child = parent * local` for the lanes of one block (fixed sizes, so the loops vectorise).
#[inline(always)]
fn compose<T: Real>(parent: &[T; 12 * LANES], child: &mut [T; 12 * LANES], local: &[[T; LANES]; 12]) {
    let mut p = [[T::default(); LANES]; 12];
    for (k, r) in p.iter_mut().enumerate() {
        r.copy_from_slice(&parent[k * LANES..(k + 1) * LANES]);
    }
    let mut out = [[T::default(); LANES]; 12];
    for row in 0..3 {
        for col in 0..3 {
            for lane in 0..LANES {
                out[row * 3 + col][lane] = p[row * 3][lane] * local[col][lane]
                    + p[row * 3 + 1][lane] * local[3 + col][lane]
                    + p[row * 3 + 2][lane] * local[6 + col][lane];
            }
        }
        for lane in 0..LANES {
            out[9 + row][lane] = p[row * 3][lane] * local[9][lane]
                + p[row * 3 + 1][lane] * local[10][lane]
                + p[row * 3 + 2][lane] * local[11][lane]
                + p[9 + row][lane];
        }
    }
    for (k, r) in out.iter().enumerate() {
        child[k * LANES..(k + 1) * LANES].copy_from_slice(r);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::kinematics::testing::{random_q, shared};
    use crate::model::robot::Robot;

    fn summit_franka() -> Model {
        Robot::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/robots/summit_franka.toml"))
            .unwrap()
            .planned
    }

    #[test]
    fn f32_sin_cos_is_accurate() {
        let worst = |range: f64| {
            let mut w: f64 = 0.0;
            for k in -100_000..=100_000 {
                let x = (k as f64 * range / 100_000.0) as f32;
                let (s, c) = x.sin_cos_fast();
                w = w.max((s as f64 - (x as f64).sin()).abs()).max((c as f64 - (x as f64).cos()).abs());
            }
            w
        };
        // Joint ranges of real robots, and far beyond them.
        assert!(worst(std::f64::consts::TAU) < 3e-7, "{}", worst(std::f64::consts::TAU));
        assert!(worst(50.0) < 2e-6, "{}", worst(50.0));
    }

    #[test]
    fn batches_match_the_reference_fk_and_jacobians() {
        for m in [
            summit_franka(),
            Model::from_urdf_file(&shared("pal_tiago/tiago.urdf")).unwrap(),
            Model::from_urdf_file(&shared("objects/sektion_cabinet/sektion_cabinet.urdf")).unwrap(),
        ] {
            let n = 37; // not a multiple of LANES: the last block is padded
            let mut seed = 3;
            let qs: Vec<Vec<f64>> = (0..n).map(|_| random_q(&m, &mut seed)).collect();
            let aos: Vec<f64> = qs.iter().flatten().copied().collect();
            let fk64 = BatchFk::<f64>::new(&m);
            let fk32 = BatchFk::<f32>::new(&m);
            let (q64, q32) = (fk64.pack(&aos), fk32.pack(&aos.iter().map(|&x| x as f32).collect::<Vec<_>>()));
            let mut p64 = vec![0.0; fk64.pose_len(n)];
            let mut p32 = vec![0.0f32; fk32.pose_len(n)];
            fk64.fk(&q64, &mut p64);
            fk32.fk(&q32, &mut p32);
            let (mut e64, mut e32): (f64, f64) = (0.0, 0.0);
            for (i, q) in qs.iter().enumerate() {
                for (l, pose) in m.fk(q).unwrap().iter().enumerate() {
                    let r = pose.rotation.to_rotation_matrix();
                    let t = pose.translation.vector;
                    let want = [
                        r[(0, 0)],
                        r[(0, 1)],
                        r[(0, 2)],
                        r[(1, 0)],
                        r[(1, 1)],
                        r[(1, 2)],
                        r[(2, 0)],
                        r[(2, 1)],
                        r[(2, 2)],
                        t.x,
                        t.y,
                        t.z,
                    ];
                    for (k, w) in want.iter().enumerate() {
                        e64 = e64.max((fk64.pose_value(&p64, i, l, k) - w).abs());
                        e32 = e32.max((fk32.pose_value(&p32, i, l, k) as f64 - w).abs());
                    }
                }
            }
            assert!(e64 < 1e-12, "{}: f64 {e64}", m.name);
            assert!(e32 < 2e-5, "{}: f32 {e32}", m.name);
            let link = m.links.len() - 1;
            let mut jac = vec![0.0; BatchFk::<f64>::blocks(n) * 6 * m.dof() * LANES];
            fk64.jacobian(&p64, link, &mut jac);
            for (i, q) in qs.iter().enumerate() {
                let want = m.jacobian(q, link).unwrap();
                let (b, lane) = (i / LANES, i % LANES);
                for r in 0..6 {
                    for d in 0..m.dof() {
                        assert!((jac[((b * 6 + r) * m.dof() + d) * LANES + lane] - want[(r, d)]).abs() < 1e-12);
                    }
                }
            }
            // The scalar single-configuration path agrees too.
            let mut one = vec![[0.0; 12]; m.links.len()];
            for (i, q) in qs.iter().enumerate() {
                fk64.fk_single(q, &mut one);
                for (l, pose) in one.iter().enumerate() {
                    for (k, v) in pose.iter().enumerate() {
                        assert!((v - fk64.pose_value(&p64, i, l, k)).abs() < 1e-13);
                    }
                }
            }
            // The parallel entry point agrees with the block kernel.
            let many = fk64.fk_many(&aos);
            for i in 0..n {
                for l in 0..m.links.len() {
                    for k in 0..12 {
                        assert_eq!(many[(i * m.links.len() + l) * 12 + k], fk64.pose_value(&p64, i, l, k));
                    }
                }
            }
        }
    }

    #[test]
    fn sphere_centres_follow_their_links() {
        let m = summit_franka();
        let fk = BatchFk::<f64>::new(&m);
        let mut seed = 8;
        let q = random_q(&m, &mut seed);
        let mut poses = vec![0.0; fk.pose_len(1)];
        fk.fk(&fk.pack(&q), &mut poses);
        let hand = m.link("panda_hand").unwrap();
        let mut out = vec![0.0; 3 * LANES];
        fk.sphere_centres(&poses, &[(hand, [0.0, 0.05, 0.02])], &mut out);
        let want = m.fk(&q).unwrap()[hand] * nalgebra::Point3::new(0.0, 0.05, 0.02);
        assert!((nalgebra::Vector3::new(out[0], out[LANES], out[2 * LANES]) - want.coords).norm() < 1e-12);
    }
}
