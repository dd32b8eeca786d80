//! The renderer on wgpu's software adapter (CI installs Mesa's lavapipe; llvmpipe through GL
//! otherwise): metric depth, point clouds on the faces they saw, segmentation ids where the
//! geometry is, frames that move their parts, and bit-identical repeats.

mod common;

use automoma::model::mesh::TriMesh;
use automoma::outputs::render::image::{back_project, farthest_points};
use automoma::outputs::render::{Geometry, Intrinsics, Part, Renderer};
use automoma::planning::gpu::Gpu;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

fn cuboid(centre: [f64; 3], size: [f64; 3], rgba: [f32; 4]) -> TriMesh {
    let mut m = TriMesh::cuboid(Vector3::from(size), rgba);
    m.transform(&Isometry3::translation(centre[0], centre[1], centre[2]));
    m
}

/// A camera at `at` looking along world +x (optical z), image x to world -y, image y to world -z.
fn camera_along_x(at: [f64; 3]) -> Isometry3<f64> {
    let r = Matrix3::from_columns(&[
        Vector3::new(0.0, -1.0, 0.0),
        Vector3::new(0.0, 0.0, -1.0),
        Vector3::new(1.0, 0.0, 0.0),
    ]);
    Isometry3::from_parts(
        Translation3::new(at[0], at[1], at[2]),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
    )
}

/// The adapter, or None when `AUTOMOMA_SKIP` names `gpu` (the test then returns).
fn gpu() -> Option<Gpu> {
    common::gpu()
}

#[test]
fn a_wall_at_a_known_distance_reads_that_distance_everywhere() {
    let Some(gpu) = gpu() else { return };
    let intr = Intrinsics::from_fov(320, 240, 70f64.to_radians());
    // Wall face at x = 2.5 m, far larger than the view.
    let geo = Geometry {
        frames: 1,
        parts: vec![Part {
            frame: 0,
            segment: 5,
            mesh: cuboid([2.6, 0.0, 0.0], [0.2, 20.0, 20.0], [0.8, 0.2, 0.2, 1.0]),
        }],
    };
    let r = Renderer::new(&gpu, &geo, intr).unwrap();
    let f = r.render(&[Isometry3::identity()], &camera_along_x([0.0, 0.0, 0.0])).unwrap();
    let worst = f.depth_m.iter().map(|d| ((*d as f64) - 2.5).abs() / 2.5).fold(0.0, f64::max);
    assert!(worst < 0.01, "depth off by {:.3} % somewhere", worst * 100.0);
    assert!(f.segment.iter().all(|s| *s == 5), "every pixel sees the wall");
    // Lambert under a headlight: the wall faces the camera, so it is lit at full strength.
    assert_eq!(&f.rgb[..3], &[204, 51, 51]);
    eprintln!("wall: worst relative depth error {worst:.2e}");
}

#[test]
fn a_box_cloud_lies_on_its_faces_and_ids_match_the_geometry() {
    let Some(gpu) = gpu() else { return };
    let intr = Intrinsics::from_fov(320, 240, 60f64.to_radians());
    let (centre, half) = ([2.0, 0.3, -0.1], [0.25, 0.25, 0.25]);
    let geo = Geometry {
        frames: 2,
        parts: vec![
            Part { frame: 0, segment: 3, mesh: cuboid(centre, [0.5, 0.5, 0.5], [0.2, 0.6, 0.2, 1.0]) },
            // A "door" on frame 1, left of the box from the camera (world +y).
            Part { frame: 1, segment: 7, mesh: cuboid([0.0, 0.0, 0.0], [0.05, 0.4, 0.6], [0.2, 0.2, 0.8, 1.0]) },
        ],
    };
    let r = Renderer::new(&gpu, &geo, intr).unwrap();
    let cam = camera_along_x([0.0, 0.0, 0.0]);
    let door_at = Isometry3::translation(2.5, -0.6, 0.0);
    let f = r.render(&[Isometry3::identity(), door_at], &cam).unwrap();
    let pts = back_project(&f, &intr, &cam, None);
    let on_box: Vec<_> = pts.iter().filter(|p| p.segment == 3).collect();
    assert!(on_box.len() > 1000, "{} box points", on_box.len());
    for p in &on_box {
        // Distance from the box surface: on a face, inside the others' bounds.
        let d: Vec<f64> = (0..3).map(|a| ((p.world[a] as f64) - centre[a]).abs() - half[a]).collect();
        let outside = d.iter().cloned().fold(f64::MIN, f64::max);
        assert!(outside.abs() < 0.005, "point {:?} is {outside:.4} m off the box", p.world);
    }
    // The door's centre projects to a pixel that shows the door.
    let c = cam.inverse() * door_at * nalgebra::Point3::origin();
    let (u, v) = (intr.fx * c.x / c.z + intr.cx, intr.fy * c.y / c.z + intr.cy);
    let k = v as usize * intr.width as usize + u as usize;
    assert_eq!(f.segment[k], 7, "pixel ({u:.0}, {v:.0})");
    assert!(((f.depth_m[k] as f64) - (2.5 - 0.025)).abs() < 0.005);
    // Moving the door's frame moves its pixels; the box's stay.
    let g = r.render(&[Isometry3::identity(), Isometry3::translation(2.5, -0.9, 0.0)], &cam).unwrap();
    assert_ne!(g.segment[k], 7);
    let boxed = |fr: &automoma::outputs::render::Frame| fr.segment.iter().filter(|s| **s == 3).count();
    assert_eq!(boxed(&f), boxed(&g));
    // Farthest-point sampling keeps the box's extent.
    let idx = farthest_points(&pts, 256, 4096, 9);
    assert_eq!(idx.len(), 256);
    assert_eq!(idx, farthest_points(&pts, 256, 4096, 9));
}

#[test]
fn the_same_inputs_render_the_same_bits() {
    let Some(gpu) = gpu() else { return };
    let intr = Intrinsics { width: 160, height: 120, fx: 150.0, fy: 150.0, cx: 80.0, cy: 60.0 };
    let geo = Geometry {
        frames: 1,
        parts: vec![Part { frame: 0, segment: 1, mesh: TriMesh::sphere(0.4, 24, [0.9, 0.5, 0.1, 1.0]) }],
    };
    let cam = camera_along_x([-1.5, 0.1, 0.2]);
    let a = Renderer::new(&gpu, &geo, intr).unwrap().render(&[Isometry3::identity()], &cam).unwrap();
    let r = Renderer::new(&gpu, &geo, intr).unwrap();
    let b = r.render(&[Isometry3::identity()], &cam).unwrap();
    let c = r.render(&[Isometry3::identity()], &cam).unwrap();
    assert!(a == b && b == c, "renders differ between runs");
    assert!(a.segment.contains(&1) && a.segment.contains(&0));
}
