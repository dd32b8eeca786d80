//! Each task's artefacts: its object (scaled, maybe generated first), scene (a file, or a
//! generated kitchen), AKR and its spheres, the robot's spheres, the field, IK, trajectories and
//! render; and a sequence's join and render.

use super::{Expander, PlanError, task_seed};
use crate::engine::graph::InputRef;
use crate::engine::key::Params;
use crate::pipeline::{ObjectSource, SceneSource, Sequence, Spec, Task, TaskKind, fmt_state};
use crate::stages;
use serde_json::{Value, json};

impl Expander<'_> {
    pub(super) fn object(&mut self, name: &str) -> Result<String, PlanError> {
        let id = format!("{}/{name}", stages::scale_object::KIND.name());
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
                format!("{}/{name}", stages::generate_object::KIND.name()),
                stages::generate_object::KIND,
                Params::new(params, None),
                inputs,
                false,
                o.place,
            )?;
            Ok(vec![(stages::scale_object::OBJECT, InputRef::Artefact(gid))])
        };
        let inputs = match &o.source {
            ObjectSource::Urdf(u) => self.source_set(u, stages::scale_object::URDF)?,
            // The base object is declared on its own turn; a `from` cycle shows as a graph cycle.
            ObjectSource::From(base) => {
                vec![(
                    stages::scale_object::OBJECT,
                    InputRef::Artefact(format!("{}/{base}", stages::scale_object::KIND.name())),
                )]
            }
            ObjectSource::Generated { generator, params, seed } => generated(
                self,
                json!({ "name": name, "generator": generator, "params": params, "seed": seed }),
                Vec::new(),
            )?,
            ObjectSource::Mesh(m) => {
                let src = vec![self.source(m, stages::generate_object::MESH)];
                generated(self, json!({ "name": name, "generator": "mesh", "params": {}, "seed": 0 }), src)?
            }
        };
        self.add(id, stages::scale_object::KIND, Params::new(json!({ "scale": o.scale }), None), inputs, false, o.place)
    }

    /// The `scene` inputs of a task's stages: a scene file with what it references, or the
    /// `generate_scene` artefact of a procedural kitchen (declared on first use).
    pub(super) fn scene_inputs(&mut self, scene: &str) -> Result<Vec<(&'static str, InputRef)>, PlanError> {
        let spec: &Spec = self.spec;
        let sc = &spec.scenes[scene];
        match &sc.source {
            SceneSource::File(f) => self.source_set(f, stages::esdf::SCENE),
            SceneSource::Kitchen { seed, confinement, wall_mount_m, objects } => {
                let id = format!("{}/{scene}", stages::generate_scene::KIND.name());
                if !self.b.contains(&id) {
                    let mut inputs = Vec::new();
                    for (o, _) in objects {
                        inputs.push((stages::generate_scene::OBJECT, InputRef::Artefact(self.object(o)?)));
                    }
                    let embeds: Vec<Value> = objects.iter().map(|(o, m)| json!({ "name": o, "mount": m })).collect();
                    // Names are parameters here: the scene file names itself and its objects.
                    let params = json!({ "name": scene, "seed": seed, "confinement": confinement, "wall_mount_m": wall_mount_m, "objects": embeds });
                    self.add(
                        id.clone(),
                        stages::generate_scene::KIND,
                        Params::new(params, None),
                        inputs,
                        false,
                        sc.place,
                    )?;
                }
                Ok(vec![(stages::esdf::SCENE, InputRef::Artefact(id))])
            }
        }
    }

    pub(super) fn robot_sources(&mut self, robot: &str) -> Result<Vec<(&'static str, InputRef)>, PlanError> {
        let r = self.spec.robots[robot].description.clone();
        self.source_set(&r, stages::akr::ROBOT)
    }

    pub(super) fn robot_spheres(&mut self, robot: &str) -> Result<String, PlanError> {
        let id = format!("spheres/robot/{robot}");
        if self.b.contains(&id) {
            return Ok(id);
        }
        let inputs = self.robot_sources(robot)?;
        let params = Params::new(json!({ "of": "robot" }), Some(self.values.spheres.clone()));
        self.add(id, stages::spheres::KIND, params, inputs, false, self.spec.robots[robot].place)
    }

    pub(super) fn akr(&mut self, t: &Task) -> Result<(String, String), PlanError> {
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
        inputs.push((stages::akr::OBJECT, InputRef::Artefact(object)));
        if let Some(g) = self.spec.objects[&t.object].grasps.clone() {
            inputs.push(self.source(&g, stages::akr::GRASPS));
        }
        // A rigid object has no joint: its grasps are the object's own (`grasps.json`).
        let params = match t.kind {
            TaskKind::PickPlace => json!({ "handle": t.handle }),
            _ => json!({ "handle": t.handle, "state": { "joint": t.joint, "value": t.start } }),
        };
        self.add(id.clone(), stages::akr::KIND, Params::new(params, None), inputs, false, t.place)?;
        let own = match t.kind {
            TaskKind::PickPlace => {
                json!({ "of": "akr", "carried_tolerance_m": stages::spheres::CARRIED_TOLERANCE_M })
            }
            _ => json!({ "of": "akr" }),
        };
        let params = Params::new(own, Some(self.values.spheres.clone()));
        self.add(
            sid.clone(),
            stages::spheres::KIND,
            params,
            vec![(stages::spheres::AKR, InputRef::Artefact(id.clone()))],
            false,
            t.place,
        )?;
        Ok((id, sid))
    }

    pub(super) fn esdf(&mut self, t: &Task) -> Result<String, PlanError> {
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
        inputs.push((stages::esdf::OBJECT, InputRef::Artefact(object)));
        for w in &t.world {
            let o = self.object(&w.object)?;
            inputs.push((stages::esdf::OTHER, InputRef::Artefact(o)));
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
        self.add(id, stages::esdf::KIND, params, inputs, false, t.place)
    }

    pub(super) fn task(&mut self, t: &Task) -> Result<Vec<String>, PlanError> {
        let (akr, akr_spheres) = self.akr(t)?;
        let robot_spheres = self.robot_spheres(&t.robot)?;
        let esdf = self.esdf(t)?;
        let seed = task_seed(self.spec.seed, &t.id);
        let art = |role: &'static str, id: &str| (role, InputRef::Artefact(id.to_string()));
        let planning_inputs = vec![
            art(stages::ik::AKR, &akr),
            art(stages::ik::ROBOT_SPHERES, &robot_spheres),
            art(stages::ik::AKR_SPHERES, &akr_spheres),
            art(stages::ik::ESDF, &esdf),
        ];
        let mut ik_own = json!({
            "kind": t.kind.name(), "joint": t.joint, "start": t.start, "goal": t.goal, "seed": seed });
        // A pick and place's IK has its own version; a can, bottle or bowl may stand at its goal
        // turned any way about its axis (other tasks' keys hold neither).
        if t.kind == TaskKind::PickPlace {
            ik_own["pick_version"] = stages::trajectories::PICK_VERSION.into();
            if self.base_object(&t.object).is_some_and(|(_, o)| o.is_axially_symmetric()) {
                ik_own["goal_yaw"] = "free".into();
            }
        }
        let ik_params = Params::new(ik_own, Some(self.values.ik.clone()));
        let ik =
            self.add(format!("ik/{}", t.id), stages::ik::KIND, ik_params, planning_inputs.clone(), false, t.place)?;
        let mut traj_inputs = vec![art(stages::trajectories::IK, &ik)];
        traj_inputs.extend(planning_inputs);
        // A sequence's step is a part, not an episode: it tallies nothing (its sequence does).
        let mut own =
            if t.part_of.is_some() { json!({ "seed": seed, "tally": false }) } else { json!({ "seed": seed }) };
        if t.kind == TaskKind::PickPlace {
            own["pick_version"] = stages::trajectories::PICK_VERSION.into();
        }
        let traj_params = Params::new(own, Some(self.values.trajopt.clone()));
        let traj = self.add(
            format!("trajectories/{}", t.id),
            stages::trajectories::KIND,
            traj_params,
            traj_inputs,
            false,
            t.place,
        )?;
        let mut outs = vec![traj.clone()];
        if self.spec.settings.render.enabled && t.part_of.is_none() {
            let mut inputs = vec![art(stages::render::TRAJECTORIES, &traj), art(stages::render::AKR, &akr)];
            inputs.extend(self.scene_inputs(&t.scene)?);
            let params = Params::new(json!({ "seed": seed, "placement": t.object }), Some(self.values.render.clone()));
            outs.push(self.add(format!("render/{}", t.id), stages::render::KIND, params, inputs, false, t.place)?);
        }
        Ok(outs)
    }

    /// The `trajectories` artefact of a sequence: its steps' trajectories joined
    /// (`stages::trajectories`); inputs the robot's spheres and, per step in order, its trajectories,
    /// AKR, AKR spheres and field.
    pub(super) fn sequence(&mut self, s: &Sequence) -> Result<String, PlanError> {
        let art = |role: &'static str, id: String| (role, InputRef::Artefact(id));
        let mut inputs = vec![art(stages::trajectories::ROBOT_SPHERES, self.robot_spheres(&s.robot)?)];
        for &k in &s.steps {
            let t = &self.spec.tasks[k];
            let (akr, sid) = self.akr(t)?;
            let esdf = self.esdf(t)?;
            inputs.extend([
                art(stages::trajectories::STEP_TRAJECTORIES, format!("trajectories/{}", t.id)),
                art(stages::trajectories::STEP_AKR, akr),
                art(stages::trajectories::STEP_AKR_SPHERES, sid),
                art(stages::trajectories::STEP_ESDF, esdf),
            ]);
        }
        let params = Params::new(
            json!({ "steps": s.steps.len(), "join_version": stages::trajectories::JOIN_VERSION }),
            Some(self.values.trajopt.clone()),
        );
        self.add(format!("trajectories/{}", s.id), stages::trajectories::KIND, params, inputs, false, s.place)
    }

    /// The `render` artefact of a sequence (when rendering is on): its joined trajectories, each
    /// step's AKR (role `step_akr`, in order) and the scene.
    pub(super) fn sequence_render(&mut self, s: &Sequence, traj: &str) -> Result<Option<String>, PlanError> {
        if !self.spec.settings.render.enabled {
            return Ok(None);
        }
        let mut inputs = vec![(stages::render::TRAJECTORIES, InputRef::Artefact(traj.to_string()))];
        let mut objects = Vec::new();
        for &k in &s.steps {
            let t = &self.spec.tasks[k];
            let (akr, _) = self.akr(t)?;
            inputs.push((stages::render::STEP_AKR, InputRef::Artefact(akr)));
            objects.push(t.object.clone());
        }
        inputs.extend(self.scene_inputs(&s.scene)?);
        // Names are parameters here, as a task's `placement` is: how the scene names the objects.
        let params = Params::new(
            json!({ "seed": task_seed(self.spec.seed, &s.id), "placements": objects }),
            Some(self.values.render.clone()),
        );
        Ok(Some(self.add(format!("render/{}", s.id), stages::render::KIND, params, inputs, false, s.place)?))
    }
}
