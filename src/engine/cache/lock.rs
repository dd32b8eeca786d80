//! File locks that hold across the hosts of a shared filesystem.
//!
//! On Linux these are open-file-description locks (`fcntl(F_OFD_SETLK[W])`, whole file): they
//! belong to the open file, not the process, so two threads of one run exclude each other as two
//! processes do, and closing another descriptor of the same file releases nothing. They are
//! byte-range locks to the filesystem, which is what NFS (NLM for v3, the protocol's own locks
//! for v4), Lustre (mounted `-o flock`) and GPFS carry to every host; `flock(2)` is local-only on
//! Lustre's `localflock` and on some NFS mounts (`local_lock=flock`). A lock's holder that dies
//! loses it (the kernel closes its files; NFS recovers a dead client's locks when its lease
//! ends). Elsewhere the standard library's locks are used.

use std::fs::File;
use std::io;

/// Blocks until `f` is locked, exclusively or shared. A shared lock needs `f` open for reading,
/// an exclusive one for writing.
pub(super) fn lock(f: &File, exclusive: bool) -> io::Result<()> {
    imp::lock(f, exclusive, true).map(|_| ())
}

/// Locks `f` exclusively if no one holds it; false when someone does.
pub(super) fn try_lock_exclusive(f: &File) -> io::Result<bool> {
    imp::lock(f, true, false)
}

#[cfg(target_os = "linux")]
mod imp {
    use std::fs::File;
    use std::io;
    use std::os::fd::AsRawFd;

    pub(super) fn lock(f: &File, exclusive: bool, wait: bool) -> io::Result<bool> {
        // SAFETY: an all-zero `flock` is a valid value (l_start 0, l_len 0: the whole file; l_pid
        // must be 0 for OFD locks).
        let mut fl: libc::flock = unsafe { std::mem::zeroed() };
        fl.l_type = if exclusive { libc::F_WRLCK } else { libc::F_RDLCK } as _;
        fl.l_whence = libc::SEEK_SET as _;
        let cmd = if wait { libc::F_OFD_SETLKW } else { libc::F_OFD_SETLK };
        loop {
            // SAFETY: `fl` outlives the call and the descriptor is open.
            let r = unsafe { libc::fcntl(f.as_raw_fd(), cmd, &mut fl as *mut libc::flock) };
            if r == 0 {
                return Ok(true);
            }
            let e = io::Error::last_os_error();
            match e.raw_os_error() {
                Some(libc::EINTR) => continue,
                Some(libc::EAGAIN | libc::EACCES) if !wait => return Ok(false),
                _ => return Err(e),
            }
        }
    }
}

#[cfg(not(target_os = "linux"))]
mod imp {
    use std::fs::File;
    use std::io;

    pub(super) fn lock(f: &File, exclusive: bool, wait: bool) -> io::Result<bool> {
        match (exclusive, wait) {
            (true, true) => f.lock().map(|_| true),
            (false, true) => f.lock_shared().map(|_| true),
            (_, false) => match f.try_lock() {
                Ok(()) => Ok(true),
                Err(std::fs::TryLockError::WouldBlock) => Ok(false),
                Err(std::fs::TryLockError::Error(e)) => Err(e),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs::OpenOptions;

    fn open(p: &std::path::Path) -> File {
        OpenOptions::new().create(true).truncate(false).read(true).write(true).open(p).unwrap()
    }

    #[test]
    fn locks_exclude_other_open_files_even_in_one_process() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.lock");
        let (a, b) = (open(&p), open(&p));
        lock(&a, true).unwrap();
        assert!(!try_lock_exclusive(&b).unwrap(), "held through another open file of this process");
        // Closing a third descriptor of the file releases nothing (a POSIX lock would go here).
        drop(open(&p));
        assert!(!try_lock_exclusive(&b).unwrap());
        drop(a);
        assert!(try_lock_exclusive(&b).unwrap(), "free once its holder is closed");
        drop(b);
        let (s1, s2, x) = (open(&p), open(&p), open(&p));
        lock(&s1, false).unwrap();
        lock(&s2, false).unwrap();
        assert!(!try_lock_exclusive(&x).unwrap(), "shared holders keep an exclusive one out");
    }

    #[test]
    fn a_lock_passes_to_a_waiting_thread() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("y.lock");
        let a = open(&p);
        lock(&a, true).unwrap();
        let p2 = p.clone();
        let t = std::thread::spawn(move || {
            let b = open(&p2);
            lock(&b, true).unwrap();
            true
        });
        std::thread::sleep(std::time::Duration::from_millis(50));
        assert!(!t.is_finished(), "waits while the lock is held");
        drop(a);
        assert!(t.join().unwrap());
    }
}
