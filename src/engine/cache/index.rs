//! The cache's accelerators on disk: `index.bin` (key -> output digest, artefact id -> last
//! key) and `sources.json` (source digests memoised by size, mtime and inode). Both end in (or
//! begin with) the blake3 of the rest; a damaged index is rebuilt from `ac/` and `ids/`, a
//! damaged memo is dropped (sources are hashed again). `ac/` is the truth.

use super::{Cache, CacheError, INDEX_MAGIC, IdRecord, MemoEntry};
use crate::engine::key::Digest;
use rustc_hash::FxHashMap as HashMap;
use std::collections::BTreeMap;
use std::fs;
use std::io;
use std::path::{Path, PathBuf};

pub(super) type DigestMap = HashMap<Digest, Digest>;

/// `index.bin`: magic, two sorted tables of 64-byte rows, each behind its row count (key ->
/// output digest, and blake3(artefact id) -> last key), then the blake3 of all that.
pub(super) fn encode_index(keys: &DigestMap, ids: &DigestMap) -> Vec<u8> {
    let mut out = Vec::with_capacity(56 + (keys.len() + ids.len()) * 64);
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
    let sum = blake3::hash(&out);
    out.extend_from_slice(sum.as_bytes());
    out
}

/// The index at `p`: empty when absent, an error when damaged.
pub(super) fn read_index(p: &Path) -> Result<(DigestMap, DigestMap), CacheError> {
    let bytes = match fs::read(p) {
        Ok(b) => b,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(Default::default()),
        Err(e) => return Err(CacheError::Io { path: p.to_path_buf(), source: e }),
    };
    let corrupt = |m: &str| CacheError::Corrupt { path: p.to_path_buf(), message: m.into() };
    if bytes.len() < 8 + 32 || &bytes[..8] != INDEX_MAGIC {
        return Err(corrupt("bad header"));
    }
    let (body, sum) = bytes.split_at(bytes.len() - 32);
    if blake3::hash(body).as_bytes() != sum {
        return Err(corrupt("checksum mismatch"));
    }
    let mut at = 8;
    let mut table = || -> Result<DigestMap, CacheError> {
        let n = body.get(at..at + 8).ok_or_else(|| corrupt("truncated"))?;
        let n = u64::from_le_bytes(n.try_into().expect("8 bytes"));
        let len = usize::try_from(n).ok().and_then(|n| n.checked_mul(64)).ok_or_else(|| corrupt("bad row count"))?;
        at += 8;
        let rows = body.get(at..at + len).ok_or_else(|| corrupt("truncated table"))?;
        at += len;
        Ok(rows
            .chunks_exact(64)
            .map(|c| (Digest(c[..32].try_into().expect("32")), Digest(c[32..].try_into().expect("32"))))
            .collect())
    };
    let keys = table()?;
    let ids = table()?;
    if at != body.len() {
        return Err(corrupt("trailing bytes"));
    }
    Ok((keys, ids))
}

/// The index under `root`, rebuilt from the entries and id records when it is damaged (then
/// the flag is set).
pub(super) fn read_or_rebuild(root: &Path) -> (DigestMap, DigestMap, bool) {
    match read_index(&root.join("index.bin")) {
        Ok((keys, ids)) => (keys, ids, false),
        Err(_) => {
            let (keys, ids) = scan(root);
            (keys, ids, true)
        }
    }
}

/// The index as `ac/` and `ids/` say.
fn scan(root: &Path) -> (DigestMap, DigestMap) {
    let cache = Cache::bare(root);
    let keys = cache.entries_and_damage().0.into_iter().map(|e| (e.key, e.output_digest)).collect();
    let ids = fs::read_dir(root.join("ids"))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|f| serde_json::from_slice::<IdRecord>(&fs::read(f.path()).ok()?).ok())
        .map(|r| (Digest::of(r.id.as_bytes()), r.key))
        .collect();
    (keys, ids)
}

/// Rewrites `index.bin` from `ac/` and `ids/`.
pub(super) fn rebuild(root: &Path, cache: &Cache) -> Result<(), CacheError> {
    let (keys, ids) = scan(root);
    cache.write_atomic(&root.join("index.bin"), &encode_index(&keys, &ids), false)
}

/// `sources.json`: the blake3 of the JSON (hex) on the first line, the JSON after it.
pub(super) fn encode_memo(memo: &BTreeMap<String, MemoEntry>) -> Vec<u8> {
    let body = serde_json::to_vec(memo).expect("memo serialises");
    let mut out = blake3::hash(&body).to_hex().as_bytes().to_vec();
    out.push(b'\n');
    out.extend(body);
    out
}

/// The memo at `p`; empty when absent or damaged (it is only an accelerator).
pub(super) fn read_memo(p: &Path) -> HashMap<PathBuf, MemoEntry> {
    let Ok(bytes) = fs::read(p) else { return Default::default() };
    let Some(nl) = bytes.iter().position(|b| *b == b'\n') else { return Default::default() };
    let (sum, body) = (&bytes[..nl], &bytes[nl + 1..]);
    if blake3::hash(body).to_hex().as_bytes() != sum {
        return Default::default();
    }
    serde_json::from_slice::<BTreeMap<String, MemoEntry>>(body)
        .map(|m| m.into_iter().map(|(k, v)| (PathBuf::from(k), v)).collect())
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::super::tests::parts;
    use super::super::{Access, Cache};
    use super::*;

    #[test]
    fn a_damaged_index_or_memo_is_rebuilt_not_fatal() {
        let dir = tempfile::tempdir().unwrap();
        let c = Cache::open(dir.path(), Access::Build).unwrap();
        let s = c.scratch().unwrap();
        fs::write(s.dir.join("o"), b"1").unwrap();
        let e = c.commit(&parts(1), s, 0.0).unwrap();
        c.record_build("some/id", &parts(1)).unwrap();
        let src = dir.path().join("src.txt");
        fs::write(&src, b"source").unwrap();
        c.hash_source(&src).unwrap();
        c.flush().unwrap();
        drop(c);
        for damage in [|b: &mut Vec<u8>| b.truncate(b.len() / 2), |b: &mut Vec<u8>| b[20] ^= 1] {
            for name in ["index.bin", "sources.json"] {
                let p = dir.path().join(name);
                let mut b = fs::read(&p).unwrap();
                damage(&mut b);
                fs::write(&p, &b).unwrap();
            }
            assert!(read_index(&dir.path().join("index.bin")).is_err());
            assert!(read_memo(&dir.path().join("sources.json")).is_empty());
            let c = Cache::open(dir.path(), Access::Build).unwrap();
            assert_eq!(c.lookup_fast(&e.key), Some(e.output_digest), "rebuilt from ac/");
            assert!(c.is_recorded("some/id", &parts(1).key()), "rebuilt from ids/");
            assert!(c.memoised_source(&src).unwrap().is_none(), "the memo starts over");
            c.hash_source(&src).unwrap();
            c.flush().unwrap();
            drop(c);
            assert!(read_index(&dir.path().join("index.bin")).is_ok());
            assert_eq!(read_memo(&dir.path().join("sources.json")).len(), 1);
        }
    }
}
