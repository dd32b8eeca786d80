//! One block of [`LANES`] configurations through the kernel: FK of the pruned chain, sphere
//! placement, the tip residual, world contacts and sphere pairs, and the reduction of the
//! bodies' wrench sums into `H` and `g` (see the module doc of `super`).
//!
//! Every function here is `#[inline(always)]` so that the AVX2 and AVX-512 copies of
//! `Kernel::run` compile all of it for their instruction sets. Lanes whose contact is inactive
//! carry zeros through the same arithmetic (masks are 0/1 multipliers), so no lane's result
//! depends on another's.

// Lane loops index several arrays at once; iterator chains would hide the lock step.
#![allow(clippy::needless_range_loop)]

use super::Kernel;
use crate::model::fk::LANES;

pub(super) type L = [f32; LANES];
const Z: L = [0.0; LANES];

/// Index of `(a, b)`, `a <= b`, in a packed symmetric 6 x 6 matrix.
const TRI: [[usize; 6]; 6] = {
    let mut t = [[0; 6]; 6];
    let mut k = 0;
    let mut a = 0;
    while a < 6 {
        let mut b = a;
        while b < 6 {
            t[a][b] = k;
            t[b][a] = k;
            k += 1;
            b += 1;
        }
        a += 1;
    }
    t
};

/// Per-call working memory: every buffer a block needs, allocated once.
pub(crate) struct Scratch {
    q: Vec<L>,
    body: Vec<[L; 12]>,
    screw: Vec<[L; 6]>,
    centres: Vec<[L; 3]>,
    bounds: Vec<[L; 3]>,
    w: Vec<[L; 21]>,
    v: Vec<[L; 6]>,
    /// Per pair slot (two bodies), the cross wrench sums `w_a w_b^T` (6 x 6, row major).
    cross: Vec<[L; 36]>,
    touched: Vec<bool>,
    /// A link pair's second-link spheres near the first link, with their lanes.
    near_b: Vec<(usize, L)>,
    pub(super) cost: L,
    pub(super) g: Vec<L>,
    pub(super) h: Vec<L>,
}

impl Scratch {
    pub(super) fn new(k: &Kernel) -> Scratch {
        let bodies = k.joints.len() + 1;
        Scratch {
            q: vec![Z; k.n],
            body: vec![[Z; 12]; bodies],
            screw: vec![[Z; 6]; k.joints.len()],
            centres: vec![[Z; 3]; k.spheres.len()],
            bounds: vec![[Z; 3]; k.links.len()],
            w: vec![[Z; 21]; bodies],
            v: vec![[Z; 6]; bodies],
            cross: vec![[Z; 36]; k.pair_bodies.len()],
            touched: vec![false; k.pair_bodies.len()],
            near_b: Vec::with_capacity(k.links.iter().map(|l| l.count).max().unwrap_or(0)),
            cost: Z,
            g: vec![Z; k.n],
            h: vec![Z; k.n * k.n],
        }
    }

    /// Loads up to [`LANES`] configurations; missing lanes repeat the last one.
    pub(super) fn load(&mut self, k: &Kernel, configs: &[Vec<f64>]) {
        for lane in 0..LANES {
            let x = &configs[lane.min(configs.len() - 1)];
            for d in 0..k.n {
                self.q[d][lane] = x[d] as f32;
            }
        }
    }
}

/// Whether any lane is non-zero (a branch-free reduction over the lanes' bits, sign aside).
#[inline(always)]
fn any(m: &L) -> bool {
    m.iter().fold(0u32, |a, &v| a | v.to_bits()) & 0x7fff_ffff != 0
}

/// Per lane, 1 where `gate` is and spheres of radii `r` and `q` at `x` and `y` are at most
/// `act` apart.
#[inline(always)]
fn within(gate: &L, x: &[L; 3], y: &[L; 3], r: f32, q: f32, act: f32) -> L {
    let mut m = Z;
    for i in 0..LANES {
        let d = [0, 1, 2].map(|c| x[c][i] - y[c][i]);
        let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        m[i] = f32::from(gate[i] != 0.0 && dist - r - q <= act);
    }
    m
}

/// `R x + t` for a pose `[L; 12]` (rotation rows, translation) and a constant point.
#[inline(always)]
fn apply(p: &[L; 12], x: &[f32; 3], out: &mut [L; 3]) {
    for r in 0..3 {
        for i in 0..LANES {
            out[r][i] = p[r * 3][i] * x[0] + p[r * 3 + 1][i] * x[1] + p[r * 3 + 2][i] * x[2] + p[9 + r][i];
        }
    }
}

/// Adds one contact per lane (wrench `w`, residual `r`, both zero where inactive) to a body.
#[inline(always)]
fn add_wrench(w: &mut [L; 21], v: &mut [L; 6], wr: &[L; 6], r: &L) {
    for a in 0..6 {
        for b in a..6 {
            let k = TRI[a][b];
            for i in 0..LANES {
                w[k][i] += wr[a][i] * wr[b][i];
            }
        }
        for i in 0..LANES {
            v[a][i] += wr[a][i] * r[i];
        }
    }
}

impl Kernel {
    #[inline(always)]
    pub(super) fn block<const GRAD: bool>(&self, s: &mut Scratch) {
        self.fk(s);
        s.cost = Z;
        if GRAD {
            s.cross.iter_mut().for_each(|c| *c = [Z; 36]);
            s.w.iter_mut().for_each(|w| *w = [Z; 21]);
            s.v.iter_mut().for_each(|v| *v = [Z; 6]);
            s.g.iter_mut().for_each(|g| *g = Z);
            s.h.iter_mut().for_each(|h| *h = Z);
        }
        self.tip::<GRAD>(s);
        if self.scales[2] != 0.0 {
            self.world::<GRAD>(s);
            self.pairs::<GRAD>(s);
        }
        if GRAD {
            self.reduce(s);
        }
    }

    /// Body poses, joint screws, sphere and bound centres.
    #[inline(always)]
    fn fk(&self, s: &mut Scratch) {
        // The root sits at minus the centre: every position below is relative to it.
        let mut root = [Z; 12];
        for k in [0, 4, 8] {
            root[k] = [1.0; LANES];
        }
        for a in 0..3 {
            root[9 + a] = [-self.centre[a]; LANES];
        }
        s.body[0] = root;
        for (k, j) in self.joints.iter().enumerate() {
            let p = s.body[j.parent];
            // The joint frame: parent * pre.
            let mut f = [Z; 12];
            for r in 0..3 {
                for c in 0..3 {
                    for i in 0..LANES {
                        f[r * 3 + c][i] =
                            p[r * 3][i] * j.rot[c] + p[r * 3 + 1][i] * j.rot[3 + c] + p[r * 3 + 2][i] * j.rot[6 + c];
                    }
                }
            }
            apply(&p, &j.trans, (&mut f[9..12]).try_into().expect("three rows"));
            let q = &s.q[j.col];
            let mut v = Z;
            for i in 0..LANES {
                v[i] = q[i] * j.scale + j.offset;
            }
            let mut out = f;
            if j.prismatic {
                for r in 0..3 {
                    for i in 0..LANES {
                        out[9 + r][i] = f[9 + r][i] + f[r * 3 + 2][i] * v[i];
                    }
                }
            } else {
                for i in 0..LANES {
                    let (sn, cs) = crate::model::fk::Real::sin_cos_fast(v[i]);
                    for r in 0..3 {
                        out[r * 3][i] = f[r * 3][i] * cs + f[r * 3 + 1][i] * sn;
                        out[r * 3 + 1][i] = f[r * 3 + 1][i] * cs - f[r * 3][i] * sn;
                    }
                }
            }
            // Screw: (a, o x a) for a revolute joint, (0, a) for a prismatic one.
            let sc = &mut s.screw[k];
            for i in 0..LANES {
                let a = [f[2][i], f[5][i], f[8][i]];
                let o = [f[9][i], f[10][i], f[11][i]];
                if j.prismatic {
                    sc[0][i] = 0.0;
                    sc[1][i] = 0.0;
                    sc[2][i] = 0.0;
                    sc[3][i] = a[0];
                    sc[4][i] = a[1];
                    sc[5][i] = a[2];
                } else {
                    sc[0][i] = a[0];
                    sc[1][i] = a[1];
                    sc[2][i] = a[2];
                    sc[3][i] = o[1] * a[2] - o[2] * a[1];
                    sc[4][i] = o[2] * a[0] - o[0] * a[2];
                    sc[5][i] = o[0] * a[1] - o[1] * a[0];
                }
            }
            s.body[k + 1] = out;
        }
        if self.scales[2] == 0.0 {
            // No collision terms (IK's pose-only phase): no spheres to place.
            return;
        }
        for (li, l) in self.links.iter().enumerate() {
            let p = &s.body[l.body];
            apply(p, &l.bound, &mut s.bounds[li]);
            for sp in l.first..l.first + l.count {
                let c = self.spheres[sp];
                apply(p, &[c[0], c[1], c[2]], &mut s.centres[sp]);
            }
        }
    }

    /// The pose residual of the target link, per kept component.
    #[inline(always)]
    fn tip<const GRAD: bool>(&self, s: &mut Scratch) {
        if self.comps.is_empty() {
            return;
        }
        let [tp, tr, ..] = self.scales;
        let b = &s.body[self.target_body];
        let mut pos = [Z; 3];
        apply(b, &self.target_t, &mut pos);
        let mut res = [Z; 6];
        for i in 0..LANES {
            let q = &self.target_q;
            let m = |r: usize, c: usize| b[r * 3][i] * q[c] + b[r * 3 + 1][i] * q[3 + c] + b[r * 3 + 2][i] * q[6 + c];
            let mm = [[m(0, 0), m(0, 1), m(0, 2)], [m(1, 0), m(1, 1), m(1, 2)], [m(2, 0), m(2, 1), m(2, 2)]];
            let dr = log_rotation(&mm);
            for c in 0..3 {
                // Positions are relative to the centre, the target's reference position.
                res[c][i] = pos[c][i] * tp;
                res[3 + c][i] = dr[c] * tr;
            }
        }
        for &c in &self.comps {
            for i in 0..LANES {
                s.cost[i] += res[c][i] * res[c][i];
            }
            if !GRAD {
                continue;
            }
            // Position row along e_c: wrench (p x e_c, e_c); rotation row: (e_c, 0).
            let mut wr = [Z; 6];
            for i in 0..LANES {
                if c < 3 {
                    let p = [pos[0][i], pos[1][i], pos[2][i]];
                    let (a, b2) = ((c + 1) % 3, (c + 2) % 3);
                    // (p x e_c)[a] = p[b2], (p x e_c)[b2] = -p[a].
                    wr[a][i] = p[b2] * tp;
                    wr[b2][i] = -p[a] * tp;
                    wr[3 + c][i] = tp;
                } else {
                    wr[c - 3][i] = tr;
                }
            }
            add_wrench(&mut s.w[self.target_body], &mut s.v[self.target_body], &wr, &res[c]);
        }
    }

    /// Signed distance and (with `GRAD`) its gradient at `p`, trilinear between voxel centres,
    /// clamped to the grid (as [`crate::geometry::esdf::Esdf::sample`]). Three lane loops: cell
    /// indices and fractions, the eight corners' gathers, the interpolation.
    #[inline(always)]
    fn sample<const GRAD: bool>(&self, p: &[L; 3], d: &mut L, g: &mut [L; 3]) {
        let [nx, ny, _] = self.dims;
        let dist = &self.field.dist[..];
        let mut cell = [0u32; LANES];
        let mut f = [Z; 3];
        for a in 0..3 {
            let hi = (self.dims[a] - 1) as f32;
            let top = (self.dims[a] - 2) as u32;
            let stride = [1, nx, nx * ny][a] as u32;
            for i in 0..LANES {
                let u = ((p[a][i] - self.origin[a]) * self.inv_voxel - 0.5).clamp(0.0, hi);
                // u >= 0, so truncation is the floor.
                let k = (u as u32).min(top);
                f[a][i] = u - k as f32;
                cell[i] += k * stride;
            }
        }
        let (dy, dz) = (nx, nx * ny);
        let mut c = [[[Z; 2]; 2]; 2];
        for (x, y, z) in [(0, 0, 0), (0, 0, 1), (0, 1, 0), (0, 1, 1), (1, 0, 0), (1, 0, 1), (1, 1, 0), (1, 1, 1)] {
            let off = x + y * dy + z * dz;
            for i in 0..LANES {
                let at = cell[i] as usize + off;
                debug_assert!(at < dist.len());
                // SAFETY: each cell index is at most (nz - 2, ny - 2, nx - 2) (clamped above; the
                // kernel needs two voxels along every axis), so its far corner `off` further is
                // at most nx * ny * nz - 1, and `dist` holds nx * ny * nz values (Kernel::new).
                c[x][y][z][i] = unsafe { *dist.get_unchecked(at) };
            }
        }
        for i in 0..LANES {
            let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
            let (fx, fy, fz) = (f[0][i], f[1][i], f[2][i]);
            let at = |x: usize, y: usize, z: usize| c[x][y][z][i];
            let cx = |j: usize, k: usize| lerp(at(0, j, k), at(1, j, k), fx);
            let (c00, c10, c01, c11) = (cx(0, 0), cx(1, 0), cx(0, 1), cx(1, 1));
            d[i] = lerp(lerp(c00, c10, fy), lerp(c01, c11, fy), fz);
            if GRAD {
                let gx = lerp(
                    lerp(at(1, 0, 0) - at(0, 0, 0), at(1, 1, 0) - at(0, 1, 0), fy),
                    lerp(at(1, 0, 1) - at(0, 0, 1), at(1, 1, 1) - at(0, 1, 1), fy),
                    fz,
                );
                let gy = lerp(c10 - c00, c11 - c01, fz);
                let gz = lerp(c01, c11, fy) - lerp(c00, c10, fy);
                g[0][i] = gx * self.inv_voxel;
                g[1][i] = gy * self.inv_voxel;
                g[2][i] = gz * self.inv_voxel;
            }
        }
    }

    /// Spheres against the field and the floor, culled per link by its bound.
    #[inline(always)]
    fn world<const GRAD: bool>(&self, s: &mut Scratch) {
        let [_, _, cs, act, _] = self.scales;
        let (mut d, mut g) = (Z, [Z; 3]);
        for &li in &self.world {
            let l = &self.links[li];
            let bc = s.bounds[li];
            let (mut field, mut floor) = (Z, Z);
            if l.field {
                self.sample::<false>(&bc, &mut d, &mut g);
                for i in 0..LANES {
                    field[i] = f32::from(d[i] + l.slack - l.radius <= act);
                }
            }
            if l.floor {
                for i in 0..LANES {
                    floor[i] = f32::from(bc[2][i] + self.centre[2] - l.radius <= act);
                }
            }
            let (check_field, check_floor) = (any(&field), any(&floor));
            if !check_field && !check_floor {
                continue;
            }
            for sp in l.first..l.first + l.count {
                let c = s.centres[sp];
                let radius = self.spheres[sp][3];
                if check_field {
                    self.sample::<GRAD>(&c, &mut d, &mut g);
                    let mut r = Z;
                    for i in 0..LANES {
                        let clr = d[i] + l.slack - radius;
                        r[i] = if field[i] != 0.0 && clr < act { (act - clr) * cs } else { 0.0 };
                    }
                    if any(&r) {
                        self.contact::<GRAD>(s, l.body, &c, &g, &r);
                    }
                }
                if check_floor {
                    let mut r = Z;
                    for i in 0..LANES {
                        let clr = c[2][i] + self.centre[2] - radius;
                        r[i] = if floor[i] != 0.0 && clr < act { (act - clr) * cs } else { 0.0 };
                    }
                    if any(&r) {
                        let up = [Z, Z, [1.0; LANES]];
                        self.contact::<GRAD>(s, l.body, &c, &up, &r);
                    }
                }
            }
        }
    }

    /// A world contact at points `c` with clearance gradient `n` and residual `r` (zero where
    /// inactive): the row is `-collision * J (c x n, n)`.
    #[inline(always)]
    fn contact<const GRAD: bool>(&self, s: &mut Scratch, body: usize, c: &[L; 3], n: &[L; 3], r: &L) {
        for i in 0..LANES {
            s.cost[i] += r[i] * r[i];
        }
        if !GRAD {
            return;
        }
        let k = -self.scales[2];
        let mut wr = [Z; 6];
        for i in 0..LANES {
            let m = f32::from(r[i] != 0.0) * k;
            let (p, g) = ([c[0][i], c[1][i], c[2][i]], [n[0][i], n[1][i], n[2][i]]);
            wr[0][i] = (p[1] * g[2] - p[2] * g[1]) * m;
            wr[1][i] = (p[2] * g[0] - p[0] * g[2]) * m;
            wr[2][i] = (p[0] * g[1] - p[1] * g[0]) * m;
            wr[3][i] = g[0] * m;
            wr[4][i] = g[1] * m;
            wr[5][i] = g[2] * m;
        }
        add_wrench(&mut s.w[body], &mut s.v[body], &wr, r);
    }

    /// Sphere pairs between links, culled by link bounds then by sphere against bound.
    #[inline(always)]
    fn pairs<const GRAD: bool>(&self, s: &mut Scratch) {
        let [_, _, cs, _, act] = self.scales;
        for (pi, &(la, lb)) in self.pairs.iter().enumerate() {
            let (a, b) = (&self.links[la], &self.links[lb]);
            let (ba, bb) = (s.bounds[la], s.bounds[lb]);
            let mut near = Z;
            for i in 0..LANES {
                let d = [0, 1, 2].map(|c| ba[c][i] - bb[c][i]);
                let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                near[i] = f32::from(dist - a.radius - b.radius <= act);
            }
            if !any(&near) {
                continue;
            }
            // B's spheres within reach of A's bound (the same test as A's spheres against B's
            // bound below; a sphere pair in contact passes both).
            s.near_b.clear();
            for sb in b.first..b.first + b.count {
                let mb = within(&near, &s.centres[sb], &ba, self.spheres[sb][3], a.radius, act);
                if any(&mb) {
                    s.near_b.push((sb, mb));
                }
            }
            if s.near_b.is_empty() {
                continue;
            }
            for sa in a.first..a.first + a.count {
                let (ca, ra) = (s.centres[sa], self.spheres[sa][3]);
                let m1 = within(&near, &ca, &bb, ra, b.radius, act);
                if !any(&m1) {
                    continue;
                }
                for nb in 0..s.near_b.len() {
                    let (sb, mb) = s.near_b[nb];
                    let (cb, rb) = (s.centres[sb], self.spheres[sb][3]);
                    let (mut r, mut n) = (Z, [Z; 3]);
                    for i in 0..LANES {
                        let d = [0, 1, 2].map(|c| ca[c][i] - cb[c][i]);
                        let dist = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                        let gap = dist - ra - rb;
                        r[i] = if m1[i] != 0.0 && mb[i] != 0.0 && gap < act { (act - gap) * cs } else { 0.0 };
                        let u = if dist > 1e-12 { d.map(|v| v / dist) } else { [0.0, 0.0, 1.0] };
                        for c in 0..3 {
                            n[c][i] = u[c];
                        }
                    }
                    if any(&r) {
                        self.pair_contact::<GRAD>(s, pi, (a.body, &ca), (b.body, &cb), &n, &r);
                    }
                }
            }
        }
    }

    /// One sphere-pair contact per lane (residual `r`, zero where inactive) between points `pa`
    /// on body `a` and `pb` on body `b`, `n` pointing from `b` to `a`: the row is
    /// `-collision * (J_a w_a + J_b w_b)` with `w_a = (p_a x n, n)`, `w_b = (p_b x -n, -n)`.
    /// Each body sums its own wrench; the cross term `w_a w_b^T` goes to the pair's slot.
    #[inline(always)]
    fn pair_contact<const GRAD: bool>(
        &self,
        s: &mut Scratch,
        pair: usize,
        (a, pa): (usize, &[L; 3]),
        (b, pb): (usize, &[L; 3]),
        n: &[L; 3],
        r: &L,
    ) {
        for i in 0..LANES {
            s.cost[i] += r[i] * r[i];
        }
        if !GRAD {
            return;
        }
        let k = -self.scales[2];
        let (mut wa, mut wb) = ([Z; 6], [Z; 6]);
        for i in 0..LANES {
            let m = f32::from(r[i] != 0.0) * k;
            let g = [n[0][i] * m, n[1][i] * m, n[2][i] * m];
            let (p, q) = ([pa[0][i], pa[1][i], pa[2][i]], [pb[0][i], pb[1][i], pb[2][i]]);
            wa[0][i] = p[1] * g[2] - p[2] * g[1];
            wa[1][i] = p[2] * g[0] - p[0] * g[2];
            wa[2][i] = p[0] * g[1] - p[1] * g[0];
            wb[0][i] = q[2] * g[1] - q[1] * g[2];
            wb[1][i] = q[0] * g[2] - q[2] * g[0];
            wb[2][i] = q[1] * g[0] - q[0] * g[1];
            for c in 0..3 {
                wa[3 + c][i] = g[c];
                wb[3 + c][i] = -g[c];
            }
        }
        match self.pair_slot[pair] {
            None => {
                // Both links on one body: one wrench.
                for e in 0..6 {
                    for i in 0..LANES {
                        wa[e][i] += wb[e][i];
                    }
                }
                add_wrench(&mut s.w[a], &mut s.v[a], &wa, r);
            }
            Some(slot) => {
                add_wrench(&mut s.w[a], &mut s.v[a], &wa, r);
                add_wrench(&mut s.w[b], &mut s.v[b], &wb, r);
                let c = &mut s.cross[slot];
                for x in 0..6 {
                    for y in 0..6 {
                        for i in 0..LANES {
                            c[x * 6 + y][i] += wa[x][i] * wb[y][i];
                        }
                    }
                }
                s.touched[slot] = true;
            }
        }
    }

    /// Sums the bodies' wrench terms up the tree and into `H` and `g`.
    #[inline(always)]
    fn reduce(&self, s: &mut Scratch) {
        for (k, j) in self.joints.iter().enumerate().rev() {
            let (w, v) = (s.w[k + 1], s.v[k + 1]);
            for e in 0..21 {
                for i in 0..LANES {
                    s.w[j.parent][e][i] += w[e][i];
                }
            }
            for e in 0..6 {
                for i in 0..LANES {
                    s.v[j.parent][e][i] += v[e][i];
                }
            }
        }
        let n = self.n;
        for (k, j) in self.joints.iter().enumerate() {
            let (w, v, sk) = (&s.w[k + 1], &s.v[k + 1], &s.screw[k]);
            // t = W s_k, and g_k = s_k . v.
            let mut t = [Z; 6];
            let mut gk = Z;
            for a in 0..6 {
                for b in 0..6 {
                    for i in 0..LANES {
                        t[a][i] += w[TRI[a][b]][i] * sk[b][i];
                    }
                }
                for i in 0..LANES {
                    gk[i] += sk[a][i] * v[a][i];
                }
            }
            for i in 0..LANES {
                s.g[j.col][i] += j.scale * gk[i];
            }
            for &l in &self.paths[k + 1] {
                let jl = &self.joints[l];
                let f = jl.scale * j.scale;
                let mut hv = Z;
                for a in 0..6 {
                    for i in 0..LANES {
                        hv[i] += s.screw[l][a][i] * t[a][i];
                    }
                }
                let (x, y) = (jl.col, j.col);
                for i in 0..LANES {
                    s.h[x * n + y][i] += f * hv[i];
                }
                if l != k {
                    for i in 0..LANES {
                        s.h[y * n + x][i] += f * hv[i];
                    }
                }
            }
        }
        // Sphere pairs between two bodies: H += J_a C J_b^T + its transpose.
        for (slot, &(a, b)) in self.pair_bodies.iter().enumerate() {
            if !s.touched[slot] {
                continue;
            }
            s.touched[slot] = false;
            let c = &s.cross[slot];
            for &ka in &self.paths[a] {
                let ja = &self.joints[ka];
                let mut u = [Z; 6];
                for x in 0..6 {
                    for y in 0..6 {
                        for i in 0..LANES {
                            u[y][i] += s.screw[ka][x][i] * c[x * 6 + y][i];
                        }
                    }
                }
                for &kb in &self.paths[b] {
                    let jb = &self.joints[kb];
                    let f = ja.scale * jb.scale;
                    let mut hv = Z;
                    for y in 0..6 {
                        for i in 0..LANES {
                            hv[i] += u[y][i] * s.screw[kb][y][i];
                        }
                    }
                    let (x, y) = (ja.col, jb.col);
                    for i in 0..LANES {
                        s.h[x * n + y][i] += f * hv[i];
                        s.h[y * n + x][i] += f * hv[i];
                    }
                }
            }
        }
    }
}

/// The rotation vector of a rotation matrix (angle in [0, pi]), robust near pi.
#[inline(always)]
pub(super) fn log_rotation(m: &[[f32; 3]; 3]) -> [f32; 3] {
    let v = [(m[2][1] - m[1][2]) * 0.5, (m[0][2] - m[2][0]) * 0.5, (m[1][0] - m[0][1]) * 0.5];
    let sn = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let cs = ((m[0][0] + m[1][1] + m[2][2] - 1.0) * 0.5).clamp(-1.0, 1.0);
    let angle = sn.atan2(cs);
    if cs > -0.5 {
        // sin(angle) = sn, well conditioned away from pi.
        let f = if sn > 1e-7 { angle / sn } else { 1.0 };
        return v.map(|x| x * f);
    }
    // Near pi: the axis from the symmetric part, (m + m^T) / 2 = cos I + (1 - cos) u u^T.
    let d = [m[0][0], m[1][1], m[2][2]];
    let a = if d[0] >= d[1] && d[0] >= d[2] {
        0
    } else if d[1] >= d[2] {
        1
    } else {
        2
    };
    let one_c = 1.0 - cs;
    let ua = ((d[a] - cs) / one_c).max(0.0).sqrt();
    let mut u = [0.0f32; 3];
    u[a] = ua;
    for b in 0..3 {
        if b != a {
            u[b] = (m[a][b] + m[b][a]) * 0.5 / (one_c * ua);
        }
    }
    let sign = if u[0] * v[0] + u[1] * v[1] + u[2] * v[2] < 0.0 { -1.0 } else { 1.0 };
    u.map(|x| x * sign * angle)
}
