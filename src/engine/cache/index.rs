//! The cache's accelerators on disk: `index.bin` (key -> output digest, artefact id -> last
//! key) and `sources.json` (source digests memoised by size, mtime and inode). Both are
//! rebuildable: `ac/` is the truth.

use super::{CacheError, INDEX_MAGIC, MemoEntry};
use crate::engine::key::Digest;
use rustc_hash::FxHashMap as HashMap;
use std::collections::BTreeMap;
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

pub(super) type DigestMap = HashMap<Digest, Digest>;

/// `index.bin`: magic, then two sorted tables of 64-byte rows, each behind its row count: key ->
/// output digest, and blake3(artefact id) -> last key.
pub(super) fn encode_index(keys: &DigestMap, ids: &DigestMap) -> Vec<u8> {
    let mut out = Vec::with_capacity(24 + (keys.len() + ids.len()) * 64);
    out.extend_from_slice(INDEX_MAGIC);
    for map in [keys, ids] {
        let mut v: Vec<(&Digest, &Digest)> = map.iter().collect();
        v.sort();
        out.extend_from_slice(&(v.len() as u64).to_le_bytes());
        for (k, d) in v {
            out.extend_from_slice(&k.0);
            out.extend_from_slice(&d.0);
        }
    }
    out
}

pub(super) fn read_index(p: &Path) -> Result<(DigestMap, DigestMap), CacheError> {
    let bytes = match fs::read(p) {
        Ok(b) => b,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(Default::default()),
        Err(e) => return Err(CacheError::Io { path: p.to_path_buf(), source: e }),
    };
    let corrupt = |m: &str| CacheError::Corrupt { path: p.to_path_buf(), message: m.into() };
    if bytes.len() < 8 || &bytes[..8] != INDEX_MAGIC {
        return Err(corrupt("bad header"));
    }
    let mut at = 8;
    let mut table = || -> Result<DigestMap, CacheError> {
        let n = bytes.get(at..at + 8).ok_or_else(|| corrupt("truncated"))?;
        let n = u64::from_le_bytes(n.try_into().expect("8 bytes")) as usize;
        at += 8;
        let rows = bytes.get(at..at + n * 64).ok_or_else(|| corrupt("truncated table"))?;
        at += n * 64;
        Ok(rows
            .chunks_exact(64)
            .map(|c| (Digest(c[..32].try_into().expect("32")), Digest(c[32..].try_into().expect("32"))))
            .collect())
    };
    let keys = table()?;
    let ids = table()?;
    if at != bytes.len() {
        return Err(corrupt("trailing bytes"));
    }
    Ok((keys, ids))
}

pub(super) fn read_memo(p: &Path) -> HashMap<PathBuf, MemoEntry> {
    // The memo is only an accelerator: an unreadable one is treated as empty.
    fs::read(p)
        .ok()
        .and_then(|b| serde_json::from_slice::<BTreeMap<String, MemoEntry>>(&b).ok())
        .map(|m| m.into_iter().map(|(k, v)| (PathBuf::from(k), v)).collect())
        .unwrap_or_default()
}
