//! The source files an artefact reads: a source with every file it references, transitively
//! (URDF `filename=` attributes, OBJ material libraries, file-like strings of TOML and JSON), so
//! editing a mesh rebuilds what uses it; and the licence and provenance notes that ship with
//! a source (those of the nearest folder at or above it that has any).

use super::{Expander, PlanError};
use crate::engine::graph::InputRef;
use crate::pipeline::{Object, ObjectSource, SourcePath, label_of};
use crate::stages;
use serde_json::Value;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

impl Expander<'_> {
    pub(super) fn source(&mut self, sp: &SourcePath, role: &'static str) -> (&'static str, InputRef) {
        (role, self.b.source(&sp.label, &sp.path))
    }

    /// A source file plus every file it references, transitively, as graph inputs.
    pub(super) fn source_set(
        &mut self,
        root: &SourcePath,
        role: &'static str,
    ) -> Result<Vec<(&'static str, InputRef)>, PlanError> {
        if let Some(v) = self.scanned.get(&root.path) {
            let mut v = v.clone();
            v[0].0 = role;
            return Ok(v);
        }
        let mut seen = BTreeSet::new();
        let mut out = vec![self.source(root, role)];
        seen.insert(root.path.clone());
        let mut stack = vec![root.path.clone()];
        while let Some(p) = stack.pop() {
            for r in references(&p)? {
                let Ok(canon) = std::fs::canonicalize(&r) else { continue };
                if !canon.is_file() || !seen.insert(canon.clone()) {
                    continue;
                }
                let label =
                    label_of(&canon, &self.spec.project_root, self.spec.shared_root.as_deref()).ok_or_else(|| {
                        PlanError::Source {
                            file: p.clone(),
                            message: format!(
                                "references `{}`, which is outside the project and the shared assets folder",
                                canon.display()
                            ),
                        }
                    })?;
                let role = match canon.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
                    Some("urdf") => "urdf",
                    Some("toml" | "json") => "description",
                    _ => "mesh",
                };
                out.push((role, self.b.source(&label, &canon)));
                stack.push(canon);
            }
        }
        // Keep the root first and the rest in label order, so keys do not depend on scan order.
        let b = &self.b;
        out[1..].sort_by(|x, y| b.label(&x.1).cmp(b.label(&y.1)));
        self.scanned.insert(root.path.clone(), out.clone());
        Ok(out)
    }

    /// The root of an object's `from` chain.
    pub(super) fn base_object<'s>(&'s self, name: &'s str) -> Option<(&'s str, &'s Object)> {
        let (mut n, mut o) = (name, self.spec.objects.get(name)?);
        for _ in 0..self.spec.objects.len() {
            match &o.source {
                ObjectSource::From(base) => {
                    n = base;
                    o = self.spec.objects.get(base)?;
                }
                _ => return Some((n, o)),
            }
        }
        None
    }

    /// The source file an object (or the object it is derived `from`) was read from: its URDF
    /// or its mesh.
    pub(super) fn object_urdf(&self, name: &str) -> Option<PathBuf> {
        match &self.base_object(name)?.1.source {
            ObjectSource::Urdf(u) | ObjectSource::Mesh(u) => Some(u.path.clone()),
            _ => None,
        }
    }

    /// The `generate_object` artefact an object comes from, if it is generated.
    pub(super) fn generated_object(&self, name: &str) -> Option<String> {
        let (n, o) = self.base_object(name)?;
        matches!(o.source, ObjectSource::Generated { .. } | ObjectSource::Mesh(_))
            .then(|| format!("{}/{n}", stages::generate_object::KIND.name()))
    }

    /// The licence and provenance files that cover source file `p`: those in the nearest folder
    /// at or above it (inside its root) that has any.
    pub(super) fn licences(&mut self, p: &Path) -> Vec<InputRef> {
        let dir = p.parent().unwrap_or(Path::new("")).to_path_buf();
        if let Some(v) = self.licence_memo.get(&dir) {
            return v.clone();
        }
        let v = self.find_licences(p);
        self.licence_memo.insert(dir, v.clone());
        v
    }

    pub(super) fn find_licences(&mut self, p: &Path) -> Vec<InputRef> {
        let roots: Vec<&Path> =
            [Some(self.spec.project_root.as_path()), self.spec.shared_root.as_deref()].into_iter().flatten().collect();
        let Some(root) = roots.iter().filter(|r| p.starts_with(r)).max_by_key(|r| r.as_os_str().len()) else {
            return Vec::new();
        };
        for dir in p.ancestors().skip(1) {
            if !dir.starts_with(root) {
                break;
            }
            let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
                .into_iter()
                .flatten()
                .flatten()
                .map(|e| e.path())
                .filter(|f| f.is_file() && is_licence(f))
                .collect();
            if !found.is_empty() {
                found.sort();
                return found
                    .into_iter()
                    .filter_map(|f| {
                        let label = label_of(&f, &self.spec.project_root, self.spec.shared_root.as_deref())?;
                        Some(self.b.source(&label, &f))
                    })
                    .collect();
            }
        }
        Vec::new()
    }
}

/// Whether a file name says it is a licence or provenance note (`LICENSE*`, `LICENCE*`,
/// `COPYING*`, `SOURCE.txt`, `*_LICENSE_NOTE*`).
fn is_licence(f: &Path) -> bool {
    let n = f.file_name().and_then(|n| n.to_str()).unwrap_or("").to_ascii_uppercase();
    n.starts_with("LICENSE")
        || n.starts_with("LICENCE")
        || n.starts_with("COPYING")
        || n == "SOURCE.TXT"
        || n.contains("LICENSE_NOTE")
}

/// Files a source file references, resolved against its folder (existence not checked).
fn references(p: &Path) -> Result<Vec<PathBuf>, PlanError> {
    let ext = p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let dir = p.parent().unwrap_or(Path::new("."));
    let read =
        || std::fs::read_to_string(p).map_err(|e| PlanError::Source { file: p.to_path_buf(), message: e.to_string() });
    let mut out = Vec::new();
    match ext.as_deref() {
        Some("urdf" | "xacro" | "xml") => {
            let text = read()?;
            for part in text.split("filename=").skip(1) {
                let Some(q) = part.chars().next().filter(|c| *c == '"' || *c == '\'') else { continue };
                let Some(end) = part[1..].find(q) else { continue };
                let raw = &part[1..1 + end];
                let raw = raw.strip_prefix("file://").unwrap_or(raw);
                if raw.starts_with("package://") {
                    continue; // package URIs are resolved by the kinematics loader, not here
                }
                out.push(dir.join(raw));
            }
        }
        Some("obj") => {
            // Material libraries; the OBJ is read as text only up to what it declares.
            let text = String::from_utf8_lossy(
                &std::fs::read(p).map_err(|e| PlanError::Source { file: p.to_path_buf(), message: e.to_string() })?,
            )
            .into_owned();
            for line in text.lines() {
                if let Some(rest) = line.trim_start().strip_prefix("mtllib") {
                    out.extend(rest.split_whitespace().map(|f| dir.join(f)));
                }
            }
        }
        Some("toml") => {
            let text = read()?;
            if let Ok(v) = text.parse::<toml::Table>() {
                collect_toml_paths(&toml::Value::Table(v), dir, &mut out);
            }
        }
        Some("json") => {
            let text = read()?;
            if let Ok(v) = serde_json::from_str::<Value>(&text) {
                collect_json_paths(&v, dir, &mut out);
            }
        }
        _ => {}
    }
    Ok(out)
}

fn looks_like_file(s: &str) -> bool {
    let lower = s.to_ascii_lowercase();
    [".urdf", ".stl", ".obj", ".dae", ".mtl", ".toml", ".json", ".glb", ".gltf", ".png", ".npy"]
        .iter()
        .any(|e| lower.ends_with(e))
}

fn collect_toml_paths(v: &toml::Value, dir: &Path, out: &mut Vec<PathBuf>) {
    match v {
        toml::Value::String(s) if looks_like_file(s) && !Path::new(s).is_absolute() => out.push(dir.join(s)),
        toml::Value::Array(a) => a.iter().for_each(|x| collect_toml_paths(x, dir, out)),
        toml::Value::Table(t) => t.values().for_each(|x| collect_toml_paths(x, dir, out)),
        _ => {}
    }
}

fn collect_json_paths(v: &Value, dir: &Path, out: &mut Vec<PathBuf>) {
    match v {
        Value::String(s) if looks_like_file(s) && !Path::new(s).is_absolute() => out.push(dir.join(s)),
        Value::Array(a) => a.iter().for_each(|x| collect_json_paths(x, dir, out)),
        Value::Object(m) => m.values().for_each(|x| collect_json_paths(x, dir, out)),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    pub(super) fn urdf_references_are_found() {
        let d = tempfile::tempdir().unwrap();
        let u = d.path().join("x.urdf");
        std::fs::write(
            &u,
            r#"<robot><link><visual><geometry><mesh filename="meshes/a.stl"/></geometry></visual>
            <collision><geometry><mesh filename='b.obj' scale="1 1 1"/></geometry></collision></link></robot>"#,
        )
        .unwrap();
        let r = references(&u).unwrap();
        assert_eq!(r, vec![d.path().join("meshes/a.stl"), d.path().join("b.obj")]);
    }
}
