//! Peak memory of the dataset writer against the number of episodes (issue 22): synthetic
//! episodes (`automoma::outputs::synthetic`: 11-DoF, 200 samples, 50 per task, two robots)
//! written as the dataset stage writes them, a task at a time, to the Parquet tables and the
//! LeRobot export. Each size runs in a fresh child process, which reports its peak resident
//! set (`VmHWM`); the writer's memory must not grow with the episodes. Target: under 2 GiB at
//! 100,000 episodes.
//!
//! `cargo bench --bench dataset_memory` runs 1,000, 10,000 and 100,000 episodes;
//! `cargo bench --bench dataset_memory -- 500 2000` runs the sizes given.

use automoma::outputs::synthetic;
use automoma::outputs::writer::{WriteOptions, Writer};
use std::time::Instant;

const ROBOTS: usize = 2;
const PER_TASK: usize = 50;
const STEPS: usize = 200;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with("--")).collect();
    if args.first().map(String::as_str) == Some("child") {
        let n: usize = args[1].parse().expect("an episode count");
        child(n, std::path::Path::new(&args[2]));
        return;
    }
    let sizes: Vec<usize> = if args.is_empty() {
        vec![1_000, 10_000, 100_000]
    } else {
        args.iter().map(|a| a.parse().expect("episode counts")).collect()
    };
    println!("{:>10} {:>12} {:>12} {:>10} {:>12}", "episodes", "frames", "peak RSS MB", "seconds", "output MB");
    for n in sizes {
        let dir = tempfile::tempdir().expect("a temporary folder");
        let out = std::process::Command::new(std::env::current_exe().expect("this binary"))
            .args(["child", &n.to_string(), &dir.path().display().to_string()])
            .output()
            .expect("the child runs");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        print!("{}", String::from_utf8_lossy(&out.stdout));
    }
}

/// Writes `n` episodes into `dir`; prints the size's row.
fn child(n: usize, dir: &std::path::Path) {
    let t0 = Instant::now();
    let head = synthetic::head(ROBOTS);
    let tasks = n.div_ceil(PER_TASK);
    let params: Vec<_> = (0..tasks).map(|t| synthetic::param(t, ROBOTS)).collect();
    let opts = WriteOptions {
        target_bytes: 128 * 1024 * 1024,
        level: 1,
        lerobot: true,
        lerobot_v21: false,
        mcap: false,
        hdf5: false,
        zarr: false,
    };
    let mut w = Writer::new(dir, &head, &params, vec![Default::default(); ROBOTS], &opts);
    let mut before = 0;
    for t in 0..tasks {
        let k = PER_TASK.min(n - before);
        w.add(&synthetic::window(&head, t, k, STEPS, before)).expect("a window is written");
        before += k;
    }
    let card = w.finish(&head, serde_json::json!({}), Default::default()).expect("the dataset is written");
    let secs = t0.elapsed().as_secs_f64();
    let hwm_kb: u64 = std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .map(|l| l.split_whitespace().nth(1).unwrap_or("0").parse().unwrap_or(0))
        })
        .unwrap_or(0);
    let bytes = size_of(dir);
    println!(
        "{:>10} {:>12} {:>12.1} {:>10.1} {:>12.1}",
        card.episodes,
        card.steps,
        hwm_kb as f64 / 1024.0,
        secs,
        bytes as f64 / 1e6
    );
}

/// Bytes of every file under `dir`.
fn size_of(dir: &std::path::Path) -> u64 {
    let files = automoma::outputs::release::list_files(dir).expect("the written folder lists");
    files.iter().map(|rel| std::fs::metadata(dir.join(rel)).map_or(0, |m| m.len())).sum()
}
