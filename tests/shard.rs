//! Sharded runs through the real binary, against one run of the same pipeline from an empty
//! cache: shards 3/3, 1/3 (killed with SIGKILL mid-run, then run again) and 2/3, then a run of
//! the whole pipeline that builds only the dataset; and the same pipeline as a 4-shard Slurm job
//! array with its collect job, on a real Slurm (`.ci/slurm.sh start`), one array task preempted
//! (requeued) mid-run. Both datasets must be byte-identical to the single run's, and across the
//! shards every artefact is built once.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

mod common;
use common::{automoma_in as automoma, scratch, tree};

/// Two generated kitchens; the Sektion's door to two angles and its drawer in each: six units
/// (2, 3 and 1 of them in shards 1/3, 2/3 and 3/3; 2, 1, 2, 1 in quarters), rendered, with every
/// export.
fn pipeline() -> String {
    common::pipeline(
        "shards",
        5,
        &[
            common::SUMMIT_AND_SEKTION,
            "[scenes.k]\ngenerator = \"kitchen\"\ncount = 2\nseed = 3\nconfinement = [0.2, 0.5]\nobjects = { sektion = \"floor\" }\n",
            &common::DOOR_TASK.replace("goal = 1.2", "goal = [1.1, 1.3]"),
            common::DRAWER_TASK,
            "[ik]\nseeds = 400\nclusters = 4\n[trajopt]\nmax_pairs = 3\nseeds_per_pair = 2\n",
            "[render]\nstride = 150\npoints = 128\nwidth = 96\nheight = 72\n",
            "[dataset]\nformats = [\"parquet\", \"lerobot\", \"mcap\"]\n",
        ],
    )
}

fn ok(o: Output, what: &str) -> Output {
    assert!(o.status.success(), "{what}: {}\n{}", o.status, String::from_utf8_lossy(&o.stderr));
    o
}

/// A project folder with the pipeline at `p.toml`.
fn project(name: &str) -> std::path::PathBuf {
    let d = scratch(name);
    std::fs::write(d.join("p.toml"), pipeline()).unwrap();
    d
}

/// A run report's artefacts: id to status.
fn statuses(path: &Path) -> BTreeMap<String, String> {
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    v["artefacts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| (a["id"].as_str().unwrap().into(), a["status"].as_str().unwrap().into()))
        .collect()
}

fn built(r: &BTreeMap<String, String>) -> Vec<&String> {
    r.iter().filter(|(_, s)| *s == "built").map(|(id, _)| id).collect()
}

/// Files under `dir/out`, the dataset's folder.
fn dataset(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let t = tree(&dir.join("out"));
    assert!(t.contains_key("dataset.json"), "no dataset card in {} ({} files)", dir.display(), t.len());
    t
}

fn assert_same(a: &BTreeMap<String, Vec<u8>>, b: &BTreeMap<String, Vec<u8>>, what: &str) {
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>(), "{what}: file lists differ");
    for (k, v) in a {
        assert!(v == &b[k], "{what}: {k} differs");
    }
}

#[test]
fn shards_in_any_order_and_a_slurm_array_give_the_single_runs_dataset() {
    // One run of the whole pipeline from an empty cache.
    let one = project("shard-one");
    ok(automoma(&one, &["run", "p.toml", "--cache", "cache", "--report", "report.json", "-q"]), "single run");
    let single = statuses(&one.join("report.json"));
    let reference = dataset(&one);
    eprintln!("single run: {} artefacts, {} built, {} files", single.len(), built(&single).len(), reference.len());

    // Shards in the order 3, 1 (killed mid-run, then again), 2 over one cache; then collect.
    let many = project("shard-many");
    let shard = |i: &str| -> BTreeMap<String, String> {
        let report = format!("shard-{}.json", i.replace('/', "-"));
        ok(automoma(&many, &["run", "p.toml", "--cache", "cache", "--shard", i, "--report", &report, "-q"]), i);
        statuses(&many.join(report))
    };
    let third = shard("3/3");
    assert!(!built(&third).is_empty(), "shard 3/3 has a unit");
    assert!(!many.join("out").exists(), "a shard exports nothing");
    assert!(!third.contains_key("dataset"), "a shard builds no dataset");
    let before_kill = entries(&many.join("cache"));
    let mut child = Command::new(env!("CARGO_BIN_EXE_automoma"))
        .args(["run", "p.toml", "--cache", "cache", "--shard", "1/3", "-q"])
        .current_dir(&many)
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while entries(&many.join("cache")) < before_kill + 2 && t0.elapsed() < Duration::from_secs(600) {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(child.try_wait().unwrap().is_none(), "shard 1/3 finished before it could be killed");
    child.kill().unwrap();
    child.wait().unwrap();
    let killed_at = entries(&many.join("cache"));
    let first = shard("1/3");
    let second = shard("2/3");
    ok(automoma(&many, &["run", "p.toml", "--cache", "cache", "--report", "collect.json", "-q"]), "collect");
    let collect = statuses(&many.join("collect.json"));
    assert_eq!(built(&collect), ["dataset"], "the collect run builds only the dataset");
    assert_same(&reference, &dataset(&many), "shards then collect");

    // Every artefact the single run built was built exactly once across the shards: by 3/3, by
    // the killed 1/3 (cached in its re-run though no earlier shard built it), by 1/3, 2/3 or
    // the collect run. No shard rebuilt what another had cached.
    let mut by: BTreeMap<&String, Vec<&str>> = BTreeMap::new();
    for (name, r) in [("3/3", &third), ("1/3", &first), ("2/3", &second), ("collect", &collect)] {
        for id in built(r) {
            by.entry(id).or_default().push(name);
        }
    }
    for (id, s) in &first {
        if s == "cached" && !by.contains_key(id) {
            by.entry(id).or_default().push("1/3 killed");
        }
    }
    for id in built(&single) {
        assert_eq!(by.get(id).map(Vec::len), Some(1), "{id} built by {:?}", by.get(id));
    }
    assert_eq!(by.len(), built(&single).len(), "built by the shards but not by the single run: {by:?}");
    let killed_built = by.values().filter(|v| v[0] == "1/3 killed").count();
    eprintln!(
        "shards built 3/3: {}, 1/3 killed: {killed_built} ({} cache entries), 1/3: {}, 2/3: {}, collect: {}",
        built(&third).len(),
        killed_at - before_kill,
        built(&first).len(),
        built(&second).len(),
        built(&collect).len()
    );
    assert!(killed_built > 0, "the killed shard committed nothing: the kill test tested nothing");

    slurm(&reference);
}

/// Entries in a cache's action store.
fn entries(cache: &Path) -> usize {
    let Ok(rd) = std::fs::read_dir(cache.join("ac")) else { return 0 };
    rd.flatten().map(|d| std::fs::read_dir(d.path()).map(|r| r.count()).unwrap_or(0)).sum()
}

/// Whether a Slurm controller answers here.
fn slurm_up() -> bool {
    Command::new("sinfo").args(["-h", "-o", "%t"]).output().is_ok_and(|o| {
        o.status.success()
            && String::from_utf8_lossy(&o.stdout).lines().any(|l| ["idle", "mix", "alloc"].contains(&l.trim()))
    })
}

/// `automoma slurm --submit` with 4 shards, waited for; every array task and the collect job
/// COMPLETED, and the dataset equal to `reference`.
fn slurm(reference: &BTreeMap<String, Vec<u8>>) {
    if !common::external("slurm", slurm_up(), "a running Slurm: `sudo .ci/slurm.sh start`") {
        return;
    }
    let dir = project("shard-slurm");
    let o = ok(
        automoma(
            &dir,
            &[
                "--cache",
                "cache",
                "slurm",
                "p.toml",
                "--shards",
                "4",
                "--cpus-per-task",
                "1",
                "--time",
                "30:00",
                "--dir",
                "slurm",
                "--submit",
            ],
        ),
        "automoma slurm --submit",
    );
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    let id = |k: &str| {
        text.lines().find_map(|l| l.strip_prefix(k)).unwrap_or_else(|| panic!("no {k} in {text}")).to_string()
    };
    let (array, collect) = (id("array_job="), id("collect_job="));
    let _cancel = Cancel(vec![array.clone(), collect.clone()]);
    let script = std::fs::read_to_string(dir.join("slurm/shards.sbatch")).unwrap();
    assert!(
        script.contains("#SBATCH --array=1-4\n") && script.contains("--shard \"${SLURM_ARRAY_TASK_ID}/4\""),
        "{script}"
    );
    // Preempt array task 1 mid-run, as a preemption with requeue does: it is killed, queued
    // again (made eligible at once; Slurm otherwise holds a requeued job back two minutes) and
    // re-runs, building what the killed run had not committed.
    let t0 = Instant::now();
    let task1 = format!("{array}_1");
    loop {
        let q = Command::new("squeue").args(["-h", "-o", "%T", "-j", &task1]).output().unwrap();
        let state = String::from_utf8_lossy(&q.stdout).trim().to_string();
        if state == "RUNNING" {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(600), "array task 1 never ran (state `{state}`)\n{}", logs(&dir));
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_millis(1500));
    let requeue = Command::new("scontrol").args(["requeue", &task1]).output().unwrap();
    assert!(requeue.status.success(), "scontrol requeue: {}", String::from_utf8_lossy(&requeue.stderr));
    // Once it is pending again, its two minutes' hold is lifted.
    for _ in 0..100 {
        let q = Command::new("squeue").args(["-h", "-o", "%T", "-j", &task1]).output().unwrap();
        if String::from_utf8_lossy(&q.stdout).trim() == "PENDING" {
            let u = Command::new("scontrol").args(["update", &format!("jobid={task1}"), "StartTime=now"]).output();
            if u.is_ok_and(|u| u.status.success()) {
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    loop {
        let q = Command::new("squeue").args(["-h", "-j", &format!("{array},{collect}")]).output().unwrap();
        if String::from_utf8_lossy(&q.stdout).trim().is_empty() {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(1200), "Slurm jobs still queued after 20 minutes:\n{}", logs(&dir));
        std::thread::sleep(Duration::from_secs(2));
    }
    let show = |job: &str| {
        let o = Command::new("scontrol").args(["show", "job", "-o", job]).output().unwrap();
        String::from_utf8_lossy(&o.stdout).lines().map(str::to_string).collect::<Vec<_>>()
    };
    let field = |line: &str, k: &str| line.split_whitespace().find_map(|w| w.strip_prefix(k)).unwrap_or("").to_string();
    let mut tasks: Vec<(String, String, String)> =
        show(&array).iter().map(|l| (field(l, "ArrayTaskId="), field(l, "JobState="), field(l, "Restarts="))).collect();
    tasks.sort();
    let want: Vec<(String, String, String)> =
        (1..=4).map(|i| (i.to_string(), "COMPLETED".to_string(), if i == 1 { "1" } else { "0" }.to_string())).collect();
    assert_eq!(tasks, want, "array tasks\n{}", logs(&dir));
    let c = show(&collect);
    assert_eq!(c.iter().map(|l| field(l, "JobState=")).collect::<Vec<_>>(), ["COMPLETED"], "collect\n{}", logs(&dir));
    assert_same(reference, &dataset(&dir), "the Slurm array then collect");
    let collected = statuses(&dir.join("slurm/reports/collect.json"));
    assert_eq!(built(&collected), ["dataset"], "the collect job builds only the dataset");
    eprintln!("slurm: array job {array} and collect job {collect} COMPLETED in {:.0?}", t0.elapsed());
}

/// Cancels the jobs when the test ends (a no-op for finished ones), so a failure leaves no work
/// queued.
struct Cancel(Vec<String>);
impl Drop for Cancel {
    fn drop(&mut self) {
        let _ = Command::new("scancel").args(&self.0).output();
    }
}

fn logs(dir: &Path) -> String {
    let mut s = String::new();
    for (k, v) in tree(&dir.join("slurm/logs")) {
        s.push_str(&format!("== {k}\n{}\n", String::from_utf8_lossy(&v)));
    }
    s
}

/// The array script's retry rule, run by bash with a stand-in `scontrol` that records its
/// arguments: a shard that fails (here: its cache cannot be opened, exit 1) requeues itself while
/// `SLURM_RESTART_COUNT` is below `--retries`, then fails; bad input (exit 2) never requeues.
#[test]
fn a_failing_shard_requeues_itself_until_its_retries_are_spent() {
    let dir = project("shard-retry");
    std::fs::write(dir.join("not-a-cache"), b"a file where the cache should be").unwrap();
    let o =
        automoma(&dir, &["--cache", "not-a-cache", "slurm", "p.toml", "--shards", "2", "--retries", "2", "--dir", "s"]);
    let o = ok(o, "automoma slurm");
    assert!(String::from_utf8_lossy(&o.stderr).contains("submit with: sbatch"), "no --submit: nothing submitted");
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let log = dir.join("scontrol.log");
    std::fs::write(bin.join("scontrol"), format!("#!/bin/sh\necho \"$@\" >> '{}'\n", log.display())).unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(bin.join("scontrol"), std::fs::Permissions::from_mode(0o755)).unwrap();
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap_or_default());
    let run = |script: &str, restarts: &str| {
        let o = Command::new("bash")
            .arg(dir.join("s").join(script))
            .env("PATH", &path)
            .env("SLURM_ARRAY_JOB_ID", "41")
            .env("SLURM_ARRAY_TASK_ID", "2")
            .env("SLURM_RESTART_COUNT", restarts)
            .env("SLURM_CPUS_PER_TASK", "1")
            .current_dir(&dir)
            .output()
            .unwrap();
        let calls = std::fs::read_to_string(&log).unwrap_or_default();
        let _ = std::fs::remove_file(&log);
        (o.status.code(), calls)
    };
    assert_eq!(run("shards.sbatch", "0"), (Some(1), "requeue 41_2\n".to_string()));
    assert_eq!(run("shards.sbatch", "1"), (Some(1), "requeue 41_2\n".to_string()));
    assert_eq!(run("shards.sbatch", "2"), (Some(1), String::new()), "retries spent: it fails");
    // Bad input: the pipeline no longer parses.
    std::fs::write(dir.join("p.toml"), "[pipeline\n").unwrap();
    assert_eq!(run("shards.sbatch", "0"), (Some(2), String::new()), "bad input is not retried");
}
