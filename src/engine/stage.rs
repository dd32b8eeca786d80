//! The stage abstraction: what turns input artefacts into an output artefact.
//!
//! A stage kind (`scale_object`, `akr`, ...) is one implementation of [`Stage`] with a name and
//! an explicit version number. One artefact in the graph is one *instance* of a stage: the kind,
//! the canonical parameters and the ordered, declared inputs (see `graph::ArtefactNode`). The
//! executor hands the instance's parameters and inputs to [`Stage::run`] through a [`Job`] and
//! collects what the stage wrote into its [`OutputDir`].
//!
//! Invariants:
//! - A stage's output is a pure function of its key: of the kind, version, parameters, input
//!   bytes and backend fingerprint. A stage reads nothing else (no clock, no environment, no
//!   global random state; seeds arrive as parameters) and writes only into its `OutputDir`.
//! - Bumping a stage's `version` is the only way to say "my code changed what I produce".
//! - Stages never see cache paths as such: inputs are plain files, the output is a scratch
//!   directory that the cache commits atomically afterwards.

use crate::engine::key::Digest;
use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A stage kind's stable name (`scale_object`, `akr`, ...), as used in artefact ids, keys and
/// reports. The engine knows no kinds: each stage declares its own ([`Stage::kind`]), and the
/// registry a build runs with says which exist.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct StageKind(&'static str);

impl StageKind {
    /// A kind named `name`: lower-case letters, digits and `_` (checked when registered).
    pub const fn new(name: &'static str) -> StageKind {
        StageKind(name)
    }

    /// The stage's stable name.
    pub fn name(self) -> &'static str {
        self.0
    }
}

impl fmt::Display for StageKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.0)
    }
}

/// Why a stage could not produce its artefact.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StageError {
    /// An input artefact lacks a file the stage needs.
    #[error("input `{input}` has no file `{file}`")]
    MissingInput { input: String, file: String },
    /// A parameter has the wrong type or value.
    #[error("parameter `{name}`: {message}")]
    Param { name: String, message: String },
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    /// An output name is not a plain relative path.
    #[error("output name `{name}` must be a relative path without `..`")]
    BadOutputName { name: String },
    /// The stage's own domain failed (bad URDF, solver gave up, ...), with its message.
    #[error("{0}")]
    Failed(String),
}

impl StageError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> StageError {
        StageError::Io { path: path.into(), source }
    }
}

/// One input of a job: a source file or a built upstream artefact, with its files on disk.
#[derive(Clone, Debug)]
pub struct InputArtefact {
    /// The role the graph gave this input (`urdf`, `mesh`, `object`, ...).
    pub role: String,
    /// Source label (project-relative path) or upstream artefact id.
    pub label: String,
    /// The upstream stage, `None` for a source file.
    pub stage: Option<StageKind>,
    /// Content digest of the whole input (file digest or output-manifest digest).
    pub digest: Digest,
    /// Files by name (for a source: its file name), each a readable path.
    pub files: Vec<(String, PathBuf)>,
}

impl InputArtefact {
    /// The path of the file `name` of this input.
    pub(crate) fn file(&self, name: &str) -> Result<&Path, StageError> {
        self.files
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, p)| p.as_path())
            .ok_or_else(|| StageError::MissingInput { input: self.label.clone(), file: name.into() })
    }

    /// Whether this input has a file `name`.
    pub(crate) fn has(&self, name: &str) -> bool {
        self.files.iter().any(|(n, _)| n == name)
    }

    /// The bytes of the file `name` of this input.
    pub fn read(&self, name: &str) -> Result<Vec<u8>, StageError> {
        let p = self.file(name)?;
        std::fs::read(p).map_err(|e| StageError::io(p, e))
    }
}

/// What a stage instance gets to run: its identity, canonical parameters and ordered inputs.
pub struct Job<'a> {
    pub id: &'a str,
    pub params: &'a serde_json::Value,
    pub inputs: &'a [InputArtefact],
}

impl Job<'_> {
    /// Inputs with the given role, in declared order.
    pub(crate) fn inputs_with_role<'s>(&'s self, role: &'s str) -> impl Iterator<Item = &'s InputArtefact> + 's {
        self.inputs.iter().filter(move |i| i.role == role)
    }

    /// A required parameter, deserialised.
    pub(crate) fn param<T: serde::de::DeserializeOwned>(&self, name: &str) -> Result<T, StageError> {
        let v =
            self.params.get(name).ok_or_else(|| StageError::Param { name: name.into(), message: "missing".into() })?;
        serde_json::from_value(v.clone()).map_err(|e| StageError::Param { name: name.into(), message: e.to_string() })
    }

    /// As [`Job::param`] for a parameter that may be absent (None); present but malformed is
    /// still an error.
    pub(crate) fn param_opt<T: serde::de::DeserializeOwned>(&self, name: &str) -> Result<Option<T>, StageError> {
        match self.params.get(name) {
            None => Ok(None),
            Some(_) => self.param(name).map(Some),
        }
    }
}

/// A scratch directory a stage writes its output files into; the cache commits it afterwards.
pub struct OutputDir {
    root: PathBuf,
}

impl OutputDir {
    /// Wraps an existing, empty scratch directory. Only the cache and tests create these.
    pub fn new(root: PathBuf) -> OutputDir {
        OutputDir { root }
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Path for output file `name` (a relative path; parent folders are created).
    pub(crate) fn path(&self, name: &str) -> Result<PathBuf, StageError> {
        check_output_name(name)?;
        let p = self.root.join(name);
        if let Some(parent) = p.parent() {
            std::fs::create_dir_all(parent).map_err(|e| StageError::io(parent, e))?;
        }
        Ok(p)
    }

    /// Writes output file `name`.
    pub fn write(&self, name: &str, bytes: &[u8]) -> Result<(), StageError> {
        let p = self.path(name)?;
        std::fs::write(&p, bytes).map_err(|e| StageError::io(&p, e))
    }
}

/// Output names are relative, `/`-separated and never climb out of the output directory.
pub(crate) fn check_output_name(name: &str) -> Result<(), StageError> {
    let bad = name.is_empty()
        || name.starts_with('/')
        || name.contains('\\')
        || name.split('/').any(|c| c.is_empty() || c == "." || c == "..");
    if bad { Err(StageError::BadOutputName { name: name.into() }) } else { Ok(()) }
}

/// The behaviour of one stage kind.
pub trait Stage: Send + Sync {
    fn kind(&self) -> StageKind;
    /// Bump whenever the bytes this stage produces for the same inputs change.
    fn version(&self) -> u32;
    /// Device-bound stages (the GPU planner) run one at a time.
    fn device_bound(&self) -> bool {
        false
    }
    /// A fingerprint of the compute backend, for stages whose bytes depend on it.
    fn backend(&self) -> Option<String> {
        None
    }
    fn run(&self, job: &Job<'_>, out: &OutputDir) -> Result<(), StageError>;
    /// A stage that counts what it did names the section of the run report its counts go in;
    /// it then writes [`TALLY_FILE`], a JSON object of counts that the report adds up over all
    /// of the run's artefacts of the stage (cached ones too).
    fn tally(&self) -> Option<&'static str> {
        None
    }
}

/// See [`Stage::tally`].
pub(crate) const TALLY_FILE: &str = "tally.json";

/// Adds the numbers of `b` into `a`, recursively through objects (other values: `b` wins).
pub(crate) fn add_counts(a: &mut serde_json::Value, b: &serde_json::Value) {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for (k, v) in y {
                add_counts(x.entry(k.clone()).or_insert(Value::Null), v);
            }
        }
        (a @ Value::Null, b) => *a = b.clone(),
        (Value::Number(x), Value::Number(y)) => {
            *x = match (x.as_u64(), y.as_u64()) {
                (Some(p), Some(q)) => (p + q).into(),
                _ => serde_json::Number::from_f64(x.as_f64().unwrap_or(0.0) + y.as_f64().unwrap_or(0.0))
                    .unwrap_or_else(|| 0.into()),
            };
        }
        (a, b) => *a = b.clone(),
    }
}

/// Stage implementations by kind. The engine ships none: `crate::stages::registry` lists the
/// kinds automoma has, and tests fill a registry with their own.
#[derive(Clone, Default)]
pub struct Registry {
    stages: HashMap<StageKind, Arc<dyn Stage>>,
}

impl Registry {
    /// A registry with no stages.
    pub fn empty() -> Registry {
        Registry::default()
    }

    /// Adds (or replaces) the implementation of `stage.kind()`.
    ///
    /// # Panics
    /// If the kind's name is not lower-case letters, digits and `_`: names enter artefact ids
    /// and keys, so a bad one is a programming error, not an input error.
    pub fn insert(&mut self, stage: Arc<dyn Stage>) {
        let name = stage.kind().name();
        assert!(
            !name.is_empty() && name.bytes().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == b'_'),
            "stage kind `{name}`: expected lower-case letters, digits and `_`"
        );
        self.stages.insert(stage.kind(), stage);
    }

    pub fn with(mut self, stage: Arc<dyn Stage>) -> Registry {
        self.insert(stage);
        self
    }

    /// The implementation of `kind`.
    pub fn get(&self, kind: StageKind) -> Option<&Arc<dyn Stage>> {
        self.stages.get(&kind)
    }

    /// The kind registered under `name`.
    pub fn kind(&self, name: &str) -> Option<StageKind> {
        self.stages.keys().copied().find(|k| k.name() == name)
    }

    /// Every registered kind, by name.
    pub fn kinds(&self) -> Vec<StageKind> {
        let mut v: Vec<StageKind> = self.stages.keys().copied().collect();
        v.sort();
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Nothing(StageKind);
    impl Stage for Nothing {
        fn kind(&self) -> StageKind {
            self.0
        }
        fn version(&self) -> u32 {
            1
        }
        fn run(&self, _: &Job<'_>, _: &OutputDir) -> Result<(), StageError> {
            Ok(())
        }
    }

    #[test]
    fn a_registry_knows_the_kinds_it_was_given() {
        let r = Registry::empty()
            .with(Arc::new(Nothing(StageKind::new("b_2"))))
            .with(Arc::new(Nothing(StageKind::new("a"))));
        assert_eq!(r.kinds().iter().map(|k| k.name()).collect::<Vec<_>>(), ["a", "b_2"]);
        assert_eq!(r.kind("b_2"), Some(StageKind::new("b_2")));
        assert_eq!(r.kind("c"), None);
    }

    #[test]
    #[should_panic(expected = "lower-case")]
    fn a_kind_name_that_could_break_ids_is_refused() {
        let _ = Registry::empty().with(Arc::new(Nothing(StageKind::new("A/b"))));
    }

    #[test]
    fn output_names_cannot_escape() {
        for bad in ["", "/etc/passwd", "../x", "a/../../x", "a//b", "./a", "a\\b"] {
            assert!(check_output_name(bad).is_err(), "{bad}");
        }
        for good in ["a.urdf", "meshes/link0.obj", "x/y/z.bin"] {
            assert!(check_output_name(good).is_ok(), "{good}");
        }
    }
}
