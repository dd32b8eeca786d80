//! Temp files of killed runs. Every name under `tmp/` carries the process id of its writer
//! (`run-<pid>-...`, `w-<pid>-...`, `init-<pid>`); a run that opens the cache removes those
//! whose writer no longer runs, so `kill -9` leaves nothing behind for long.

use crate::base::process::{alive, pid_after};
use std::fs;
use std::path::Path;

/// The tags temp names start with, each followed by the writer's pid.
const TAGS: [&str; 3] = ["run-", "w-", "init-"];

/// Removes every entry of `tmp` whose writer is not running (best effort: what cannot be
/// removed now is tried again next time).
pub(super) fn remove_stale(tmp: &Path) {
    let Ok(rd) = fs::read_dir(tmp) else { return };
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = TAGS.iter().find(|t| name.starts_with(**t)).and_then(|t| pid_after(&name, t)) else { continue };
        if alive(pid) {
            continue;
        }
        let p = e.path();
        let _ = if e.file_type().is_ok_and(|t| t.is_dir()) { fs::remove_dir_all(&p) } else { fs::remove_file(&p) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_temp_files_of_dead_processes_go() {
        let dir = tempfile::tempdir().unwrap();
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        let me = std::process::id();
        for name in [format!("run-{dead}-1-0"), format!("run-{me}-1-0")] {
            fs::create_dir_all(dir.path().join(&name).join("sub")).unwrap();
            fs::write(dir.path().join(&name).join("sub/f"), b"x").unwrap();
        }
        fs::write(dir.path().join(format!("w-{dead}-2-0")), b"x").unwrap();
        fs::write(dir.path().join("unrelated"), b"x").unwrap();
        remove_stale(dir.path());
        let mut left: Vec<String> =
            fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        left.sort();
        assert_eq!(left, [format!("run-{me}-1-0"), "unrelated".to_string()]);
    }
}
