//! The process environment the GPU drivers expect. Mesa prints a warning into the terminal
//! (through the progress bar) when `XDG_RUNTIME_DIR` is unset, as it is under `sudo`, in
//! containers and in CI; the command line then points it at a private folder of its own.

use std::path::{Path, PathBuf};

/// Sets `XDG_RUNTIME_DIR` to `<temp>/automoma-runtime-<uid>` (created mode 0700, refused when
/// it is a symlink or another user's) where it is unset. Call before any thread starts.
pub(super) fn ensure_runtime_dir() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some() {
        return;
    }
    if let Some(dir) = private_dir(&std::env::temp_dir()) {
        // SAFETY: called first thing in `main`, before any other thread exists.
        unsafe { std::env::set_var("XDG_RUNTIME_DIR", dir) };
    }
}

#[cfg(unix)]
fn private_dir(temp: &Path) -> Option<PathBuf> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
    // The owner of /proc/self is this process's user (Linux; elsewhere Mesa is rare: skip).
    let uid = std::fs::metadata("/proc/self").map(|m| m.uid()).ok()?;
    let dir = temp.join(format!("automoma-runtime-{uid}"));
    let _ = std::fs::DirBuilder::new().mode(0o700).create(&dir);
    let m = std::fs::symlink_metadata(&dir).ok()?;
    let private = m.is_dir() && m.uid() == uid && m.permissions().mode() & 0o077 == 0;
    private.then_some(dir)
}

#[cfg(not(unix))]
fn private_dir(_temp: &Path) -> Option<PathBuf> {
    None
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;

    #[test]
    fn the_runtime_folder_is_private_and_a_foreign_one_is_refused() {
        let t = tempfile::tempdir().unwrap();
        let d = private_dir(t.path()).expect("a private folder");
        use std::os::unix::fs::PermissionsExt;
        assert_eq!(std::fs::metadata(&d).unwrap().permissions().mode() & 0o777, 0o700);
        assert_eq!(private_dir(t.path()), Some(d.clone()), "found again");
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o755)).unwrap();
        assert_eq!(private_dir(t.path()), None, "a folder others can read is not used");
        std::fs::remove_dir(&d).unwrap();
        std::os::unix::fs::symlink(t.path(), &d).unwrap();
        assert_eq!(private_dir(t.path()), None, "a symlink is not followed");
    }
}
