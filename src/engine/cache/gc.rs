//! `automoma gc`: action entries no listed pipeline reaches removed oldest first down to a size,
//! then every blob no remaining entry references, and the temp files.

use super::{Access, ActionEntry, Cache, CacheError, encode_index, io_err};
use crate::engine::key::Digest;
use rustc_hash::FxHashMap as HashMap;
use serde::Serialize;
use std::fs::{self, OpenOptions};
use std::path::Path;

/// What `gc` removed.
#[derive(Clone, Debug, Default, Serialize)]
pub struct GcSummary {
    pub entries_removed: usize,
    pub(crate) blobs_removed: usize,
    pub(crate) bytes_removed: u64,
    pub(crate) bytes_kept: u64,
}

/// Removes action entries that are not in `keep` (all of them may go when `keep` is `None`),
/// oldest first, until the blob store is at most `max_size` bytes (no limit: all candidates go),
/// then every blob no remaining entry references, and all temp files. Needs the cache to itself.
pub fn gc(
    root: &Path,
    keep: Option<&std::collections::HashSet<Digest>>,
    max_size: Option<u64>,
) -> Result<GcSummary, CacheError> {
    let lock = exclusive(root)?;
    let cache = Cache::open(root, Access::ReadOnly)?;
    let (entries, damaged) = cache.entries_and_damage();
    // Entries that cannot be read serve nothing: they go first.
    for (p, _) in &damaged {
        let _ = fs::remove_file(p);
    }
    let blob_sizes = list_blobs(&root.join("cas"))?;
    let total: u64 = blob_sizes.values().sum();
    let mut candidates: Vec<&ActionEntry> =
        entries.iter().filter(|e| keep.is_none_or(|k| !k.contains(&e.key))).collect();
    candidates.sort_by_key(|e| (e.created, e.key));
    let mut removed_keys = std::collections::HashSet::new();
    // Size each blob by how many entries still reference it, so eviction stops as soon as the
    // store fits.
    let mut refs: HashMap<Digest, usize> = HashMap::default();
    for e in &entries {
        for o in &e.outputs {
            *refs.entry(o.digest).or_default() += 1;
        }
    }
    let mut size = total;
    for e in candidates {
        if let Some(limit) = max_size
            && size <= limit
        {
            break;
        }
        removed_keys.insert(e.key);
        for o in &e.outputs {
            let r = refs.get_mut(&o.digest).expect("counted");
            *r -= 1;
            if *r == 0 {
                size = size.saturating_sub(blob_sizes.get(&o.digest).copied().unwrap_or(0));
            }
        }
    }
    let mut summary = GcSummary { entries_removed: damaged.len(), ..GcSummary::default() };
    for key in &removed_keys {
        let p = cache.ac_path(key);
        fs::remove_file(&p).map_err(io_err(&p))?;
        let l = root.join("locks").join(format!("{}.lock", key.to_hex()));
        let _ = fs::remove_file(l);
        summary.entries_removed += 1;
    }
    for (d, sz) in &blob_sizes {
        if refs.get(d).copied().unwrap_or(0) == 0 {
            let p = cache.blob_path(d);
            fs::remove_file(&p).map_err(io_err(&p))?;
            summary.blobs_removed += 1;
            summary.bytes_removed += sz;
        } else {
            summary.bytes_kept += sz;
        }
    }
    // Id records of removed keys point at nothing any more; keep them (explain still reads them)
    // but rebuild the index from what remains, and empty tmp/.
    let remaining: HashMap<Digest, Digest> =
        entries.iter().filter(|e| !removed_keys.contains(&e.key)).map(|e| (e.key, e.output_digest)).collect();
    let (_, ids, _) = super::index::read_or_rebuild(root);
    cache.write_atomic(&root.join("index.bin"), &encode_index(&remaining, &ids), false)?;
    if let Ok(rd) = fs::read_dir(root.join("tmp")) {
        for t in rd.flatten() {
            let p = t.path();
            let _ = if p.is_dir() { fs::remove_dir_all(&p) } else { fs::remove_file(&p) };
        }
    }
    drop(lock);
    Ok(summary)
}

/// The gc lock held exclusively: no run uses the cache until it drops.
pub(super) fn exclusive(root: &Path) -> Result<fs::File, CacheError> {
    let lock_path = root.join("gc.lock");
    let lock = OpenOptions::new()
        .create(true)
        .truncate(false)
        .read(true)
        .write(true)
        .open(&lock_path)
        .map_err(io_err(&lock_path))?;
    if !super::lock::try_lock_exclusive(&lock).map_err(io_err(&lock_path))? {
        return Err(CacheError::Busy { path: root.to_path_buf() });
    }
    Ok(lock)
}

pub(super) fn list_blobs(cas: &Path) -> Result<HashMap<Digest, u64>, CacheError> {
    let mut out = HashMap::default();
    let Ok(rd) = fs::read_dir(cas) else { return Ok(out) };
    for d in rd {
        let d = d.map_err(io_err(cas))?;
        for f in fs::read_dir(d.path()).map_err(io_err(&d.path()))? {
            let f = f.map_err(io_err(&d.path()))?;
            if let Some(digest) = f.file_name().to_str().and_then(Digest::from_hex) {
                let len = f.metadata().map_err(io_err(&f.path()))?.len();
                out.insert(digest, len);
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::super::tests::parts;
    use super::*;

    #[test]
    fn gc_keeps_what_is_listed_and_refuses_while_in_use() {
        let dir = tempfile::tempdir().unwrap();
        let c = Cache::open(dir.path(), Access::Build).unwrap();
        let mut ks = Vec::new();
        for n in 0..3 {
            let s = c.scratch().unwrap();
            fs::write(s.dir.join("o"), format!("blob {n}")).unwrap();
            ks.push(c.commit(&parts(n), s, 0.0).unwrap().key);
        }
        c.flush().unwrap();
        assert!(matches!(gc(dir.path(), None, None), Err(CacheError::Busy { .. })));
        drop(c);
        let keep: std::collections::HashSet<Digest> = [ks[1]].into_iter().collect();
        let s = gc(dir.path(), Some(&keep), None).unwrap();
        assert_eq!((s.entries_removed, s.blobs_removed), (2, 2));
        let c = Cache::open(dir.path(), Access::ReadOnly).unwrap();
        assert!(c.lookup(&ks[0]).is_none());
        assert!(c.lookup(&ks[1]).is_some());
    }
}
