//! Frames per second of the renderer at 320 x 240 with colour, depth and segmentation, on
//! whatever adapter wgpu picks (Mesa's software one on the 2-core machine; a real GPU when one
//! is there): summit_franka (its real visual meshes, at its planning home) in front of the
//! Sektion cabinet in the demo's open kitchen, from a head camera. Target (issue 8): at least
//! 100 frames/s on the 2-core machine. Also the full per-frame work of the `render` stage
//! (PNG encoding, back-projection, farthest-point sampling to 1024 points), and with `[render]
//! video` a colour-only frame and its H.264 encoding. Meshes are clustered to `RENDER_CELL_M` as
//! the stage does.

use automoma::model::kinematics::{Model, pose_from_xyz_rpy};
use automoma::outputs::render::image::{
    back_project, body_to_optical, depth_png, farthest_points, rgb_png, segment_png,
};
use automoma::outputs::render::{Geometry, Intrinsics, Part, Renderer};
use automoma::planning::gpu::Gpu;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::Isometry3;
use std::path::Path;

fn geometry() -> (Geometry, Vec<Isometry3<f64>>) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let robot = automoma::model::robot::Robot::load(&root.join("assets/robots/summit_franka.toml")).unwrap();
    let object =
        Model::from_urdf_file(&root.join("../shared/assets/objects/sektion_cabinet/sektion_cabinet.urdf")).unwrap();
    let scene = automoma::world::scene::Scene::load(&root.join("assets/scenes/demo_kitchen_open.toml")).unwrap();
    let mut parts = Vec::new();
    let mut poses = Vec::new();
    let mut add = |m: &Model, q: &[f64], at: Isometry3<f64>| {
        let fk = m.fk(q).unwrap();
        for (l, p) in m.links.iter().zip(&fk) {
            if let Some(mesh) = automoma::model::object::merge(&l.name, &l.visuals).unwrap() {
                parts.push(Part {
                    frame: poses.len() as u32,
                    segment: parts.len() as u32 + 1,
                    mesh: mesh.clustered(automoma::outputs::render::rig::RENDER_CELL_M),
                });
                poses.push(at * p);
            }
        }
    };
    add(&robot.full, &robot.full.neutral(), Isometry3::translation(0.0, 1.6, 0.0));
    add(&object, &object.neutral(), *scene.placement("sektion").unwrap());
    for s in &scene.solids {
        parts.push(Part { frame: poses.len() as u32, segment: parts.len() as u32 + 1, mesh: s.mesh.clone() });
        poses.push(Isometry3::identity());
    }
    (Geometry { frames: poses.len(), parts }, poses)
}

fn bench(c: &mut Criterion) {
    let gpu = Gpu::new(true).expect("a wgpu adapter");
    eprintln!("adapter: {}", gpu.adapter);
    let (geo, poses) = geometry();
    let tris: usize = geo.parts.iter().map(|p| p.mesh.triangles.len()).sum();
    eprintln!("{} parts, {tris} triangles", geo.parts.len());
    let intr = Intrinsics::from_fov(320, 240, 1.0);
    let r = Renderer::new(&gpu, &geo, intr).unwrap();
    let cam = pose_from_xyz_rpy([0.1, 1.6, 1.3], [0.0, 0.6, std::f64::consts::FRAC_PI_2]) * body_to_optical();
    let mut g = c.benchmark_group("render");
    g.throughput(Throughput::Elements(1));
    g.sample_size(30);
    g.bench_function("frame_320x240_rgb_depth_seg", |b| b.iter(|| r.render(&poses, &cam).unwrap()));
    g.bench_function("frame_plus_png_and_1024_point_cloud", |b| {
        b.iter(|| {
            let f = r.render(&poses, &cam).unwrap();
            let (a, d, s) = (rgb_png(&f), depth_png(&f), segment_png(&f));
            let cloud = back_project(&f, &intr, &cam, None);
            let pick = farthest_points(&cloud, 1024, 4096, 1);
            (a.len() + d.len() + s.len(), pick.len())
        })
    });
    // `[render] video`: a colour-only frame (what every step between stills costs) and its H.264
    // encoding at the default quantiser, one camera's stream as the stage runs it, the camera
    // turning 0.01 rad a frame so that consecutive frames differ.
    let turning = |k: usize| {
        let yaw = std::f64::consts::FRAC_PI_2 + 0.01 * (k % 40) as f64;
        pose_from_xyz_rpy([0.1, 1.6, 1.3], [0.0, 0.6, yaw]) * body_to_optical()
    };
    g.bench_function("video_frame_rgb_only", |b| b.iter(|| r.render_rgb(&poses, &cam).unwrap()));
    let frames: Vec<Vec<u8>> = (0..40).map(|k| r.render_rgb(&poses, &turning(k)).unwrap().rgb).collect();
    let settings = automoma::outputs::video::Settings { width: 320, height: 240, fps: 20.0, qp: 22, gop: 20 };
    let mut enc = automoma::outputs::video::Encoder::new(settings).unwrap();
    let mut k = 0;
    g.bench_function("video_h264_encode_320x240", |b| {
        b.iter(|| {
            k += 1;
            enc.encode(&frames[k % frames.len()]).unwrap().bytes.len()
        })
    });
    let mut enc = automoma::outputs::video::Encoder::new(settings).unwrap();
    let mut k = 0;
    g.bench_function("video_frame_rgb_plus_h264", |b| {
        b.iter(|| {
            k += 1;
            enc.encode(&r.render_rgb(&poses, &turning(k)).unwrap().rgb).unwrap().bytes.len()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
