//! Keeps the house as ARCHITECTURE.md draws it: every folder of `src/` has a code-map entry,
//! every module states its job, imports point one way (the table [`MAY_IMPORT`]), no module
//! imports itself through others (no cycles, between folders or between files), and files and
//! functions stay small enough to read. Failures name the file and line.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// What each folder (top-level module) of `src/` may import, besides itself. The order is the
/// dependency order, lowest first: `base` knows nothing of the others, the engine only `base`, the domain
/// libraries (`model` ... `outputs`) know no engine, stage or pipeline, `stages` is the glue, and
/// `pipeline`, `plan` and `cli` sit on top.
const MAY_IMPORT: &[(&str, &[&str])] = &[
    ("base", &[]),
    ("engine", &["base"]),
    ("model", &["base"]),
    ("world", &["base", "model"]),
    ("geometry", &["base", "model"]),
    ("planning", &["base", "model", "geometry"]),
    ("outputs", &["base", "model", "world", "geometry", "planning"]),
    ("stages", &["base", "engine", "model", "world", "geometry", "planning", "outputs"]),
    ("pipeline", &["engine", "model", "world", "stages"]),
    ("plan", &["engine", "pipeline", "stages"]),
    ("cli", &["base", "engine", "model", "world", "geometry", "planning", "outputs", "stages", "pipeline", "plan"]),
];

/// Files longer than [`MAX_FILE_LINES`] or holding a function longer than [`MAX_FN_LINES`], each
/// with the reason it stays so.
const LONG: &[(&str, &str)] = &[];

const MAX_FILE_LINES: usize = 800;
const MAX_FN_LINES: usize = 150;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn sources() -> Vec<PathBuf> {
    fn walk(d: &Path, out: &mut Vec<PathBuf>) {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(d).unwrap().map(|e| e.unwrap().path()).collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|e| e == "rs") {
                out.push(p);
            }
        }
    }
    let mut out = Vec::new();
    walk(&root().join("src"), &mut out);
    out
}

/// The module path of a source file (`src/planning/ik.rs` -> `planning::ik`; `mod.rs` is its
/// folder; `lib.rs` is the crate root, empty).
fn module_of(file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(root().join("src")).unwrap();
    let mut parts: Vec<String> = rel.with_extension("").iter().map(|c| c.to_string_lossy().into_owned()).collect();
    if parts.last().is_some_and(|p| p == "mod" || p == "lib") {
        parts.pop();
    }
    parts
}

/// One `crate::` reference: where it is and the module path it names (as far as it is a
/// module: the longest prefix that is one).
struct Reference {
    file: PathBuf,
    line: usize,
    target: Vec<String>,
}

/// Every `crate::a::b::...` and `super::...` path outside comments, resolved to a module.
fn references(modules: &BTreeSet<Vec<String>>) -> Vec<Reference> {
    let mut out = Vec::new();
    for file in sources() {
        let me = module_of(&file);
        let text = std::fs::read_to_string(&file).unwrap();
        for (i, code) in statements(&text) {
            let code = code.as_str();
            for (at, base) in [("crate::", Vec::new()), ("super::", parent_of(&me))] {
                let mut rest = code;
                while let Some(k) = rest.find(at) {
                    let boundary = rest[..k].chars().last().is_none_or(|c| !c.is_alphanumeric() && c != '_');
                    let tail = &rest[k + at.len()..];
                    rest = tail;
                    if !boundary {
                        continue;
                    }
                    for named in paths_in(tail) {
                        // `use super::*` (a test module's glob of its parent) names no module.
                        if named.is_empty() {
                            continue;
                        }
                        let mut path: Vec<String> = base.iter().cloned().chain(named).collect();
                        while !path.is_empty() && !modules.contains(&path) {
                            path.pop();
                        }
                        if !path.is_empty() {
                            out.push(Reference { file: file.clone(), line: i + 1, target: path.clone() });
                        }
                    }
                }
            }
        }
    }
    out
}

/// The file's lines outside comments, with their line numbers; a `use` that rustfmt broke over
/// several lines is joined into its first.
fn statements(text: &str) -> Vec<(usize, String)> {
    let mut out: Vec<(usize, String)> = Vec::new();
    let mut open = false;
    for (i, line) in text.lines().enumerate() {
        let code = line.trim_start();
        if code.starts_with("//") {
            continue;
        }
        let code = code.split(" //").next().unwrap_or(code);
        if open {
            out.last_mut().expect("an open use").1.push_str(code);
        } else {
            out.push((i, code.to_string()));
            open = ["use ", "pub use ", "pub(crate) use ", "pub(super) use "].iter().any(|p| code.starts_with(p));
        }
        if open && code.trim_end().ends_with(';') {
            open = false;
        }
    }
    out
}

/// The paths a `use` tail names (`a::b`, `a::{b, c::d}`): each path's segments, groups expanded.
fn paths_in(tail: &str) -> Vec<Vec<String>> {
    fn path(s: &[char], i: &mut usize, prefix: Vec<String>, out: &mut Vec<Vec<String>>) {
        let mut cur = prefix;
        loop {
            while *i < s.len() && s[*i] == ' ' {
                *i += 1;
            }
            if *i < s.len() && s[*i] == '{' {
                *i += 1;
                loop {
                    path(s, i, cur.clone(), out);
                    while *i < s.len() && (s[*i] == ' ' || s[*i] == '\n') {
                        *i += 1;
                    }
                    match s.get(*i) {
                        Some(',') => *i += 1,
                        Some('}') => {
                            *i += 1;
                            return;
                        }
                        _ => return,
                    }
                    while *i < s.len() && s[*i] == ' ' {
                        *i += 1;
                    }
                    if s.get(*i) == Some(&'}') {
                        *i += 1;
                        return;
                    }
                }
            }
            let start = *i;
            while *i < s.len() && (s[*i].is_alphanumeric() || s[*i] == '_') {
                *i += 1;
            }
            let seg: String = s[start..*i].iter().collect();
            if !seg.is_empty() && seg != "self" && seg != "super" {
                cur.push(seg);
            }
            if s.get(*i) == Some(&':') && s.get(*i + 1) == Some(&':') && !s[start..*i].is_empty() {
                *i += 2;
                continue;
            }
            out.push(cur);
            return;
        }
    }
    let chars: Vec<char> = tail.chars().collect();
    let mut out = Vec::new();
    path(&chars, &mut 0, Vec::new(), &mut out);
    out
}

/// The module `super` names in module `me` (a `mod.rs` is its folder's module).
fn parent_of(me: &[String]) -> Vec<String> {
    me[..me.len().saturating_sub(1)].to_vec()
}

/// The library's modules (`main.rs`, the binary, only calls `automoma::cli::main`).
fn modules() -> BTreeSet<Vec<String>> {
    sources().iter().map(|f| module_of(f)).filter(|m| !m.is_empty() && m[0] != "main").collect()
}

/// Strongly connected components of more than one node (Tarjan).
fn cycles(edges: &BTreeMap<String, BTreeSet<String>>) -> Vec<Vec<String>> {
    struct T<'a> {
        edges: &'a BTreeMap<String, BTreeSet<String>>,
        index: BTreeMap<String, usize>,
        low: BTreeMap<String, usize>,
        stack: Vec<String>,
        out: Vec<Vec<String>>,
    }
    fn visit(t: &mut T<'_>, v: &str) {
        let n = t.index.len();
        t.index.insert(v.into(), n);
        t.low.insert(v.into(), n);
        t.stack.push(v.into());
        for w in t.edges.get(v).into_iter().flatten() {
            if !t.index.contains_key(w) {
                visit(t, w);
                let lw = t.low[w];
                let lv = t.low.get_mut(v).unwrap();
                *lv = (*lv).min(lw);
            } else if t.stack.contains(w) {
                let iw = t.index[w];
                let lv = t.low.get_mut(v).unwrap();
                *lv = (*lv).min(iw);
            }
        }
        if t.low[v] == t.index[v] {
            let mut comp = Vec::new();
            loop {
                let w = t.stack.pop().unwrap();
                let done = w == v;
                comp.push(w);
                if done {
                    break;
                }
            }
            if comp.len() > 1 {
                comp.sort();
                t.out.push(comp);
            }
        }
    }
    let mut t = T { edges, index: BTreeMap::new(), low: BTreeMap::new(), stack: Vec::new(), out: Vec::new() };
    let nodes: Vec<String> = edges.keys().cloned().collect();
    for v in nodes {
        if !t.index.contains_key(&v) {
            visit(&mut t, &v);
        }
    }
    t.out
}

fn rel(p: &Path) -> String {
    p.strip_prefix(root()).unwrap_or(p).display().to_string()
}

#[test]
fn imports_point_down_the_layers() {
    let modules = modules();
    let allowed: BTreeMap<&str, &[&str]> = MAY_IMPORT.iter().copied().collect();
    let mut bad = Vec::new();
    for r in references(&modules) {
        let from = module_of(&r.file);
        let (Some(a), Some(b)) = (from.first(), r.target.first()) else { continue };
        if a == b {
            continue;
        }
        match allowed.get(a.as_str()) {
            None => bad.push(format!("{}:{}: folder `{a}` is not in MAY_IMPORT", rel(&r.file), r.line)),
            Some(ok) if !ok.contains(&b.as_str()) => bad.push(format!(
                "{}:{}: `{a}` imports `crate::{}`, but `{a}` may import only {ok:?}",
                rel(&r.file),
                r.line,
                r.target.join("::")
            )),
            _ => {}
        }
    }
    assert!(bad.is_empty(), "imports against the layers:\n{}", bad.join("\n"));
    for top in modules.iter().filter(|m| m.len() == 1) {
        assert!(allowed.contains_key(top[0].as_str()), "src/{}: a folder without a row in MAY_IMPORT", top[0]);
    }
}

#[test]
fn no_import_cycles_between_folders_or_files() {
    let modules = modules();
    let refs = references(&modules);
    let mut folders: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut files: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut at: BTreeMap<(String, String), String> = BTreeMap::new();
    for r in &refs {
        let from = module_of(&r.file);
        let (a, b) = (from.join("::"), r.target.join("::"));
        if from.is_empty() || a == b || b.starts_with(&format!("{a}::")) {
            continue;
        }
        at.entry((a.clone(), b.clone())).or_insert_with(|| format!("{}:{}", rel(&r.file), r.line));
        files.entry(a.clone()).or_default().insert(b.clone());
        if from[0] != r.target[0] {
            at.entry((from[0].clone(), r.target[0].clone())).or_insert_with(|| format!("{}:{}", rel(&r.file), r.line));
            folders.entry(from[0].clone()).or_default().insert(r.target[0].clone());
        }
    }
    let show = |edges: &BTreeMap<String, BTreeSet<String>>, c: &[String]| -> String {
        let mut lines = Vec::new();
        for a in c {
            for b in edges.get(a).into_iter().flatten().filter(|b| c.contains(b)) {
                lines.push(format!("  {a} -> {b} ({})", at[&(a.clone(), b.clone())]));
            }
        }
        lines.join("\n")
    };
    let folder_cycles = cycles(&folders);
    assert!(
        folder_cycles.is_empty(),
        "folders in an import cycle:\n{}",
        folder_cycles.iter().map(|c| show(&folders, c)).collect::<Vec<_>>().join("\n--\n")
    );
    let file_cycles = cycles(&files);
    assert!(
        file_cycles.is_empty(),
        "modules in an import cycle:\n{}",
        file_cycles.iter().map(|c| show(&files, c)).collect::<Vec<_>>().join("\n--\n")
    );
}

#[test]
fn files_and_functions_stay_readable() {
    let mut bad = Vec::new();
    let excused = |f: &str| LONG.iter().any(|(p, _)| *p == f);
    for file in sources() {
        let name = rel(&file);
        let text = std::fs::read_to_string(&file).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        if lines.len() > MAX_FILE_LINES && !excused(&name) {
            bad.push(format!("{name}: {} lines (at most {MAX_FILE_LINES})", lines.len()));
        }
        // A function runs from its `fn` line to the first line after it that closes at its
        // indentation (rustfmt's layout).
        for (i, l) in lines.iter().enumerate() {
            let t = l.trim_start();
            let indent = l.len() - t.len();
            let is_fn = ["fn ", "pub fn ", "pub(crate) fn ", "pub(super) fn ", "const fn ", "pub const fn "]
                .iter()
                .any(|p| t.starts_with(p));
            if !is_fn || t.ends_with(';') {
                continue;
            }
            let close = " ".repeat(indent) + "}";
            if let Some(len) = lines[i..].iter().position(|x| *x == close)
                && len + 1 > MAX_FN_LINES
                && !excused(&name)
            {
                bad.push(format!("{name}:{}: a function of {} lines (at most {MAX_FN_LINES})", i + 1, len + 1));
            }
        }
    }
    assert!(bad.is_empty(), "too long to read in one sitting (or list it in LONG with a reason):\n{}", bad.join("\n"));
}

#[test]
fn every_folder_is_in_the_code_map_and_every_module_states_its_job() {
    let doc = std::fs::read_to_string(root().join("ARCHITECTURE.md")).unwrap();
    let mut missing = Vec::new();
    for m in modules().iter().filter(|m| m.len() == 1) {
        if !doc.contains(&format!("### `{}/`", m[0])) && !doc.contains(&format!("### `{}`", m[0])) {
            missing.push(m[0].clone());
        }
    }
    assert!(missing.is_empty(), "folders without a code-map entry in ARCHITECTURE.md: {missing:?}");
    for f in sources() {
        let text = std::fs::read_to_string(&f).unwrap();
        assert!(text.starts_with("//!"), "{} lacks a module doc", rel(&f));
    }
}

/// A stage kind is one file in `src/stages/` and one name in `stages/mod.rs`'s `kinds!` list:
/// the file declares its `KIND` (named as the file) and its `stage()`, and nothing else lists
/// kinds (the engine's `StageKind` is an open name).
#[test]
fn a_stage_kind_is_one_file_and_one_line() {
    let dir = root().join("src/stages");
    let listed: BTreeSet<String> = {
        let text = std::fs::read_to_string(dir.join("mod.rs")).unwrap();
        let at = text.find("kinds![").expect("stages/mod.rs has a kinds![...] list");
        let end = at + text[at..].find(']').unwrap();
        text[at + "kinds![".len()..end].split(',').map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect()
    };
    let files: BTreeSet<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.file_name().is_some_and(|n| n != "mod.rs"))
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(listed, files, "every file of src/stages/ is a kind in the kinds! list, and every kind a file");
    for kind in &files {
        let text = std::fs::read_to_string(dir.join(format!("{kind}.rs"))).unwrap();
        assert!(
            text.contains(&format!("const KIND: StageKind = StageKind::new(\"{kind}\");")),
            "src/stages/{kind}.rs: declare `const KIND: StageKind = StageKind::new(\"{kind}\");`"
        );
        assert!(text.contains("pub(crate) fn stage() -> Arc<dyn Stage>"), "src/stages/{kind}.rs: no `stage()`");
    }
    let registered: BTreeSet<String> =
        automoma::stages::registry().kinds().iter().map(|k| k.name().to_string()).collect();
    assert_eq!(registered, files, "the registry holds exactly the listed kinds");
    // No other file names a kind by a string of its own.
    for file in sources().into_iter().filter(|f| !f.starts_with(&dir)) {
        let text = std::fs::read_to_string(&file).unwrap();
        for kind in &files {
            assert!(
                !text.contains(&format!("StageKind::new(\"{kind}\")")),
                "{}: names stage kind `{kind}`; use stages::{kind}::KIND",
                rel(&file)
            );
        }
    }
}
