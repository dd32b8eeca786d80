//! ESDF build for a 5 m x 5 m x 2.5 m kitchen at 2 cm (250 x 250 x 125 = 7.8 M voxels): floor,
//! walls, counters, an island, wall cabinets (boxes) and the Sektion carcass's real meshes.
//! Target (issue 4): under 2 s on the 2 cores.

use automoma::geometry::esdf::{Esdf, Grid};
use automoma::model::kinematics::{Model, pose_from_xyz_rpy};
use automoma::model::mesh::{DEFAULT_RGBA, TriMesh};
use automoma::model::object::geometry_mesh;
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Point3, Vector3};
use std::path::Path;

fn kitchen() -> Vec<TriMesh> {
    let mut out = Vec::new();
    let mut b = |c: [f64; 3], s: [f64; 3]| {
        let mut m = TriMesh::cuboid(Vector3::from(s), DEFAULT_RGBA);
        m.transform(&pose_from_xyz_rpy(c, [0.0; 3]));
        out.push(m);
    };
    b([2.5, 2.5, -0.05], [5.0, 5.0, 0.1]); // floor
    b([2.5, 4.95, 1.25], [5.0, 0.1, 2.5]); // walls
    b([0.05, 2.5, 1.25], [0.1, 5.0, 2.5]);
    b([4.95, 2.5, 1.25], [0.1, 5.0, 2.5]);
    b([1.5, 4.6, 0.45], [3.0, 0.6, 0.9]); // counters
    b([0.4, 3.0, 0.45], [0.6, 2.4, 0.9]);
    b([1.5, 4.75, 1.8], [3.0, 0.35, 0.7]); // wall cabinets
    b([2.6, 2.2, 0.45], [1.6, 0.8, 0.9]); // island
    b([4.5, 1.0, 0.9], [0.7, 0.7, 1.8]); // fridge
    let cab = Model::from_urdf_file(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/assets/objects/sektion_cabinet/sektion_cabinet.urdf"),
    )
    .unwrap();
    let place = pose_from_xyz_rpy([3.8, 4.5, 0.4], [0.0, 0.0, -std::f64::consts::FRAC_PI_2]);
    for g in &cab.links[cab.link("sektion").unwrap()].collisions {
        let mut m = geometry_mesh(g).unwrap();
        m.transform(&place);
        out.push(m);
    }
    out
}

fn bench(c: &mut Criterion) {
    let solids = kitchen();
    let refs: Vec<&TriMesh> = solids.iter().collect();
    let grid = Grid::covering(Point3::new(0.0, 0.0, 0.0), Point3::new(5.0, 5.0, 2.5), 0.02);
    eprintln!(
        "kitchen: {} solids, {} triangles, grid {:?} = {} voxels",
        solids.len(),
        solids.iter().map(|s| s.triangles.len()).sum::<usize>(),
        grid.dims,
        grid.len()
    );
    let mut g = c.benchmark_group("esdf");
    g.sample_size(10);
    g.bench_function("kitchen_5x5x2.5m_2cm", |b| b.iter(|| Esdf::build(&refs, grid.clone())));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
