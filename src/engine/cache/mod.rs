//! The on-disk cache: an action cache (key -> output manifest) over a content-addressed store.
//!
//! Layout under the cache root (`cache/` by default):
//!
//! ```text
//! FORMAT                 "automoma-cache 1"
//! cas/ab/abcdef...       blobs, named by the blake3 of their bytes, write-once, read-only
//! ac/ab/<key>.json       action entries: key parts, output manifest, output digest, seconds
//! ids/<hash(id)>.json    the key parts of the last build of each artefact id (for `explain`)
//! index.bin              key -> output digest for every action entry (an accelerator only)
//! sources.json           source-file digests memoised by (size, mtime, inode)
//! locks/<key>.lock       held while one process builds that key
//! gc.lock                shared by runs, exclusive for `gc`
//! tmp/                   scratch directories and temp files, same filesystem as the rest
//! ```
//!
//! Invariants:
//! - Only this module writes under the cache root.
//! - Every file is written to `tmp/` first and renamed into place; blobs and action entries are
//!   fsynced before the rename. A reader therefore sees a whole file or none, and a run killed at
//!   any instant leaves a valid cache (at worst some garbage in `tmp/`, which `gc` removes).
//! - Blobs and action entries are write-once: two processes that build the same key write the
//!   same bytes, and a per-key lock keeps them from doing the work twice.
//! - `ac/` is the truth; `index.bin` and `sources.json` are rebuildable accelerators, merged under
//!   a lock so concurrent runs never lose each other's entries, checksummed, and rebuilt (from
//!   `ac/` and `ids/`) or dropped when damaged.
//! - Nothing is served unchecked: a blob is re-hashed before a stage or an export reads it, an
//!   entry must name its key and its manifest's digest, and what fails is
//!   [`CacheError::Damaged`], which the executor answers by evicting and rebuilding the entry.
//!   A blob that exists is replaced at commit when it fails its digest.
//! - Temp files of processes that no longer run are removed when a run opens the cache.

use crate::engine::key::{Digest, KeyParts};
use rustc_hash::FxHashMap as HashMap;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs::{self, File, OpenOptions};
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, RwLock};
use std::time::{SystemTime, UNIX_EPOCH};

mod export;
mod gc;
mod index;
mod lock;
mod tmp;
mod verify;

pub use export::{EXPORT_LISTING, prune_export, remove_stale_exports};
pub use gc::{GcSummary, gc};
use index::{encode_index, read_memo};
pub use verify::{VerifyReport, verify};

const FORMAT: &str = "automoma-cache 1\n";
const INDEX_MAGIC: &[u8; 8] = b"AMIDX002";

/// Errors at the cache boundary.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CacheError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error("{path}: corrupt cache file: {message}")]
    Corrupt { path: PathBuf, message: String },
    /// A blob or action entry that is not what the cache stored: the executor evicts and
    /// rebuilds it.
    #[error("{path}: damaged: {message}")]
    Damaged { path: PathBuf, message: String },
    #[error("{path}: not an automoma cache (its FORMAT file says {found:?})")]
    Format { path: PathBuf, found: String },
    #[error("the cache at {path} is in use by a running automoma; gc and cache verify need it to themselves")]
    Busy { path: PathBuf },
}

fn io_err(path: &Path) -> impl FnOnce(io::Error) -> CacheError + '_ {
    move |source| CacheError::Io { path: path.to_path_buf(), source }
}

/// One output file of an artefact.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub(crate) struct OutputFile {
    pub(crate) name: String,
    pub(crate) digest: Digest,
    pub(crate) size: u64,
}

/// What the action cache stores for a key.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ActionEntry {
    pub(crate) key: Digest,
    pub(crate) parts: KeyParts,
    pub(crate) outputs: Vec<OutputFile>,
    /// Digest of the manifest (names and digests): what downstream keys hash.
    pub output_digest: Digest,
    /// Wall time the stage took, seconds.
    pub(crate) seconds: f64,
    /// Unix time of the build, seconds.
    pub(crate) created: u64,
}

/// Digest of an output manifest: names and content digests, in name order.
pub(crate) fn manifest_digest(outputs: &[OutputFile]) -> Digest {
    let mut h = blake3::Hasher::new();
    h.update(b"automoma-manifest-v1");
    h.update(&(outputs.len() as u64).to_le_bytes());
    for o in outputs {
        h.update(&(o.name.len() as u64).to_le_bytes());
        h.update(o.name.as_bytes());
        h.update(&o.digest.0);
    }
    h.finalize().into()
}

/// The last build of an artefact id.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(crate) struct IdRecord {
    pub(crate) id: String,
    pub(crate) key: Digest,
    pub(crate) parts: KeyParts,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
struct Stamp {
    size: u64,
    mtime_ns: i128,
    ino: u64,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
struct MemoEntry {
    stamp: Stamp,
    digest: Digest,
}

/// A scratch directory for one stage run; removed on drop unless committed.
pub struct Scratch {
    pub(crate) dir: PathBuf,
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.dir);
    }
}

/// A held per-key build lock.
pub(crate) struct KeyLock {
    _file: File,
}

/// An open cache.
pub struct Cache {
    root: PathBuf,
    index: RwLock<HashMap<Digest, Digest>>,
    added: Mutex<Vec<(Digest, Digest)>>,
    ids: RwLock<HashMap<Digest, Digest>>,
    ids_added: Mutex<Vec<(Digest, Digest)>>,
    memo: RwLock<HashMap<PathBuf, MemoEntry>>,
    memo_added: Mutex<Vec<(PathBuf, MemoEntry)>>,
    /// Keys evicted this run (removed from `index.bin` at the next flush).
    removed: Mutex<Vec<Digest>>,
    /// Blobs hashed (or written) by this process and found sound.
    verified: RwLock<rustc_hash::FxHashSet<Digest>>,
    tmp_counter: AtomicU64,
    _gc_lock: Option<File>,
}

/// How a cache is opened.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    /// A run: creates the layout and holds the gc lock shared.
    Build,
    /// `status`, `explain`: reads only, takes no lock, creates nothing.
    ReadOnly,
}

impl Cache {
    /// Opens (and for [`Access::Build`] creates) the cache at `root`.
    pub fn open(root: &Path, access: Access) -> Result<Cache, CacheError> {
        // Absolute, so that paths handed to stages (and links to blobs) hold from any folder.
        let root = &std::path::absolute(root).map_err(io_err(root))?;
        let format_path = root.join("FORMAT");
        match fs::read_to_string(&format_path) {
            Ok(s) if s == FORMAT => {}
            Ok(s) => return Err(CacheError::Format { path: root.to_path_buf(), found: s }),
            Err(e) if e.kind() == io::ErrorKind::NotFound => {
                if access == Access::Build {
                    fs::create_dir_all(root.join("tmp")).map_err(io_err(root))?;
                    atomic_write(root, &format_path, FORMAT.as_bytes(), false)?;
                }
            }
            Err(e) => return Err(CacheError::Io { path: format_path, source: e }),
        }
        let gc_lock = if access == Access::Build {
            for d in ["cas", "ac", "ids", "locks", "tmp"] {
                let p = root.join(d);
                fs::create_dir_all(&p).map_err(io_err(&p))?;
            }
            let p = root.join("gc.lock");
            let f =
                OpenOptions::new().create(true).truncate(false).read(true).write(true).open(&p).map_err(io_err(&p))?;
            lock::lock(&f, false).map_err(io_err(&p))?;
            Some(f)
        } else {
            None
        };
        if access == Access::Build {
            tmp::remove_stale(&root.join("tmp"));
        }
        let mut cache = Cache::bare(root);
        cache._gc_lock = gc_lock;
        let (index, ids, rebuilt) = index::read_or_rebuild(root);
        if rebuilt && access == Access::Build {
            // Written back at the next flush.
            *cache.added.get_mut().unwrap() = index.iter().map(|(k, d)| (*k, *d)).collect();
            *cache.ids_added.get_mut().unwrap() = ids.iter().map(|(k, d)| (*k, *d)).collect();
        }
        *cache.index.get_mut().unwrap() = index;
        *cache.ids.get_mut().unwrap() = ids;
        *cache.memo.get_mut().unwrap() = read_memo(&root.join("sources.json"));
        Ok(cache)
    }

    /// A cache handle on `root` with empty accelerators, no lock and nothing created.
    fn bare(root: &Path) -> Cache {
        Cache {
            root: root.to_path_buf(),
            index: RwLock::new(HashMap::default()),
            added: Mutex::new(Vec::new()),
            ids: RwLock::new(HashMap::default()),
            ids_added: Mutex::new(Vec::new()),
            memo: RwLock::new(HashMap::default()),
            memo_added: Mutex::new(Vec::new()),
            removed: Mutex::new(Vec::new()),
            verified: RwLock::new(Default::default()),
            tmp_counter: AtomicU64::new(0),
            _gc_lock: None,
        }
    }

    pub(crate) fn root(&self) -> &Path {
        &self.root
    }

    /// Content digest of a source file, memoised by (size, mtime, inode) so a no-op run does not
    /// rehash large files. A file whose stamp changed is rehashed.
    pub(crate) fn hash_source(&self, path: &Path) -> Result<Digest, CacheError> {
        let meta = fs::metadata(path).map_err(io_err(path))?;
        let stamp = stamp_of(&meta);
        if let Some(m) = self.memo.read().unwrap().get(path)
            && m.stamp == stamp
        {
            return Ok(m.digest);
        }
        let digest = hash_file(path)?;
        let entry = MemoEntry { stamp, digest };
        self.memo.write().unwrap().insert(path.to_path_buf(), entry.clone());
        self.memo_added.lock().unwrap().push((path.to_path_buf(), entry));
        Ok(digest)
    }

    /// The memoised digest of a source file whose (size, mtime, inode) has not changed since it
    /// was hashed; `None` when it must be hashed (again).
    pub(crate) fn memoised_source(&self, path: &Path) -> Result<Option<Digest>, CacheError> {
        let meta = fs::metadata(path).map_err(io_err(path))?;
        let stamp = stamp_of(&meta);
        Ok(self.memo.read().unwrap().get(path).filter(|m| m.stamp == stamp).map(|m| m.digest))
    }

    /// The output digest stored for `key`, if the key was built.
    pub(crate) fn lookup(&self, key: &Digest) -> Option<Digest> {
        if let Some(d) = self.index.read().unwrap().get(key) {
            return Some(*d);
        }
        // Not in the index (built by a run that was killed before it flushed, or by a
        // concurrent run): the action entry itself is the truth.
        let entry = self.entry(key).ok().flatten()?;
        self.index.write().unwrap().insert(*key, entry.output_digest);
        self.added.lock().unwrap().push((*key, entry.output_digest));
        Some(entry.output_digest)
    }

    /// Like [`Cache::lookup`] but consults only the in-memory index (no file system access).
    pub(crate) fn lookup_fast(&self, key: &Digest) -> Option<Digest> {
        self.index.read().unwrap().get(key).copied()
    }

    fn ac_path(&self, key: &Digest) -> PathBuf {
        let h = key.to_hex();
        self.root.join("ac").join(&h[..2]).join(format!("{h}.json"))
    }

    /// Path of the blob with this digest.
    pub(crate) fn blob_path(&self, d: &Digest) -> PathBuf {
        let h = d.to_hex();
        self.root.join("cas").join(&h[..2]).join(h)
    }

    /// The full action entry for `key`.
    pub fn entry(&self, key: &Digest) -> Result<Option<ActionEntry>, CacheError> {
        let p = self.ac_path(key);
        let bytes = match fs::read(&p) {
            Ok(b) => b,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(CacheError::Io { path: p, source: e }),
        };
        let e: ActionEntry = serde_json::from_slice(&bytes)
            .map_err(|e| CacheError::Damaged { path: p.clone(), message: format!("unreadable entry: {e}") })?;
        verify::check_entry(&e, key).map_err(|message| CacheError::Damaged { path: p, message })?;
        Ok(Some(e))
    }

    /// Takes the build lock of `key` (blocks while another process builds it).
    pub(crate) fn lock_key(&self, key: &Digest) -> Result<KeyLock, CacheError> {
        let p = self.root.join("locks").join(format!("{}.lock", key.to_hex()));
        let f = OpenOptions::new().create(true).truncate(false).write(true).open(&p).map_err(io_err(&p))?;
        lock::lock(&f, true).map_err(io_err(&p))?;
        Ok(KeyLock { _file: f })
    }

    fn tmp_name(&self, tag: &str) -> PathBuf {
        let n = self.tmp_counter.fetch_add(1, Ordering::Relaxed);
        let nanos = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0);
        self.root.join("tmp").join(format!("{tag}-{}-{nanos}-{n}@{}", std::process::id(), crate::base::process::host()))
    }

    /// A fresh scratch directory for a stage run.
    pub(crate) fn scratch(&self) -> Result<Scratch, CacheError> {
        let dir = self.tmp_name("run");
        fs::create_dir_all(&dir).map_err(io_err(&dir))?;
        Ok(Scratch { dir })
    }

    /// A read-only view of an artefact's files under their names: a scratch folder of symbolic
    /// links to the blobs (removed when the returned guard drops), so files that refer to each
    /// other by relative path resolve. `label` names the artefact in errors.
    pub fn view(&self, entry: &ActionEntry, label: &str) -> Result<(Scratch, Vec<(String, PathBuf)>), CacheError> {
        let view = self.scratch()?;
        let mut files = Vec::with_capacity(entry.outputs.len());
        for o in &entry.outputs {
            self.check_blob(o, label)?;
            let blob = self.blob_path(&o.digest);
            let link = view.dir.join(&o.name);
            let parent = link.parent().expect("a file in the view has a parent");
            fs::create_dir_all(parent).map_err(io_err(parent))?;
            std::os::unix::fs::symlink(&blob, &link).map_err(io_err(&link))?;
            files.push((o.name.clone(), link));
        }
        Ok((view, files))
    }

    /// Moves everything the stage wrote into the store and records the action entry. The
    /// scratch directory is consumed.
    pub(crate) fn commit(&self, parts: &KeyParts, scratch: Scratch, seconds: f64) -> Result<ActionEntry, CacheError> {
        let key = parts.key();
        let mut files = Vec::new();
        walk_files(&scratch.dir, &scratch.dir, &mut files)?;
        files.sort();
        let mut outputs = Vec::with_capacity(files.len());
        for name in files {
            let p = scratch.dir.join(&name);
            let digest = hash_file(&p)?;
            let size = fs::metadata(&p).map_err(io_err(&p))?.len();
            let blob = self.blob_path(&digest);
            let sound = self.check_blob(&OutputFile { name: name.clone(), digest, size }, "commit").is_ok();
            if !sound {
                let f = File::open(&p).map_err(io_err(&p))?;
                f.sync_all().map_err(io_err(&p))?;
                drop(f);
                let mut perm = fs::metadata(&p).map_err(io_err(&p))?.permissions();
                perm.set_readonly(true);
                fs::set_permissions(&p, perm).map_err(io_err(&p))?;
                let dir = blob.parent().expect("blob has a parent");
                fs::create_dir_all(dir).map_err(io_err(dir))?;
                fs::rename(&p, &blob).map_err(io_err(&blob))?;
                self.verified.write().unwrap().insert(digest);
            }
            outputs.push(OutputFile { name, digest, size });
        }
        let entry = ActionEntry {
            key,
            parts: parts.clone(),
            output_digest: manifest_digest(&outputs),
            outputs,
            seconds,
            created: unix_now(),
        };
        let bytes = serde_json::to_vec_pretty(&entry).expect("entries serialise");
        let p = self.ac_path(&key);
        let dir = p.parent().expect("entry has a parent");
        fs::create_dir_all(dir).map_err(io_err(dir))?;
        self.write_atomic(&p, &bytes, true)?;
        self.index.write().unwrap().insert(key, entry.output_digest);
        self.added.lock().unwrap().push((key, entry.output_digest));
        drop(scratch);
        Ok(entry)
    }

    fn id_path(&self, id: &str) -> PathBuf {
        let h = Digest::of(id.as_bytes()).to_hex();
        self.root.join("ids").join(format!("{}.json", &h[..32]))
    }

    /// The last recorded build of artefact `id`.
    pub(crate) fn last_build(&self, id: &str) -> Option<IdRecord> {
        let bytes = fs::read(self.id_path(id)).ok()?;
        serde_json::from_slice::<IdRecord>(&bytes).ok().filter(|r| r.id == id)
    }

    /// Whether `key` is already recorded as the last build of artefact `id`.
    pub(crate) fn is_recorded(&self, id: &str, key: &Digest) -> bool {
        self.ids.read().unwrap().get(&Digest::of(id.as_bytes())) == Some(key)
    }

    /// Records that artefact `id` now has the key of `parts` (last writer wins). Cheap when
    /// nothing changed: the index remembers each id's last key.
    pub(crate) fn record_build(&self, id: &str, parts: &KeyParts) -> Result<(), CacheError> {
        let key = parts.key();
        if self.is_recorded(id, &key) {
            return Ok(());
        }
        let idh = Digest::of(id.as_bytes());
        let rec = IdRecord { id: id.to_string(), key, parts: parts.clone() };
        let bytes = serde_json::to_vec(&rec).expect("records serialise");
        self.write_atomic(&self.id_path(id), &bytes, false)?;
        self.ids.write().unwrap().insert(idh, key);
        self.ids_added.lock().unwrap().push((idh, key));
        Ok(())
    }

    /// Writes `bytes` to `dest` through a temp file and a rename.
    pub(crate) fn write_atomic(&self, dest: &Path, bytes: &[u8], sync: bool) -> Result<(), CacheError> {
        let tmp = self.tmp_name("w");
        write_then_rename(&tmp, dest, bytes, sync)
    }

    /// Writes the index and source memo accelerators, merged with what other processes wrote.
    pub(crate) fn flush(&self) -> Result<(), CacheError> {
        let added: Vec<_> = std::mem::take(&mut *self.added.lock().unwrap());
        let ids_added: Vec<_> = std::mem::take(&mut *self.ids_added.lock().unwrap());
        let memo_added: Vec<_> = std::mem::take(&mut *self.memo_added.lock().unwrap());
        let removed: Vec<_> = std::mem::take(&mut *self.removed.lock().unwrap());
        if added.is_empty() && ids_added.is_empty() && memo_added.is_empty() && removed.is_empty() {
            return Ok(());
        }
        let lock_path = self.root.join("index.lock");
        let lock =
            OpenOptions::new().create(true).truncate(false).write(true).open(&lock_path).map_err(io_err(&lock_path))?;
        lock::lock(&lock, true).map_err(io_err(&lock_path))?;
        if !added.is_empty() || !ids_added.is_empty() || !removed.is_empty() {
            let p = self.root.join("index.bin");
            let (mut keys, mut ids, _) = index::read_or_rebuild(&self.root);
            for k in &removed {
                keys.remove(k);
            }
            keys.extend(added);
            ids.extend(ids_added);
            self.write_atomic(&p, &encode_index(&keys, &ids), false)?;
        }
        if !memo_added.is_empty() {
            let p = self.root.join("sources.json");
            let mut on_disk = read_memo(&p);
            on_disk.extend(memo_added);
            let sorted: BTreeMap<String, MemoEntry> =
                on_disk.into_iter().map(|(k, v)| (k.to_string_lossy().into_owned(), v)).collect();
            self.write_atomic(&p, &index::encode_memo(&sorted), false)?;
        }
        Ok(())
    }

    /// Every sound action entry in the cache, by key, and the entry files that are unreadable or
    /// inconsistent, with why (for `gc`, `cache verify` and rebuilding the index).
    pub(crate) fn entries_and_damage(&self) -> (Vec<ActionEntry>, Vec<(PathBuf, String)>) {
        let (mut out, mut damaged) = (Vec::new(), Vec::new());
        let ac = self.root.join("ac");
        let files = fs::read_dir(&ac)
            .into_iter()
            .flatten()
            .flatten()
            .flat_map(|d| fs::read_dir(d.path()).into_iter().flatten().flatten());
        for f in files {
            let p = f.path();
            let Some(key) = p.file_stem().and_then(|s| s.to_str()).and_then(Digest::from_hex) else { continue };
            match self.entry(&key) {
                Ok(Some(e)) => out.push(e),
                Ok(None) => {}
                Err(CacheError::Damaged { path, message }) => damaged.push((path, message)),
                Err(e) => damaged.push((p, e.to_string())),
            }
        }
        out.sort_by_key(|e| e.key);
        damaged.sort();
        (out, damaged)
    }
}

fn file_name(p: &Path) -> String {
    p.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
}

fn unix_now() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0)
}

fn stamp_of(meta: &fs::Metadata) -> Stamp {
    use std::os::unix::fs::MetadataExt;
    Stamp {
        size: meta.len(),
        mtime_ns: meta.mtime() as i128 * 1_000_000_000 + meta.mtime_nsec() as i128,
        ino: meta.ino(),
    }
}

/// blake3 of a file's bytes, streamed.
pub(crate) fn hash_file(path: &Path) -> Result<Digest, CacheError> {
    let mut f = File::open(path).map_err(io_err(path))?;
    let mut h = blake3::Hasher::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf).map_err(io_err(path))?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().into())
}

fn walk_files(root: &Path, dir: &Path, out: &mut Vec<String>) -> Result<(), CacheError> {
    for e in fs::read_dir(dir).map_err(io_err(dir))? {
        let e = e.map_err(io_err(dir))?;
        let p = e.path();
        let ft = e.file_type().map_err(io_err(&p))?;
        if ft.is_dir() {
            walk_files(root, &p, out)?;
        } else if ft.is_file() {
            let rel = p.strip_prefix(root).expect("under root");
            let name: Vec<String> = rel.components().map(|c| c.as_os_str().to_string_lossy().into_owned()).collect();
            out.push(name.join("/"));
        } else {
            return Err(CacheError::Corrupt { path: p, message: "stages may write only plain files".into() });
        }
    }
    Ok(())
}

/// Writes `bytes` to `tmp`, then renames it to `dest`; on any failure the temp file is removed
/// and the error names `dest`.
fn write_then_rename(tmp: &Path, dest: &Path, bytes: &[u8], sync: bool) -> Result<(), CacheError> {
    let written = (|| {
        let mut f = File::create(tmp)?;
        f.write_all(bytes)?;
        if sync {
            f.sync_all()?;
        }
        drop(f);
        fs::rename(tmp, dest)
    })();
    if let Err(e) = written {
        let _ = fs::remove_file(tmp);
        return Err(io_err(dest)(e));
    }
    if sync
        && let Some(dir) = dest.parent()
        && let Ok(d) = File::open(dir)
    {
        let _ = d.sync_all();
    }
    Ok(())
}

fn atomic_write(root: &Path, dest: &Path, bytes: &[u8], sync: bool) -> Result<(), CacheError> {
    let tmp = root.join("tmp").join(format!("init-{}@{}", std::process::id(), crate::base::process::host()));
    write_then_rename(&tmp, dest, bytes, sync)
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::engine::key::KeyInput;
    use serde_json::json;

    pub(super) fn parts(n: u32) -> KeyParts {
        KeyParts {
            stage: "t".into(),
            version: n,
            params: json!({}),
            inputs: vec![KeyInput { label: "x".into(), digest: Digest::of(b"x") }],
            backend: None,
        }
    }

    #[test]
    fn commit_then_lookup_survives_reopen_and_dedupes_blobs() {
        let dir = tempfile::tempdir().unwrap();
        let c = Cache::open(dir.path(), Access::Build).unwrap();
        let mut keys = Vec::new();
        for n in 0..2 {
            let s = c.scratch().unwrap();
            fs::create_dir_all(s.dir.join("sub")).unwrap();
            fs::write(s.dir.join("sub/a.txt"), b"same bytes").unwrap();
            fs::write(s.dir.join("b.txt"), format!("{n}")).unwrap();
            let e = c.commit(&parts(n), s, 0.1).unwrap();
            assert_eq!(e.outputs.iter().map(|o| o.name.as_str()).collect::<Vec<_>>(), ["b.txt", "sub/a.txt"]);
            keys.push((e.key, e.output_digest));
        }
        c.flush().unwrap();
        drop(c);
        let c = Cache::open(dir.path(), Access::Build).unwrap();
        for (k, d) in &keys {
            assert_eq!(c.lookup(k), Some(*d));
        }
        assert_eq!(gc::list_blobs(&dir.path().join("cas")).unwrap().len(), 3);
        assert!(c.lookup(&Digest::of(b"never")).is_none());
    }

    #[test]
    fn entries_missing_from_the_index_are_found() {
        let dir = tempfile::tempdir().unwrap();
        let c = Cache::open(dir.path(), Access::Build).unwrap();
        let s = c.scratch().unwrap();
        fs::write(s.dir.join("o"), b"1").unwrap();
        let e = c.commit(&parts(7), s, 0.0).unwrap();
        // No flush: as if the run was killed.
        drop(c);
        let c = Cache::open(dir.path(), Access::Build).unwrap();
        assert_eq!(c.lookup(&e.key), Some(e.output_digest));
    }

    #[test]
    fn source_memo_rehashes_on_change() {
        let dir = tempfile::tempdir().unwrap();
        let c = Cache::open(&dir.path().join("c"), Access::Build).unwrap();
        let f = dir.path().join("src.txt");
        fs::write(&f, b"one").unwrap();
        assert_eq!(c.hash_source(&f).unwrap(), Digest::of(b"one"));
        fs::write(&f, b"two!").unwrap();
        assert_eq!(c.hash_source(&f).unwrap(), Digest::of(b"two!"));
    }
}
