//! The ESDF of a real scene against parry's exact point-to-mesh distances: within one voxel,
//! with the right sign, at random points.

use automoma::geometry::esdf::{Esdf, Grid};
use automoma::model::kinematics::Model;
use automoma::model::mesh::TriMesh;
use automoma::model::object::geometry_mesh;
use automoma::world::scene::Scene;
use nalgebra::Point3;
use parry3d::math::Vec3;
use parry3d::query::PointQuery;
use parry3d::shape::{TriMesh as ParryMesh, TriMeshFlags};
use std::path::Path;

fn solids() -> Vec<TriMesh> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let scene = Scene::load(&root.join("assets/scenes/demo_kitchen_tight.toml")).unwrap();
    let mut out: Vec<TriMesh> = scene.solids.iter().map(|s| s.mesh.clone()).collect();
    // The Sektion carcass's real convex pieces, placed as in the scene: meshes, not boxes.
    let cab =
        Model::from_urdf_file(&root.join("../shared/assets/objects/sektion_cabinet/sektion_cabinet.urdf")).unwrap();
    let place = scene.placement("sektion").unwrap();
    let carcass = &cab.links[cab.link("sektion").unwrap()];
    for g in &carcass.collisions {
        let mut m = geometry_mesh(g).unwrap();
        m.transform(place);
        out.push(m);
    }
    out
}

fn parry(m: &TriMesh) -> ParryMesh {
    let v: Vec<Vec3> = m.vertices.iter().map(|p| Vec3::new(p.x as f32, p.y as f32, p.z as f32)).collect();
    ParryMesh::with_flags(v, m.triangles.clone(), TriMeshFlags::ORIENTED | TriMeshFlags::MERGE_DUPLICATE_VERTICES)
        .unwrap()
}

#[test]
fn esdf_matches_parry_within_one_voxel_with_the_right_sign() {
    let solids = solids();
    let voxel = 0.02;
    let grid = Grid::covering(Point3::new(-1.5, 1.0, -0.2), Point3::new(1.5, 3.3, 1.6), voxel);
    let refs: Vec<&TriMesh> = solids.iter().collect();
    let e = Esdf::build(&refs, grid.clone());
    let shapes: Vec<ParryMesh> = solids.iter().map(parry).collect();
    let mut seed = 99u64;
    let mut rnd = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((seed >> 11) as f64) / ((1u64 << 53) as f64)
    };
    let (lo, hi) = (grid.origin, grid.max());
    let (mut checked, mut inside_points, mut worst) = (0, 0, 0.0f64);
    for _ in 0..2000 {
        let p = Point3::new(
            lo.x + 0.1 + rnd() * (hi.x - lo.x - 0.2),
            lo.y + 0.1 + rnd() * (hi.y - lo.y - 0.2),
            lo.z + 0.1 + rnd() * (hi.z - lo.z - 0.2),
        );
        let q = Vec3::new(p.x as f32, p.y as f32, p.z as f32);
        let inside = shapes.iter().any(|s| s.contains_local_point(q));
        let (got, _) = e.sample(&p);
        if inside {
            inside_points += 1;
            // Inside the union: negative, and at least as deep as inside any one solid.
            let own = shapes
                .iter()
                .filter(|s| s.contains_local_point(q))
                .map(|s| s.distance_to_local_point(q, false) as f64)
                .fold(0.0, f64::max);
            if own > voxel {
                assert!(got < 0.0, "{p}: inside, esdf {got}");
                assert!(-got >= own - voxel, "{p}: depth {own}, esdf {got}");
            }
        } else {
            let exact = shapes.iter().map(|s| s.distance_to_local_point(q, true) as f64).fold(f64::INFINITY, f64::min);
            worst = worst.max((got - exact).abs());
            assert!((got - exact).abs() <= voxel + 1e-6, "{p}: exact {exact}, esdf {got}");
            if exact > voxel {
                assert!(got > 0.0, "{p}: outside, esdf {got}");
            }
        }
        checked += 1;
    }
    assert!(inside_points > 50, "the sample reaches inside solids ({inside_points})");
    eprintln!("{checked} points, {inside_points} inside; worst outside error {worst:.4} m (voxel {voxel} m)");
}
