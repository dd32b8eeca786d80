//! The preflight of a loaded pipeline's asset files: every robot description, object URDF,
//! scene file and grasp file is read and checked, and every task's joint, handle, start and goal
//! is checked against its object (the joint moves, the handle is a link, the states lie within
//! the joint's limits after scaling; a grasp file's grasps keep the robot's gripper out of an
//! unscaled URDF object), so bad assets are input errors (exit 2) found before any stage runs,
//! not stage failures after minutes of work.
//!
//! Generated objects are checked through their generator (a family member's joints and links
//! without its meshes); a `from` object takes its source's joints, scaled by both factors.
//! Meshes an object URDF names are checked to exist here and loaded by the stage; a scene
//! file's meshes are loaded (that is how a scene is checked).

use super::ctx::snippet;
use super::{ObjectSource, PipelineError, Place, SceneSource, Spec, TaskKind};
use crate::model::kinematics::{JointKind, Model};
use crate::model::robot::Robot;
use crate::world::grasp::GraspFile;
use crate::world::procgen::{self, Family};
use crate::world::scene::Scene;
use std::collections::HashMap;

/// Slack on a joint limit: a state written to a limit's printed digits is still inside it.
const LIMIT_SLACK: f64 = 1e-9;

/// Checks the asset files `spec` names and its tasks against them. The pipeline file is read
/// again only for an error's snippet, so a clean preflight costs no pipeline I/O.
pub(super) fn check(spec: &Spec) -> Result<(), PipelineError> {
    let at = |place: &Place, message: String| PipelineError::At {
        file: spec.file.clone(),
        line: place.line,
        column: place.column,
        message,
        snippet: std::fs::read_to_string(&spec.file)
            .map(|text| snippet(&text, place.line, place.column))
            .unwrap_or_default(),
    };
    let mut robots = HashMap::new();
    for (name, r) in &spec.robots {
        let robot = Robot::load(&r.description.path).map_err(|e| at(&r.place, format!("robots.{name}: {e}")))?;
        robots.insert(name.as_str(), robot);
    }
    for (name, s) in &spec.scenes {
        if let SceneSource::File(f) = &s.source {
            Scene::load(&f.path).map_err(|e| at(&s.place, format!("scenes.{name}: {e}")))?;
        }
    }
    let mut kin = HashMap::new();
    for (name, o) in &spec.objects {
        // Family members share a generator but not a seed: each is checked.
        object_kinematics(spec, name, &mut kin).map_err(|e| at(&o.place, format!("objects.{name}: {e}")))?;
        if let Some(g) = &o.grasps {
            let file = GraspFile::load(&g.path).map_err(|e| at(&o.place, format!("objects.{name}: grasps: {e}")))?;
            if let Some(Some(k)) = kin.get(name) {
                grasps_fit(k, &file)
                    .map_err(|m| at(&o.place, format!("objects.{name}: grasps: {}: {m}", g.path.display())))?;
            }
        }
    }
    for t in spec.tasks.iter().filter(|t| matches!(t.kind, TaskKind::Open | TaskKind::Close)) {
        let Some(Some(k)) = kin.get(&t.object) else { continue };
        task_states(k, &t.object, &t.joint, &t.handle, t.start, t.goal)
            .map_err(|m| at(&t.place, format!("task `{}`: {m}", t.id)))?;
        // A grasp file's grasps must keep the robot's gripper out of the object: checked here for
        // an unscaled URDF object (a scaled one is checked by its `akr` stage, on its meshes).
        let Some(o) = spec.objects.get(&t.object) else { continue };
        if let (Some(g), ObjectSource::Urdf(p), Some(robot)) = (&o.grasps, &o.source, robots.get(t.robot.as_str()))
            && o.scale == 1.0
        {
            let fail = |m: String| at(&o.place, format!("objects.{}: grasps: {m} (task `{}`)", t.object, t.id));
            let file = GraspFile::load(&g.path).map_err(|e| fail(e.to_string()))?;
            let model = Model::from_urdf_file(&p.path).map_err(|e| fail(e.to_string()))?;
            let mut q = vec![0.0; model.dof()];
            if let Ok(ji) = model.joint(&t.joint)
                && let crate::model::kinematics::Source::Active(qi) = model.joints[ji].source
            {
                q[qi] = t.start;
            }
            crate::stages::akr::check_grasp_file(robot, &model, &t.handle, &file, &q).map_err(fail)?;
        }
    }
    Ok(())
}

/// What a task needs of its object: link names and the movable joints' limits after scaling.
#[derive(Clone)]
struct Kinematics {
    links: Vec<String>,
    joints: Vec<JointLimits>,
    scale: f64,
}

#[derive(Clone)]
struct JointLimits {
    name: String,
    prismatic: bool,
    /// Radians or metres; infinite for a continuous joint.
    lower: f64,
    upper: f64,
}

/// The kinematics of object `name` (None for a rigid object), memoised in `memo`.
fn object_kinematics(spec: &Spec, name: &str, memo: &mut HashMap<String, Option<Kinematics>>) -> Result<(), String> {
    if memo.contains_key(name) {
        return Ok(());
    }
    let Some(o) = spec.objects.get(name) else { return Ok(()) };
    // A `from` cycle is the graph's to report (with its path); here it ends the recursion.
    memo.insert(name.to_string(), None);
    let k = match &o.source {
        ObjectSource::Urdf(p) => Some(of_model(&Model::from_urdf_file(&p.path).map_err(|e| e.to_string())?)),
        ObjectSource::From(src) => {
            object_kinematics(spec, src, memo)?;
            memo.get(src).cloned().flatten()
        }
        ObjectSource::Generated { generator, params, seed } => match Family::from_name(generator) {
            Ok(family) => {
                let params: procgen::Params = serde_json::from_value(params.clone()).map_err(|e| e.to_string())?;
                let r = params.resolve(family, *seed).map_err(|e| e.to_string())?;
                let g = procgen::generate(name, &r);
                Some(Kinematics {
                    links: g.links.iter().map(|l| l.name.clone()).collect(),
                    joints: g
                        .joints
                        .iter()
                        .filter(|j| j.kind != "fixed")
                        .map(|j| JointLimits {
                            name: j.name.clone(),
                            prismatic: j.kind == "prismatic",
                            lower: j.lower,
                            upper: j.upper,
                        })
                        .collect(),
                    scale: 1.0,
                })
            }
            Err(_) => None,
        },
        ObjectSource::Mesh(_) => None,
    };
    memo.insert(name.to_string(), k.map(|k| Kinematics { scale: k.scale * o.scale, ..k }));
    Ok(())
}

fn of_model(m: &Model) -> Kinematics {
    Kinematics {
        links: m.links.iter().map(|l| l.name.clone()).collect(),
        joints: m
            .joints
            .iter()
            .filter(|j| j.kind.is_movable())
            .map(|j| JointLimits {
                name: j.name.clone(),
                prismatic: j.kind == JointKind::Prismatic,
                lower: j.lower,
                upper: j.upper,
            })
            .collect(),
        scale: 1.0,
    }
}

/// Checks that a grasp file names links and joints the object has.
fn grasps_fit(k: &Kinematics, file: &GraspFile) -> Result<(), String> {
    for (i, g) in file.grasps.iter().enumerate() {
        if !k.links.contains(&g.grasp.link) {
            return Err(format!("grasp[{i}]: the object has no link `{}`", g.grasp.link));
        }
        if let Some(j) = g.states.keys().find(|j| !k.joints.iter().any(|kj| kj.name == **j)) {
            return Err(format!("grasp[{i}].states: the object has no movable joint `{j}`"));
        }
    }
    Ok(())
}

/// Checks a task's joint, handle and states against its object's kinematics.
fn task_states(k: &Kinematics, object: &str, joint: &str, handle: &str, start: f64, goal: f64) -> Result<(), String> {
    let Some(j) = k.joints.iter().find(|j| j.name == joint) else {
        let names: Vec<&str> = k.joints.iter().map(|j| j.name.as_str()).collect();
        return Err(format!(
            "object `{object}` has no movable joint `{joint}` (its movable joints: {})",
            names.join(", ")
        ));
    };
    if !k.links.iter().any(|l| l == handle) {
        return Err(format!("handle `{handle}` is not a link of object `{object}`"));
    }
    let s = if j.prismatic { k.scale } else { 1.0 };
    let (lower, upper) = (j.lower * s, j.upper * s);
    let unit = if j.prismatic { "m" } else { "rad" };
    for (what, v) in [("start", start), ("goal", goal)] {
        if !v.is_finite() || v < lower - LIMIT_SLACK || v > upper + LIMIT_SLACK {
            let scaled = if j.prismatic && k.scale != 1.0 { format!(", scaled by {}", k.scale) } else { String::new() };
            let v = crate::stages::compact(v);
            return Err(format!(
                "{what} = {v} {unit} is outside joint `{joint}`'s limits [{lower}, {upper}] {unit} (object `{object}`{scaled})"
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drawer() -> Kinematics {
        Kinematics {
            links: vec!["body".into(), "handle".into()],
            joints: vec![JointLimits { name: "slide".into(), prismatic: true, lower: 0.0, upper: 0.4 }],
            scale: 2.0,
        }
    }

    #[test]
    fn states_must_lie_within_the_scaled_limits() {
        let k = drawer();
        assert!(task_states(&k, "d", "slide", "handle", 0.0, 0.8).is_ok(), "0.4 m scaled by 2");
        let e = task_states(&k, "d", "slide", "handle", 0.0, 5.0).unwrap_err();
        assert!(
            e.contains("goal = 5 m is outside joint `slide`'s limits [0, 0.8] m") && e.contains("scaled by 2"),
            "{e}"
        );
        assert!(task_states(&k, "d", "slide", "handle", -0.1, 0.2).unwrap_err().contains("start = -0.1"));
        assert!(task_states(&k, "d", "slide", "handle", 0.0, 1e308).is_err());
        assert!(task_states(&k, "d", "slide", "handle", 0.0, f64::NAN).is_err());
        assert!(task_states(&k, "d", "hinge", "handle", 0.0, 0.1).unwrap_err().contains("no movable joint `hinge`"));
        assert!(task_states(&k, "d", "slide", "knob", 0.0, 0.1).unwrap_err().contains("`knob` is not a link"));
    }
}
