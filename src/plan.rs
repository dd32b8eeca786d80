//! Expansion of a checked pipeline [`Spec`] into the artefact [`Graph`].
//!
//! This module is the one place that knows which stage consumes what:
//!
//! ```text
//! object URDF + meshes ─> scale_object/<object> ─┬─> akr/<robot>/<object>/<handle> ─> spheres/akr/...
//! robot TOML + URDFs + meshes ─> spheres/robot/<robot>       │
//! scene file(s) + scale_object ─> esdf/<scene>/<object>/<joint>/<start>..<goal>
//! akr + spheres + esdf ─> ik/<task> ─> trajectories/<task> ─> render/<task> ─> dataset
//! trajectories + akr + esdf + scale_object + robot/scene sources + licences ─> dataset
//! per step of a sequence: trajectories + akr + spheres + esdf ─> trajectories/<sequence> ─> render/<sequence>
//! ```
//!
//! Invariants:
//! - Expansion is deterministic: the same spec gives the same node order, ids and parameters.
//! - Parameters hold only what changes a stage's bytes: names of robots, objects and scenes are
//!   *not* parameters (renaming does not rebuild), settings tables and seeds are. The
//!   exceptions are `esdf`'s `placement` and `others` and `render`'s `placement(s)`: an object's
//!   name is how a scene file says where it stands.
//! - Source files are found by scanning what a source references (URDF `filename=` attributes,
//!   string values of TOML files that name existing files), so editing a mesh rebuilds what
//!   uses it. Referenced files that do not exist are left to the stage to report.

use crate::engine::graph::{Graph, GraphBuilder, GraphError, InputRef, Origin};
use crate::engine::key::Params;
use crate::engine::stage::StageKind;
use crate::pipeline::{ObjectSource, SceneSource, SourcePath, Spec, Task, TaskKind, fmt_state, label_of};
use serde_json::{Value, json};
use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Why a spec could not be expanded.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    #[error("{}: {source}", file.display())]
    Graph { file: PathBuf, source: GraphError },
    #[error("{}: {message}", file.display())]
    Source { file: PathBuf, message: String },
}

/// Expands a spec into its graph.
pub fn expand(spec: &Spec) -> Result<Graph, PlanError> {
    let st = &spec.settings;
    let values = SettingsValues {
        spheres: to_value(&st.spheres),
        esdf: to_value(&st.esdf),
        ik: to_value(&st.ik),
        trajopt: to_value(&st.trajopt),
        render: to_value(&st.render),
        dataset: to_value(&st.dataset),
    };
    let mut ex =
        Expander { spec, b: GraphBuilder::new(), scanned: HashMap::new(), licence_memo: HashMap::new(), values };
    ex.all()?;
    ex.b.build().map_err(|source| PlanError::Graph { file: spec.file.clone(), source })
}

struct Expander<'a> {
    spec: &'a Spec,
    b: GraphBuilder,
    scanned: HashMap<PathBuf, Vec<(&'static str, InputRef)>>,
    /// Licence files found for a source file's folder, by folder.
    licence_memo: HashMap<PathBuf, Vec<InputRef>>,
    values: SettingsValues,
}

/// Settings tables as JSON values, converted once per expansion.
struct SettingsValues {
    spheres: Arc<Value>,
    esdf: Arc<Value>,
    ik: Arc<Value>,
    trajopt: Arc<Value>,
    render: Arc<Value>,
    dataset: Arc<Value>,
}

fn to_value<T: serde::Serialize>(t: &T) -> Arc<Value> {
    Arc::new(serde_json::to_value(t).expect("settings serialise"))
}

/// A per-task seed: the pipeline seed mixed with the task id, so tasks differ and a new pipeline
/// seed changes every stochastic stage.
pub fn task_seed(pipeline_seed: u64, task_id: &str) -> u64 {
    let mut h = blake3::Hasher::new();
    h.update(b"automoma-task-seed");
    h.update(&pipeline_seed.to_le_bytes());
    h.update(task_id.as_bytes());
    u64::from_le_bytes(h.finalize().as_bytes()[..8].try_into().expect("8 bytes"))
}

impl Expander<'_> {
    fn add(
        &mut self,
        id: String,
        kind: StageKind,
        params: Params,
        inputs: Vec<(&'static str, InputRef)>,
        export: bool,
        origin: Origin,
    ) -> Result<String, PlanError> {
        self.b
            .artefact(id.clone(), kind, params, inputs, export, Some(origin))
            .map_err(|source| PlanError::Graph { file: self.spec.file.clone(), source })?;
        Ok(id)
    }

    fn source(&mut self, sp: &SourcePath, role: &'static str) -> (&'static str, InputRef) {
        (role, self.b.source(&sp.label, &sp.path))
    }

    /// A source file plus every file it references, transitively, as graph inputs.
    fn source_set(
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

    fn object(&mut self, name: &str) -> Result<String, PlanError> {
        let id = format!("{}/{name}", StageKind::ScaleObject.name());
        if self.b.contains(&id) {
            return Ok(id);
        }
        let o = self.spec.objects[name].clone();
        let generated = |ex: &mut Self,
                         params: Value,
                         inputs: Vec<(&'static str, InputRef)>|
         -> Result<Vec<(&'static str, InputRef)>, PlanError> {
            // The name is a parameter here: it is written into the URDF.
            let gid = ex.add(
                format!("{}/{name}", StageKind::GenerateObject.name()),
                StageKind::GenerateObject,
                Params::new(params, None),
                inputs,
                false,
                o.place,
            )?;
            Ok(vec![("object", InputRef::Artefact(gid))])
        };
        let inputs = match &o.source {
            ObjectSource::Urdf(u) => self.source_set(u, "urdf")?,
            // The base object is declared on its own turn; a `from` cycle shows as a graph cycle.
            ObjectSource::From(base) => {
                vec![("object", InputRef::Artefact(format!("{}/{base}", StageKind::ScaleObject.name())))]
            }
            ObjectSource::Generated { generator, params, seed } => generated(
                self,
                json!({ "name": name, "generator": generator, "params": params, "seed": seed }),
                Vec::new(),
            )?,
            ObjectSource::Mesh(m) => {
                let src = vec![self.source(m, "mesh")];
                generated(self, json!({ "name": name, "generator": "mesh", "params": {}, "seed": 0 }), src)?
            }
        };
        self.add(id, StageKind::ScaleObject, Params::new(json!({ "scale": o.scale }), None), inputs, false, o.place)
    }

    /// The `scene` inputs of a task's stages: a scene file with what it references, or the
    /// `generate_scene` artefact of a procedural kitchen (declared on first use).
    fn scene_inputs(&mut self, scene: &str) -> Result<Vec<(&'static str, InputRef)>, PlanError> {
        let spec: &Spec = self.spec;
        let sc = &spec.scenes[scene];
        match &sc.source {
            SceneSource::File(f) => self.source_set(f, "scene"),
            SceneSource::Kitchen { seed, confinement, wall_mount_m, objects } => {
                let id = format!("{}/{scene}", StageKind::GenerateScene.name());
                if !self.b.contains(&id) {
                    let mut inputs = Vec::new();
                    for (o, _) in objects {
                        inputs.push(("object", InputRef::Artefact(self.object(o)?)));
                    }
                    let embeds: Vec<Value> = objects.iter().map(|(o, m)| json!({ "name": o, "mount": m })).collect();
                    // Names are parameters here: the scene file names itself and its objects.
                    let params = json!({ "name": scene, "seed": seed, "confinement": confinement, "wall_mount_m": wall_mount_m, "objects": embeds });
                    self.add(id.clone(), StageKind::GenerateScene, Params::new(params, None), inputs, false, sc.place)?;
                }
                Ok(vec![("scene", InputRef::Artefact(id))])
            }
        }
    }

    fn robot_sources(&mut self, robot: &str) -> Result<Vec<(&'static str, InputRef)>, PlanError> {
        let r = self.spec.robots[robot].description.clone();
        self.source_set(&r, "robot")
    }

    fn robot_spheres(&mut self, robot: &str) -> Result<String, PlanError> {
        let id = format!("spheres/robot/{robot}");
        if self.b.contains(&id) {
            return Ok(id);
        }
        let inputs = self.robot_sources(robot)?;
        let params = Params::new(json!({ "of": "robot" }), Some(self.values.spheres.clone()));
        self.add(id, StageKind::Spheres, params, inputs, false, self.spec.robots[robot].place)
    }

    fn akr(&mut self, t: &Task) -> Result<(String, String), PlanError> {
        // Grasps depend on the object's state (a closed door affords other grasps than an open
        // one): tasks that start away from zero get their own AKR.
        let at = if t.start == 0.0 { String::new() } else { format!("@{}={}", t.joint, fmt_state(t.start)) };
        let id = format!("akr/{}/{}/{}{at}", t.robot, t.object, t.handle);
        let sid = format!("spheres/akr/{}/{}/{}{at}", t.robot, t.object, t.handle);
        if self.b.contains(&id) {
            return Ok((id, sid));
        }
        let object = self.object(&t.object)?;
        let mut inputs = self.robot_sources(&t.robot)?;
        inputs.push(("object", InputRef::Artefact(object)));
        if let Some(g) = self.spec.objects[&t.object].grasps.clone() {
            inputs.push(self.source(&g, "grasps"));
        }
        // A rigid object has no joint: its grasps are the object's own (`grasps.json`).
        let params = match t.kind {
            TaskKind::PickPlace => json!({ "handle": t.handle }),
            _ => json!({ "handle": t.handle, "state": { "joint": t.joint, "value": t.start } }),
        };
        self.add(id.clone(), StageKind::Akr, Params::new(params, None), inputs, false, t.place)?;
        let own = match t.kind {
            TaskKind::PickPlace => {
                json!({ "of": "akr", "carried_tolerance_m": crate::geometry::collision::CARRIED_TOLERANCE_M })
            }
            _ => json!({ "of": "akr" }),
        };
        let params = Params::new(own, Some(self.values.spheres.clone()));
        self.add(
            sid.clone(),
            StageKind::Spheres,
            params,
            vec![("akr", InputRef::Artefact(id.clone()))],
            false,
            t.place,
        )?;
        Ok((id, sid))
    }

    fn esdf(&mut self, t: &Task) -> Result<String, PlanError> {
        let mut id = match &t.to {
            Some(to) => format!("esdf/{}/{}/to={to}", t.scene, t.object),
            None => format!("esdf/{}/{}/{}/{}..{}", t.scene, t.object, t.joint, fmt_state(t.start), fmt_state(t.goal)),
        };
        // A sequence's step sees the sequence's other objects as it finds them.
        for w in &t.world {
            match &w.joint {
                Some(j) => id.push_str(&format!("/with={}@{j}={}", w.object, fmt_state(w.state))),
                None => id.push_str(&format!("/with={}", w.object)),
            }
        }
        if self.b.contains(&id) {
            return Ok(id);
        }
        let mut inputs = self.scene_inputs(&t.scene)?;
        let object = self.object(&t.object)?;
        inputs.push(("object", InputRef::Artefact(object)));
        for w in &t.world {
            let o = self.object(&w.object)?;
            inputs.push(("other", InputRef::Artefact(o)));
        }
        let mut own = match &t.to {
            // Where on `to` the object goes is drawn from a seed of the scene, object and surface.
            Some(to) => json!({ "placement": t.object, "to": to, "seed": task_seed(self.spec.seed, &id) }),
            None => json!({ "placement": t.object, "joint": t.joint, "start": t.start, "goal": t.goal }),
        };
        if !t.world.is_empty() {
            // Names are parameters here, as `placement` is: how the scene names the objects.
            own["others"] = serde_json::to_value(&t.world).expect("object states serialise");
        }
        let params = Params::new(own, Some(self.values.esdf.clone()));
        self.add(id, StageKind::Esdf, params, inputs, false, t.place)
    }

    fn task(&mut self, t: &Task) -> Result<Vec<String>, PlanError> {
        let (akr, akr_spheres) = self.akr(t)?;
        let robot_spheres = self.robot_spheres(&t.robot)?;
        let esdf = self.esdf(t)?;
        let seed = task_seed(self.spec.seed, &t.id);
        let art = |role: &'static str, id: &str| (role, InputRef::Artefact(id.to_string()));
        let planning_inputs = vec![
            art("akr", &akr),
            art("robot_spheres", &robot_spheres),
            art("akr_spheres", &akr_spheres),
            art("esdf", &esdf),
        ];
        let ik_params = Params::new(
            json!({
            "kind": t.kind.name(), "joint": t.joint, "start": t.start, "goal": t.goal, "seed": seed }),
            Some(self.values.ik.clone()),
        );
        let ik = self.add(format!("ik/{}", t.id), StageKind::Ik, ik_params, planning_inputs.clone(), false, t.place)?;
        let mut traj_inputs = vec![art("ik", &ik)];
        traj_inputs.extend(planning_inputs);
        // A sequence's step is a part, not an episode: it tallies nothing (its sequence does).
        let own = if t.part_of.is_some() { json!({ "seed": seed, "tally": false }) } else { json!({ "seed": seed }) };
        let traj_params = Params::new(own, Some(self.values.trajopt.clone()));
        let traj = self.add(
            format!("trajectories/{}", t.id),
            StageKind::Trajectories,
            traj_params,
            traj_inputs,
            false,
            t.place,
        )?;
        let mut outs = vec![traj.clone()];
        if self.spec.settings.render.enabled && t.part_of.is_none() {
            let mut inputs = vec![art("trajectories", &traj), art("akr", &akr)];
            inputs.extend(self.scene_inputs(&t.scene)?);
            let params = Params::new(json!({ "seed": seed, "placement": t.object }), Some(self.values.render.clone()));
            outs.push(self.add(format!("render/{}", t.id), StageKind::Render, params, inputs, false, t.place)?);
        }
        Ok(outs)
    }

    fn all(&mut self) -> Result<(), PlanError> {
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
            for id in &outs {
                ds.push(role_of(id), InputRef::Artefact(id.clone()), &self.b);
            }
            let sh = self.ship(&mut ds, t)?;
            tasks.push(TaskRow {
                id: &t.id,
                name: t.name(),
                kind: t.kind.name(),
                robot: &t.robot,
                object: t.object.clone(),
                scene: &t.scene,
                joint: &t.joint,
                handle: &t.handle,
                start: t.start,
                goal: t.goal,
                to: t.to.as_deref(),
                trajectories: outs[0].clone(),
                render: outs.get(1).cloned(),
                akr: sh.akr,
                esdf: sh.esdf,
                scaled_object: sh.scaled_object,
                robot_file: sh.robot_file,
                scene_file: sh.scene_file,
                scene_generated: sh.scene_generated,
                steps: Vec::new(),
            });
        }
        for s in &self.spec.sequences {
            let traj = self.sequence(s)?;
            ds.push(StageKind::Trajectories.name(), InputRef::Artefact(traj.clone()), &self.b);
            let render = self.sequence_render(s, &traj)?;
            if let Some(r) = &render {
                ds.push(StageKind::Render.name(), InputRef::Artefact(r.clone()), &self.b);
            }
            let mut steps = Vec::new();
            let mut first = None;
            for &k in &s.steps {
                let t = &self.spec.tasks[k];
                let sh = self.ship(&mut ds, t)?;
                steps.push(StepRow {
                    kind: t.kind.name(),
                    object: &t.object,
                    joint: &t.joint,
                    handle: &t.handle,
                    start: t.start,
                    goal: t.goal,
                    to: t.to.as_deref(),
                    akr: sh.akr.clone(),
                    esdf: sh.esdf.clone(),
                    scaled_object: sh.scaled_object.clone(),
                });
                first.get_or_insert(sh);
            }
            // The episodes' single-valued columns name the first step's files.
            let first = first.expect("a sequence has steps");
            let objects: Vec<&str> = s.steps.iter().map(|&k| self.spec.tasks[k].object.as_str()).collect();
            tasks.push(TaskRow {
                id: &s.id,
                name: s.name(),
                kind: crate::pipeline::TaskKind::Sequence.name(),
                robot: &s.robot,
                object: objects.join("+"),
                scene: &s.scene,
                joint: "",
                handle: "",
                start: 0.0,
                goal: 0.0,
                to: None,
                trajectories: traj,
                render,
                akr: first.akr,
                esdf: first.esdf,
                scaled_object: first.scaled_object,
                robot_file: first.robot_file,
                scene_file: first.scene_file,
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
            self.add("dataset".into(), StageKind::Dataset, params, ds.inputs, true, Origin { line: 1, column: 1 })?;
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
        for id in [&akr, &esdf] {
            ds.push(role_of(id), InputRef::Artefact(id.clone()), &self.b);
        }
        // The scaled object ships, with its own licence (found once per object).
        if ds.push(StageKind::ScaleObject.name(), InputRef::Artefact(object.clone()), &self.b)
            && let Some(u) = self.object_urdf(&t.object)
        {
            for l in self.licences(&u) {
                ds.push("licence", l, &self.b);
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
            ds.push(StageKind::GenerateScene.name(), id, &self.b);
            let spec: &Spec = self.spec;
            if let SceneSource::Kitchen { objects, .. } = &spec.scenes[&t.scene].source {
                for (o, _) in objects {
                    if let Some(u) = self.object_urdf(o) {
                        for l in self.licences(&u) {
                            ds.push("licence", l, &self.b);
                        }
                    }
                }
            }
        }
        if let Some(g) = self.generated_object(&t.object) {
            ds.push(StageKind::GenerateObject.name(), InputRef::Artefact(g), &self.b);
        }
        for (_, r) in robot.into_iter().chain(scene) {
            let path = self.b.source_path(&r).map(Path::to_path_buf);
            if ds.push("asset", r, &self.b)
                && let Some(p) = path
            {
                for l in self.licences(&p) {
                    ds.push("licence", l, &self.b);
                }
            }
        }
        Ok(Shipped { akr, esdf, scaled_object: object, robot_file, scene_file, scene_generated })
    }

    /// The `trajectories` artefact of a sequence: its steps' trajectories joined
    /// (`crate::planning::sequence`); inputs the robot's spheres and, per step in order, its trajectories,
    /// AKR, AKR spheres and field.
    fn sequence(&mut self, s: &crate::pipeline::Sequence) -> Result<String, PlanError> {
        let art = |role: &'static str, id: String| (role, InputRef::Artefact(id));
        let mut inputs = vec![art("robot_spheres", self.robot_spheres(&s.robot)?)];
        for &k in &s.steps {
            let t = &self.spec.tasks[k];
            let (akr, sid) = self.akr(t)?;
            let esdf = self.esdf(t)?;
            inputs.extend([
                art("step_trajectories", format!("trajectories/{}", t.id)),
                art("step_akr", akr),
                art("step_akr_spheres", sid),
                art("step_esdf", esdf),
            ]);
        }
        let params = Params::new(
            json!({ "steps": s.steps.len(), "join_version": crate::planning::sequence::VERSION }),
            Some(self.values.trajopt.clone()),
        );
        self.add(format!("trajectories/{}", s.id), StageKind::Trajectories, params, inputs, false, s.place)
    }

    /// The `render` artefact of a sequence (when rendering is on): its joined trajectories, each
    /// step's AKR (role `step_akr`, in order) and the scene.
    fn sequence_render(&mut self, s: &crate::pipeline::Sequence, traj: &str) -> Result<Option<String>, PlanError> {
        if !self.spec.settings.render.enabled {
            return Ok(None);
        }
        let mut inputs = vec![("trajectories", InputRef::Artefact(traj.to_string()))];
        let mut objects = Vec::new();
        for &k in &s.steps {
            let t = &self.spec.tasks[k];
            let (akr, _) = self.akr(t)?;
            inputs.push(("step_akr", InputRef::Artefact(akr)));
            objects.push(t.object.clone());
        }
        inputs.extend(self.scene_inputs(&s.scene)?);
        // Names are parameters here, as a task's `placement` is: how the scene names the objects.
        let params = Params::new(
            json!({ "seed": task_seed(self.spec.seed, &s.id), "placements": objects }),
            Some(self.values.render.clone()),
        );
        Ok(Some(self.add(format!("render/{}", s.id), StageKind::Render, params, inputs, false, s.place)?))
    }

    /// The root of an object's `from` chain.
    fn base_object<'s>(&'s self, name: &'s str) -> Option<(&'s str, &'s crate::pipeline::Object)> {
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
    fn object_urdf(&self, name: &str) -> Option<PathBuf> {
        match &self.base_object(name)?.1.source {
            ObjectSource::Urdf(u) | ObjectSource::Mesh(u) => Some(u.path.clone()),
            _ => None,
        }
    }

    /// The `generate_object` artefact an object comes from, if it is generated.
    fn generated_object(&self, name: &str) -> Option<String> {
        let (n, o) = self.base_object(name)?;
        matches!(o.source, ObjectSource::Generated { .. } | ObjectSource::Mesh(_))
            .then(|| format!("{}/{n}", StageKind::GenerateObject.name()))
    }

    /// The licence and provenance files that cover source file `p`: those in the nearest folder
    /// at or above it (inside its root) that has any.
    fn licences(&mut self, p: &Path) -> Vec<InputRef> {
        let dir = p.parent().unwrap_or(Path::new("")).to_path_buf();
        if let Some(v) = self.licence_memo.get(&dir) {
            return v.clone();
        }
        let v = self.find_licences(p);
        self.licence_memo.insert(dir, v.clone());
        v
    }

    fn find_licences(&mut self, p: &Path) -> Vec<InputRef> {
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

/// A dataset input's role: the stage kind its id starts with.
fn role_of(id: &str) -> &'static str {
    StageKind::from_name(id.split('/').next().unwrap_or("")).map(StageKind::name).unwrap_or("input")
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

/// One task as the dataset stage reads it ([`crate::outputs::dataset::TaskParam`]), borrowed from the
/// spec where it can be.
#[derive(serde::Serialize)]
struct TaskRow<'a> {
    id: &'a str,
    name: &'a str,
    kind: &'a str,
    robot: &'a str,
    object: String,
    scene: &'a str,
    joint: &'a str,
    handle: &'a str,
    start: f64,
    goal: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    to: Option<&'a str>,
    trajectories: String,
    render: Option<String>,
    akr: String,
    esdf: String,
    scaled_object: String,
    robot_file: String,
    scene_file: String,
    scene_generated: bool,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    steps: Vec<StepRow<'a>>,
}

/// One step of a sequence as the dataset stage reads it ([`crate::outputs::dataset::StepParam`]).
#[derive(serde::Serialize)]
struct StepRow<'a> {
    kind: &'a str,
    object: &'a str,
    joint: &'a str,
    handle: &'a str,
    start: f64,
    goal: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    to: Option<&'a str>,
    akr: String,
    esdf: String,
    scaled_object: String,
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
    fn push(&mut self, role: &'static str, r: InputRef, b: &GraphBuilder) -> bool {
        let label = b.label(&r);
        if self.seen.contains(label) {
            return false;
        }
        self.seen.insert(label.to_string());
        self.inputs.push((role, r));
        true
    }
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
    fn task_seeds_differ_by_task_and_pipeline_seed() {
        assert_ne!(task_seed(1, "a"), task_seed(1, "b"));
        assert_ne!(task_seed(1, "a"), task_seed(2, "a"));
        assert_eq!(task_seed(1, "a"), task_seed(1, "a"));
    }

    #[test]
    fn urdf_references_are_found() {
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
