//! Releases: a dataset folder with a manifest that pins every byte, and the checks and summary
//! a person runs on one (`automoma release`, `verify`, `inspect`).
//!
//! `manifest.json` lists every other file of the release with its size and blake3 digest (and,
//! for a file exported from the cache, the digest the cache stored it under: the release is
//! refused when they differ, and `verify` checks both), the pipeline file (copied in as `pipeline.toml`), the tool's name and version, and the key of every
//! artefact of the pipeline's graph. Nothing in it depends on time, paths or thread count, so
//! rebuilding the same pipeline and seed from an empty cache gives the same manifest.
//!
//! Invariants: a release folder is written beside its final place and renamed into it, so a
//! killed release leaves no half folder (and the next release removes the staging folders of
//! releases whose process is gone); `verify` reads only the folder.

use crate::outputs::dataset::{Card, read_card};
use crate::outputs::parquet::{DatasetError, read_parquet};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub(crate) const MANIFEST_FILE: &str = "manifest.json";
pub(crate) const MANIFEST_FORMAT: &str = "automoma-release";
pub(crate) const PIPELINE_COPY: &str = "pipeline.toml";

/// Why a release could not be written, read or verified.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReleaseError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: {message}", path.display())]
    Manifest { path: PathBuf, message: String },
    #[error("{}: already exists and is not empty; release into a new folder", path.display())]
    NotEmpty { path: PathBuf },
    #[error(transparent)]
    Dataset(#[from] DatasetError),
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> ReleaseError + '_ {
    move |e| ReleaseError::Io { path: path.into(), source: e }
}

/// One file of a release.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq, Eq)]
pub(crate) struct ManifestFile {
    pub(crate) path: String,
    pub(crate) bytes: u64,
    pub(crate) blake3: String,
    /// The digest of the cache's blob this file was exported from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) cache_blake3: Option<String>,
}

/// `manifest.json`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub(crate) struct Manifest {
    pub(crate) format: String,
    pub(crate) version: u32,
    pub(crate) tool: String,
    pub(crate) pipeline: String,
    pub(crate) seed: u64,
    /// Artefact id to key (hex), for every artefact of the pipeline.
    pub(crate) artefacts: BTreeMap<String, String>,
    pub(crate) files: Vec<ManifestFile>,
}

/// Every file under `dir` (relative, `/`-separated, sorted), except the manifest.
pub fn list_files(dir: &Path) -> Result<Vec<String>, ReleaseError> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).map_err(io(&d))? {
            let p = e.map_err(io(&d))?.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p
                    .strip_prefix(dir)
                    .expect("under dir")
                    .components()
                    .map(|c| c.as_os_str().to_string_lossy())
                    .collect::<Vec<_>>()
                    .join("/");
                if rel != MANIFEST_FILE {
                    out.push(rel);
                }
            }
        }
    }
    out.sort();
    Ok(out)
}

fn digest_file(p: &Path) -> Result<(u64, String), ReleaseError> {
    let mut h = blake3::Hasher::new();
    let f = std::fs::File::open(p).map_err(io(p))?;
    let n = std::io::copy(&mut std::io::BufReader::new(f), &mut h).map_err(io(p))?;
    Ok((n, h.finalize().to_hex().to_string()))
}

/// A folder for the release's files before it is renamed into `out` (which must be absent or
/// empty).
pub(crate) fn staging(out: &Path) -> Result<PathBuf, ReleaseError> {
    if out.exists() && std::fs::read_dir(out).map_err(io(out))?.next().is_some() {
        return Err(ReleaseError::NotEmpty { path: out.into() });
    }
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "release".into());
    if let Some(parent) = out.parent() {
        remove_stale_staging(if parent.as_os_str().is_empty() { Path::new(".") } else { parent });
    }
    let tmp = out.with_file_name(format!(".{name}{STAGING_TAG}{}", std::process::id()));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;
    Ok(tmp)
}

/// The tag of a staging folder: `.<name>.automoma-tmp-<pid>` beside the release `<name>`.
const STAGING_TAG: &str = ".automoma-tmp-";

/// Removes the staging folders in `parent` of releases whose process no longer runs.
fn remove_stale_staging(parent: &Path) {
    for e in std::fs::read_dir(parent).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with('.')
            && e.file_type().is_ok_and(|t| t.is_dir())
            && let Some(pid) = crate::base::process::pid_after(&name, STAGING_TAG)
            && !crate::base::process::alive(pid)
        {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

/// Completes a release staged in `tmp` (the dataset's files already there): copies the
/// pipeline file in, writes the manifest, renames `tmp` to `out`. `from_cache` holds, by path
/// in the release, the digest each exported file has in the cache; a file that differs from
/// it is refused.
pub(crate) fn finish(
    tmp: &Path,
    out: &Path,
    pipeline_file: &Path,
    (pipeline, seed): (&str, u64),
    artefacts: BTreeMap<String, String>,
    from_cache: &BTreeMap<String, String>,
) -> Result<Manifest, ReleaseError> {
    let copy = tmp.join(PIPELINE_COPY);
    let text = std::fs::read(pipeline_file).map_err(io(pipeline_file))?;
    std::fs::write(&copy, text).map_err(io(&copy))?;
    let mut files = Vec::new();
    for rel in list_files(tmp)? {
        let (bytes, blake3) = digest_file(&tmp.join(&rel))?;
        let cache_blake3 = from_cache.get(&rel).cloned();
        if cache_blake3.as_ref().is_some_and(|c| *c != blake3) {
            return Err(ReleaseError::Manifest {
                path: tmp.join(&rel),
                message: format!("blake3 {blake3}, but the cache stored it as {}", cache_blake3.unwrap_or_default()),
            });
        }
        files.push(ManifestFile { path: rel, bytes, blake3, cache_blake3 });
    }
    let m = Manifest {
        format: MANIFEST_FORMAT.into(),
        version: 2,
        tool: format!("automoma {}", env!("CARGO_PKG_VERSION")),
        pipeline: pipeline.into(),
        seed,
        artefacts,
        files,
    };
    let text = serde_json::to_string_pretty(&m).expect("manifest serialises");
    let manifest = tmp.join(MANIFEST_FILE);
    std::fs::write(&manifest, text).map_err(io(&manifest))?;
    if out.exists() {
        std::fs::remove_dir(out).map_err(io(out))?; // empty, checked by `staging`
    }
    std::fs::rename(tmp, out).map_err(io(out))?;
    Ok(m)
}

/// Reads `dir/manifest.json`.
pub(crate) fn read_manifest(dir: &Path) -> Result<Manifest, ReleaseError> {
    let p = dir.join(MANIFEST_FILE);
    let bytes = std::fs::read(&p).map_err(io(&p))?;
    let m: Manifest = serde_json::from_slice(&bytes)
        .map_err(|e| ReleaseError::Manifest { path: p.clone(), message: e.to_string() })?;
    if m.format != MANIFEST_FORMAT {
        return Err(ReleaseError::Manifest {
            path: p,
            message: format!("format: expected `{MANIFEST_FORMAT}`, found `{}`", m.format),
        });
    }
    Ok(m)
}

/// What `verify` found wrong, one line per file.
pub(crate) fn verify(dir: &Path) -> Result<(Manifest, Vec<String>), ReleaseError> {
    let m = read_manifest(dir)?;
    let mut problems = Vec::new();
    let listed: std::collections::BTreeSet<&str> = m.files.iter().map(|f| f.path.as_str()).collect();
    for f in &m.files {
        let p = dir.join(&f.path);
        if !p.is_file() {
            problems.push(format!("{}: missing", f.path));
            continue;
        }
        let (bytes, digest) = digest_file(&p)?;
        if bytes != f.bytes {
            problems.push(format!("{}: {} bytes, the manifest says {}", f.path, bytes, f.bytes));
        } else if digest != f.blake3 {
            problems.push(format!("{}: blake3 {}, the manifest says {}", f.path, digest, f.blake3));
        } else if let Some(c) = f.cache_blake3.as_ref().filter(|c| **c != digest) {
            problems.push(format!("{}: blake3 {digest}, the cache it was released from stored {c}", f.path));
        }
    }
    for rel in list_files(dir)? {
        if !listed.contains(rel.as_str()) {
            problems.push(format!("{rel}: not in the manifest"));
        }
    }
    Ok((m, problems))
}

/// The summary `inspect` prints.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub(crate) pipeline: String,
    pub(crate) episodes: u64,
    pub(crate) steps: u64,
    pub(crate) robots: Vec<String>,
    pub(crate) objects: Vec<String>,
    pub(crate) scenes: Vec<String>,
    pub(crate) validity: serde_json::Value,
    /// Episodes per robot, read from `episodes.parquet`.
    pub(crate) episodes_by_robot: BTreeMap<String, u64>,
    pub(crate) files: usize,
    pub(crate) bytes: u64,
    pub(crate) formats: Vec<String>,
    pub(crate) released: bool,
}

/// Summarises the dataset (or release) in `dir`.
pub(crate) fn inspect(dir: &Path) -> Result<Summary, ReleaseError> {
    let card: Card = read_card(dir)?;
    let mut by_robot = BTreeMap::new();
    for b in read_parquet(&dir.join("episodes.parquet"))? {
        let robots =
            b.column_by_name("robot").and_then(|c| c.as_any().downcast_ref::<arrow_array::StringArray>().cloned());
        let Some(robots) = robots else {
            return Err(DatasetError::Parquet {
                path: dir.join("episodes.parquet"),
                message: "no string column `robot`".into(),
            }
            .into());
        };
        for r in robots.iter().flatten() {
            *by_robot.entry(r.to_string()).or_insert(0u64) += 1;
        }
    }
    let files = list_files(dir)?;
    let mut bytes = 0;
    for f in &files {
        bytes += std::fs::metadata(dir.join(f)).map_err(io(&dir.join(f)))?.len();
    }
    let mut formats = vec!["parquet".to_string()];
    formats.extend(
        ["lerobot", "lerobot_v21", "mcap", "hdf5", "zarr"]
            .iter()
            .filter(|k| card.files.contains_key(**k))
            .map(|k| k.to_string()),
    );
    Ok(Summary {
        pipeline: card.pipeline,
        episodes: card.episodes,
        steps: card.steps,
        robots: card.robots,
        objects: card.objects,
        scenes: card.scenes,
        validity: card.validity,
        episodes_by_robot: by_robot,
        files: files.len(),
        bytes,
        formats,
        released: dir.join(MANIFEST_FILE).is_file(),
    })
}

/// `inspect`'s text for a terminal.
pub(crate) fn summary_text(s: &Summary) -> String {
    use std::fmt::Write as _;
    let mut o = String::new();
    let _ = writeln!(o, "dataset   {}{}", s.pipeline, if s.released { " (release, manifest present)" } else { "" });
    let _ = writeln!(o, "episodes  {}  ({} steps)", s.episodes, s.steps);
    for (r, n) in &s.episodes_by_robot {
        let _ = writeln!(o, "  {r}: {n} episodes");
    }
    let _ = writeln!(o, "robots    {}", s.robots.join(", "));
    let _ = writeln!(o, "objects   {}", s.objects.join(", "));
    let _ = writeln!(o, "scenes    {}", s.scenes.join(", "));
    let v = &s.validity;
    let _ = write!(o, "validity  {} valid of {} attempted pairs", v["valid"], v["attempted"]);
    if let Some(r) = v["rejected"].as_object().filter(|r| !r.is_empty()) {
        let parts: Vec<String> = r.iter().map(|(k, n)| format!("{k} {n}")).collect();
        let _ = write!(o, "; rejected: {}", parts.join(", "));
    }
    o.push('\n');
    let _ = writeln!(o, "formats   {}", s.formats.join(", "));
    let _ = writeln!(o, "on disk   {} files, {:.1} MB", s.files, s.bytes as f64 / 1e6);
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A staged release of two files, finished into `dir/rel`.
    fn release(dir: &Path, from_cache: &BTreeMap<String, String>) -> Result<Manifest, ReleaseError> {
        let out = dir.join("rel");
        let tmp = staging(&out)?;
        std::fs::create_dir_all(tmp.join("steps")).unwrap();
        std::fs::write(tmp.join("episodes.parquet"), b"episodes").unwrap();
        std::fs::write(tmp.join("steps/part-0.parquet"), b"steps").unwrap();
        std::fs::write(dir.join("p.toml"), b"[pipeline]\nname = \"t\"\n").unwrap();
        let artefacts = BTreeMap::from([("dataset".to_string(), "ab".repeat(32))]);
        finish(&tmp, &out, &dir.join("p.toml"), ("t", 3), artefacts, from_cache)
    }

    #[test]
    fn the_manifest_pins_every_file_and_verify_finds_each_change() {
        let d = tempfile::tempdir().unwrap();
        let digest = blake3::hash(b"episodes").to_hex().to_string();
        let m = release(d.path(), &BTreeMap::from([("episodes.parquet".to_string(), digest.clone())])).unwrap();
        let paths: Vec<&str> = m.files.iter().map(|f| f.path.as_str()).collect();
        assert_eq!(paths, ["episodes.parquet", PIPELINE_COPY, "steps/part-0.parquet"]);
        assert_eq!(m.files[0].cache_blake3.as_deref(), Some(digest.as_str()));
        let rel = d.path().join("rel");
        assert!(verify(&rel).unwrap().1.is_empty());
        // Same length, other bytes; another length; a stray file; a missing file.
        std::fs::write(rel.join("episodes.parquet"), b"EPISODES").unwrap();
        std::fs::write(rel.join("steps/part-0.parquet"), b"steps!").unwrap();
        std::fs::write(rel.join("extra.txt"), b"x").unwrap();
        std::fs::remove_file(rel.join(PIPELINE_COPY)).unwrap();
        let problems = verify(&rel).unwrap().1;
        assert_eq!(problems.len(), 4, "{problems:?}");
        assert!(problems[0].starts_with("episodes.parquet: blake3"), "{problems:?}");
        assert!(problems[1].starts_with("pipeline.toml: missing"), "{problems:?}");
        assert!(problems[2].contains("6 bytes, the manifest says 5"), "{problems:?}");
        assert!(problems[3].starts_with("extra.txt: not in the manifest"), "{problems:?}");
    }

    #[test]
    fn a_file_that_differs_from_its_cache_digest_is_refused_and_no_release_appears() {
        let d = tempfile::tempdir().unwrap();
        let wrong = BTreeMap::from([("episodes.parquet".to_string(), "00".repeat(32))]);
        let e = release(d.path(), &wrong).unwrap_err().to_string();
        assert!(e.contains("episodes.parquet") && e.contains("the cache stored it as"), "{e}");
        assert!(!d.path().join("rel").exists());
    }

    #[test]
    fn staging_folders_of_dead_releases_are_removed_and_a_full_folder_refused() {
        let d = tempfile::tempdir().unwrap();
        // pid 0x7fff_fff0 is not running; our own staging folder is kept.
        let dead = d.path().join(format!(".old{STAGING_TAG}{}", 0x7fff_fff0));
        let ours = d.path().join(format!(".mine{STAGING_TAG}{}", std::process::id()));
        std::fs::create_dir_all(&dead).unwrap();
        std::fs::create_dir_all(&ours).unwrap();
        let tmp = staging(&d.path().join("rel")).unwrap();
        assert!(!dead.exists() && ours.exists() && tmp.exists());
        std::fs::create_dir_all(d.path().join("full")).unwrap();
        std::fs::write(d.path().join("full/x"), b"x").unwrap();
        assert!(matches!(staging(&d.path().join("full")), Err(ReleaseError::NotEmpty { .. })));
    }

    #[test]
    fn the_same_inputs_give_the_same_manifest() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        release(a.path(), &BTreeMap::new()).unwrap();
        release(b.path(), &BTreeMap::new()).unwrap();
        let read = |d: &Path| std::fs::read(d.join("rel").join(MANIFEST_FILE)).unwrap();
        assert_eq!(read(a.path()), read(b.path()));
    }
}
