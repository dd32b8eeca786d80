//! The cache checks what it serves: every kind of damage to blobs, entries and accelerators
//! (flipped byte, an edit that is still valid JSON, truncation, a deleted blob, a deleted entry,
//! a truncated index) is found, rebuilt and never exported; `cache verify` finds and repairs
//! it; killed runs leave no temp files after the next run. Stand-in stages from `common`.

mod common;

use automoma::engine::cache::{self, Access, Cache};
use automoma::engine::exec::{self, Plan, Status};
use common::*;
use std::path::Path;

/// The dataset stand-in: exported, so export must check it.
const EXPORTED: &str = "dataset";
/// An upstream artefact that the trajectories of the door read.
const UPSTREAM: &str = "akr/bot/door/handle";

fn key_of(r: &exec::Report, id: &str) -> String {
    r.by_id(id).and_then(|a| a.key).unwrap_or_else(|| panic!("{id} has no key")).to_hex()
}

/// Rewrites a read-only blob.
fn rewrite(p: &Path, f: impl FnOnce(&mut Vec<u8>)) {
    let mut b = std::fs::read(p).unwrap();
    f(&mut b);
    let mut perm = std::fs::metadata(p).unwrap().permissions();
    #[allow(clippy::permissions_set_readonly_false)]
    perm.set_readonly(false);
    std::fs::set_permissions(p, perm).unwrap();
    std::fs::write(p, b).unwrap();
}

type Damage = (&'static str, fn(&Path, &str));

/// Each kind of damage, applied to the first blob (or the entry) of the artefact with `key`.
const DAMAGE: [Damage; 5] = [
    ("a flipped byte", |c, k| {
        rewrite(&blobs(c, k)[0].1, |b| {
            let mid = b.len() / 2;
            b[mid] ^= 0x20
        })
    }),
    ("an edit that is still valid JSON", |c, k| {
        rewrite(&blobs(c, k)[0].1, |b| {
            let mut v: serde_json::Value = serde_json::from_slice(b).unwrap();
            v["id"] = "edited".into();
            *b = serde_json::to_vec_pretty(&v).unwrap();
        })
    }),
    ("truncation", |c, k| rewrite(&blobs(c, k)[0].1, |b| b.truncate(b.len() / 3))),
    ("a deleted blob", |c, k| std::fs::remove_file(&blobs(c, k)[0].1).unwrap()),
    ("a deleted entry", |c, k| std::fs::remove_file(entry_path(c, k)).unwrap()),
];

fn reference() -> std::collections::BTreeMap<String, Vec<u8>> {
    let q = Project::new();
    let r = run_in(&q.pipeline(), &q.cache(), 2);
    assert_eq!(r.summary.failed, 0, "{:#?}", r.artefacts);
    tree(&q.output())
}

#[test]
fn damage_to_an_exported_artefact_is_rebuilt_never_exported() {
    let clean = reference();
    for (what, damage) in DAMAGE {
        let p = Project::new();
        let first = run_in(&p.pipeline(), &p.cache(), 2);
        let key = key_of(&first, EXPORTED);
        std::fs::remove_dir_all(p.output()).unwrap();
        damage(&p.cache(), &key);
        let r = run_in(&p.pipeline(), &p.cache(), 2);
        assert_eq!(r.summary.failed, 0, "{what}: {:#?}", r.artefacts);
        let a = r.by_id(EXPORTED).unwrap();
        assert_eq!(a.status, Status::Built, "{what}: {a:?}");
        assert!(a.reason.as_deref().unwrap_or("").contains("damaged"), "{what}: {a:?}");
        assert_eq!(r.summary.built, 1, "{what}: only the damaged artefact is rebuilt");
        assert_eq!(tree(&p.output()), clean, "{what}: the export holds the clean bytes");
        assert!(cache::verify(&p.cache(), false).unwrap().damaged.is_empty(), "{what}: the cache is whole again");
    }
}

#[test]
fn damage_to_an_input_is_found_when_a_consumer_stages_it() {
    let clean = reference();
    for (what, damage) in DAMAGE {
        let p = Project::new();
        let first = run_in(&p.pipeline(), &p.cache(), 2);
        damage(&p.cache(), &key_of(&first, UPSTREAM));
        // A consumer that must be built again: its entry and the index are gone.
        let consumer = first
            .artefacts
            .iter()
            .find(|a| a.id.starts_with("trajectories/open/bot/door/"))
            .map(|a| a.key.unwrap().to_hex())
            .unwrap();
        std::fs::remove_file(entry_path(&p.cache(), &consumer)).unwrap();
        std::fs::remove_file(p.cache().join("index.bin")).unwrap();
        let r = run_in(&p.pipeline(), &p.cache(), 2);
        assert_eq!(r.summary.failed, 0, "{what}: {:#?}", r.artefacts);
        let up = r.by_id(UPSTREAM).unwrap();
        assert_eq!(up.status, Status::Built, "{what}: {up:?}");
        // Without its entry and the index, the upstream is simply not in the cache.
        let why = if what == "a deleted entry" { "not in cache" } else { "damaged" };
        assert!(up.reason.as_deref().unwrap_or("").contains(why), "{what}: {up:?}");
        assert_eq!(tree(&p.output()), clean, "{what}");
        assert!(cache::verify(&p.cache(), false).unwrap().damaged.is_empty(), "{what}");
    }
}

#[test]
fn a_damaged_index_is_rebuilt_and_nothing_is_built_again() {
    for cut in [3usize, 100, 1000] {
        let p = Project::new();
        let n = run_in(&p.pipeline(), &p.cache(), 2).artefacts.len();
        rewrite(&p.cache().join("index.bin"), |b| b.truncate(cut.min(b.len() - 1)));
        let r = run_in(&p.pipeline(), &p.cache(), 2);
        assert_eq!((r.summary.failed, r.summary.built, r.summary.cached), (0, 0, n), "cut at {cut}");
        // The next run reads the rewritten index.
        let r = run_in(&p.pipeline(), &p.cache(), 2);
        assert_eq!(r.summary.cached, n);
    }
}

#[test]
fn status_calls_a_damaged_entry_stale_and_cache_verify_finds_and_repairs_it() {
    let p = Project::new();
    let first = run_in(&p.pipeline(), &p.cache(), 2);
    let key = key_of(&first, UPSTREAM);
    std::fs::remove_file(&blobs(&p.cache(), &key)[0].1).unwrap();
    let spec = automoma::pipeline::Spec::load(&p.pipeline()).unwrap();
    let graph = automoma::plan::expand(&spec).unwrap();
    let lines = exec::status(&graph, &registry(), &Cache::open(&p.cache(), Access::ReadOnly).unwrap());
    let line = lines.iter().find(|l| l.id == UPSTREAM).unwrap();
    assert!(
        matches!(&line.plan, Plan::Stale { reasons } if reasons[0].contains("damaged") && reasons[0].contains("missing")),
        "{:?}",
        line.plan
    );
    // A flipped byte elsewhere: verify names both, repair removes them, the run rebuilds them.
    let other = key_of(&first, EXPORTED);
    rewrite(&blobs(&p.cache(), &other)[0].1, |b| b[0] ^= 1);
    let v = cache::verify(&p.cache(), false).unwrap();
    // The damaged blob, the entry whose blob is missing, the entry whose blob is damaged.
    assert_eq!(v.damaged.len(), 3, "{:?}", v.damaged);
    assert!(v.damaged.iter().any(|d| d.contains("is missing")) && v.damaged.iter().any(|d| d.contains("hash to")));
    let fixed = cache::verify(&p.cache(), true).unwrap();
    assert_eq!(fixed.removed, 3, "the damaged blob and the two entries that refer to a bad blob: {fixed:?}");
    assert!(cache::verify(&p.cache(), false).unwrap().damaged.is_empty());
    let r = run_in(&p.pipeline(), &p.cache(), 2);
    assert_eq!(r.summary.failed, 0);
    assert!(r.by_id(UPSTREAM).unwrap().status == Status::Built && r.by_id(EXPORTED).unwrap().status == Status::Built);
}

#[test]
fn a_blob_that_exists_but_is_damaged_is_replaced_when_its_bytes_are_built_again() {
    let p = Project::new();
    let first = run_in(&p.pipeline(), &p.cache(), 2);
    let key = key_of(&first, UPSTREAM);
    let (_, blob) = blobs(&p.cache(), &key).remove(0);
    rewrite(&blob, |b| b[0] ^= 1);
    // The entry goes too, so the rebuild commits the same bytes onto the damaged blob.
    std::fs::remove_file(entry_path(&p.cache(), &key)).unwrap();
    std::fs::remove_file(p.cache().join("index.bin")).unwrap();
    let r = run_in(&p.pipeline(), &p.cache(), 2);
    assert_eq!(r.summary.failed, 0);
    assert!(cache::verify(&p.cache(), false).unwrap().damaged.is_empty(), "the blob was replaced");
}

// --- Killed runs leave no temp files behind the next run. -------------------------------------

#[test]
#[ignore = "child process entry point"]
fn child_run() {
    let (Ok(pipeline), Ok(cache)) = (std::env::var("CHILD_PIPELINE"), std::env::var("CHILD_CACHE")) else { return };
    run_in(Path::new(&pipeline), Path::new(&cache), 2);
}

#[test]
fn twenty_five_kills_leave_no_temp_files_after_the_next_run() {
    let clean = reference();
    let p = Project::new();
    let mut kills = 0;
    for k in 0..25u64 {
        let mut c = std::process::Command::new(std::env::current_exe().unwrap())
            .args(["--exact", "child_run", "--ignored", "--test-threads=1"])
            .env("CHILD_PIPELINE", p.pipeline())
            .env("CHILD_CACHE", p.cache())
            .env("AUTOMOMA_TEST_SLEEP_MS", "15")
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        // Spread the kills over the run; each run resumes where the last one was killed.
        std::thread::sleep(std::time::Duration::from_millis(20 + (k * 37) % 120));
        if c.try_wait().unwrap().is_none() {
            c.kill().unwrap();
            kills += 1;
        }
        c.wait().unwrap();
        // A killed run's artefacts are rebuilt: start over now and then.
        if k % 5 == 0 {
            let _ = std::fs::remove_dir_all(p.cache());
        }
    }
    assert!(kills >= 20, "only {kills} of 25 runs were killed mid-way");
    let left = std::fs::read_dir(p.cache().join("tmp")).map(|d| d.count()).unwrap_or(0);
    assert!(left > 0, "the kills left no temp folders: the test would prove nothing");
    let r = run_in(&p.pipeline(), &p.cache(), 2);
    assert_eq!(r.summary.failed, 0);
    assert_eq!(std::fs::read_dir(p.cache().join("tmp")).unwrap().count(), 0, "cache/tmp is empty");
    let stray: Vec<String> = tree(&p.output()).into_keys().filter(|n| n.contains("automoma-tmp")).collect();
    assert!(stray.is_empty(), "{stray:?}");
    let mut out = tree(&p.output());
    out.remove(automoma::engine::cache::EXPORT_LISTING);
    let mut want = clean;
    want.remove(automoma::engine::cache::EXPORT_LISTING);
    assert_eq!(out, want);
}
