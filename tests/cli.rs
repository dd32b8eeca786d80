//! The command line as a user meets it: exit codes, messages that name the place, reports.

mod common;

use common::*;
use std::process::{Command, Output};

fn automoma(p: &Project, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_automoma"))
        .args(args)
        .current_dir(p.root())
        .env_remove("AUTOMOMA_CACHE")
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn malformed_toml_exits_2_naming_file_line_and_column() {
    let p = Project::new();
    p.write_pipeline(&PIPELINE.replace("[objects.drawer]", "[objects.drawer"));
    let o = automoma(&p, &["status", "pipelines/p.toml"]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    let line = PIPELINE.lines().position(|l| l == "[objects.drawer]").unwrap() + 1;
    assert!(e.contains(&format!("p.toml:{line}:")), "{e}");
}

#[test]
fn unknown_keys_exit_2_and_say_what_was_expected() {
    let p = Project::new();
    p.write_pipeline(&PIPELINE.replace("scale = 1.0", "scael = 1.0"));
    let o = automoma(&p, &["run", "pipelines/p.toml"]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(e.contains("unknown field `scael`") && e.contains("expected"), "{e}");
    let line = PIPELINE.lines().position(|l| l == "scale = 1.0").unwrap() + 1;
    assert!(e.contains(&format!("p.toml:{line}:1:")), "{e}");
}

#[test]
fn missing_files_exit_2() {
    let p = Project::new();
    std::fs::remove_file(p.root().join("assets/k2.toml")).unwrap();
    let o = automoma(&p, &["run", "pipelines/p.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("scenes.k2.file: file"), "{}", stderr(&o));
    let o = automoma(&p, &["run", "pipelines/nope.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("nope.toml: cannot read"), "{}", stderr(&o));
}

#[test]
fn cycles_exit_2_with_the_path_of_nodes() {
    let p = Project::new();
    let text = PIPELINE.replace(
        "[objects.drawer]\nurdf = \"../assets/drawer.urdf\"",
        "[objects.drawer]\nfrom = \"twin\"\n\n[objects.twin]\nfrom = \"drawer\"",
    );
    p.write_pipeline(&text);
    let o = automoma(&p, &["dag", "pipelines/p.toml"]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(e.contains("cycle: "), "{e}");
    assert!(
        e.contains("scale_object/drawer -> scale_object/twin")
            || e.contains("scale_object/twin -> scale_object/drawer"),
        "{e}"
    );
}

#[test]
fn usage_errors_exit_2() {
    let p = Project::new();
    assert_eq!(automoma(&p, &["frobnicate"]).status.code(), Some(2));
    assert_eq!(automoma(&p, &["gc"]).status.code(), Some(2));
    let o = automoma(&p, &["explain", "pipelines/p.toml", "akr/nope"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("no artefact `akr/nope`"));
}

#[test]
fn dag_status_and_explain_describe_the_graph() {
    let p = Project::new();
    let dot = stdout(&automoma(&p, &["dag", "pipelines/p.toml", "--format", "dot"]));
    assert!(dot.starts_with("digraph automoma {") && dot.contains("akr/bot/door/handle"), "{dot}");
    let text = stdout(&automoma(&p, &["dag", "pipelines/p.toml"]));
    assert!(text.contains("scale_object/door\n  <- urdf: assets/door.urdf\n"), "{text}");
    let st = automoma(&p, &["status", "pipelines/p.toml"]);
    assert_eq!(st.status.code(), Some(0));
    let s = stdout(&st);
    assert!(s.contains("build  scale_object/door  (not in cache)"), "{s}");
    assert!(s.contains("maybe  akr/bot/door/handle  (input scale_object/door will be rebuilt)"), "{s}");
    let ex = stdout(&automoma(&p, &["explain", "pipelines/p.toml", "scale_object/door"]));
    assert_eq!(ex, "scale_object/door:\n  not in cache\n");
    assert!(!p.cache().exists(), "status and explain create nothing");
}

#[test]
fn failures_name_their_cause_exit_1_and_keep_what_was_built() {
    // The fixture's assets pass the preflight, but its handles have no geometry and its scenes
    // place nothing: the real stages fail at run time, each naming its cause.
    let p = Project::new();
    let o = automoma(&p, &["run", "pipelines/p.toml", "--quiet", "--report", "report.json", "--jobs", "2"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("failed: akr/bot/door/handle:") && e.contains("link `handle` has no geometry to grasp"), "{e}");
    assert!(e.contains("failed: esdf/k1/") && e.contains("scene `k1` places no object `door`"), "{e}");
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(p.root().join("report.json")).unwrap()).unwrap();
    let arts = r["artefacts"].as_array().unwrap();
    assert!(!arts.is_empty());
    for a in arts {
        for f in ["stage", "id", "key", "status", "seconds"] {
            assert!(a.get(f).is_some(), "{a}");
        }
        // The objects scale and the robot's spheres fit; everything else fails, by its own
        // error or its input's.
        let built = a["stage"] == "scale_object" || a["id"] == "spheres/robot/bot";
        assert_eq!(a["status"], if built { "built" } else { "failed" }, "{a}");
    }
    assert_eq!(r["summary"]["built"], 3);
    assert_eq!(r["summary"]["failed"].as_u64().unwrap() as usize, arts.len() - 3);
    // The built artefacts are kept: a second run finds them cached.
    automoma(&p, &["run", "pipelines/p.toml", "--quiet", "--report", "report2.json"]);
    let r2: serde_json::Value = serde_json::from_slice(&std::fs::read(p.root().join("report2.json")).unwrap()).unwrap();
    assert_eq!(r2["summary"]["cached"], 3);
    assert_eq!(r2["summary"]["built"], 0);
}

#[test]
fn a_cache_that_is_not_ours_is_refused() {
    let p = Project::new();
    std::fs::create_dir_all(p.root().join("notcache")).unwrap();
    std::fs::write(p.root().join("notcache/FORMAT"), "something else\n").unwrap();
    let o = automoma(&p, &["run", "pipelines/p.toml", "--cache", "notcache"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("not an automoma cache"), "{}", stderr(&o));
}
