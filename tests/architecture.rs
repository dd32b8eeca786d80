//! Keeps ARCHITECTURE.md true: every module under `src/` has a heading in its code map.

#[test]
fn every_module_is_in_the_code_map() {
    let root = env!("CARGO_MANIFEST_DIR");
    let doc = std::fs::read_to_string(format!("{root}/ARCHITECTURE.md")).unwrap();
    let mut missing = Vec::new();
    for e in std::fs::read_dir(format!("{root}/src")).unwrap() {
        let p = e.unwrap().path();
        let stem = p.file_stem().unwrap().to_string_lossy().into_owned();
        if ["lib", "main"].contains(&stem.as_str()) {
            continue;
        }
        if !doc.contains(&format!("### `{stem}`")) {
            missing.push(stem);
        }
    }
    assert!(missing.is_empty(), "modules without a code-map entry in ARCHITECTURE.md: {missing:?}");
}

#[test]
fn every_module_states_its_job() {
    let root = env!("CARGO_MANIFEST_DIR");
    for e in std::fs::read_dir(format!("{root}/src")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "rs") {
            let text = std::fs::read_to_string(&p).unwrap();
            assert!(text.starts_with("//!"), "{} lacks a module doc", p.display());
        }
    }
}
