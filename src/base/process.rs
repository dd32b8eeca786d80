//! Whether another process still runs: the test by which temp files a killed run left behind
//! (named with its process id) are told from those of a run in progress.

/// Whether process `pid` exists (signal 0 reaches it, or it exists under another user). A pid
/// reused by an unrelated process reads as alive, so its temp files wait for a later run.
pub(crate) fn alive(pid: u32) -> bool {
    if pid == std::process::id() {
        return true;
    }
    let Ok(pid) = libc::pid_t::try_from(pid) else { return false };
    if pid <= 0 {
        return false;
    }
    // SAFETY: kill with signal 0 sends nothing; it only checks that the process exists.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// The process id in a temp name `<anything><tag><pid>[-<rest>]`, e.g. `run-123-...` with tag
/// `run-`, or `.episodes.parquet.automoma-tmp-123` with tag `.automoma-tmp-`.
pub(crate) fn pid_after(name: &str, tag: &str) -> Option<u32> {
    let rest = &name[name.rfind(tag)? + tag.len()..];
    rest.split('-').next()?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_lives_and_a_finished_child_does_not() {
        assert!(alive(std::process::id()));
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        child.wait().unwrap();
        assert!(!alive(pid));
        assert!(!alive(0) && !alive(u32::MAX));
    }

    #[test]
    fn pids_are_read_from_temp_names() {
        assert_eq!(pid_after("run-123-999-4", "run-"), Some(123));
        assert_eq!(pid_after(".episodes.parquet.automoma-tmp-77", ".automoma-tmp-"), Some(77));
        assert_eq!(pid_after(".rel.automoma-tmp-5", ".automoma-tmp-"), Some(5));
        assert_eq!(pid_after("notes.txt", ".automoma-tmp-"), None);
    }
}
