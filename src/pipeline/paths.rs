//! Where a pipeline's files are: the project root, the shared assets root, and the *label* of a
//! path (project-relative, or `shared/...`), which is what enters keys.

use std::path::{Path, PathBuf};

/// The project root of a pipeline file: the nearest folder at or above the file's folder that
/// holds `automoma.project`, `.git` or `Cargo.toml`; failing that, the nearest that holds a
/// `pipelines/` folder; failing that, the file's folder.
pub(crate) fn project_root_of(file: &Path) -> PathBuf {
    let dir = file.parent().unwrap_or(Path::new("."));
    let find =
        |markers: &[&str]| dir.ancestors().find(|d| markers.iter().any(|m| d.join(m).exists())).map(Path::to_path_buf);
    find(&["automoma.project", ".git", "Cargo.toml"])
        .or_else(|| find(&["pipelines"]))
        .unwrap_or_else(|| dir.to_path_buf())
}

/// The shared assets root: `$AUTOMOMA_SHARED`, else `<project>/../shared`, else `<project>/shared`.
pub(crate) fn shared_root_of(project: &Path) -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("AUTOMOMA_SHARED") {
        return std::fs::canonicalize(p).ok();
    }
    [project.join("../shared"), project.join("shared")].into_iter().find_map(|p| std::fs::canonicalize(p).ok())
}

/// The key label of a canonical path, if it lies under an allowed root.
pub(crate) fn label_of(canon: &Path, project_root: &Path, shared_root: Option<&Path>) -> Option<String> {
    let slash =
        |p: &Path| p.components().map(|c| c.as_os_str().to_string_lossy().into_owned()).collect::<Vec<_>>().join("/");
    if let Ok(rel) = canon.strip_prefix(project_root) {
        return Some(slash(rel));
    }
    if let Some(s) = shared_root
        && let Ok(rel) = canon.strip_prefix(s)
    {
        return Some(format!("shared/{}", slash(rel)));
    }
    None
}

/// Removes `.` and folds `..` without touching the file system.
pub(super) fn normalise(p: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            std::path::Component::CurDir => {}
            std::path::Component::ParentDir => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    out
}
