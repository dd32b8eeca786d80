//! Procedural kitchens: 300 of them (confinement spread from 0 to 1, the Sektion cabinet and a
//! generated dishwasher embedded), laid out and written as the `generate_scene` stage writes them
//! (scene TOML, appliance OBJs, `kitchen.json`, the embedded objects' files), in parallel on the
//! machine's cores. Target (issue 5): 300 kitchens in under a minute on 2 cores.

use automoma::base::files::Files;
use automoma::engine::stage::OutputDir;
use automoma::model::kinematics::Model;
use automoma::world::kitchen::{Embed, KitchenSpec, Mount, generate};
use criterion::{Criterion, criterion_group, criterion_main};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

const KITCHENS: u64 = 300;

/// Writes an object's files once and returns (its embedding, its files).
fn object(dir: &Path, name: &str, files: Files, mount: Mount) -> (Embed, Vec<(String, PathBuf)>) {
    let d = dir.join(name);
    files.write_to(&d).unwrap();
    let model = Model::from_urdf_file(&d.join("object.urdf")).unwrap();
    let mut files = Vec::new();
    for e in walk(&d) {
        files.push((e.strip_prefix(&d).unwrap().display().to_string(), e));
    }
    (Embed::of_model(name, mount, &model).unwrap(), files)
}

fn walk(d: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(d).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() { out.extend(walk(&p)) } else { out.push(p) }
    }
    out.sort();
    out
}

fn bench(c: &mut Criterion) {
    let tmp = tempfile::tempdir().unwrap();
    let sektion = Model::from_urdf_file(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/assets/objects/sektion_cabinet/sektion_cabinet.urdf"),
    )
    .unwrap();
    let objects = [
        object(tmp.path(), "sektion", automoma::model::object::scale(&sektion, 1.0).unwrap().files(), Mount::Floor),
        object(
            tmp.path(),
            "dishwasher",
            {
                let r = automoma::world::procgen::Params::default()
                    .resolve(automoma::world::procgen::Family::Dishwasher, 1)
                    .unwrap();
                automoma::world::procgen::generate("dishwasher", &r).files()
            },
            Mount::Floor,
        ),
    ];
    let mut g = c.benchmark_group("kitchen");
    g.sample_size(10);
    let mut run = 0;
    g.bench_function(format!("generate_and_write_{KITCHENS}_kitchens_{}_threads", rayon::current_num_threads()), |b| {
        b.iter(|| {
            run += 1;
            let out = tmp.path().join(format!("run-{run}"));
            (0..KITCHENS).into_par_iter().for_each(|i| {
                let od = OutputDir::new(out.join(format!("k-{i}")));
                for (e, files) in &objects {
                    for (n, p) in files {
                        od.write(&format!("objects/{}/{n}", e.name), &std::fs::read(p).unwrap()).unwrap();
                    }
                }
                let spec = KitchenSpec {
                    name: format!("k-{i}"),
                    seed: i,
                    confinement: i as f64 / (KITCHENS - 1) as f64,
                    wall_mount_m: 1.0,
                    embed: objects.iter().map(|o| o.0.clone()).collect(),
                };
                generate(&spec).files().write_to(od.root()).unwrap();
            });
            std::fs::remove_dir_all(&out).unwrap();
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
