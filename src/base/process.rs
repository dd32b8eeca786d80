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

/// This host, as temp names carry it (`@<host>`): eight hex digits of blake3 over the host name,
/// so that a run on one host of a shared filesystem never takes another host's live writer for a
/// dead one of its own (process ids are per host).
pub(crate) fn host() -> &'static str {
    static HOST: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    HOST.get_or_init(|| {
        let mut buf = [0u8; 256];
        // SAFETY: the buffer is writable for its length; gethostname NUL-terminates within it
        // or truncates, and the last byte stays 0.
        let r = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len() - 1) };
        let name = if r == 0 { &buf[..buf.iter().position(|&b| b == 0).unwrap_or(0)] } else { &b"unknown"[..] };
        blake3::hash(name).to_hex()[..8].to_string()
    })
}

/// The host tag of a temp name (what follows its last `@`), if it has one.
pub(crate) fn host_of(name: &str) -> Option<&str> {
    name.rsplit_once('@').map(|(_, h)| h)
}

/// The process id in a temp name `<anything><tag><pid>[-<rest>][@<host>]`, e.g. `run-123-...` with tag
/// `run-`, or `.episodes.parquet.automoma-tmp-123` with tag `.automoma-tmp-`.
pub(crate) fn pid_after(name: &str, tag: &str) -> Option<u32> {
    let rest = &name[name.rfind(tag)? + tag.len()..];
    rest.split(['-', '@']).next()?.parse().ok()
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
    fn temp_names_carry_a_host_tag() {
        assert_eq!(host().len(), 8);
        assert!(host().bytes().all(|b| b.is_ascii_hexdigit()));
        assert_eq!(host(), host(), "one value per process");
        assert_eq!(host_of("run-1-2-3@0badf00d"), Some("0badf00d"));
        assert_eq!(host_of("run-1-2-3"), None);
        assert_eq!(pid_after("run-123-9-4@0badf00d", "run-"), Some(123));
        assert_eq!(pid_after("init-77@0badf00d", "init-"), Some(77));
    }

    #[test]
    fn pids_are_read_from_temp_names() {
        assert_eq!(pid_after("run-123-999-4", "run-"), Some(123));
        assert_eq!(pid_after(".episodes.parquet.automoma-tmp-77", ".automoma-tmp-"), Some(77));
        assert_eq!(pid_after(".rel.automoma-tmp-5", ".automoma-tmp-"), Some(5));
        assert_eq!(pid_after("notes.txt", ".automoma-tmp-"), None);
    }
}
