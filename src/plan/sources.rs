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
                let fail = |m: String| PlanError::Source { file: p.clone(), message: format!("line {}: {m}", r.line) };
                let canon = match std::fs::canonicalize(&r.path) {
                    Ok(c) if c.is_file() => c,
                    _ if r.strict => return Err(fail(format!("`{}` is not a file", r.raw))),
                    _ => continue,
                };
                if !seen.insert(canon.clone()) {
                    continue;
                }
                let label =
                    label_of(&canon, &self.spec.project_root, self.spec.shared_root.as_deref()).ok_or_else(|| {
                        fail(format!(
                            "`{}` resolves to {}, outside the project and the shared assets folder",
                            r.raw,
                            canon.display()
                        ))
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

/// A file that a source file names.
struct Reference {
    /// As written.
    raw: String,
    /// Resolved against the source's folder (existence not checked).
    path: PathBuf,
    /// Its line in the source (1-based; 0 for binary sources).
    line: usize,
    /// Named where only a file can be (a URDF's `filename`, a TOML `file`, `urdf` or `mesh`
    /// key): it must exist. Other file-like strings are references only when they exist.
    strict: bool,
}

/// TOML keys whose values are always file names.
const PATH_KEYS: [&str; 5] = ["file", "urdf", "mesh", "grasps", "description"];

/// Files a source file references, resolved against its folder.
fn references(p: &Path) -> Result<Vec<Reference>, PlanError> {
    let ext = p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let dir = p.parent().unwrap_or(Path::new("."));
    let bytes = match ext.as_deref() {
        Some("urdf" | "xacro" | "xml" | "obj" | "toml" | "json") => {
            std::fs::read(p).map_err(|e| PlanError::Source { file: p.to_path_buf(), message: e.to_string() })?
        }
        _ => return Ok(Vec::new()),
    };
    let text = String::from_utf8_lossy(&bytes);
    let line_of = |raw: &str| text.find(raw).map(|i| text[..i].matches('\n').count() + 1).unwrap_or(0);
    let mut named: Vec<(String, bool)> = Vec::new();
    match ext.as_deref() {
        Some("urdf" | "xacro" | "xml") => {
            // `filename` of `<mesh>` elements (a Gazebo `<plugin filename=...>` names a library).
            for (at, _) in text.match_indices("filename=") {
                let element = text[..at].rfind('<').map(|lt| &text[lt + 1..at]).unwrap_or("");
                if !element.starts_with("mesh") {
                    continue;
                }
                let part = &text[at + "filename=".len()..];
                let Some(q) = part.chars().next().filter(|c| *c == '"' || *c == '\'') else { continue };
                let Some(end) = part[1..].find(q) else { continue };
                let raw = &part[1..1 + end];
                if raw.starts_with("package://") {
                    continue; // package URIs are resolved by the kinematics loader, not here
                }
                named.push((raw.to_string(), true));
            }
        }
        Some("obj") => {
            // Material libraries; the OBJ is read as text only up to what it declares.
            for line in text.lines() {
                if let Some(rest) = line.trim_start().strip_prefix("mtllib") {
                    named.extend(rest.split_whitespace().map(|f| (f.to_string(), false)));
                }
            }
        }
        Some("toml") => {
            if let Ok(v) = text.parse::<toml::Table>() {
                collect_toml_paths(&toml::Value::Table(v), false, &mut named);
            }
        }
        _ => {
            if let Ok(v) = serde_json::from_str::<Value>(&text) {
                collect_json_paths(&v, &mut named);
            }
        }
    }
    Ok(named
        .into_iter()
        .map(|(raw, strict)| {
            let plain = raw.strip_prefix("file://").unwrap_or(&raw);
            Reference { path: dir.join(plain), line: line_of(&raw), strict, raw }
        })
        .collect())
}

fn looks_like_file(s: &str) -> bool {
    let lower = s.to_ascii_lowercase();
    [".urdf", ".stl", ".obj", ".dae", ".mtl", ".toml", ".json", ".glb", ".gltf", ".png", ".npy"]
        .iter()
        .any(|e| lower.ends_with(e))
}

/// File names in a TOML value: strings under [`PATH_KEYS`] (strict) and file-like strings.
fn collect_toml_paths(v: &toml::Value, under_path_key: bool, out: &mut Vec<(String, bool)>) {
    match v {
        toml::Value::String(s) if under_path_key || looks_like_file(s) => out.push((s.clone(), under_path_key)),
        toml::Value::Array(a) => a.iter().for_each(|x| collect_toml_paths(x, under_path_key, out)),
        toml::Value::Table(t) => {
            t.iter().for_each(|(k, x)| collect_toml_paths(x, PATH_KEYS.contains(&k.as_str()), out))
        }
        _ => {}
    }
}

fn collect_json_paths(v: &Value, out: &mut Vec<(String, bool)>) {
    match v {
        Value::String(s) if looks_like_file(s) => out.push((s.clone(), false)),
        Value::Array(a) => a.iter().for_each(|x| collect_json_paths(x, out)),
        Value::Object(m) => m.values().for_each(|x| collect_json_paths(x, out)),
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
        let r: Vec<(PathBuf, usize, bool)> =
            references(&u).unwrap().into_iter().map(|r| (r.path, r.line, r.strict)).collect();
        assert_eq!(r, vec![(d.path().join("meshes/a.stl"), 1, true), (d.path().join("b.obj"), 2, true)]);
    }

    #[test]
    fn toml_path_keys_are_references_whatever_their_extension() {
        let d = tempfile::tempdir().unwrap();
        let t = d.path().join("s.toml");
        std::fs::write(&t, "format = 1\n[[mesh]]\nfile = \"../../etc/passwd\"\nnote = \"a.stl\"\nname = \"x\"\n")
            .unwrap();
        let r: Vec<(String, usize, bool)> =
            references(&t).unwrap().into_iter().map(|r| (r.raw, r.line, r.strict)).collect();
        assert_eq!(r, vec![("../../etc/passwd".to_string(), 3, true), ("a.stl".to_string(), 4, false)]);
    }
}
