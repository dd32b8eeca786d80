//! The dataset end to end, through the real binary: `release` twice from empty caches with
//! different thread counts (byte-identical), `verify` (and what it says about a tampered
//! release), `inspect`, the episodes and steps checked in Rust against the dataset's own AKR
//! URDFs, and the Python readers users have (DuckDB, polars, pyarrow, pandas, HF datasets, mcap).

use arrow_array::{Array, FixedSizeListArray, Float32Array, Float64Array, Int64Array, StringArray};
use automoma::model::kinematics::Model;
use automoma::outputs::parquet::read_parquet;
use std::path::Path;

mod common;
use common::{automoma_in as automoma, column, python_checks, scratch};

/// A generated kitchen with the Sektion.
const KITCHEN: &str =
    "[scenes.k]\ngenerator = \"kitchen\"\nseed = 2\nconfinement = 0.3\nobjects = { sektion = \"floor\" }\n";
/// Every export.
const DATASET: &str = "[dataset]\nformats = [\"parquet\", \"lerobot\", \"lerobot_v21\", \"mcap\"]\n";

/// The drawer alone (its episodes are short) in the generated kitchen, `max_pairs` start/goal
/// pairs, with the test's `[render]` and `[dataset]` tables.
fn drawer_pipeline(max_pairs: u32, render: &str, dataset: &str) -> String {
    let trajopt = format!("[ik]\nseeds = 500\nclusters = 4\n[trajopt]\nmax_pairs = {max_pairs}\nseeds_per_pair = 2\n");
    common::pipeline(
        "dataset",
        11,
        &[common::SUMMIT_AND_SEKTION, KITCHEN, common::DRAWER_TASK, &trajopt, render, dataset],
    )
}

/// The door and the drawer in a generated kitchen, rendered, with every export.
fn pipeline() -> String {
    common::pipeline(
        "dataset",
        11,
        &[
            common::SUMMIT_AND_SEKTION,
            KITCHEN,
            common::DOOR_TASK,
            common::DRAWER_TASK,
            "[ik]\nseeds = 500\nclusters = 4\n[trajopt]\nmax_pairs = 4\nseeds_per_pair = 2\n",
            "[render]\nstride = 150\npoints = 256\nwidth = 160\nheight = 120\n",
            DATASET,
        ],
    )
}

fn tree(dir: &Path) -> Vec<(String, Vec<u8>)> {
    automoma::outputs::release::list_files(dir)
        .unwrap()
        .into_iter()
        .map(|f| (f.clone(), std::fs::read(dir.join(&f)).unwrap()))
        .collect()
}

/// `manifest` with file `path` listed as `bytes` long with digest `blake3`.
fn relisted(manifest: &str, path: &str, bytes: &[u8]) -> String {
    let mut v: serde_json::Value = serde_json::from_str(manifest).unwrap();
    for f in v["files"].as_array_mut().unwrap() {
        if f["path"] == path {
            f["bytes"] = bytes.len().into();
            f["blake3"] = blake3::hash(bytes).to_hex().as_str().into();
        }
    }
    serde_json::to_string_pretty(&v).unwrap()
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
    std::fs::write(dir.join("p.toml"), pipeline()).unwrap();
    let a = automoma(&dir, &["release", "p.toml", "--quiet", "--cache", "c1", "--jobs", "2", "--out", "rel1"]);
    assert!(a.status.success(), "{}", String::from_utf8_lossy(&a.stderr));
    let b = automoma(&dir, &["release", "p.toml", "--quiet", "--cache", "c2", "--jobs", "1", "--out", "rel2"]);
    assert!(b.status.success(), "{}", String::from_utf8_lossy(&b.stderr));
    let (t1, t2) = (tree(&dir.join("rel1")), tree(&dir.join("rel2")));
    assert_eq!(t1.iter().map(|f| &f.0).collect::<Vec<_>>(), t2.iter().map(|f| &f.0).collect::<Vec<_>>());
    for (x, y) in t1.iter().zip(&t2) {
        assert!(x.1 == y.1, "{} differs between --jobs 2 and --jobs 1 from empty caches", x.0);
    }
    assert_eq!(
        std::fs::read(dir.join("rel1/manifest.json")).unwrap(),
        std::fs::read(dir.join("rel2/manifest.json")).unwrap()
    );
    for want in [
        "renders/summit_franka-door_right_joint/part-00000.parquet",
        "assets/shared/assets/objects/sektion_cabinet/LICENSE",
        "assets/shared/assets/franka_panda/LICENSE",
        "assets/project/assets/LICENSE",
        "episodes.parquet",
        "dataset.json",
        "steps/summit_franka-door_right_joint/part-00000.parquet",
        "steps/summit_franka-drawer_top_joint/part-00000.parquet",
        "lerobot/summit_franka-door_right_joint/meta/info.json",
        "lerobot/summit_franka-drawer_top_joint/meta/info.json",
        "mcap/summit_franka_sektion_k.mcap",
        "pipeline.toml",
    ] {
        assert!(t1.iter().any(|f| f.0 == want), "{want} is missing");
    }
    assert!(!t1.iter().any(|f| f.0.ends_with("tally.json")), "run-report counts are not shipped");

    // verify, inspect, and a release onto an existing one.
    let v = automoma(&dir, &["verify", "rel1"]);
    assert!(
        v.status.success() && String::from_utf8_lossy(&v.stdout).contains("ok"),
        "{}",
        String::from_utf8_lossy(&v.stdout)
    );
    let card = automoma::outputs::dataset::read_card(&dir.join("rel1")).unwrap();
    assert!(card.episodes > 0, "the reduced demo found no valid trajectory");
    let i = automoma(&dir, &["inspect", "rel1"]);
    let text = String::from_utf8_lossy(&i.stdout);
    assert!(
        i.status.success() && text.contains(&format!("episodes  {}", card.episodes)) && text.contains("summit_franka"),
        "{text}"
    );
    // A flipped byte in the cache's blob of episodes.parquet is found, rebuilt and never shipped.
    let h = blake3::hash(&std::fs::read(dir.join("rel1/episodes.parquet")).unwrap()).to_hex();
    let blob = dir.join("c1/cas").join(&h[..2]).join(h.as_str());
    let mut perm = std::fs::metadata(&blob).unwrap().permissions();
    #[allow(clippy::permissions_set_readonly_false)]
    perm.set_readonly(false);
    std::fs::set_permissions(&blob, perm).unwrap();
    let mut bytes = std::fs::read(&blob).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 1;
    std::fs::write(&blob, bytes).unwrap();
    let damaged = automoma(&dir, &["cache", "verify", "--cache", "c1"]);
    assert_eq!(damaged.status.code(), Some(1), "{}", String::from_utf8_lossy(&damaged.stderr));
    assert!(String::from_utf8_lossy(&damaged.stderr).contains(h.as_str()));
    let r3 = automoma(&dir, &["release", "p.toml", "--quiet", "--cache", "c1", "--out", "rel3"]);
    assert!(r3.status.success(), "{}", String::from_utf8_lossy(&r3.stderr));
    assert!(tree(&dir.join("rel3")) == t1, "the release from the damaged cache holds the clean bytes");
    assert!(automoma(&dir, &["verify", "rel3"]).status.success());
    let whole = automoma(&dir, &["cache", "verify", "--cache", "c1"]);
    assert!(whole.status.success(), "{}", String::from_utf8_lossy(&whole.stderr));
    // Bytes and manifest edited together still differ from what the cache stored.
    let rel3 = dir.join("rel3");
    let edited = b"{\"edited\": true}\n";
    std::fs::write(rel3.join("dataset.json"), edited).unwrap();
    let m = relisted(&std::fs::read_to_string(rel3.join("manifest.json")).unwrap(), "dataset.json", edited);
    std::fs::write(rel3.join("manifest.json"), m).unwrap();
    let v = automoma(&dir, &["verify", "rel3"]);
    assert_eq!(v.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&v.stdout).contains("dataset.json: blake3"),
        "{}",
        String::from_utf8_lossy(&v.stdout)
    );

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
    assert!(
        out.contains("episodes.parquet: blake3")
            && out.contains("dataset.json: missing")
            && out.contains("extra.txt: not in the manifest"),
        "{out}"
    );

    check_episodes(&dir.join("rel1"), card.episodes as usize, card.steps as usize);
    check_groups(&dir.join("rel1"));
    check_renders(&dir.join("rel1"), card.episodes as usize);

    // Re-rendering the release with another camera leaves it intact and covers every episode.
    std::fs::write(dir.join("cams.toml"), "stride = 400\npoints = 64\n[[cameras]]\nname = \"overview\"\nlink = \"world\"\nxyz = [0.5, 0.5, 2.0]\nrpy = [0.0, 0.9, 1.2]\nwidth = 80\nheight = 60\n").unwrap();
    let r = automoma(&dir, &["render", "rel1", "--cameras", "cams.toml", "--out", "again"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let mut eps = std::collections::BTreeSet::new();
    for g in ["summit_franka-door_right_joint", "summit_franka-drawer_top_joint"] {
        for b in read_parquet(&dir.join(format!("again/{g}/part-00000.parquet"))).unwrap() {
            eps.extend(column::<Int64Array>(&b, "episode_index").values().iter().copied());
        }
    }
    assert_eq!(eps.len(), card.episodes as usize);
    assert!(automoma(&dir, &["verify", "rel1"]).status.success());
    python_checks(&dir.join("rel1"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// With every frame rendered, LeRobot gets image features (HF `Image` structs) that decode to the
/// camera's size; the Python readers check them.
#[test]
fn lerobot_gets_images_when_every_frame_is_rendered() {
    let dir = scratch("lerobot-images");
    // Every frame rendered, small images.
    let pipeline = drawer_pipeline(1, "[render]\nstride = 1\npoints = 16\nwidth = 32\nheight = 24\n", DATASET);
    std::fs::write(dir.join("p.toml"), pipeline).unwrap();
    let o = automoma(&dir, &["run", "p.toml", "--quiet", "--cache", "c"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = dir.join("out");
    let info: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("lerobot/summit_franka/meta/info.json")).unwrap()).unwrap();
    for f in ["observation.images.head", "observation.images.wrist"] {
        assert_eq!(info["features"][f]["dtype"], "image", "{f}: {}", info["features"]);
    }
    // Depth stays in renders/: LeRobot 0.4.4 reads image features as 8-bit.
    assert!(info["features"].get("observation.images.wrist_depth").is_none(), "{}", info["features"]);
    assert_eq!(info["features"]["observation.images.head"]["shape"], serde_json::json!([24, 32, 3]));
    let data = read_parquet(&out.join("lerobot/summit_franka/data/chunk-000/file-000.parquet")).unwrap();
    let rows: usize = data.iter().map(|b| b.num_rows()).sum();
    assert_eq!(rows as u64, info["total_frames"].as_u64().unwrap());
    python_checks(&out);
    // `verify --format lerobot` passes the export and finds what is broken in a copy: a frame
    // count off by one, a feature without statistics, a frame out of place.
    let v = automoma(&dir, &["verify", "out", "--format", "lerobot"]);
    let said = String::from_utf8_lossy(&v.stdout).to_string();
    assert!(v.status.success() && said.contains(": ok, LeRobot v3.0"), "{said}{}", String::from_utf8_lossy(&v.stderr));
    let broken = dir.join("broken");
    let cp = std::process::Command::new("cp").arg("-r").arg(out.join("lerobot/summit_franka")).arg(&broken).status();
    assert!(cp.unwrap().success());
    let edit = |rel: &str, f: &dyn Fn(&mut serde_json::Value)| {
        let p = broken.join(rel);
        let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
        f(&mut v);
        std::fs::write(&p, serde_json::to_vec(&v).unwrap()).unwrap();
    };
    edit("meta/info.json", &|v| v["total_frames"] = serde_json::json!(v["total_frames"].as_u64().unwrap() + 1));
    edit("meta/stats.json", &|v| {
        v.as_object_mut().unwrap().remove("action");
    });
    let v = automoma(&dir, &["verify", "broken", "--format", "lerobot"]);
    let said = String::from_utf8_lossy(&v.stdout).to_string();
    assert_eq!(v.status.code(), Some(1), "{said}");
    for want in ["total_frames", "no statistics for `action`", "expected [", " problems, LeRobot v3.0"] {
        assert!(said.contains(want), "{want}: {said}");
    }
    // The v2.1 export passes too, and a copy without an episode's data file does not.
    assert!(said_ok(&automoma(&dir, &["verify", "out/lerobot_v21/summit_franka", "--format", "lerobot"]), "v2.1"));
    let broken21 = dir.join("broken21");
    let cp =
        std::process::Command::new("cp").arg("-r").arg(out.join("lerobot_v21/summit_franka")).arg(&broken21).status();
    assert!(cp.unwrap().success());
    std::fs::remove_file(broken21.join("data/chunk-000/episode_000000.parquet")).unwrap();
    let v = automoma(&dir, &["verify", "broken21", "--format", "lerobot"]);
    let said = String::from_utf8_lossy(&v.stdout).to_string();
    assert!(v.status.code() == Some(1) && said.contains("episode_000000.parquet: missing"), "{said}");
    // A second run builds nothing.
    let again = automoma(&dir, &["run", "p.toml", "--quiet", "--cache", "c", "--report", "r.json"]);
    assert!(again.status.success());
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("r.json")).unwrap()).unwrap();
    assert_eq!(r["summary"]["built"], 0, "{}", r["summary"]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// With `[render] video = true`, LeRobot gets video features: H.264 MP4 files under `videos/`
/// that PyAV decodes to the renders (PSNR >= 35 dB against every PNG of the same frame), v3.0
/// and v2.1 alike, and that `verify` checks against `meta/episodes`.
#[test]
fn lerobot_gets_videos_that_decode_to_the_renders() {
    let dir = scratch("lerobot-videos");
    let pipeline = drawer_pipeline(
        3,
        "[render]\nstride = 7\npoints = 16\nwidth = 96\nheight = 72\nvideo = true\nvideo_qp = 20\n",
        DATASET,
    );
    std::fs::write(dir.join("p.toml"), pipeline).unwrap();
    let o = automoma(&dir, &["run", "p.toml", "--quiet", "--cache", "c"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = dir.join("out");
    for (layout, version) in [("lerobot", "v3.0"), ("lerobot_v21", "v2.1")] {
        let g = out.join(format!("{layout}/summit_franka"));
        let info: serde_json::Value =
            serde_json::from_slice(&std::fs::read(g.join("meta/info.json")).unwrap()).unwrap();
        for f in ["observation.images.head", "observation.images.wrist"] {
            assert_eq!(info["features"][f]["dtype"], "video", "{layout} {f}: {}", info["features"]);
            assert_eq!(info["features"][f]["info"]["video.codec"], "h264");
        }
        assert!(info["video_path"].is_string(), "{info}");
        assert!(said_ok(
            &automoma(&dir, &["verify", &format!("out/{layout}/summit_franka"), "--format", "lerobot"]),
            version
        ));
    }
    let mp4s = |d: &Path| common::tree(d).into_keys().filter(|k| k.ends_with(".mp4")).count();
    assert_eq!(mp4s(&out.join("lerobot/summit_franka")), 2, "one file per camera");
    assert!(mp4s(&out.join("lerobot_v21/summit_franka")) >= 2);
    let mods = "av, numpy, pyarrow, PIL";
    if common::external("python", common::python_has(mods), "python3 -m pip install av numpy pyarrow pillow") {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/video_check.py");
        let o = std::process::Command::new("python3").arg(script).arg(&out).arg("35").output().unwrap();
        let said = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "{said}\n{}", String::from_utf8_lossy(&o.stderr));
        eprintln!("{}", said.lines().find(|l| l.starts_with("psnr_db")).unwrap_or_default());
    }
    // A v2.1 episode's video of another episode (other length) and a file that is no video:
    // verify finds both.
    let broken = dir.join("broken");
    let cp =
        std::process::Command::new("cp").arg("-r").arg(out.join("lerobot_v21/summit_franka")).arg(&broken).status();
    assert!(cp.unwrap().success());
    let lengths: Vec<u64> = std::fs::read_to_string(broken.join("meta/episodes.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["length"].as_u64().unwrap())
        .collect();
    let other = lengths.iter().position(|&l| l != lengths[0]).expect("episodes of two lengths");
    let video =
        |cam: &str, k: usize| broken.join(format!("videos/chunk-000/observation.images.{cam}/episode_{k:06}.mp4"));
    std::fs::copy(video("head", other), video("head", 0)).unwrap();
    std::fs::write(video("wrist", 0), b"not a video").unwrap();
    let v = automoma(&dir, &["verify", "broken", "--format", "lerobot"]);
    let said = String::from_utf8_lossy(&v.stdout).to_string();
    assert_eq!(v.status.code(), Some(1), "{said}");
    assert!(
        said.contains(&format!("head/episode_000000.mp4: {} frames; episode 0 has {}", lengths[other], lengths[0])),
        "{said}"
    );
    assert!(said.contains("wrist/episode_000000.mp4"), "{said}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// robomimic HDF5 and DP3 zarr from the same episodes: h5py and zarr read them, and they agree
/// with each other and the steps table; zarr without a cloud at every frame is refused.
#[test]
fn robomimic_hdf5_and_dp3_zarr_agree_with_the_steps() {
    let dir = scratch("policy-formats");
    let parts = |stride: u32| {
        let render = format!("[render]\nstride = {stride}\npoints = 32\nwidth = 32\nheight = 24\n");
        drawer_pipeline(2, &render, "[dataset]\nformats = [\"parquet\", \"hdf5\", \"zarr\"]\n")
    };
    std::fs::write(dir.join("bad.toml"), parts(2)).unwrap();
    let o = automoma(&dir, &["run", "bad.toml", "--quiet", "--cache", "c"]);
    let said = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(o.status.code(), Some(2), "{said}");
    assert!(said.contains("bad.toml:") && said.contains("stride = 1, found stride = 2"), "{said}");
    std::fs::write(dir.join("p.toml"), parts(1)).unwrap();
    let o = automoma(&dir, &["run", "p.toml", "--quiet", "--cache", "c"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = dir.join("out");
    let card: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("dataset.json")).unwrap()).unwrap();
    for kind in ["hdf5", "zarr"] {
        assert!(card["files"][kind].as_array().is_some_and(|f| !f.is_empty()), "{kind}: {}", card["files"]);
    }
    let mods = "h5py, zarr, numpy, pyarrow, pandas";
    if common::external("python", common::python_has(mods), "python3 -m pip install h5py 'zarr<3' numpy pyarrow pandas")
    {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/policy_formats_check.py");
        let o = std::process::Command::new("python3").arg(script).arg(&out).output().unwrap();
        assert!(o.status.success(), "{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    }
    // `verify --format hdf5|zarr` passes both, and finds a missing chunk and a cut file.
    for (format, what) in [("hdf5", "robomimic HDF5"), ("zarr", "DP3 zarr")] {
        let v = automoma(&dir, &["verify", "out", "--format", format]);
        let said = String::from_utf8_lossy(&v.stdout).to_string();
        assert!(v.status.success() && said.contains(&format!(": ok, {what}")), "{said}");
    }
    let cp = std::process::Command::new("cp").arg("-r").arg(&out).arg(dir.join("broken")).status();
    assert!(cp.unwrap().success());
    std::fs::remove_file(dir.join("broken/zarr/summit_franka.zarr/data/state/0.0")).unwrap();
    let h5 = dir.join("broken/hdf5/summit_franka.hdf5");
    let bytes = std::fs::read(&h5).unwrap();
    std::fs::write(&h5, &bytes[..bytes.len() / 2]).unwrap();
    for (format, want) in [("zarr", "data/state/0.0: missing chunk"), ("hdf5", "summit_franka.hdf5: ")] {
        let v = automoma(&dir, &["verify", "broken", "--format", format]);
        let said = String::from_utf8_lossy(&v.stdout).to_string();
        assert!(v.status.code() == Some(1) && said.contains(want) && said.contains("problems"), "{format}: {said}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `automoma verify` succeeded and said the LeRobot dataset (of `version`) is ok.
fn said_ok(o: &std::process::Output, version: &str) -> bool {
    o.status.success() && String::from_utf8_lossy(&o.stdout).contains(&format!(": ok, LeRobot {version}"))
}

/// Every step checked against the dataset's own files: the end-effector and tip poses are the
/// forward kinematics of the state through the shipped AKR URDF, the tip stays at the object's
/// placement within the post-processing thresholds, actions are the next states.
/// Every group's steps, in the card's group order (for these pipelines, dataset order).
fn steps_of(rel: &Path) -> Vec<arrow_array::RecordBatch> {
    let card = automoma::outputs::dataset::read_card(rel).unwrap();
    card.files["steps"].iter().flat_map(|f| read_parquet(&rel.join(&f.path)).unwrap()).collect()
}

/// Doors and drawers are different groups: every state dimension of a group is one joint in one
/// unit, its values that joint's (a door's angle in rad up to 1.5, a drawer's travel in m up to
/// its 0.4 m limit), in the steps, the card, LeRobot's `info.json` and its stats.
fn check_groups(rel: &Path) {
    let card: serde_json::Value = serde_json::from_slice(&std::fs::read(rel.join("dataset.json")).unwrap()).unwrap();
    let groups = card["groups"].as_array().unwrap();
    assert_eq!(groups.len(), 2, "a door group and a drawer group: {groups:?}");
    let eb = &read_parquet(&rel.join("episodes.parquet")).unwrap()[0];
    let (joint, group) = (column::<StringArray>(eb, "joint"), column::<StringArray>(eb, "group"));
    for g in groups {
        let name = g["name"].as_str().unwrap();
        let joints: Vec<&str> = g["joints"].as_array().unwrap().iter().map(|j| j.as_str().unwrap()).collect();
        let units: Vec<&str> = g["units"].as_array().unwrap().iter().map(|u| u.as_str().unwrap()).collect();
        assert_eq!(joints.len(), units.len());
        assert_eq!(&units[..3], ["m", "m", "rad"], "{name}: the virtual base");
        assert!(units[3..10].iter().all(|u| *u == "rad"), "{name}: the Panda's joints");
        let (object_joint, unit, hi) = match *joints.last().unwrap() {
            "object/door_right_joint" => ("door_right_joint", "rad", 1.5),
            "object/drawer_top_joint" => ("drawer_top_joint", "m", 0.4),
            other => panic!("{name}: unexpected last dimension {other}"),
        };
        assert_eq!(*units.last().unwrap(), unit, "{name}");
        // Every episode of the group moves that joint, and only its episodes are in the group.
        for r in 0..eb.num_rows() {
            assert_eq!(group.value(r) == name, joint.value(r) == object_joint, "episode {r}");
        }
        let mut top = 0.0f64;
        for f in std::fs::read_dir(rel.join("steps").join(name)).unwrap() {
            for b in read_parquet(&f.unwrap().path()).unwrap() {
                let s = column::<FixedSizeListArray>(&b, "state");
                for r in 0..b.num_rows() {
                    let v = *rows(s, r).last().unwrap();
                    assert!((-1e-6..=hi + 1e-6).contains(&v), "{name}: {object_joint} = {v} {unit}");
                    top = top.max(v);
                }
            }
        }
        assert!(top > 0.2, "{name}: the object moves ({top} {unit})");
        let info: serde_json::Value =
            serde_json::from_slice(&std::fs::read(rel.join(format!("lerobot/{name}/meta/info.json"))).unwrap())
                .unwrap();
        // LeRobot: the robot's joints and the gripper are the state (and the action), the
        // object's joint leads the environment state.
        let (state, env) = (&info["features"]["observation.state"], &info["features"]["observation.environment_state"]);
        let names = |f: &serde_json::Value, k: &str| f[k].as_array().unwrap().clone();
        assert_eq!(
            names(state, "names").len(),
            joints.len(),
            "{name}: the robot's {} joints and the gripper",
            joints.len() - 1
        );
        assert_eq!(names(state, "names").last().unwrap(), "gripper");
        assert_eq!(info["features"]["action"]["names"], state["names"], "{name}: the action commands the state");
        assert_eq!(names(env, "names")[0], serde_json::json!(joints.last().unwrap()));
        assert_eq!(names(&env["info"], "units")[0], serde_json::json!(unit));
        assert_eq!(env["shape"], serde_json::json!([8]), "{name}: the joint and the handle's pose");
        let stats: serde_json::Value =
            serde_json::from_slice(&std::fs::read(rel.join(format!("lerobot/{name}/meta/stats.json"))).unwrap())
                .unwrap();
        let max = stats["observation.environment_state"]["max"][0].as_f64().unwrap();
        assert!(max <= hi + 1e-6 && (max - top).abs() < 1e-5, "{name}: stats max {max} vs {top} {unit}");
    }
}

fn check_episodes(rel: &Path, episodes: usize, steps: usize) {
    let eb = read_parquet(&rel.join("episodes.parquet")).unwrap();
    let sb = steps_of(rel);
    assert_eq!(eb.iter().map(|b| b.num_rows()).sum::<usize>(), episodes);
    assert_eq!(sb.iter().map(|b| b.num_rows()).sum::<usize>(), steps);
    let e = &eb[0];
    let urdfs = column::<StringArray>(e, "akr_urdf");
    let lengths = column::<Int64Array>(e, "length");
    let placement = column::<FixedSizeListArray>(e, "object_placement");
    let mut row = 0;
    let mut b = 0;
    let record: automoma::model::akr::AkrRecord = {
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
            let ee = automoma::base::pose::pose7(&poses[tcp]);
            let tp = automoma::base::pose::pose7(&poses[tip]);
            let got_ee = rows(column::<FixedSizeListArray>(s, "ee_pose"), row);
            // Steps are float32: the state read back is within a float32 rounding of the
            // planner's, and poses through it within a few of those.
            assert!(ee.iter().zip(&got_ee).all(|(a, b)| (a - b).abs() < 2e-5), "ee_pose of episode {k} step {t}");
            assert!(
                tp.iter()
                    .zip(&rows(column::<FixedSizeListArray>(s, "object_tip_pose"), row))
                    .all(|(a, b)| (a - b).abs() < 2e-5)
            );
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

/// Renders in the release: every episode has images from both default cameras at its first and
/// last step, and the pixels the segmentation gives to the grasped handle's link, back-projected
/// through their depth, lie on that link's mesh where FK puts it.
fn check_renders(rel: &Path, episodes: usize) {
    use arrow_array::BinaryArray;
    let card = automoma::outputs::dataset::read_card(rel).unwrap();
    let files = &card.files["renders"];
    let mut seen = std::collections::BTreeSet::new();
    let eb = &read_parquet(&rel.join("episodes.parquet")).unwrap()[0];
    let info_paths = column::<StringArray>(eb, "render_info");
    let urdfs = column::<StringArray>(eb, "akr_urdf");
    let handles = column::<StringArray>(eb, "handle");
    let steps = steps_of(rel);
    let state_of = |ep: i64, t: i64| -> Vec<f64> {
        for s in &steps {
            let (e, f) = (column::<Int64Array>(s, "episode_index"), column::<Int64Array>(s, "frame_index"));
            if let Some(r) = (0..s.num_rows()).find(|&r| e.value(r) == ep && f.value(r) == t) {
                return rows(column::<FixedSizeListArray>(s, "state"), r);
            }
        }
        panic!("no step {t} of episode {ep}");
    };
    let mut checked = 0;
    for f in files {
        for b in read_parquet(&rel.join(&f.path)).unwrap() {
            let ep = column::<Int64Array>(&b, "episode_index");
            let fr = column::<Int64Array>(&b, "frame_index");
            let cam = column::<StringArray>(&b, "camera");
            for r in 0..b.num_rows() {
                seen.insert((ep.value(r), cam.value(r).to_string()));
                let png = column::<BinaryArray>(&b, "segmentation_png").value(r);
                assert_eq!(&png[..4], b"\x89PNG");
                if cam.value(r) != "wrist" || checked >= 4 {
                    continue;
                }
                // The wrist camera looks at the handle it holds.
                let k = ep.value(r) as usize;
                let info: automoma::stages::render::RenderRecord =
                    serde_json::from_slice(&std::fs::read(rel.join(info_paths.value(k))).unwrap()).unwrap();
                let handle = format!("object/{}", handles.value(k));
                let Some(seg) = info.segments.iter().find(|s| s.name == handle) else { continue };
                let model = Model::from_urdf_file(&rel.join(urdfs.value(k))).unwrap();
                let poses = model.fk(&state_of(ep.value(r), fr.value(r))).unwrap();
                let link = model.link(&handle).unwrap();
                let mesh = automoma::model::object::merge(&handle, &model.links[link].visuals).unwrap().unwrap();
                let (lo, hi) = mesh.bounds().unwrap();
                let pts = column::<FixedSizeListArray>(&b, "points").value(r);
                let segs = column::<FixedSizeListArray>(&b, "points_segment").value(r);
                let segs = segs.as_any().downcast_ref::<arrow_array::Int32Array>().unwrap();
                let xyz = pts.as_any().downcast_ref::<FixedSizeListArray>().unwrap().values().clone();
                let xyz = xyz.as_any().downcast_ref::<Float32Array>().unwrap();
                let inv = poses[link].inverse();
                let mut on = 0;
                for p in 0..segs.len() {
                    if segs.value(p) as u32 != seg.id {
                        continue;
                    }
                    let w = nalgebra::Point3::new(
                        xyz.value(3 * p) as f64,
                        xyz.value(3 * p + 1) as f64,
                        xyz.value(3 * p + 2) as f64,
                    );
                    let l = inv * w;
                    let inside = (0..3).all(|a| l[a] >= lo[a] - 0.01 && l[a] <= hi[a] + 0.01);
                    assert!(inside, "a point labelled {handle} is {l:?} in its frame, outside {lo:?}..{hi:?}");
                    on += 1;
                }
                if on > 0 {
                    checked += 1;
                }
            }
        }
    }
    for k in 0..episodes as i64 {
        for c in ["head", "wrist"] {
            assert!(seen.contains(&(k, c.to_string())), "episode {k} has no {c} render");
        }
    }
    assert!(checked > 0, "no wrist image showed the handle");
}
