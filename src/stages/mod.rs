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

/// `v` for a message: plain digits, or an exponent where plain digits would run long (1e308,
/// 1e-300).
pub(crate) fn compact(v: f64) -> String {
    if v != 0.0 && !(1e-6..1e9).contains(&v.abs()) { format!("{v:e}") } else { format!("{v}") }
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
            Err(format!("{}: expected {} to {}, found {}", self.key, self.min, self.max, compact(self.value)))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The README's settings table states every bound: each numeric key's row gives its default
    /// (where it has one) and `min to max` as the code checks them.
    #[test]
    fn the_readme_states_every_bound() {
        let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
        let row = |table: &str, key: &str| -> Vec<String> {
            let head = format!("| {table} | `{key}` |");
            let line = readme.lines().find(|l| l.starts_with(&head)).unwrap_or_else(|| panic!("no README row {head}"));
            line.split('|').map(|c| c.trim().to_string()).filter(|c| !c.is_empty()).collect()
        };
        let mut camera = crate::outputs::render::rig::Camera::new("c", "base", [0.0; 3], [0.0; 3]);
        (camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy) =
            (Some(1), Some(1), Some(1.0), Some(1.0), Some(0.0), Some(0.0));
        let tables = [
            ("`[spheres]`", spheres::SpheresSettings::default().bounds(), true),
            ("`[esdf]`", esdf::EsdfSettings::default().bounds(), true),
            ("`[ik]`", ik::IkSettings::default().bounds(), true),
            ("`[trajopt]`", trajectories::TrajoptSettings::default().bounds(), true),
            ("`[render]`", render::RenderSettings::default().bounds(), true),
            ("`[[render.cameras]]`", render::RenderSettings::camera_bounds(&camera), false),
            ("`[dataset]`", dataset::DatasetSettings::default().bounds(), true),
        ];
        let mut checked = 0;
        for (table, bounds, defaults) in tables {
            for b in bounds {
                let cells = row(table, b.key);
                assert_eq!(cells[3], format!("{} to {}", b.min, b.max), "{table} {}", b.key);
                if defaults {
                    let written: f64 = cells[2].parse().unwrap_or_else(|_| panic!("{table} {}: {}", b.key, cells[2]));
                    assert!((written - b.value).abs() < 1e-12, "{table} {}: README {written}, code {}", b.key, b.value);
                }
                checked += 1;
            }
        }
        assert!(checked >= 35, "{checked}");
    }
}
