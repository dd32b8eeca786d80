//! The dataset end to end, through the real binary: `release` twice from empty caches with
//! different thread counts (byte-identical), `verify` (and what it says about a tampered
//! release), `inspect`, the episodes and steps checked in Rust against the dataset's own AKR
//! URDFs, and the Python readers users have (DuckDB, polars, pyarrow, pandas, HF datasets, mcap).

use arrow_array::{Array, FixedSizeListArray, Float32Array, Float64Array, Int64Array, StringArray};
use automoma::dataset::read_parquet;
use automoma::kinematics::Model;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/automoma-tests").join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const PIPELINE: &str = r#"[pipeline]
name = "dataset"
seed = 11
output = "out"

[robots.summit_franka]
description = "../../../assets/robots/summit_franka.toml"

[objects.sektion]
urdf = "../../../../shared/assets/objects/sektion_cabinet/sektion_cabinet.urdf"

[scenes.k]
file = "../../../assets/scenes/demo_kitchen_open.toml"

[[tasks]]
name = "door"
kind = "open"
robot = "summit_franka"
object = "sektion"
scene = "k"
joint = "door_right_joint"
handle = "door_right_nob_link"
goal = 1.2

[[tasks]]
name = "drawer"
kind = "open"
robot = "summit_franka"
object = "sektion"
scene = "k"
joint = "drawer_top_joint"
handle = "drawer_handle_top"
goal = 0.3

[ik]
seeds = 500
clusters = 4

[trajopt]
max_pairs = 4
seeds_per_pair = 2

[render]
enabled = false

[dataset]
formats = ["parquet", "lerobot", "mcap"]
"#;

fn automoma(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_automoma")).args(args).current_dir(dir).output().unwrap()
}

fn tree(dir: &Path) -> Vec<(String, Vec<u8>)> {
    automoma::release::list_files(dir).unwrap().into_iter().map(|f| (f.clone(), std::fs::read(dir.join(&f)).unwrap())).collect()
}

fn column<'a, T: 'static>(b: &'a arrow_array::RecordBatch, name: &str) -> &'a T {
    b.column_by_name(name).unwrap_or_else(|| panic!("column {name}")).as_any().downcast_ref::<T>().unwrap_or_else(|| panic!("type of {name}"))
}

fn rows(a: &FixedSizeListArray, i: usize) -> Vec<f64> {
    let v = a.value(i);
    match v.as_any().downcast_ref::<Float64Array>() {
        Some(f) => f.values().to_vec(),
        None => v.as_any().downcast_ref::<Float32Array>().unwrap().values().iter().map(|x| *x as f64).collect(),
    }
}

#[test]
fn releases_are_reproducible_verifiable_and_readable() {
    let dir = scratch("dataset");
    std::fs::write(dir.join("p.toml"), PIPELINE).unwrap();
    let a = automoma(&dir, &["release", "p.toml", "--quiet", "--cache", "c1", "--jobs", "2", "--out", "rel1"]);
    assert!(a.status.success(), "{}", String::from_utf8_lossy(&a.stderr));
    let b = automoma(&dir, &["release", "p.toml", "--quiet", "--cache", "c2", "--jobs", "1", "--out", "rel2"]);
    assert!(b.status.success(), "{}", String::from_utf8_lossy(&b.stderr));
    let (t1, t2) = (tree(&dir.join("rel1")), tree(&dir.join("rel2")));
    assert_eq!(t1.iter().map(|f| &f.0).collect::<Vec<_>>(), t2.iter().map(|f| &f.0).collect::<Vec<_>>());
    for (x, y) in t1.iter().zip(&t2) {
        assert!(x.1 == y.1, "{} differs between --jobs 2 and --jobs 1 from empty caches", x.0);
    }
    assert_eq!(std::fs::read(dir.join("rel1/manifest.json")).unwrap(), std::fs::read(dir.join("rel2/manifest.json")).unwrap());
    for want in ["assets/shared/assets/objects/sektion_cabinet/LICENSE", "assets/shared/assets/franka_panda/LICENSE", "assets/project/assets/LICENSE", "episodes.parquet", "dataset.json", "steps/summit_franka/part-00000.parquet", "lerobot/summit_franka/meta/info.json", "mcap/summit_franka_sektion_k.mcap", "pipeline.toml"] {
        assert!(t1.iter().any(|f| f.0 == want), "{want} is missing");
    }

    // verify, inspect, and a release onto an existing one.
    let v = automoma(&dir, &["verify", "rel1"]);
    assert!(v.status.success() && String::from_utf8_lossy(&v.stdout).contains("ok"), "{}", String::from_utf8_lossy(&v.stdout));
    let card = automoma::dataset::read_card(&dir.join("rel1")).unwrap();
    assert!(card.episodes > 0, "the reduced demo found no valid trajectory");
    let i = automoma(&dir, &["inspect", "rel1"]);
    let text = String::from_utf8_lossy(&i.stdout);
    assert!(i.status.success() && text.contains(&format!("episodes  {}", card.episodes)) && text.contains("summit_franka"), "{text}");
    let again = automoma(&dir, &["release", "p.toml", "--quiet", "--cache", "c1", "--out", "rel1"]);
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("not empty"));

    // Tampering is found, file by file.
    let rel2 = dir.join("rel2");
    let mut bytes = std::fs::read(rel2.join("episodes.parquet")).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 1;
    std::fs::write(rel2.join("episodes.parquet"), bytes).unwrap();
    std::fs::remove_file(rel2.join("dataset.json")).unwrap();
    std::fs::write(rel2.join("extra.txt"), "x").unwrap();
    let v = automoma(&dir, &["verify", "rel2"]);
    let out = String::from_utf8_lossy(&v.stdout);
    assert_eq!(v.status.code(), Some(1), "{out}");
    assert!(out.contains("episodes.parquet: blake3") && out.contains("dataset.json: missing") && out.contains("extra.txt: not in the manifest"), "{out}");

    check_episodes(&dir.join("rel1"), card.episodes as usize, card.steps as usize);
    python_checks(&dir.join("rel1"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Every step checked against the dataset's own files: the end-effector and tip poses are the
/// forward kinematics of the state through the shipped AKR URDF, the tip stays at the object's
/// placement within the post-processing thresholds, actions are the next states.
fn check_episodes(rel: &Path, episodes: usize, steps: usize) {
    let eb = read_parquet(&rel.join("episodes.parquet")).unwrap();
    let sb = read_parquet(&rel.join("steps/summit_franka/part-00000.parquet")).unwrap();
    assert_eq!(eb.iter().map(|b| b.num_rows()).sum::<usize>(), episodes);
    assert_eq!(sb.iter().map(|b| b.num_rows()).sum::<usize>(), steps);
    let e = &eb[0];
    let urdfs = column::<StringArray>(e, "akr_urdf");
    let lengths = column::<Int64Array>(e, "length");
    let placement = column::<FixedSizeListArray>(e, "object_placement");
    let mut row = 0;
    let mut b = 0;
    let record: automoma::akr::AkrRecord = {
        let p = rel.join(urdfs.value(0)).with_file_name("akr.json");
        serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
    };
    for k in 0..e.num_rows() {
        let model = Model::from_urdf_file(&rel.join(urdfs.value(k))).unwrap();
        let (tcp, tip) = (model.link(&record.tcp_link).unwrap(), model.link(&record.tip_link).unwrap());
        let place = rows(placement, k);
        for t in 0..lengths.value(k) as usize {
            if row >= sb[b].num_rows() {
                b += 1;
                row = 0;
            }
            let s = &sb[b];
            assert_eq!(column::<Int64Array>(s, "episode_index").value(row), k as i64);
            assert_eq!(column::<Int64Array>(s, "frame_index").value(row), t as i64);
            let x = rows(column::<FixedSizeListArray>(s, "state"), row);
            let poses = model.fk(&x).unwrap();
            let ee = automoma::dataset::pose7(&poses[tcp]);
            let tp = automoma::dataset::pose7(&poses[tip]);
            let got_ee = rows(column::<FixedSizeListArray>(s, "ee_pose"), row);
            // Steps are float32: the state read back is within a float32 rounding of the
            // planner's, and poses through it within a few of those.
            assert!(ee.iter().zip(&got_ee).all(|(a, b)| (a - b).abs() < 2e-5), "ee_pose of episode {k} step {t}");
            assert!(tp.iter().zip(&rows(column::<FixedSizeListArray>(s, "object_tip_pose"), row)).all(|(a, b)| (a - b).abs() < 2e-5));
            let d = ((tp[0] - place[0]).powi(2) + (tp[1] - place[1]).powi(2) + (tp[2] - place[2]).powi(2)).sqrt();
            assert!(d <= 0.01 + 2e-5, "tip {d} m from the placement at episode {k} step {t}");
            let last = t + 1 == lengths.value(k) as usize;
            let action = rows(column::<FixedSizeListArray>(s, "action"), row);
            if last {
                assert_eq!(action, x);
            } else {
                let (nb, nr) = if row + 1 < s.num_rows() { (b, row + 1) } else { (b + 1, 0) };
                assert_eq!(action, rows(column::<FixedSizeListArray>(&sb[nb], "state"), nr));
            }
            row += 1;
        }
    }
}

/// DuckDB, polars, pyarrow, pandas, HF datasets and mcap on the release. Skipped when those
/// are not installed, unless `AUTOMOMA_REQUIRE_PYTHON_CHECKS` is set (CI sets it).
fn python_checks(rel: &Path) {
    let mods = "import duckdb, polars, pyarrow, pandas, mcap, datasets, google.protobuf";
    let have = Command::new("python3").args(["-c", mods]).status().map(|s| s.success()).unwrap_or(false);
    if !have {
        assert!(std::env::var_os("AUTOMOMA_REQUIRE_PYTHON_CHECKS").is_none(), "python3 lacks one of: {mods}");
        eprintln!("skipped the Python readers: pip install pyarrow duckdb polars mcap datasets protobuf");
        return;
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/dataset_check.py");
    let hf = rel.parent().unwrap().join("hf-cache");
    let o = Command::new("python3").arg(script).arg(rel).env("HF_HOME", &hf).env("HF_DATASETS_CACHE", &hf).output().unwrap();
    assert!(o.status.success(), "{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
}
