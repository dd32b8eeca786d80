//! Progress display for runs: an indicatif bar on a terminal, plain lines otherwise.
//!
//! The bar shows done / total, how many artefacts are running and the latest one started. When
//! stderr is not a terminal (CI logs, pipes) the bar hides itself and each built or failed
//! artefact gets one readable line instead. `quiet` turns both off.

use crate::engine::exec::{ArtefactReport, Observer, Status};
use crate::engine::stage::StageKind;
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::HashSet;
use std::io::IsTerminal;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

pub(crate) struct Progress {
    bar: ProgressBar,
    lines: bool,
    running: Mutex<HashSet<String>>,
    done: AtomicUsize,
    total: AtomicUsize,
}

impl Progress {
    pub(crate) fn new(quiet: bool) -> Progress {
        let tty = std::io::stderr().is_terminal();
        let bar = if quiet || !tty { ProgressBar::hidden() } else { ProgressBar::new(0) };
        bar.set_style(
            ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} {msg}")
                .expect("a valid template")
                .progress_chars("=> "),
        );
        Progress {
            bar,
            lines: !quiet && !tty,
            running: Mutex::new(HashSet::new()),
            done: AtomicUsize::new(0),
            total: AtomicUsize::new(0),
        }
    }

    /// Clears the bar.
    pub(crate) fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

impl Observer for Progress {
    fn begin(&self, artefacts: usize) {
        self.total.store(artefacts, Ordering::Relaxed);
        self.bar.set_length(artefacts as u64);
    }

    fn started(&self, id: &str, stage: StageKind) {
        let mut running = self.running.lock().unwrap_or_else(|p| p.into_inner());
        running.insert(id.to_string());
        self.bar.set_message(format!("{} running, latest {stage}: {id}", running.len()));
    }

    fn finished(&self, report: &ArtefactReport) {
        let done = self.done.fetch_add(1, Ordering::Relaxed) + 1;
        self.running.lock().unwrap_or_else(|p| p.into_inner()).remove(&report.id);
        self.bar.inc(1);
        if self.lines && matches!(report.status, Status::Built | Status::Failed) {
            let total = self.total.load(Ordering::Relaxed);
            let what = match report.status {
                Status::Built => format!("built ({:.2} s)", report.seconds),
                _ => format!("FAILED: {}", report.error.as_deref().unwrap_or("")),
            };
            eprintln!("[{done}/{total}] {} {}", report.id, what);
        }
    }
}
