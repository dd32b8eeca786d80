//! `dataset`: every valid trajectory of the pipeline as the dataset of `crate::outputs::dataset`
//! (Parquet tables, renders, assets, the card), plus the LeRobot and MCAP exports the settings ask
//! for. Inputs: every task's `trajectories`, `akr`, `esdf`, `scale_object` (and `render`) artefacts
//! and, for a generated scene, its `generate_scene` artefact, each with its stage's name as its
//! role; the robot and scene sources ([`ASSET`]) with their licences ([`LICENCE`]). Parameters
//! `pipeline`, `seed`, `tasks` (a JSON text of [`TaskParam`]s, found among the inputs by their
//! artefact ids) and settings `[dataset]`.

use super::akr::{AKR_JSON, AkrRecord};
use super::esdf::{ESDF_JSON, EsdfHeader};
use super::generate_scene::scene_file;
use super::trajectories::read_set;
use super::failed;
use crate::engine::stage::{
    InputArtefact, Job, OutputDir, Stage, StageError, StageKind, TALLY_FILE, add_counts, check_output_name,
};
use crate::model::akr::load_models;
use crate::outputs::dataset::{self as layout, source_dest};
use crate::outputs::writer::{WriteOptions, Writer};
use crate::outputs::episodes::{Collected, Renders, StepData, TaskData};
use crate::outputs::render::rig::RenderRecord;

/// The `tasks` parameter: what each task is and where its episodes come from.
pub(crate) use crate::outputs::episodes::{StepParam, TaskParam};
use crate::outputs::parquet::{DatasetError, read_parquet};
use crate::outputs::lerobot;
use crate::planning::sequence::grasps_of_step;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

pub const KIND: StageKind = StageKind::new("dataset");

/// Input role: a robot or scene source file, shipped under `assets/`.
pub(crate) const ASSET: &str = "asset";
/// Input role: a licence or provenance note of a shipped source's folder.
pub(crate) const LICENCE: &str = "licence";

/// Output formats of the dataset.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum Format {
    Parquet,
    Lerobot,
    /// LeRobot v2.1 with GR00T's `modality.json` (`lerobot_v21` in the pipeline).
    #[serde(rename = "lerobot_v21")]
    LerobotV21,
    Mcap,
    /// robomimic HDF5.
    Hdf5,
    /// DP3's zarr point clouds (needs `[render] stride = 1`).
    Zarr,
}

/// `[dataset]`: what the dataset stage writes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DatasetSettings {
    pub(crate) formats: Vec<Format>,
    /// Frames per second of exported episodes; must be `1 / [trajopt] dt_s`.
    pub(crate) fps: f64,
    /// Steps files are closed once their size passes this, megabytes.
    pub(crate) file_target_mb: u32,
    /// zstd level of every Parquet file (1 fastest; higher levels give smaller files slower).
    pub zstd_level: i32,
}

impl Default for DatasetSettings {
    fn default() -> Self {
        DatasetSettings { formats: vec![Format::Parquet], fps: 20.0, file_target_mb: 128, zstd_level: 1 }
    }
}

impl DatasetSettings {
    pub(crate) fn bounds(&self) -> Vec<super::Bound> {
        use super::Bound;
        vec![
            Bound::new("fps", self.fps, 1.0, 1000.0),
            Bound::new("file_target_mb", self.file_target_mb, 1.0, 4096.0),
            Bound::new("zstd_level", self.zstd_level, 1.0, 22.0),
        ]
    }
}

impl From<DatasetError> for StageError {
    fn from(e: DatasetError) -> StageError {
        match e {
            DatasetError::Io { path, source } => StageError::Io { path, source },
            e => StageError::Failed(e.to_string()),
        }
    }
}

pub(crate) fn stage() -> Arc<dyn Stage> {
    Arc::new(Dataset)
}

struct Dataset;

impl Stage for Dataset {
    fn kind(&self) -> StageKind {
        KIND
    }
    fn version(&self) -> u32 {
        // 4: sequences; the steps' `step` and the episodes' `step_akr_urdfs` columns. 5: the
        // exact certificate's columns and card, groups by meaning and unit, no tally files.
        // 6: MCAP camera calibrations, raw 16UC1 depth, log times from 2026-01-01. 7: LeRobot's
        // per-episode statistics (meta/episodes stats/*) and stats.json aggregated from them.
        // 8: LeRobot's state is the robot's joints and the gripper, the object's joints and the
        // handle's pose its environment state, the action the next state. 9: a pick and place's
        // `object_goal_placement` is the placement each episode reached (a can's free turn).
        9
    }
    fn run(&self, job: &Job<'_>, out: &OutputDir) -> Result<(), StageError> {
        let settings: DatasetSettings = job.param("settings")?;
        let text: String = job.param("tasks")?;
        let params: Vec<TaskParam<'static>> = serde_json::from_str(&text)
            .map_err(|e| StageError::Param { name: "tasks".into(), message: e.to_string() })?;
        let mut c = Collected::new(job.param("pipeline")?, job.param("seed")?, settings.fps);
        // First pass, a task at a time: the groups (named once all are known) and the render
        // records of their tasks, which decide LeRobot's image features.
        let mut records: Vec<Vec<Option<RenderRecord>>> = Vec::new();
        for p in &params {
            let task = read(job, p.clone(), false)?;
            if let Some(g) = c.plan(&task)? {
                records.resize_with(records.len().max(g + 1), Vec::new);
                records[g].push(read_render_record(job, p)?);
            }
        }
        c.name_groups();
        let cameras = records.iter().map(|r| lerobot::per_frame_cameras(r.iter().map(Option::as_ref))).collect();
        // Second pass: each task read, its episodes derived and written, then dropped.
        let root = out.root();
        let opts = WriteOptions {
            target_bytes: settings.file_target_mb as u64 * 1024 * 1024,
            level: settings.zstd_level,
            lerobot: settings.formats.contains(&Format::Lerobot),
            lerobot_v21: settings.formats.contains(&Format::LerobotV21),
            mcap: settings.formats.contains(&Format::Mcap),
            hdf5: settings.formats.contains(&Format::Hdf5),
            zarr: settings.formats.contains(&Format::Zarr),
        };
        let mut w = Writer::new(root, &c, &params, cameras, &opts);
        let mut validity = serde_json::json!({});
        for p in params {
            let task = read(job, p, true)?;
            add_counts(&mut validity, &layout::validity_of(&task));
            c.add(task)?;
            w.add(&c)?;
            c.next_window();
        }
        copy_assets(job, root)?;
        w.finish(&c, validity, Default::default())?;
        Ok(())
    }
}

/// The input whose label (artefact id or source label) is `label`.
fn input<'a>(job: &'a Job<'_>, label: &str) -> Result<&'a InputArtefact, StageError> {
    job.inputs
        .iter()
        .find(|i| i.label == label)
        .ok_or_else(|| StageError::MissingInput { input: job.id.into(), file: label.into() })
}

/// A task (or a sequence) with its renders when `renders`.
fn read(job: &Job<'_>, param: TaskParam<'static>, renders: bool) -> Result<TaskData, StageError> {
    let mut t = if param.steps.is_empty() { read_task(job, param)? } else { read_sequence(job, param)? };
    if renders {
        t.render = read_renders(job, &t.param)?;
    }
    Ok(t)
}

/// An `akr` artefact's record and folder.
fn read_akr(job: &Job<'_>, id: &str) -> Result<(AkrRecord, std::path::PathBuf), StageError> {
    let akr = input(job, id)?;
    let record: AkrRecord = serde_json::from_slice(&akr.read(AKR_JSON)?).map_err(|e| failed(format!("{id}: {e}")))?;
    Ok((record, akr.file(AKR_JSON)?.parent().unwrap_or(Path::new(".")).to_path_buf()))
}

/// Where an `esdf` artefact places the object at the start and at the end.
fn placements(job: &Job<'_>, id: &str) -> Result<([f64; 7], [f64; 7]), StageError> {
    let header: EsdfHeader =
        serde_json::from_slice(&input(job, id)?.read(ESDF_JSON)?).map_err(|e| failed(format!("{id}: {e}")))?;
    Ok((header.placement, header.goal_placement.unwrap_or(header.placement)))
}

/// A task of one object: its trajectories, AKR, placements, scene and renders.
fn read_task(job: &Job<'_>, param: TaskParam<'static>) -> Result<TaskData, StageError> {
    let traj = input(job, &param.trajectories)?;
    let set = read_set(traj)?;
    let (record, akr_dir) = read_akr(job, &param.akr)?;
    let (placement, goal_placement) = placements(job, &param.esdf)?;
    let scene_path = scene_file(input(job, &param.scene_file)?)?.to_path_buf();
    let models = load_models(&akr_dir, set.trajectories.iter().flat_map(|t| t.grasps_used()))
        .map_err(|e| failed(format!("{}: {e}", param.akr)))?;
    let lineage_digest = traj.digest.to_string();
    Ok(TaskData {
        param,
        record,
        akr_dir,
        models,
        placement,
        goal_placement,
        set,
        lineage_digest,
        scene_path,
        render: None,
        steps: Vec::new(),
    })
}

/// A sequence (`param.steps`): its joined trajectories and every step's AKR and placements; the
/// task's AKR is its first step's, its placements its last step's.
fn read_sequence(job: &Job<'_>, param: TaskParam<'static>) -> Result<TaskData, StageError> {
    let traj = input(job, &param.trajectories)?;
    let set = read_set(traj)?;
    let scene_path = scene_file(input(job, &param.scene_file)?)?.to_path_buf();
    let mut steps = Vec::new();
    for (k, sp) in param.steps.iter().enumerate() {
        let (record, akr_dir) = read_akr(job, &sp.akr)?;
        let (placement, goal_placement) = placements(job, &sp.esdf)?;
        let models = load_models(&akr_dir, grasps_of_step(&set.trajectories, k))
            .map_err(|e| failed(format!("{}: {e}", sp.akr)))?;
        steps.push(StepData { record, akr_dir, models, placement, goal_placement });
    }
    let first = steps.first().ok_or_else(|| failed(format!("{}: a sequence without steps", param.trajectories)))?;
    let (record, akr_dir, models) = (first.record.clone(), first.akr_dir.clone(), first.models.clone());
    let last = steps.last().expect("steps");
    let (placement, goal_placement) = (last.placement, last.goal_placement);
    let lineage_digest = traj.digest.to_string();
    Ok(TaskData {
        param,
        record,
        akr_dir,
        models,
        placement,
        goal_placement,
        set,
        lineage_digest,
        scene_path,
        render: None,
        steps,
    })
}

/// A task's `render` artefact, when it was rendered.
fn read_renders(job: &Job<'_>, param: &TaskParam<'_>) -> Result<Option<Renders>, StageError> {
    let Some(id) = &param.render else { return Ok(None) };
    let r = input(job, id)?;
    let rows = read_parquet(r.file(super::render::RENDER_PARQUET)?)?;
    let record_bytes = r.read(super::render::RENDER_JSON)?;
    let record: RenderRecord = serde_json::from_slice(&record_bytes).map_err(|e| failed(format!("{id}: {e}")))?;
    let video = match record.video {
        Some(_) => read_parquet(r.file(super::render::VIDEO_PARQUET)?)?,
        None => Vec::new(),
    };
    Ok(Some(Renders::new(rows, record, record_bytes, video)))
}

/// A task's `render.json`, when it was rendered.
fn read_render_record(job: &Job<'_>, param: &TaskParam<'_>) -> Result<Option<RenderRecord>, StageError> {
    let Some(id) = &param.render else { return Ok(None) };
    let bytes = input(job, id)?.read(super::render::RENDER_JSON)?;
    serde_json::from_slice(&bytes).map(Some).map_err(|e| failed(format!("{id}: {e}")))
}

/// Copies every asset input into `root/assets/` (sources by label, artefacts by id).
fn copy_assets(job: &Job<'_>, root: &Path) -> Result<(), StageError> {
    let shipped = [super::akr::KIND, super::scale_object::KIND, super::generate_object::KIND, super::generate_scene::KIND];
    for i in job.inputs {
        let dest = match (i.role.as_str(), i.stage) {
            (ASSET | LICENCE, None) => vec![(source_dest(&i.label), i.files.first().map(|f| f.1.clone()))],
            // An artefact's run-report counts are not an asset.
            (_, Some(k)) if shipped.contains(&k) => i
                .files
                .iter()
                .filter(|(n, _)| n != TALLY_FILE)
                .map(|(n, p)| (format!("assets/{}/{n}", i.label), Some(p.clone())))
                .collect(),
            _ => continue,
        };
        for (rel, src) in dest {
            let Some(src) = src else { continue };
            check_output_name(&rel)?;
            let to = root.join(&rel);
            if let Some(d) = to.parent() {
                std::fs::create_dir_all(d).map_err(|e| StageError::io(d, e))?;
            }
            let bytes = std::fs::read(&src).map_err(|e| StageError::io(&src, e))?;
            std::fs::write(&to, bytes).map_err(|e| StageError::io(&to, e))?;
        }
    }
    Ok(())
}
