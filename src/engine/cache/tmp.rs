//! Temp files of killed runs. Every name under `tmp/` carries the process id and host of its
//! writer (`run-<pid>-...@<host>`, `w-<pid>-...@<host>`, `init-<pid>@<host>`); a run that opens
//! the cache removes this host's whose writer no longer runs, so `kill -9` leaves nothing behind
//! for long. On a cache shared by many hosts another host's temp files are left to it (its
//! pids mean nothing here) unless they are older than [`FOREIGN_STALE`]: its host died.

use crate::base::process::{alive, host, host_of, pid_after};
use std::fs;
use std::path::Path;
use std::time::Duration;

/// How old another host's temp file must be before any host removes it. Far longer than any
/// stage runs between writes to its scratch folder's files.
pub(super) const FOREIGN_STALE: Duration = Duration::from_secs(7 * 24 * 3600);

/// The tags temp names start with, each followed by the writer's pid.
const TAGS: [&str; 3] = ["run-", "w-", "init-"];

/// Removes every entry of `tmp` whose writer is not running (best effort: what cannot be
/// removed now is tried again next time).
pub(super) fn remove_stale(tmp: &Path) {
    let Ok(rd) = fs::read_dir(tmp) else { return };
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(pid) = TAGS.iter().find(|t| name.starts_with(**t)).and_then(|t| pid_after(&name, t)) else { continue };
        let stale = match host_of(&name) {
            Some(h) if h != host() => {
                e.metadata().and_then(|m| m.modified()).is_ok_and(|t| t.elapsed().is_ok_and(|a| a > FOREIGN_STALE))
            }
            // This host's, or written before names carried a host (so this host's too).
            _ => !alive(pid),
        };
        if !stale {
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
        let here = host();
        // A dead writer of another host: its pid is not ours to judge, so its files stay.
        let foreign = format!("run-{dead}-3-0@ffffffff");
        assert_ne!(here, "ffffffff");
        for name in [format!("run-{dead}-1-0@{here}"), format!("run-{me}-1-0@{here}"), foreign.clone()] {
            fs::create_dir_all(dir.path().join(&name).join("sub")).unwrap();
            fs::write(dir.path().join(&name).join("sub/f"), b"x").unwrap();
        }
        fs::write(dir.path().join(format!("w-{dead}-2-0")), b"x").unwrap();
        fs::write(dir.path().join(format!("init-{dead}@{here}")), b"x").unwrap();
        fs::write(dir.path().join("unrelated"), b"x").unwrap();
        remove_stale(dir.path());
        let mut left: Vec<String> =
            fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        left.sort();
        assert_eq!(left, [format!("run-{me}-1-0@{here}"), foreign.clone(), "unrelated".to_string()]);
        // Once older than a week, a foreign host's temp files go too (that host died).
        let old = std::time::SystemTime::now() - FOREIGN_STALE - Duration::from_secs(60);
        let d = fs::File::open(dir.path().join(&foreign)).unwrap();
        d.set_modified(old).unwrap();
        remove_stale(dir.path());
        assert!(!dir.path().join(&foreign).exists());
    }
}
