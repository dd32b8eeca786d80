//! What a rendered frame becomes: point clouds (back-projection and seeded farthest-point
//! sampling), PNG images, and the optical frame of a ROS-style camera body.

use crate::base::rng::Rng;
use crate::outputs::render::{Frame, Intrinsics};
use nalgebra::{Isometry3, Point3, Vector3};

/// One point of a cloud.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// World frame, metres.
    pub world: [f32; 3],
    /// Camera (optical) frame, metres.
    pub(crate) camera: [f32; 3],
    pub(crate) rgb: [u8; 3],
    pub segment: u32,
}

/// Every pixel with depth, back-projected (pixel centres) to the camera and world frames,
/// kept if its world position is inside `crop` (`[min, max]` corners) when given.
pub fn back_project(f: &Frame, intr: &Intrinsics, camera: &Isometry3<f64>, crop: Option<&[[f64; 3]; 2]>) -> Vec<Point> {
    let mut out = Vec::new();
    for j in 0..f.height as usize {
        for i in 0..f.width as usize {
            let k = j * f.width as usize + i;
            let z = f.depth_m[k] as f64;
            if z <= 0.0 {
                continue;
            }
            let pc = Point3::new((i as f64 + 0.5 - intr.cx) * z / intr.fx, (j as f64 + 0.5 - intr.cy) * z / intr.fy, z);
            let pw = camera * pc;
            if let Some([lo, hi]) = crop
                && (0..3).any(|a| pw[a] < lo[a] || pw[a] > hi[a])
            {
                continue;
            }
            out.push(Point {
                world: [pw.x as f32, pw.y as f32, pw.z as f32],
                camera: [pc.x as f32, pc.y as f32, pc.z as f32],
                rgb: [f.rgb[3 * k], f.rgb[3 * k + 1], f.rgb[3 * k + 2]],
                segment: f.segment[k],
            });
        }
    }
    out
}

/// At most `n` points by farthest-point sampling (world frame), from a seeded start; a seeded
/// subset of at most `candidates` points is sampled first so large clouds stay cheap. Returns
/// indices into `points`, in sampling order.
pub fn farthest_points(points: &[Point], n: usize, candidates: usize, seed: u64) -> Vec<usize> {
    if points.len() <= n {
        return (0..points.len()).collect();
    }
    let mut rng = Rng::derive(seed, 0);
    let pool: Vec<usize> = if points.len() > candidates.max(n) {
        // Seeded partial Fisher-Yates, then back in index order (stable, reproducible).
        let mut idx: Vec<usize> = (0..points.len()).collect();
        let m = candidates.max(n);
        for k in 0..m {
            let last = idx.len() - 1;
            let j = k + (rng.next_f64() * (idx.len() - k) as f64) as usize;
            idx.swap(k, j.min(last));
        }
        let mut p = idx[..m].to_vec();
        p.sort_unstable();
        p
    } else {
        (0..points.len()).collect()
    };
    let pos = |k: usize| points[pool[k]].world;
    let mut dist = vec![f32::INFINITY; pool.len()];
    let mut out = Vec::with_capacity(n);
    let mut cur = (rng.next_f64() * pool.len() as f64) as usize % pool.len();
    for _ in 0..n {
        out.push(pool[cur]);
        let c = pos(cur);
        let mut best = (0usize, -1f32);
        for (k, d) in dist.iter_mut().enumerate() {
            let p = pos(k);
            let e = (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2);
            if e < *d {
                *d = e;
            }
            if *d > best.1 {
                best = (k, *d);
            }
        }
        cur = best.0;
    }
    out
}

/// PNG bytes of `data` (8-bit RGB when `rgb`, else 16-bit grey from `grey16`).
fn png_bytes(w: u32, h: u32, rgb: Option<&[u8]>, grey16: Option<&[u16]>) -> Vec<u8> {
    let mut out = Vec::new();
    {
        let mut e = png::Encoder::new(&mut out, w, h);
        let bytes: Vec<u8> = match (rgb, grey16) {
            (Some(c), _) => {
                e.set_color(png::ColorType::Rgb);
                e.set_depth(png::BitDepth::Eight);
                c.to_vec()
            }
            (None, Some(g)) => {
                e.set_color(png::ColorType::Grayscale);
                e.set_depth(png::BitDepth::Sixteen);
                g.iter().flat_map(|v| v.to_be_bytes()).collect()
            }
            (None, None) => Vec::new(),
        };
        e.set_compression(png::Compression::Fast);
        let mut w = e.write_header().expect("writing to a Vec");
        w.write_image_data(&bytes).expect("writing to a Vec");
    }
    out
}

/// The depth image as 16-bit millimetres (0: no hit; saturates at 65.535 m).
pub fn depth_png(f: &Frame) -> Vec<u8> {
    let mm: Vec<u16> = f.depth_m.iter().map(|d| (d * 1000.0).round().clamp(0.0, 65535.0) as u16).collect();
    png_bytes(f.width, f.height, None, Some(&mm))
}

pub fn rgb_png(f: &Frame) -> Vec<u8> {
    png_bytes(f.width, f.height, Some(&f.rgb), None)
}

/// The segmentation image as 16-bit ids.
pub fn segment_png(f: &Frame) -> Vec<u8> {
    let ids: Vec<u16> = f.segment.iter().map(|s| (*s).min(65535) as u16).collect();
    png_bytes(f.width, f.height, None, Some(&ids))
}

/// A ROS `camera_link` (x forward, y left, z up) to its optical frame (x right, y down, z forward).
pub fn body_to_optical() -> Isometry3<f64> {
    let r = nalgebra::Matrix3::from_columns(&[
        Vector3::new(0.0, -1.0, 0.0),
        Vector3::new(0.0, 0.0, -1.0),
        Vector3::new(1.0, 0.0, 0.0),
    ]);
    Isometry3::from_parts(
        nalgebra::Translation3::identity(),
        nalgebra::UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(r)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn farthest_points_spread_and_repeat() {
        let pts: Vec<Point> = (0..1000)
            .map(|i| Point {
                world: [(i % 10) as f32, (i / 10 % 10) as f32, (i / 100) as f32],
                camera: [0.0; 3],
                rgb: [0; 3],
                segment: 0,
            })
            .collect();
        let a = farthest_points(&pts, 8, 500, 3);
        assert_eq!(a, farthest_points(&pts, 8, 500, 3));
        assert_eq!(a.len(), 8);
        // Eight samples of a 10x10x10 lattice by FPS reach its corners region: spread > 6 m.
        let spread = a.iter().flat_map(|&i| a.iter().map(move |&j| (i, j))).map(|(i, j)| {
            let (p, q) = (pts[i].world, pts[j].world);
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        });
        assert!(spread.fold(0f32, f32::max) > 6.0);
    }
}
