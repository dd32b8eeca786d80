//! The dataset artefact: every task's (and sequence's) trajectories and renders, and what its
//! episodes need besides (AKR, field, scaled object, robot and scene sources, licences), each
//! input once; its `tasks` parameter describes each task ([`TaskParam`]).

use super::{Expander, PlanError};
use crate::engine::graph::{GraphBuilder, InputRef, Origin};
use crate::engine::key::Params;
use crate::pipeline::{SceneSource, Spec, Task, TaskKind};
use crate::stages;
use crate::stages::dataset::{StepParam, TaskParam};
use serde_json::json;
use std::borrow::Cow;
use std::path::Path;

impl Expander<'_> {
    pub(super) fn all(&mut self) -> Result<(), PlanError> {
        // Objects first, in name order, so `from` chains are declared whatever their order.
        let names: Vec<String> = self.spec.objects.keys().cloned().collect();
        for n in &names {
            self.object(n)?;
        }
        let mut ds = DatasetInputs::default();
        let mut tasks = Vec::new();
        for t in &self.spec.tasks {
            let outs = self.task(t)?;
            // A sequence's steps ship with their sequence, below.
            if t.part_of.is_some() {
                continue;
            }
            // The task's trajectories, then its render (when rendering is on).
            for (id, kind) in outs.iter().zip([stages::trajectories::KIND, stages::render::KIND]) {
                ds.push(kind.name(), InputRef::Artefact(id.clone()), &self.b);
            }
            let sh = self.ship(&mut ds, t)?;
            tasks.push(TaskParam {
                id: Cow::Borrowed(&t.id),
                name: Cow::Borrowed(t.name()),
                kind: Cow::Borrowed(t.kind.name()),
                robot: Cow::Borrowed(&t.robot),
                object: Cow::Borrowed(&t.object),
                scene: Cow::Borrowed(&t.scene),
                joint: Cow::Borrowed(&t.joint),
                handle: Cow::Borrowed(&t.handle),
                start: t.start,
                goal: t.goal,
                to: t.to.as_deref().map(Cow::Borrowed),
                trajectories: Cow::Owned(outs[0].clone()),
                render: outs.get(1).cloned().map(Cow::Owned),
                akr: Cow::Owned(sh.akr),
                esdf: Cow::Owned(sh.esdf),
                scaled_object: Cow::Owned(sh.scaled_object),
                robot_file: Cow::Owned(sh.robot_file),
                scene_file: Cow::Owned(sh.scene_file),
                scene_generated: sh.scene_generated,
                steps: Vec::new(),
            });
        }
        for s in &self.spec.sequences {
            let traj = self.sequence(s)?;
            ds.push(stages::trajectories::KIND.name(), InputRef::Artefact(traj.clone()), &self.b);
            let render = self.sequence_render(s, &traj)?;
            if let Some(r) = &render {
                ds.push(stages::render::KIND.name(), InputRef::Artefact(r.clone()), &self.b);
            }
            let mut steps = Vec::new();
            let mut first = None;
            for &k in &s.steps {
                let t = &self.spec.tasks[k];
                let sh = self.ship(&mut ds, t)?;
                steps.push(StepParam {
                    kind: Cow::Borrowed(t.kind.name()),
                    object: Cow::Borrowed(&t.object),
                    joint: Cow::Borrowed(&t.joint),
                    handle: Cow::Borrowed(&t.handle),
                    start: t.start,
                    goal: t.goal,
                    to: t.to.as_deref().map(Cow::Borrowed),
                    akr: Cow::Owned(sh.akr.clone()),
                    esdf: Cow::Owned(sh.esdf.clone()),
                    scaled_object: Cow::Owned(sh.scaled_object.clone()),
                });
                first.get_or_insert(sh);
            }
            // The episodes' single-valued columns name the first step's files.
            let first = first.expect("a sequence has steps");
            let objects: Vec<&str> = s.steps.iter().map(|&k| self.spec.tasks[k].object.as_str()).collect();
            tasks.push(TaskParam {
                id: Cow::Borrowed(&s.id),
                name: Cow::Borrowed(s.name()),
                kind: Cow::Borrowed(TaskKind::Sequence.name()),
                robot: Cow::Borrowed(&s.robot),
                object: Cow::Owned(objects.join("+")),
                scene: Cow::Borrowed(&s.scene),
                joint: Cow::Borrowed(""),
                handle: Cow::Borrowed(""),
                start: 0.0,
                goal: 0.0,
                to: None,
                trajectories: Cow::Owned(traj),
                render: render.map(Cow::Owned),
                akr: Cow::Owned(first.akr),
                esdf: Cow::Owned(first.esdf),
                scaled_object: Cow::Owned(first.scaled_object),
                robot_file: Cow::Owned(first.robot_file),
                scene_file: Cow::Owned(first.scene_file),
                scene_generated: first.scene_generated,
                steps,
            });
        }
        if !ds.inputs.is_empty() {
            // One compact JSON text rather than a tree of values: a pipeline of thousands of
            // tasks expands (and no-ops) without building and dropping that tree.
            let tasks = serde_json::to_string(&tasks).expect("task parameters serialise");
            let params = Params::new(
                json!({ "pipeline": self.spec.name, "seed": self.spec.seed, "tasks": tasks }),
                Some(self.values.dataset.clone()),
            );
            self.add("dataset".into(), stages::dataset::KIND, params, ds.inputs, true, Origin { line: 1, column: 1 })?;
        }
        Ok(())
    }

    /// Adds what a task's episodes need besides its trajectories to the dataset's inputs (its
    /// AKR, field and scaled object, the robot and scene sources, and their licences) and says
    /// what they are.
    fn ship(&mut self, ds: &mut DatasetInputs, t: &Task) -> Result<Shipped, PlanError> {
        let (akr, _) = self.akr(t)?;
        let esdf = self.esdf(t)?;
        let object = self.object(&t.object)?;
        for (id, kind) in [(&akr, stages::akr::KIND), (&esdf, stages::esdf::KIND)] {
            ds.push(kind.name(), InputRef::Artefact(id.clone()), &self.b);
        }
        // The scaled object ships, with its own licence (found once per object).
        if ds.push(stages::scale_object::KIND.name(), InputRef::Artefact(object.clone()), &self.b)
            && let Some(u) = self.object_urdf(&t.object)
        {
            for l in self.licences(&u) {
                ds.push(stages::dataset::LICENCE, l, &self.b);
            }
        }
        // Everything a simulator needs to replay the episodes, with the licences.
        let robot = self.robot_sources(&t.robot)?;
        let mut scene = self.scene_inputs(&t.scene)?;
        let robot_file = self.b.label(&robot[0].1).to_string();
        let scene_file = self.b.label(&scene[0].1).to_string();
        let scene_generated = matches!(scene[0].1, InputRef::Artefact(_));
        if scene_generated {
            // A generated scene ships as an artefact, with the licences of what it embeds.
            let id = scene.remove(0).1;
            ds.push(stages::generate_scene::KIND.name(), id, &self.b);
            let spec: &Spec = self.spec;
            if let SceneSource::Kitchen { objects, .. } = &spec.scenes[&t.scene].source {
                for (o, _) in objects {
                    if let Some(u) = self.object_urdf(o) {
                        for l in self.licences(&u) {
                            ds.push(stages::dataset::LICENCE, l, &self.b);
                        }
                    }
                }
            }
        }
        if let Some(g) = self.generated_object(&t.object) {
            ds.push(stages::generate_object::KIND.name(), InputRef::Artefact(g), &self.b);
        }
        for (_, r) in robot.into_iter().chain(scene) {
            let path = self.b.source_path(&r).map(Path::to_path_buf);
            if ds.push(stages::dataset::ASSET, r, &self.b)
                && let Some(p) = path
            {
                for l in self.licences(&p) {
                    ds.push(stages::dataset::LICENCE, l, &self.b);
                }
            }
        }
        Ok(Shipped { akr, esdf, scaled_object: object, robot_file, scene_file, scene_generated })
    }
}

/// What [`Expander::ship`] added for a task.
struct Shipped {
    akr: String,
    esdf: String,
    scaled_object: String,
    robot_file: String,
    scene_file: String,
    scene_generated: bool,
}

/// The dataset's inputs, each once, in first-seen order.
#[derive(Default)]
struct DatasetInputs {
    inputs: Vec<(&'static str, InputRef)>,
    seen: rustc_hash::FxHashSet<String>,
}

impl DatasetInputs {
    /// Adds `r` unless it is there already; says whether it was new.
    pub(super) fn push(&mut self, role: &'static str, r: InputRef, b: &GraphBuilder) -> bool {
        let label = b.label(&r);
        if self.seen.contains(label) {
            return false;
        }
        self.seen.insert(label.to_string());
        self.inputs.push((role, r));
        true
    }
}
