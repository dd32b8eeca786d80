//! Euclidean signed distance fields of scenes on a voxel grid, and the batched queries the
//! planner makes of them.
//!
//! Build: (1) mark *surface* voxels, those whose centre lies within half a voxel diagonal of a
//! triangle; (2) an exact Euclidean distance transform of the surface voxels, linear in the voxel
//! count: along z by two sweeps over whole slabs, then along y and x per slab by Felzenszwalb and
//! Huttenlocher's lower envelope of parabolas, slabs in parallel; (3) the sign from ray parity
//! along z through each voxel column, with triangles binned by their xy bounds and the ray nudged
//! off lattice lines so shared edges are not counted twice. Distances are to the nearest
//! surface-voxel centre, so they are within one voxel of the exact distance to the mesh.
//!
//! Conventions: metres; negative inside solids; voxel `(i, j, k)` has its centre at
//! `origin + (i + 0.5, j + 0.5, k + 0.5) * voxel`; values are stored x fastest
//! (`(k * ny + j) * nx + i`). Lookups are trilinear between voxel centres and clamp to the grid;
//! the gradient is that of the trilinear interpolant.

use crate::model::mesh::TriMesh;
use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

/// A voxel grid's placement.
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    /// Minimum corner of voxel (0, 0, 0), metres.
    pub origin: Point3<f64>,
    /// Voxel edge, metres.
    pub(crate) voxel: f64,
    pub dims: [usize; 3],
}

impl Grid {
    /// The smallest grid of `voxel`-sized cells covering `[lo, hi]`.
    pub fn covering(lo: Point3<f64>, hi: Point3<f64>, voxel: f64) -> Grid {
        let dims = [0, 1, 2].map(|a| (((hi[a] - lo[a]) / voxel).ceil() as usize).max(1));
        Grid { origin: lo, voxel, dims }
    }

    pub fn len(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub(crate) fn index(&self, i: usize, j: usize, k: usize) -> usize {
        (k * self.dims[1] + j) * self.dims[0] + i
    }

    pub(crate) fn centre(&self, i: usize, j: usize, k: usize) -> Point3<f64> {
        self.origin + Vector3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * self.voxel
    }

    /// The index along axis `a` of the cell holding coordinate `x`, clamped to the grid.
    pub(crate) fn cell_of(&self, x: f64, a: usize) -> usize {
        (((x - self.origin[a]) / self.voxel).floor().max(0.0) as usize).min(self.dims[a] - 1)
    }

    pub fn max(&self) -> Point3<f64> {
        self.origin + Vector3::new(self.dims[0] as f64, self.dims[1] as f64, self.dims[2] as f64) * self.voxel
    }
}

/// A signed distance field.
#[derive(Clone, Debug, PartialEq)]
pub struct Esdf {
    pub(crate) grid: Grid,
    /// Signed distance at each voxel centre, metres.
    pub(crate) dist: Vec<f32>,
}

/// Squared distance from `p` to triangle `abc` (Ericson, Real-Time Collision Detection 5.1.5).
pub(crate) fn point_triangle_dist2(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>) -> f64 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return ap.norm_squared();
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return bp.norm_squared();
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (p - (a + ab * v)).norm_squared();
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return cp.norm_squared();
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (p - (a + ac * w)).norm_squared();
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (p - (b + (c - b) * w)).norm_squared();
    }
    let denom = 1.0 / (va + vb + vc);
    let (v, w) = (vb * denom, vc * denom);
    (p - (a + ab * v + ac * w)).norm_squared()
}

/// 1-D squared distance transform (Felzenszwalb-Huttenlocher) of `f` in place; `v`, `z` scratch.
fn edt_1d(f: &mut [f32], v: &mut Vec<usize>, z: &mut Vec<f32>, d: &mut Vec<f32>) {
    let n = f.len();
    v.clear();
    z.clear();
    d.clear();
    d.extend_from_slice(f);
    // Only finite entries are parabola roots.
    let mut k: isize = -1;
    for q in 0..n {
        if !d[q].is_finite() {
            continue;
        }
        loop {
            if k < 0 {
                k = 0;
                v.push(q);
                z.push(f32::NEG_INFINITY);
                z.push(f32::INFINITY);
                break;
            }
            let p = v[k as usize];
            let s = ((d[q] + (q * q) as f32) - (d[p] + (p * p) as f32)) / (2.0 * (q as f32 - p as f32));
            if s <= z[k as usize] {
                v.pop();
                z.pop();
                k -= 1;
                continue;
            }
            k += 1;
            v.push(q);
            z[k as usize] = s;
            z.push(f32::INFINITY);
            break;
        }
    }
    if k < 0 {
        return; // no finite entry: the line stays at infinity
    }
    let mut j = 0usize;
    for (q, out) in f.iter_mut().enumerate() {
        while z[j + 1] < q as f32 {
            j += 1;
        }
        let p = v[j];
        let dq = q as f32 - p as f32;
        *out = dq * dq + d[p];
    }
}

impl Esdf {
    /// The values as little-endian `f32`, x fastest (the form `esdf.f32` stores).
    pub(crate) fn to_bytes(&self) -> Vec<u8> {
        let mut bytes = Vec::with_capacity(4 * self.dist.len());
        for v in &self.dist {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
        bytes
    }

    /// The field of `grid` from its values as [`Esdf::to_bytes`] wrote them (`None` when their
    /// number does not match the grid).
    pub fn from_bytes(grid: Grid, bytes: &[u8]) -> Option<Esdf> {
        if bytes.len() != grid.len() * 4 {
            return None;
        }
        let dist = bytes.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect();
        Some(Esdf { grid, dist })
    }

    /// Builds the field of `meshes` (in one frame) on `grid`. Each mesh is one closed solid;
    /// solids may overlap.
    pub fn build(meshes: &[&TriMesh], grid: Grid) -> Esdf {
        let [nx, ny, nz] = grid.dims;
        let h = grid.voxel;
        let tris: Vec<[Point3<f64>; 3]> = meshes
            .iter()
            .flat_map(|m| {
                m.triangles
                    .iter()
                    .map(|t| [m.vertices[t[0] as usize], m.vertices[t[1] as usize], m.vertices[t[2] as usize]])
            })
            .collect();
        let solid_of: Vec<u32> =
            meshes.iter().enumerate().flat_map(|(s, m)| std::iter::repeat_n(s as u32, m.triangles.len())).collect();

        let surface = surface_voxels(&grid, &tris);

        let inside = column_signs(&grid, &tris, &solid_of, meshes.len());
        let plane = nx * ny;
        // Seeds are surface voxels on the union's boundary: a surface voxel deep inside the union
        // (it and its in-grid neighbours inside) is an internal face of overlapping solids.
        let mut surface = surface;
        surface.par_chunks_mut(plane).enumerate().for_each(|(k, slab)| {
            for (col, seed) in slab.iter_mut().enumerate() {
                if !*seed || !inside.at(col, k) {
                    continue;
                }
                let (i, j) = (col % nx, col / nx);
                let outside_beside = (i > 0 && !inside.at(col - 1, k))
                    || (i + 1 < nx && !inside.at(col + 1, k))
                    || (j > 0 && !inside.at(col - nx, k))
                    || (j + 1 < ny && !inside.at(col + nx, k))
                    || (k > 0 && !inside.at(col, k - 1))
                    || (k + 1 < nz && !inside.at(col, k + 1));
                *seed = outside_beside;
            }
        });

        let mut dist = squared_edt(&grid, &surface);
        dist.par_chunks_mut(plane).enumerate().for_each(|(k, slab)| {
            for (col, x) in slab.iter_mut().enumerate() {
                let d = x.sqrt() * h as f32;
                *x = if inside.at(col, k) { -d } else { d };
            }
        });
        Esdf { grid, dist }
    }

    /// Signed distance at `p` (the value of [`Esdf::sample`] without the gradient).
    pub(crate) fn value(&self, p: &Point3<f64>) -> f64 {
        let g = &self.grid;
        let mut base = [0usize; 3];
        let mut frac = [0.0f64; 3];
        for a in 0..3 {
            let u = ((p[a] - g.origin[a]) / g.voxel - 0.5).clamp(0.0, (g.dims[a] - 1) as f64);
            // u >= 0, so truncation is the floor.
            let i = (u as usize).min(g.dims[a].saturating_sub(2));
            base[a] = i;
            frac[a] = if g.dims[a] > 1 { u - i as f64 } else { 0.0 };
        }
        let (nx, ny) = (g.dims[0], g.dims[1]);
        let (dx, dy, dz) =
            (usize::from(g.dims[0] > 1), if g.dims[1] > 1 { nx } else { 0 }, if g.dims[2] > 1 { nx * ny } else { 0 });
        let i0 = g.index(base[0], base[1], base[2]);
        let d = &self.dist;
        let lerp = |a: f32, b: f32, t: f64| a as f64 + (b as f64 - a as f64) * t;
        let [fx, fy, fz] = frac;
        let c00 = lerp(d[i0], d[i0 + dx], fx);
        let c10 = lerp(d[i0 + dy], d[i0 + dy + dx], fx);
        let c01 = lerp(d[i0 + dz], d[i0 + dz + dx], fx);
        let c11 = lerp(d[i0 + dz + dy], d[i0 + dz + dy + dx], fx);
        let c0 = c00 + (c10 - c00) * fy;
        let c1 = c01 + (c11 - c01) * fy;
        c0 + (c1 - c0) * fz
    }

    /// Signed distance and its gradient at `p` (trilinear between voxel centres, clamped).
    pub fn sample(&self, p: &Point3<f64>) -> (f64, Vector3<f64>) {
        let g = &self.grid;
        let mut base = [0usize; 3];
        let mut frac = [0.0f64; 3];
        for a in 0..3 {
            let u = ((p[a] - g.origin[a]) / g.voxel - 0.5).clamp(0.0, (g.dims[a] - 1) as f64);
            let i = (u.floor() as usize).min(g.dims[a].saturating_sub(2));
            base[a] = i;
            frac[a] = if g.dims[a] > 1 { u - i as f64 } else { 0.0 };
        }
        let at = |di: usize, dj: usize, dk: usize| {
            let i = (base[0] + di).min(g.dims[0] - 1);
            let j = (base[1] + dj).min(g.dims[1] - 1);
            let k = (base[2] + dk).min(g.dims[2] - 1);
            self.dist[g.index(i, j, k)] as f64
        };
        let [fx, fy, fz] = frac;
        let c = [
            [[at(0, 0, 0), at(0, 0, 1)], [at(0, 1, 0), at(0, 1, 1)]],
            [[at(1, 0, 0), at(1, 0, 1)], [at(1, 1, 0), at(1, 1, 1)]],
        ];
        let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
        let cx = |j: usize, k: usize| lerp(c[0][j][k], c[1][j][k], fx);
        let v = lerp(lerp(cx(0, 0), cx(1, 0), fy), lerp(cx(0, 1), cx(1, 1), fy), fz);
        let dx = lerp(
            lerp(c[1][0][0] - c[0][0][0], c[1][1][0] - c[0][1][0], fy),
            lerp(c[1][0][1] - c[0][0][1], c[1][1][1] - c[0][1][1], fy),
            fz,
        );
        let dy = lerp(cx(1, 0) - cx(0, 0), cx(1, 1) - cx(0, 1), fz);
        let dz = lerp(cx(0, 1), cx(1, 1), fy) - lerp(cx(0, 0), cx(1, 0), fy);
        (v, Vector3::new(dx, dy, dz) / g.voxel)
    }

    /// Batched sphere query: for sphere `s` with centre `centres[3s..3s+3]` and radius
    /// `radii[s]`, `out[s]` = signed distance from the sphere's surface to the scene (negative
    /// when it penetrates) and `grad[3s..3s+3]` its gradient with respect to the centre.
    #[cfg(test)]
    pub(crate) fn spheres(&self, centres: &[f32], radii: &[f32], out: &mut [f32], grad: &mut [f32]) {
        let n = radii.len();
        assert!(centres.len() == 3 * n && out.len() == n && grad.len() == 3 * n);
        for s in 0..n {
            let p = Point3::new(centres[3 * s] as f64, centres[3 * s + 1] as f64, centres[3 * s + 2] as f64);
            let (d, g) = self.sample(&p);
            out[s] = (d - radii[s] as f64) as f32;
            grad[3 * s] = g.x as f32;
            grad[3 * s + 1] = g.y as f32;
            grad[3 * s + 2] = g.z as f32;
        }
    }
}

/// Batched sphere-sphere self-collision: for each pair `(a, b)` of `pairs`, the signed gap
/// `|c_a - c_b| - r_a - r_b` (metres; negative when they overlap).
#[cfg(test)]
pub(crate) fn sphere_pair_gaps(centres: &[f32], radii: &[f32], pairs: &[(u32, u32)], out: &mut [f32]) {
    assert_eq!(out.len(), pairs.len());
    for (o, &(a, b)) in out.iter_mut().zip(pairs) {
        let (a, b) = (a as usize, b as usize);
        let d = [0, 1, 2].map(|k| centres[3 * a + k] - centres[3 * b + k]);
        *o = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() - radii[a] - radii[b];
    }
}

/// (1) Surface voxels: those whose centre lies within half a voxel diagonal of a triangle, per
/// z slab in parallel.
fn surface_voxels(grid: &Grid, tris: &[[Point3<f64>; 3]]) -> Vec<bool> {
    let [nx, ny, _] = grid.dims;
    let h = grid.voxel;
    let reach2 = 0.75 * h * h; // (half the voxel diagonal)^2
    let cell = |x: f64, a: usize| grid.cell_of(x, a);
    let mut surface = vec![false; grid.len()];
    surface.par_chunks_mut(nx * ny).enumerate().for_each(|(k, slab)| {
        let zc = grid.origin.z + (k as f64 + 0.5) * h;
        for t in tris {
            let (lo, hi) = (t[0].inf(&t[1]).inf(&t[2]), t[0].sup(&t[1]).sup(&t[2]));
            let r = h * 0.87;
            if zc < lo.z - r || zc > hi.z + r {
                continue;
            }
            let (i0, i1) = (cell(lo.x - r, 0), cell(hi.x + r, 0));
            let (j0, j1) = (cell(lo.y - r, 1), cell(hi.y + r, 1));
            for j in j0..=j1 {
                for i in i0..=i1 {
                    let c = grid.centre(i, j, k);
                    if !slab[j * nx + i] && point_triangle_dist2(&c, &t[0], &t[1], &t[2]) <= reach2 {
                        slab[j * nx + i] = true;
                    }
                }
            }
        }
    });
    surface
}

/// Which voxels lie inside a solid: a bit per voxel, each column's `nz` bits in consecutive
/// words (column `j * nx + i`, bit `k`).
struct Inside {
    words_per_column: usize,
    bits: Vec<u64>,
}

impl Inside {
    fn at(&self, col: usize, k: usize) -> bool {
        self.bits[col * self.words_per_column + k / 64] >> (k % 64) & 1 == 1
    }
}

/// (2) Inside flags per column: ray parity along +z per solid (a point is inside when it is
/// inside any solid, so overlapping solids are fine), triangles binned by xy.
fn column_signs(grid: &Grid, tris: &[[Point3<f64>; 3]], solid_of: &[u32], solids: usize) -> Inside {
    let [nx, ny, nz] = grid.dims;
    let h = grid.voxel;
    let cell = |x: f64, a: usize| grid.cell_of(x, a);
    let (bx, by) = (nx.div_ceil(16), ny.div_ceil(16));
    let mut bins: Vec<Vec<usize>> = vec![Vec::new(); bx * by];
    for (ti, t) in tris.iter().enumerate() {
        let (lo, hi) = (t[0].inf(&t[1]).inf(&t[2]), t[0].sup(&t[1]).sup(&t[2]));
        if hi.x < grid.origin.x || hi.y < grid.origin.y || lo.x > grid.max().x || lo.y > grid.max().y {
            continue;
        }
        let (i0, i1) = (cell(lo.x, 0) / 16, cell(hi.x, 0) / 16);
        let (j0, j1) = (cell(lo.y, 1) / 16, cell(hi.y, 1) / 16);
        for bj in j0..=j1 {
            for bi in i0..=i1 {
                bins[bj * bx + bi].push(ti);
            }
        }
    }
    // A nudge off the lattice (irrational fractions of a voxel) so rays miss shared edges.
    let (ex, ey) = (h * 1.234_567e-4, h * 7.654_321e-5);
    let words_per_column = nz.div_ceil(64);
    let mut bits = vec![0u64; nx * ny * words_per_column];
    bits.par_chunks_mut(words_per_column).enumerate().for_each_init(
        || (Vec::new(), vec![false; solids]),
        |(hits, odd), (col, flags)| {
            let (i, j) = (col % nx, col / nx);
            let (x, y) = (grid.origin.x + (i as f64 + 0.5) * h + ex, grid.origin.y + (j as f64 + 0.5) * h + ey);
            hits.clear();
            for &ti in &bins[(j / 16) * bx + i / 16] {
                let [a, b, c] = &tris[ti];
                // Barycentric test in xy, then the plane's z at (x, y).
                let det = (b.y - c.y) * (a.x - c.x) + (c.x - b.x) * (a.y - c.y);
                if det.abs() < 1e-18 {
                    continue; // vertical triangle: parallel to the ray
                }
                let l1 = ((b.y - c.y) * (x - c.x) + (c.x - b.x) * (y - c.y)) / det;
                let l2 = ((c.y - a.y) * (x - c.x) + (a.x - c.x) * (y - c.y)) / det;
                let l3 = 1.0 - l1 - l2;
                if l1 >= 0.0 && l2 >= 0.0 && l3 >= 0.0 {
                    hits.push((l1 * a.z + l2 * b.z + l3 * c.z, solid_of[ti]));
                }
            }
            hits.sort_by(|p, q| p.0.total_cmp(&q.0));
            odd.fill(false);
            let mut odd_count = 0usize;
            let mut crossed = 0usize;
            for k in 0..nz {
                let zc = grid.origin.z + (k as f64 + 0.5) * h;
                while crossed < hits.len() && hits[crossed].0 < zc {
                    let s = hits[crossed].1 as usize;
                    odd[s] = !odd[s];
                    if odd[s] {
                        odd_count += 1
                    } else {
                        odd_count -= 1
                    }
                    crossed += 1;
                }
                if odd_count > 0 {
                    flags[k / 64] |= 1 << (k % 64);
                }
            }
        },
    );
    Inside { words_per_column, bits }
}

/// (3) Exact squared EDT to surface-voxel centres, in voxels^2. Along z first, where the input is
/// binary: two sweeps over whole slabs (slab k from slab k - 1, then from slab k + 1) give each
/// voxel its distance to the nearest surface voxel of its column. Then per z slab, in parallel,
/// the lower envelope of parabolas along y and along x. Every value is an integer, below 2^24
/// wherever the nearest surface voxel is closer than 4,096 voxels, so f32 holds it exactly and
/// the result does not depend on the order of the passes.
fn squared_edt(grid: &Grid, surface: &[bool]) -> Vec<f32> {
    /// Values per parallel task of a sweep's slab.
    const CHUNK: usize = 4096;
    let [nx, ny, nz] = grid.dims;
    let plane = nx * ny;
    let mut d: Vec<f32> = surface.par_iter().map(|&s| if s { 0.0 } else { f32::INFINITY }).collect();
    let step = |slab: &mut [f32], from: &[f32]| {
        slab.par_chunks_mut(CHUNK).zip(from.par_chunks(CHUNK)).for_each(|(to, from)| {
            for (x, &f) in to.iter_mut().zip(from) {
                *x = x.min(f + 1.0);
            }
        })
    };
    for k in 1..nz {
        let (below, rest) = d.split_at_mut(k * plane);
        step(&mut rest[..plane], &below[(k - 1) * plane..]);
    }
    for k in (0..nz.saturating_sub(1)).rev() {
        let (upto, above) = d.split_at_mut((k + 1) * plane);
        step(&mut upto[k * plane..], &above[..plane]);
    }
    d.par_chunks_mut(plane).for_each_init(
        || (Vec::new(), Vec::new(), Vec::new(), vec![0.0f32; ny]),
        |(v, z, scratch, line), slab| {
            for x in slab.iter_mut() {
                *x *= *x;
            }
            for i in 0..nx {
                for (j, y) in line.iter_mut().enumerate() {
                    *y = slab[j * nx + i];
                }
                edt_1d(line, v, z, scratch);
                for (j, y) in line.iter().enumerate() {
                    slab[j * nx + i] = *y;
                }
            }
            for row in slab.chunks_mut(nx) {
                edt_1d(row, v, z, scratch);
            }
        },
    );
    d
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::mesh::DEFAULT_RGBA;
    use nalgebra::Isometry3;

    fn boxes(specs: &[([f64; 3], [f64; 3])]) -> TriMesh {
        let mut m = TriMesh::default();
        for (c, s) in specs {
            let mut b = TriMesh::cuboid(Vector3::from(*s), DEFAULT_RGBA);
            b.transform(&Isometry3::translation(c[0], c[1], c[2]));
            m.append(&b);
        }
        m
    }

    #[test]
    fn edt_1d_is_exact() {
        let mut f = vec![f32::INFINITY, 0.0, f32::INFINITY, f32::INFINITY, f32::INFINITY, 0.0, f32::INFINITY];
        edt_1d(&mut f, &mut Vec::new(), &mut Vec::new(), &mut Vec::new());
        assert_eq!(f, vec![1.0, 0.0, 1.0, 4.0, 1.0, 0.0, 1.0]);
        let mut none = vec![f32::INFINITY; 4];
        edt_1d(&mut none, &mut Vec::new(), &mut Vec::new(), &mut Vec::new());
        assert!(none.iter().all(|x| x.is_infinite()));
    }

    #[test]
    fn the_squared_edt_is_the_brute_force_minimum() {
        let grid = Grid { origin: Point3::origin(), voxel: 1.0, dims: [13, 7, 9] };
        let mut rng = crate::base::rng::Rng::derive(7, 0);
        for density in [0.0, 0.002, 0.03, 0.3] {
            let surface: Vec<bool> = (0..grid.len()).map(|_| rng.next_f64() < density).collect();
            let d2 = squared_edt(&grid, &surface);
            let [nx, ny, nz] = grid.dims;
            for k in 0..nz {
                for j in 0..ny {
                    for i in 0..nx {
                        let mut best = f32::INFINITY;
                        for (s, _) in surface.iter().enumerate().filter(|(_, s)| **s) {
                            let (a, b, c) = (s % nx, (s / nx) % ny, s / (nx * ny));
                            let sq = |p: usize, q: usize| (p as f32 - q as f32).powi(2);
                            best = best.min(sq(a, i) + sq(b, j) + sq(c, k));
                        }
                        assert_eq!(d2[grid.index(i, j, k)], best, "density {density} at ({i}, {j}, {k})");
                    }
                }
            }
        }
    }

    #[test]
    fn a_box_field_has_the_right_sign_and_distance() {
        let m = boxes(&[([0.0, 0.0, 0.5], [1.0, 1.0, 1.0])]);
        let grid = Grid::covering(Point3::new(-1.0, -1.0, -0.5), Point3::new(1.0, 1.0, 1.5), 0.02);
        let e = Esdf::build(&[&m], grid);
        let (inside, _) = e.sample(&Point3::new(0.0, 0.0, 0.5));
        // Within one voxel (0.02 m) of the exact distance, as the module promises.
        assert!((inside + 0.5).abs() <= 0.0201, "{inside}");
        let (outside, g) = e.sample(&Point3::new(0.8, 0.0, 0.5));
        for p in [Point3::new(0.8, 0.0, 0.5), Point3::new(0.013, -0.31, 0.77), Point3::new(-5.0, 0.0, 0.5)] {
            assert!((e.value(&p) - e.sample(&p).0).abs() < 1e-6);
        }
        assert!((outside - 0.3).abs() <= 0.0201, "{outside}");
        assert!((g - Vector3::x()).norm() < 0.1, "{g}");
        let mut out = [0.0f32];
        let mut grad = [0.0f32; 3];
        e.spheres(&[0.8, 0.0, 0.5], &[0.1], &mut out, &mut grad);
        assert!((out[0] - 0.2).abs() <= 0.0201);
    }

    #[test]
    fn overlapping_solids_stay_inside() {
        let a = boxes(&[([0.0, 0.0, 0.5], [1.0, 1.0, 1.0])]);
        let b = boxes(&[([0.4, 0.0, 0.5], [1.0, 1.0, 1.0])]);
        let e = Esdf::build(&[&a, &b], Grid::covering(Point3::new(-1.0, -1.0, -0.5), Point3::new(1.5, 1.0, 1.5), 0.02));
        assert!(e.sample(&Point3::new(0.2, 0.0, 0.5)).0 < -0.3);
    }

    #[test]
    fn sphere_pairs() {
        let mut out = [0.0f32; 1];
        sphere_pair_gaps(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0], &[0.2, 0.3], &[(0, 1)], &mut out);
        assert!((out[0] - 0.5).abs() < 1e-6);
    }
}
