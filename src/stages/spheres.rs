//! `spheres/robot/<robot>` and `spheres/akr/...`: collision spheres per link and the
//! self-collision pairs ([`SPHERES_JSON`], a [`SphereSet`]). Parameter `of`: `robot` (input role
//! [`ROBOT`], a description TOML: its planning model is fitted, less its `skip_links`) or `akr`
//! (input role [`AKR`], an `akr` artefact: every link fitted once, pairs per grasp; a parameter
//! `carried_tolerance_m` fits a carried rigid object's links tighter); settings `[spheres]`.

use super::akr::{AKR_JSON, AkrRecord, urdf_file};
use super::{failed, input, pretty};
use crate::engine::stage::{Job, OutputDir, Stage, StageError, StageKind};
use crate::geometry::spheres::{self, Fit};
use crate::model::akr::OBJECT_PREFIX;
use crate::model::kinematics::Model;
use crate::model::robot::Robot;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;

pub(crate) use crate::geometry::spheres::SphereSet;

/// Fit tolerance of a carried rigid object's links (parameter `carried_tolerance_m`), metres.
pub(crate) use crate::geometry::collision::CARRIED_TOLERANCE_M;

pub(crate) const KIND: StageKind = StageKind::new("spheres");

/// Input role: the robot's description TOML.
pub(crate) const ROBOT: &str = "robot";
/// Input role: an `akr` artefact.
pub(crate) const AKR: &str = "akr";

/// The sphere set.
pub(crate) const SPHERES_JSON: &str = "spheres.json";

/// `[spheres]`: collision-sphere fitting.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpheresSettings {
    /// Voxel edge used to fit spheres, metres.
    pub(crate) voxel_size_m: f64,
    /// Inward offset of the surface before fitting, metres (keeps the fit conservative).
    pub(crate) shrink_m: f64,
    /// How far a sphere may stick out of its link's mesh, metres.
    pub(crate) tolerance_m: f64,
    /// Upper bound on spheres per link.
    pub(crate) max_per_link: u32,
    /// Configurations sampled to select self-collision pairs.
    pub(crate) self_collision_samples: u32,
}

impl Default for SpheresSettings {
    fn default() -> Self {
        let Fit { voxel_size_m, shrink_m, tolerance_m, max_per_link } = Fit::default();
        SpheresSettings { voxel_size_m, shrink_m, tolerance_m, max_per_link, self_collision_samples: 1000 }
    }
}

impl SpheresSettings {
    /// Allowed ranges (a fit tolerance under 5 mm needs link fields finer than their voxel
    /// budget; one over 10 cm is no collision model).
    pub(crate) fn bounds(&self) -> Vec<super::Bound> {
        use super::Bound;
        vec![
            Bound::new("voxel_size_m", self.voxel_size_m, 0.002, 0.1),
            Bound::new("shrink_m", self.shrink_m, 0.0, 0.05),
            Bound::new("tolerance_m", self.tolerance_m, 0.005, 0.1),
            Bound::new("max_per_link", self.max_per_link, 1.0, 1024.0),
            Bound::new("self_collision_samples", self.self_collision_samples, 1.0, 100_000.0),
        ]
    }

    /// How each link is fitted.
    pub fn fit(&self) -> Fit {
        Fit {
            voxel_size_m: self.voxel_size_m,
            shrink_m: self.shrink_m,
            tolerance_m: self.tolerance_m,
            max_per_link: self.max_per_link,
        }
    }
}

pub(crate) fn stage() -> Arc<dyn Stage> {
    Arc::new(Spheres)
}

struct Spheres;

impl Stage for Spheres {
    fn kind(&self) -> StageKind {
        KIND
    }
    fn version(&self) -> u32 {
        // 2: robots' `skip_links`. 3: robots' per-link `tolerance_m`.
        3
    }
    fn run(&self, job: &Job<'_>, out: &OutputDir) -> Result<(), StageError> {
        let of: String = job.param("of")?;
        let settings: SpheresSettings = job.param("settings")?;
        let (fit, samples) = (settings.fit(), settings.self_collision_samples as usize);
        let set = match of.as_str() {
            "robot" => {
                let r = Robot::load(&input(job, ROBOT)?.files[0].1).map_err(failed)?;
                spheres::robot_set(&r.planned, &r.sphere_skip, &r.sphere_tolerance, &r.home, &fit, samples)
            }
            "akr" => {
                let akr = input(job, AKR)?;
                let rec: AkrRecord = serde_json::from_slice(&akr.read(AKR_JSON)?).map_err(failed)?;
                let models = (0..rec.grasps.len())
                    .map(|g| Model::from_urdf_file(akr.file(&urdf_file(g))?).map_err(failed))
                    .collect::<Result<Vec<_>, _>>()?;
                // A carried (rigid) object is fitted tighter than the rest.
                let tolerance: BTreeMap<String, f64> = match job.param::<f64>("carried_tolerance_m") {
                    Ok(t) => models[0]
                        .links
                        .iter()
                        .filter(|l| l.name.starts_with(OBJECT_PREFIX))
                        .map(|l| (l.name.clone(), t))
                        .collect(),
                    Err(_) => BTreeMap::new(),
                };
                spheres::akr_set(&models, &rec.home, &fit, &tolerance, samples)
            }
            other => {
                return Err(StageError::Param {
                    name: "of".into(),
                    message: format!("expected `robot` or `akr`, found `{other}`"),
                });
            }
        }
        .map_err(failed)?;
        out.write(SPHERES_JSON, &pretty(&set)?)
    }
}
