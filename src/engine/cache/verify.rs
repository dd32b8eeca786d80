//! What the cache serves is what it stored: blobs are re-hashed before a stage or an export
//! reads them (once per blob per process; blake3 reads at GB/s), action entries are checked
//! against their key and manifest, and what fails is evicted so the executor rebuilds it.
//! [`verify`] re-hashes the whole store (`automoma cache verify [--repair]`).

use super::{ActionEntry, Cache, CacheError, OutputFile, hash_file, io_err, manifest_digest};
use crate::engine::key::Digest;
use serde::Serialize;
use std::fs;
use std::io;
use std::path::Path;

impl Cache {
    /// Checks that `o`'s blob exists and hashes to its name; `label` names the artefact.
    pub(crate) fn check_blob(&self, o: &OutputFile, label: &str) -> Result<(), CacheError> {
        if self.verified.read().unwrap().contains(&o.digest) {
            return Ok(());
        }
        let p = self.blob_path(&o.digest);
        let damaged = |message: String| CacheError::Damaged { path: p.clone(), message };
        match hash_file(&p) {
            Ok(d) if d == o.digest => {
                self.verified.write().unwrap().insert(o.digest);
                Ok(())
            }
            Ok(d) => Err(damaged(format!("`{label}` file `{}`: its bytes hash to {}", o.name, d.short()))),
            Err(CacheError::Io { source, .. }) if source.kind() == io::ErrorKind::NotFound => {
                Err(damaged(format!("`{label}` file `{}`: the blob is missing", o.name)))
            }
            Err(e) => Err(e),
        }
    }

    /// The bytes of `o`'s blob, checked against its digest.
    pub(crate) fn read_blob(&self, o: &OutputFile, label: &str) -> Result<Vec<u8>, CacheError> {
        let p = self.blob_path(&o.digest);
        let bytes = match fs::read(&p) {
            Ok(b) => b,
            Err(e) if e.kind() == io::ErrorKind::NotFound => {
                return Err(CacheError::Damaged {
                    message: format!("`{label}` file `{}`: the blob is missing", o.name),
                    path: p,
                });
            }
            Err(e) => return Err(io_err(&p)(e)),
        };
        let d = Digest::of(&bytes);
        if d != o.digest {
            return Err(CacheError::Damaged {
                message: format!("`{label}` file `{}`: its bytes hash to {}", o.name, d.short()),
                path: p,
            });
        }
        self.verified.write().unwrap().insert(o.digest);
        Ok(bytes)
    }

    /// A check without hashing, for `status`: the entry of `key` is readable, has output digest
    /// `digest`, and every blob exists with its recorded size.
    pub(crate) fn looks_sound(&self, key: &Digest, digest: Digest) -> Result<(), String> {
        let e = match self.entry(key) {
            Ok(Some(e)) => e,
            Ok(None) => return Err("its action entry is missing".into()),
            Err(e) => return Err(e.to_string()),
        };
        if e.output_digest != digest {
            return Err("the index and its action entry disagree".into());
        }
        for o in &e.outputs {
            match fs::metadata(self.blob_path(&o.digest)) {
                Ok(m) if m.len() == o.size => {}
                Ok(m) => return Err(format!("the blob of `{}` has {} bytes, not {}", o.name, m.len(), o.size)),
                Err(_) => return Err(format!("the blob of `{}` is missing", o.name)),
            }
        }
        Ok(())
    }

    /// Removes the action entry of `key` and those of its blobs that fail their digest (sound
    /// blobs may be shared with other entries and stay), so the next build of `key` starts clean.
    pub(crate) fn evict(&self, key: &Digest) -> Result<(), CacheError> {
        let ac = self.ac_path(key);
        let outputs = fs::read(&ac)
            .ok()
            .and_then(|b| serde_json::from_slice::<ActionEntry>(&b).ok())
            .map(|e| e.outputs)
            .unwrap_or_default();
        for o in &outputs {
            if let Err(CacheError::Damaged { path, .. }) = self.check_blob(o, "evicted") {
                remove_if_present(&path)?;
            }
        }
        remove_if_present(&ac)?;
        self.index.write().unwrap().remove(key);
        self.removed.lock().unwrap().push(*key);
        Ok(())
    }
}

fn remove_if_present(p: &Path) -> Result<(), CacheError> {
    match fs::remove_file(p) {
        Err(e) if e.kind() != io::ErrorKind::NotFound => Err(io_err(p)(e)),
        _ => Ok(()),
    }
}

/// Checks an action entry read for `key`: it names that key, and its output digest is its
/// manifest's.
pub(super) fn check_entry(e: &ActionEntry, key: &Digest) -> Result<(), String> {
    if e.key != *key {
        return Err(format!("it names key {}", e.key.short()));
    }
    if manifest_digest(&e.outputs) != e.output_digest {
        return Err("its output digest is not its manifest's".into());
    }
    Ok(())
}

/// What [`verify`] found.
#[derive(Clone, Debug, Default, Serialize)]
pub struct VerifyReport {
    pub entries: usize,
    pub blobs: usize,
    pub bytes: u64,
    /// One line per damaged file: its path and what is wrong.
    pub damaged: Vec<String>,
    /// Entries and blobs removed (with `repair`).
    pub removed: usize,
}

/// Re-hashes every blob and reads every action entry of the cache at `root`. With `repair`,
/// removes damaged blobs and every entry that is unreadable or refers to a missing or damaged
/// blob (a later run rebuilds them), and rewrites the index. Needs the cache to itself.
pub fn verify(root: &Path, repair: bool) -> Result<VerifyReport, CacheError> {
    let _lock = super::gc::exclusive(root)?;
    let cache = Cache::open(root, super::Access::ReadOnly)?;
    let mut rep = VerifyReport::default();
    let blobs = super::gc::list_blobs(&root.join("cas"))?;
    let mut bad_blobs = std::collections::HashSet::new();
    let mut sorted: Vec<_> = blobs.into_iter().collect();
    sorted.sort();
    for (d, size) in sorted {
        rep.blobs += 1;
        rep.bytes += size;
        let p = cache.blob_path(&d);
        let h = hash_file(&p)?;
        if h != d {
            rep.damaged.push(format!("{}: its bytes hash to {}", p.display(), h.short()));
            bad_blobs.insert(d);
            if repair {
                remove_if_present(&p)?;
                rep.removed += 1;
            }
        }
    }
    let (entries, unreadable) = cache.entries_and_damage();
    for (p, why) in unreadable {
        rep.damaged.push(format!("{}: {why}", p.display()));
        if repair {
            remove_if_present(&p)?;
            rep.removed += 1;
        }
    }
    for e in entries {
        rep.entries += 1;
        let missing = e.outputs.iter().find(|o| bad_blobs.contains(&o.digest) || !cache.blob_path(&o.digest).is_file());
        if let Some(o) = missing {
            let what = if bad_blobs.contains(&o.digest) { "is damaged" } else { "is missing" };
            rep.damaged.push(format!("{}: the blob of `{}` {what}", cache.ac_path(&e.key).display(), o.name));
            if repair {
                remove_if_present(&cache.ac_path(&e.key))?;
                rep.removed += 1;
            }
        }
    }
    if repair {
        super::index::rebuild(root, &cache)?;
    }
    Ok(rep)
}
