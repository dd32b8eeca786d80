//! The stage kinds automoma ships, one file each: the thin glue between the engine and the
//! domain libraries. A stage file owns its kind's name, its settings table (where it has one),
//! the roles of its inputs, the names of the files it writes and the records in them; it reads
//! its inputs, calls the libraries and writes what they return. Nothing below this folder knows
//! a stage, a job or a file name of another stage's output.
//!
//! [`kinds!`] below is the only list of kinds: adding one is a file here and its line there.

use crate::base::files::Files;
use crate::engine::stage::{InputArtefact, Job, OutputDir, Registry, StageError};

/// Declares each stage module and puts its `stage()` into [`registry`].
macro_rules! kinds {
    ($($kind:ident),* $(,)?) => {
        $(pub mod $kind;)*

        /// Every stage kind automoma ships (the planner on the CPU; the command line swaps in
        /// [`trajectories::on`] for `--backend gpu`).
        pub fn registry() -> Registry {
            let mut r = Registry::empty();
            $(r.insert($kind::stage());)*
            r
        }
    };
}

kinds![generate_object, generate_scene, scale_object, akr, spheres, esdf, ik, trajectories, render, dataset];

/// The first input of role `role`.
pub(crate) fn input<'j>(job: &'j Job<'_>, role: &'j str) -> Result<&'j InputArtefact, StageError> {
    job.inputs_with_role(role)
        .next()
        .ok_or_else(|| StageError::MissingInput { input: job.id.into(), file: format!("an input of role `{role}`") })
}

/// A domain error as the stage's failure.
pub(crate) fn failed(e: impl std::fmt::Display) -> StageError {
    StageError::Failed(e.to_string())
}

/// Writes what a library produced into the stage's output folder.
pub(crate) fn write_files(out: &OutputDir, files: &Files) -> Result<(), StageError> {
    files.iter().try_for_each(|(name, bytes)| out.write(name, bytes))
}

/// A JSON record as pretty-printed bytes (the form every stage's JSON files take).
pub(crate) fn pretty<T: serde::Serialize>(record: &T) -> Result<Vec<u8>, StageError> {
    serde_json::to_string_pretty(record).map(String::into_bytes).map_err(failed)
}

/// A setting's allowed range, inclusive: the pipeline refuses a value outside it (or one that is
/// not finite) before any work, and the README's settings table states it. The ranges keep
/// every stage's work and memory bounded on any input.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Bound {
    /// The key in its table, e.g. `voxel_size_m`.
    pub(crate) key: &'static str,
    pub(crate) value: f64,
    pub(crate) min: f64,
    pub(crate) max: f64,
}

impl Bound {
    pub(crate) fn new(key: &'static str, value: impl Into<f64>, min: f64, max: f64) -> Bound {
        Bound { key, value: value.into(), min, max }
    }

    /// What is wrong with the value, if anything.
    pub(crate) fn check(&self) -> Result<(), String> {
        if self.value.is_finite() && (self.min..=self.max).contains(&self.value) {
            Ok(())
        } else {
            Err(format!("{}: expected {} to {}, found {}", self.key, self.min, self.max, self.value))
        }
    }
}
