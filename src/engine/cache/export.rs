//! Exporting artefacts out of the cache: their files copied into a folder (atomically per file,
//! skipping files that already hold the right bytes), and the listing that lets the next export
//! remove what it no longer writes, and nothing else.

use super::{ActionEntry, Cache, CacheError, file_name, io_err, write_then_rename};
use std::fs;
use std::path::Path;

impl Cache {
    /// Copies an artefact's files into `dest` (outside the cache), atomically per file, skipping
    /// files that already hold the right bytes; each blob is checked against its digest first
    /// ([`CacheError::Damaged`] names it). `label` names the artefact. Returns how many files
    /// were written.
    pub(crate) fn materialise(&self, entry: &ActionEntry, dest: &Path, label: &str) -> Result<usize, CacheError> {
        let mut written = 0;
        for o in &entry.outputs {
            let target = dest.join(&o.name);
            if let Ok(meta) = fs::metadata(&target)
                && meta.len() == o.size
                && self.hash_source(&target)? == o.digest
            {
                continue;
            }
            let dir = target.parent().expect("output has a parent");
            fs::create_dir_all(dir).map_err(io_err(dir))?;
            let bytes = self.read_blob(o, label)?;
            let tmp = dir.join(format!(".{}{TMP_TAG}{}", file_name(&target), std::process::id()));
            write_then_rename(&tmp, &target, &bytes, false)?;
            written += 1;
        }
        Ok(written)
    }
}

/// The tag of an export's temp files: `.<name>.automoma-tmp-<pid>` beside `<name>`.
const TMP_TAG: &str = ".automoma-tmp-";

/// Removes, anywhere under the export folder `dest`, the temp files of exports whose process no
/// longer runs (a killed run's half-written files). Best effort.
pub fn remove_stale_exports(dest: &Path) {
    let mut stack = vec![dest.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in fs::read_dir(&d).into_iter().flatten().flatten() {
            let Ok(t) = e.file_type() else { continue };
            let name = e.file_name().to_string_lossy().into_owned();
            if t.is_dir() {
                stack.push(e.path());
            } else if t.is_file()
                && name.starts_with('.')
                && let Some(pid) = crate::base::process::pid_after(&name, TMP_TAG)
                && !crate::base::process::alive(pid)
            {
                let _ = fs::remove_file(e.path());
            }
        }
    }
}

/// The file in an export folder that lists, per exported artefact id, the files the last
/// export wrote.
pub const EXPORT_LISTING: &str = ".automoma-export.json";

/// After `entry` of artefact `id` was materialised into `dest`: removes the files an earlier
/// export of `id` wrote that this one did not (so a shrunk dataset leaves no stale parts
/// behind), then records this export's files. Only files the listing names are ever removed.
pub fn prune_export(dest: &Path, id: &str, entry: &ActionEntry) -> Result<(), CacheError> {
    let listing = dest.join(EXPORT_LISTING);
    let mut all: std::collections::BTreeMap<String, Vec<String>> =
        fs::read(&listing).ok().and_then(|b| serde_json::from_slice(&b).ok()).unwrap_or_default();
    let now: Vec<String> = entry.outputs.iter().map(|o| o.name.clone()).collect();
    let keep: std::collections::BTreeSet<&str> = now.iter().map(String::as_str).collect();
    for old in all.get(id).into_iter().flatten() {
        if keep.contains(old.as_str()) || crate::engine::stage::check_output_name(old).is_err() {
            continue;
        }
        let p = dest.join(old);
        match fs::remove_file(&p) {
            Ok(()) => {
                // Drop folders the removal emptied, up to the export folder.
                let mut d = p.parent();
                while let Some(dir) = d.filter(|d| *d != dest) {
                    if fs::remove_dir(dir).is_err() {
                        break;
                    }
                    d = dir.parent();
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(io_err(&p)(e)),
        }
    }
    all.insert(id.to_string(), now);
    let bytes = serde_json::to_vec_pretty(&all).expect("listing serialises");
    let tmp = dest.join(format!(".{EXPORT_LISTING}{TMP_TAG}{}", std::process::id()));
    write_then_rename(&tmp, &listing, &bytes, false)
}

#[cfg(test)]
mod tests {
    use super::super::Access;
    use super::super::tests::parts;
    use super::*;

    #[test]
    fn exports_drop_only_their_own_stale_files() {
        let dir = tempfile::tempdir().unwrap();
        let c = Cache::open(&dir.path().join("c"), Access::Build).unwrap();
        let out = dir.path().join("out");
        let entry = |files: &[&str], n: u32| {
            let s = c.scratch().unwrap();
            for f in files {
                let p = s.dir.join(f);
                fs::create_dir_all(p.parent().unwrap()).unwrap();
                fs::write(p, f.as_bytes()).unwrap();
            }
            c.commit(&parts(n), s, 0.1).unwrap()
        };
        let big = entry(&["a.txt", "steps/p1.parquet", "steps/p2.parquet"], 1);
        let small = entry(&["a.txt", "steps/p1.parquet"], 2);
        c.materialise(&big, &out, "big").unwrap();
        prune_export(&out, "dataset", &big).unwrap();
        fs::write(out.join("mine.txt"), "a user's file").unwrap();
        c.materialise(&small, &out, "small").unwrap();
        prune_export(&out, "dataset", &small).unwrap();
        assert!(!out.join("steps/p2.parquet").exists(), "the stale part is gone");
        assert!(out.join("steps/p1.parquet").exists() && out.join("a.txt").exists());
        assert!(out.join("mine.txt").exists(), "files no export wrote are left alone");
    }
}
