//! The dataset in memory, as every writer (the Parquet tables, LeRobot, MCAP) reads it: the
//! tasks as the plan describes them ([`TaskParam`]), each with its AKR and trajectories
//! ([`TaskData`]), the groups (one robot with one state size) and the episodes (one per valid
//! trajectory) with their derived poses.
//!
//! Invariants: episodes are in task order (the pipeline's), then trajectory order; every pose is
//! `[x, y, z, qw, qx, qy, qz]` in the world frame.

use crate::base::pose::pose7;
use crate::model::akr::AkrRecord;
use crate::model::kinematics::Model;
use crate::model::poses::{SequencePoses, sequence_name, trajectory_poses};
use crate::outputs::parquet::DatasetError;
use crate::planning::trajectory::{StepLayout, Trajectory, TrajectorySet};
use arrow_array::RecordBatch;
use serde::{Deserialize, Serialize};
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Text of a [`TaskParam`]: borrowed from the pipeline where the plan writes it, owned where
/// the dataset stage reads it back.
pub(crate) type Text<'a> = Cow<'a, str>;

/// One task as the plan describes it to the dataset stage (the stage's `tasks` parameter):
/// what the task is, and the artefacts and sources its episodes come from.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TaskParam<'a> {
    pub(crate) id: Text<'a>,
    pub(crate) name: Text<'a>,
    pub(crate) kind: Text<'a>,
    pub(crate) robot: Text<'a>,
    pub(crate) object: Text<'a>,
    pub(crate) scene: Text<'a>,
    pub(crate) joint: Text<'a>,
    pub(crate) handle: Text<'a>,
    pub(crate) start: f64,
    pub(crate) goal: f64,
    /// `pick_place`: the target surface (name or prefix) as the pipeline gives it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) to: Option<Text<'a>>,
    pub(crate) trajectories: Text<'a>,
    pub(crate) render: Option<Text<'a>>,
    pub(crate) akr: Text<'a>,
    pub(crate) esdf: Text<'a>,
    pub(crate) scaled_object: Text<'a>,
    pub(crate) robot_file: Text<'a>,
    /// A source label, or the id of a `generate_scene` artefact when `scene_generated`.
    pub(crate) scene_file: Text<'a>,
    #[serde(default)]
    pub(crate) scene_generated: bool,
    /// A sequence's steps, in order (empty for other tasks).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub(crate) steps: Vec<StepParam<'a>>,
}

/// One step of a sequence as the plan describes it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(crate) struct StepParam<'a> {
    pub(crate) kind: Text<'a>,
    pub(crate) object: Text<'a>,
    pub(crate) joint: Text<'a>,
    pub(crate) handle: Text<'a>,
    pub(crate) start: f64,
    pub(crate) goal: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) to: Option<Text<'a>>,
    pub(crate) akr: Text<'a>,
    pub(crate) esdf: Text<'a>,
    pub(crate) scaled_object: Text<'a>,
}

/// A task of one object as a sentence.
fn sentence(kind: &str, object: &str, joint: &str, handle: &str, start: f64, goal: f64, to: Option<&str>) -> String {
    match to {
        Some(to) => format!("pick up the {object} and place it on the {to}"),
        None => format!("{kind} the {handle} of the {object} ({joint} from {start} to {goal})"),
    }
}

impl TaskParam<'_> {
    /// The task as a sentence, which is what LeRobot calls a task; a sequence's steps joined by
    /// ", then ".
    pub(crate) fn instruction(&self) -> String {
        if !self.steps.is_empty() {
            return self
                .steps
                .iter()
                .map(|s| sentence(&s.kind, &s.object, &s.joint, &s.handle, s.start, s.goal, s.to.as_deref()))
                .collect::<Vec<_>>()
                .join(", then ");
        }
        sentence(&self.kind, &self.object, &self.joint, &self.handle, self.start, self.goal, self.to.as_deref())
    }
}

/// One step of a sequence task, read.
pub struct StepData {
    pub(crate) record: AkrRecord,
    pub(crate) akr_dir: PathBuf,
    /// Per grasp the step uses, its AKR model.
    pub(crate) models: BTreeMap<usize, Model>,
    pub(crate) placement: [f64; 7],
    pub(crate) goal_placement: [f64; 7],
}

/// What one task contributes: its description, its AKR and its trajectories.
pub struct TaskData {
    pub param: TaskParam<'static>,
    pub record: AkrRecord,
    /// The AKR's folder (its URDFs and meshes) and per grasp its model, where used.
    pub akr_dir: PathBuf,
    pub models: BTreeMap<usize, Model>,
    /// The object's root pose in the world, `[x, y, z, qw, qx, qy, qz]`.
    pub placement: [f64; 7],
    /// Where the root ends: a pick and place's goal placement, else `placement`.
    pub goal_placement: [f64; 7],
    pub set: TrajectorySet,
    pub lineage_digest: String,
    pub scene_path: PathBuf,
    /// The task's renders (`render.parquet` rows and `render.json`), when rendered.
    pub render: Option<Renders>,
    /// A sequence's steps (empty for other tasks); `record`, `akr_dir` and `models` are then
    /// its first step's, `placement` and `goal_placement` its last step's.
    pub steps: Vec<StepData>,
}

impl TaskData {
    /// Where episode `e`'s object root ends: for a task that moves it (a pick and place, or a
    /// sequence whose last step is one: its goal placement differs from its placement) its pose
    /// at the last sample, the placement actually reached (a can's turn at its goal is the
    /// planner's choice); else its placement.
    pub(crate) fn reached_placement(&self, e: &Episode) -> [f64; 7] {
        match e.tip.last() {
            Some(end) if self.goal_placement != self.placement => *end,
            _ => self.goal_placement,
        }
    }
}

/// A task's `render` artefact, read.
pub struct Renders {
    pub(crate) rows: Vec<RecordBatch>,
    pub(crate) record: crate::outputs::render::rig::RenderRecord,
    pub(crate) record_bytes: Vec<u8>,
    /// `(trajectory, frame_index, camera)` to `(batch, row)` in `rows`, built once on reading.
    pub(crate) shots: std::collections::HashMap<(i32, i64, String), (usize, usize)>,
    /// `video.parquet`'s rows (with `[render] video`).
    pub(crate) video: Vec<RecordBatch>,
    /// `(trajectory, camera)` to its clip's `(batch, row)` in `video`, frame by frame.
    pub(crate) clips: std::collections::HashMap<(i32, String), Vec<(usize, usize)>>,
}

impl Renders {
    /// A task's renders from its `render.parquet` rows, its `render.json` (parsed and as bytes)
    /// and its `video.parquet` rows (empty without video).
    pub(crate) fn new(
        rows: Vec<RecordBatch>,
        record: crate::outputs::render::rig::RenderRecord,
        record_bytes: Vec<u8>,
        video: Vec<RecordBatch>,
    ) -> Renders {
        let mut r = Renders { rows, record, record_bytes, shots: Default::default(), video, clips: Default::default() };
        r.shots = r.index().into_iter().map(|(t, f, cam, b, row)| ((t, f, cam), (b, row))).collect();
        for (bi, b) in r.video.iter().enumerate() {
            let (Some(tr), Some(fr), Some(cam)) =
                (int32(b, "trajectory"), int64(b, "frame_index"), string(b, "camera"))
            else {
                continue;
            };
            for row in 0..b.num_rows() {
                let clip = r.clips.entry((tr.value(row), cam.value(row).to_string())).or_default();
                // Frames in order; a gap leaves the clip short, which its users report.
                if fr.value(row) == clip.len() as i64 {
                    clip.push((bi, row));
                }
            }
        }
        r
    }

    /// A clip frame's sample bytes and whether it is a key frame.
    pub(crate) fn clip_sample(&self, b: usize, row: usize) -> (&[u8], bool) {
        let batch = &self.video[b];
        let bytes = batch
            .column_by_name("sample")
            .and_then(|c| c.as_any().downcast_ref::<arrow_array::BinaryArray>())
            .map(|a| a.value(row))
            .unwrap_or_default();
        let key = batch
            .column_by_name("key_frame")
            .and_then(|c| c.as_any().downcast_ref::<arrow_array::BooleanArray>())
            .is_some_and(|a| a.value(row));
        (bytes, key)
    }

    /// `(trajectory, frame_index, camera, batch, row)` of every rendered image, in file order.
    pub(crate) fn index(&self) -> Vec<(i32, i64, String, usize, usize)> {
        let mut out = Vec::new();
        for (bi, b) in self.rows.iter().enumerate() {
            if let (Some(tr), Some(fr), Some(cam)) =
                (int32(b, "trajectory"), int64(b, "frame_index"), string(b, "camera"))
            {
                for r in 0..b.num_rows() {
                    out.push((tr.value(r), fr.value(r), cam.value(r).to_string(), bi, r));
                }
            }
        }
        out
    }
}

/// One robot with one state layout and meaning: every state dimension of a group is one named
/// joint in one unit across all its episodes (a door's angle and a drawer's travel are never
/// one column).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Group {
    pub name: String,
    pub robot: String,
    pub joints: Vec<String>,
    /// Per state dimension, its unit: `m` (prismatic) or `rad` (revolute).
    pub units: Vec<String>,
    pub base: usize,
    pub arm: usize,
    pub object: usize,
}

/// The unit of every active joint of `m`, in configuration order: `m` for a prismatic joint,
/// `rad` for the others.
pub(crate) fn units_of(m: &Model) -> Vec<String> {
    use crate::model::kinematics::JointKind;
    m.active.iter().map(|&j| if m.joints[j].kind == JointKind::Prismatic { "m" } else { "rad" }.to_string()).collect()
}

/// One episode: a valid trajectory with its derived poses.
pub struct Episode {
    pub index: usize,
    pub task: usize,
    pub group: usize,
    /// Index into the task's `set.trajectories`.
    pub trajectory: usize,
    pub ee: Vec<[f64; 7]>,
    pub tip: Vec<[f64; 7]>,
    /// The grasped link's world pose per sample (a sequence: the current step's handle; a
    /// rigid object's: the object's).
    pub handle: Vec<[f64; 7]>,
}

/// What the writers take: the dataset's head (pipeline, seed, fps, every group) and a window of
/// its tasks with their episodes. The dataset stage reads one task at a time into the window and
/// hands it to the writers (`crate::outputs::writer::Writer`), so memory does not grow with the
/// number of episodes; the groups are planned ([`Collected::plan`]) and named beforehand.
pub struct Collected {
    pub pipeline: String,
    pub seed: u64,
    pub fps: f64,
    /// The window's tasks; an episode's `task` indexes them.
    pub tasks: Vec<TaskData>,
    pub groups: Vec<Group>,
    /// The window's episodes, their `index` counted over the whole dataset.
    pub episodes: Vec<Episode>,
    /// Episodes before the window.
    pub(crate) episodes_before: usize,
}

impl Collected {
    pub(crate) fn trajectory(&self, e: &Episode) -> &Trajectory {
        &self.tasks[e.task].set.trajectories[e.trajectory]
    }

    /// The group of `robot` whose state is `joints` in `units` (base `base`, arm `arm`, the rest
    /// the object's), added if there is none yet and `plan` says so.
    fn group(
        &mut self,
        robot: &str,
        joints: &[String],
        units: Vec<String>,
        base: usize,
        arm: usize,
        plan: bool,
    ) -> Result<usize, DatasetError> {
        if let Some(g) = self.groups.iter().position(|g| g.robot == robot && g.joints == joints && g.units == units) {
            return Ok(g);
        }
        if !plan {
            return Err(DatasetError::Input {
                what: robot.to_string(),
                message: format!("no group planned for the state {joints:?}"),
            });
        }
        self.groups.push(Group {
            name: String::new(),
            robot: robot.to_string(),
            joints: joints.to_vec(),
            units,
            base,
            arm,
            object: joints.len() - base - arm,
        });
        Ok(self.groups.len() - 1)
    }

    /// Every trajectory of `id`'s `set` must carry its exact-geometry certificate.
    fn check_certified(id: &str, set: &TrajectorySet) -> Result<(), DatasetError> {
        if let Some(k) = set.trajectories.iter().position(|t| t.exact.is_none()) {
            return Err(DatasetError::Input {
                what: id.to_string(),
                message: format!("trajectory {k} has no exact-geometry certificate"),
            });
        }
        Ok(())
    }

    /// The dataset's `fps` must be 1 / the trajectories' `dt_s` (`id`'s set).
    fn check_fps(&self, id: &str, set: &TrajectorySet) -> Result<(), DatasetError> {
        if (set.dt_s * self.fps - 1.0).abs() > 1e-9 {
            return Err(DatasetError::Input {
                what: "settings.fps".into(),
                message: format!("{} fps, but {id} has dt {} s", self.fps, set.dt_s),
            });
        }
        Ok(())
    }

    /// A dataset of pipeline `pipeline` (seed `seed`) at `fps`, with no groups or tasks yet.
    pub(crate) fn new(pipeline: String, seed: u64, fps: f64) -> Collected {
        Collected {
            pipeline,
            seed,
            fps,
            tasks: Vec::new(),
            groups: Vec::new(),
            episodes: Vec::new(),
            episodes_before: 0,
        }
    }

    /// Empties the window, keeping the count of its episodes.
    pub(crate) fn next_window(&mut self) {
        self.episodes_before += self.episodes.len();
        self.tasks.clear();
        self.episodes.clear();
    }

    /// The first pass: the group `t`'s episodes will go to, added if new (`None`: `t` has no
    /// trajectories); checks what [`Collected::add`] checks.
    pub(crate) fn plan(&mut self, t: &TaskData) -> Result<Option<usize>, DatasetError> {
        self.group_of(t, true)
    }

    fn group_of(&mut self, t: &TaskData, plan: bool) -> Result<Option<usize>, DatasetError> {
        let id = t.param.trajectories.clone();
        let failed = |e: &dyn std::fmt::Display| DatasetError::Input { what: id.to_string(), message: e.to_string() };
        self.check_fps(&id, &t.set)?;
        Self::check_certified(&id, &t.set)?;
        if t.set.trajectories.is_empty() {
            // No episodes: no group either.
            return Ok(None);
        }
        if t.steps.is_empty() {
            let model = t.models.values().next().ok_or_else(|| failed(&"no AKR model"))?;
            let units = units_of(model);
            return self.group(&t.param.robot, &t.record.joints, units, t.record.base, t.record.arm, plan).map(Some);
        }
        if t.set.steps.len() != t.param.steps.len() {
            return Err(failed(&format!("{} step layouts for {} steps", t.set.steps.len(), t.param.steps.len())));
        }
        // The robot's joints, then each step's object joints under the object's name.
        let joints: Vec<String> = t
            .set
            .joints
            .iter()
            .map(|j| {
                let named = j
                    .strip_prefix("step")
                    .and_then(|r| r.split_once('/'))
                    .and_then(|(k, rest)| Some((t.param.steps.get(k.parse::<usize>().ok()?)?, rest)));
                match named {
                    Some((sp, rest)) => sequence_name(&sp.object, rest),
                    None => j.clone(),
                }
            })
            .collect();
        // The robot's units from the first step's AKR, then each step's object joints'.
        let mut units = Vec::new();
        for (k, sd) in t.steps.iter().enumerate() {
            let m = sd.models.values().next().ok_or_else(|| failed(&format!("step {k} holds no grasp")))?;
            let u = units_of(m);
            let r = sd.record.base + sd.record.arm;
            units.extend_from_slice(if k == 0 { &u[..] } else { &u[r..] });
        }
        if units.len() != joints.len() {
            return Err(failed(&format!("{} units for {} joints", units.len(), joints.len())));
        }
        let (base, arm) = (t.steps[0].record.base, t.steps[0].record.arm);
        self.group(&t.param.robot, &joints, units, base, arm, plan).map(Some)
    }

    /// Adds a task (or a sequence, when `t.steps` is not empty) to the window and derives its
    /// episodes: one per trajectory, with the TCP's and the tip's world pose at every sample.
    /// Its group must have been planned.
    pub(crate) fn add(&mut self, t: TaskData) -> Result<(), DatasetError> {
        let id = t.param.trajectories.clone();
        let failed = |e: &dyn std::fmt::Display| DatasetError::Input { what: id.to_string(), message: e.to_string() };
        let task = self.tasks.len();
        let Some(group) = self.group_of(&t, false)? else {
            self.tasks.push(t);
            return Ok(());
        };
        let first = self.episodes_before + self.episodes.len();
        if t.steps.is_empty() {
            for (k, tr) in t.set.trajectories.iter().enumerate() {
                let m = &t.models[&tr.grasp];
                let link = |name: &str| m.link(name).map_err(|e| failed(&e));
                let (tcp, tip, handle) =
                    (link(&t.record.tcp_link)?, link(&t.record.tip_link)?, link(&t.record.handle_link)?);
                let len = tr.positions.len();
                let (mut ee, mut tp, mut hp) =
                    (Vec::with_capacity(len), Vec::with_capacity(len), Vec::with_capacity(len));
                // Through a grasp switch the object stands still while released.
                for poses in
                    trajectory_poses(&t.models, &tr.grasp_per_sample(), &tr.positions).map_err(|e| failed(&e))?
                {
                    ee.push(pose7(&poses[tcp]));
                    tp.push(pose7(&poses[tip]));
                    hp.push(pose7(&poses[handle]));
                }
                self.episodes.push(Episode { index: first + k, task, group, trajectory: k, ee, tip: tp, handle: hp });
            }
        } else {
            // The TCP (a robot link) and each step's tip (its object's ground link) among the
            // episode's links.
            let tcp_name = &t.steps[0].record.tcp_link;
            let named = |f: &dyn Fn(&AkrRecord) -> &str| -> Vec<String> {
                t.steps.iter().zip(&t.param.steps).map(|(sd, sp)| sequence_name(&sp.object, f(&sd.record))).collect()
            };
            let (tips, handles) = (named(&|r| &r.tip_link), named(&|r| &r.handle_link));
            for (ti, tr) in t.set.trajectories.iter().enumerate() {
                let (links, poses) =
                    sequence_poses(&t.steps, &t.param.steps, &t.set.steps, tr).map_err(|e| failed(&e))?;
                let tcp = links
                    .iter()
                    .position(|l| &l.name == tcp_name)
                    .ok_or_else(|| failed(&format!("no link `{tcp_name}`")))?;
                let at = |names: &[String]| -> Result<Vec<usize>, DatasetError> {
                    names
                        .iter()
                        .map(|n| {
                            links.iter().position(|l| &l.name == n).ok_or_else(|| failed(&format!("no link `{n}`")))
                        })
                        .collect()
                };
                let (tip_at, handle_at) = (at(&tips)?, at(&handles)?);
                let step_of = tr.step_per_sample();
                let ee = poses.iter().map(|p| pose7(&p[tcp])).collect();
                let tip = poses.iter().zip(&step_of).map(|(p, &k)| pose7(&p[tip_at[k]])).collect();
                let handle = poses.iter().zip(&step_of).map(|(p, &k)| pose7(&p[handle_at[k]])).collect();
                self.episodes.push(Episode { index: first + ti, task, group, trajectory: ti, ee, tip, handle });
            }
        }
        self.tasks.push(t);
        Ok(())
    }

    /// Names the groups: a robot's name, or for a robot with several groups
    /// `<robot>-<its object joints>` (`+` between them, `.` for a sequence's `/`; `rigid` when
    /// it has none), with `-<k>` after a name taken already. Call once every task is planned.
    pub(crate) fn name_groups(&mut self) {
        let mut taken = std::collections::BTreeSet::new();
        for i in 0..self.groups.len() {
            let g = &self.groups[i];
            let shared = self.groups.iter().filter(|h| h.robot == g.robot).count() > 1;
            let mut name = if shared {
                let joints: Vec<String> = g.joints[g.base + g.arm..]
                    .iter()
                    .map(|j| j.strip_prefix(crate::model::akr::OBJECT_PREFIX).unwrap_or(j).replace('/', "."))
                    .collect();
                let what = if joints.is_empty() { "rigid".to_string() } else { joints.join("+") };
                format!("{}-{what}", g.robot)
            } else {
                g.robot.clone()
            };
            if taken.contains(&name) {
                name = (2..).map(|k| format!("{name}-{k}")).find(|n| !taken.contains(n)).expect("a free name");
            }
            taken.insert(name.clone());
            self.groups[i].name = name;
        }
    }
}

/// Every link of a sequence's episode posed per sample ([`crate::model::poses::sequence_poses`]).
pub(crate) fn sequence_poses(
    steps: &[StepData],
    params: &[StepParam<'_>],
    layouts: &[StepLayout],
    t: &Trajectory,
) -> Result<SequencePoses, String> {
    crate::planning::sequence::episode_poses(&by_step(steps, params), layouts, t)
}

/// Each step's AKR models and object name, as [`crate::model::poses::sequence_poses`] takes them.
pub(crate) fn by_step<'a>(
    steps: &'a [StepData],
    params: &'a [StepParam<'_>],
) -> Vec<(&'a BTreeMap<usize, Model>, &'a str)> {
    steps.iter().zip(params).map(|(s, p)| (&s.models, &*p.object)).collect()
}

fn int32<'b>(b: &'b RecordBatch, name: &str) -> Option<&'b arrow_array::Int32Array> {
    b.column_by_name(name).and_then(|c| c.as_any().downcast_ref())
}
fn int64<'b>(b: &'b RecordBatch, name: &str) -> Option<&'b arrow_array::Int64Array> {
    b.column_by_name(name).and_then(|c| c.as_any().downcast_ref())
}
fn string<'b>(b: &'b RecordBatch, name: &str) -> Option<&'b arrow_array::StringArray> {
    b.column_by_name(name).and_then(|c| c.as_any().downcast_ref())
}
