//! What a task's signed distance field holds and covers: the scene's solids above the floor,
//! without the task's own object and its sequence's other objects as the scene draws them; those
//! other objects instead at the states the task finds them in (every link a solid); the task
//! object's static links; and the box the field must cover (the object at its start and goal,
//! grown to the other objects so that transitions between a sequence's steps stay inside).
//!
//! Every closed shell of a mesh is its own solid (the field's sign test assumes closed solids).
//! Units: metres, radians.

use crate::model::kinematics::{KinematicsError, Model, Source};
use crate::model::mesh::TriMesh;
use crate::model::object::{ObjectError, merge};
use crate::world::placement::{Surface, placements_heading};
use crate::world::rigid::StablePose;
use crate::world::scene::Scene;
use nalgebra::{Isometry3, Point3};

/// Solids whose top is at or below this height (metres) are floor slabs, left out of fields: the
/// planner treats the floor as the plane z = 0, which the base stands on.
pub(crate) const FLOOR_TOP_M: f64 = 1e-3;

/// An axis-aligned box, `(lo, hi)`, world frame, metres.
pub(crate) type Aabb = (Point3<f64>, Point3<f64>);

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub(crate) enum WorkspaceError {
    #[error("scene `{scene}` places no object `{object}`")]
    NotPlaced { scene: String, object: String },
    #[error("joint `{joint}` of `{object}` is not a movable joint")]
    NotMovable { object: String, joint: String },
    #[error("object `{0}` has no collision geometry")]
    NoGeometry(String),
    #[error("scene `{scene}` has no surface `{to}` or `{to}_...` (it has: {has})")]
    NoSurface { scene: String, to: String, has: String },
    #[error("no room for `{object}` on surface `{to}` of scene `{scene}`")]
    NoRoom { scene: String, object: String, to: String },
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    #[error(transparent)]
    Object(#[from] ObjectError),
}

/// One closed shell of what a task's field holds, named.
#[derive(Clone, Debug)]
pub struct Obstacle {
    pub name: String,
    pub mesh: TriMesh,
    /// One of a sequence's other objects (not the scene's own).
    pub other: bool,
}

/// The surroundings of one task: a scene with some of its objects replaced.
pub(crate) struct Workspace<'a> {
    scene: &'a Scene,
    /// Objects whose drawing by the scene is left out: the task's and its sequence's others.
    except: Vec<String>,
    /// The sequence's other objects at their states: every link's closed shells, world frame,
    /// each named `<object>/<link>`.
    others: Vec<(String, TriMesh)>,
}

impl<'a> Workspace<'a> {
    /// The scene around the task's object `object` (left out: the task sees it through its AKR).
    pub(crate) fn new(scene: &'a Scene, object: &str) -> Workspace<'a> {
        Workspace { scene, except: vec![object.to_string()], others: Vec::new() }
    }

    /// Where the scene places `object`.
    pub(crate) fn placement(&self, object: &str) -> Result<Isometry3<f64>, WorkspaceError> {
        self.scene
            .placement(object)
            .copied()
            .ok_or_else(|| WorkspaceError::NotPlaced { scene: self.scene.name.clone(), object: object.to_string() })
    }

    /// Adds another object of the task's sequence where the scene places it, `joint` (if any)
    /// at `state` and its other joints at zero, every link a solid.
    pub(crate) fn add_other(
        &mut self,
        object: &str,
        model: &Model,
        joint: Option<&str>,
        state: f64,
    ) -> Result<(), WorkspaceError> {
        let at = self.placement(object)?;
        let mut q = vec![0.0; model.dof()];
        if let Some(j) = joint {
            q[active_index(model, object, j)?] = state;
        }
        for (li, m) in posed_links(model, &q, &at, &|_| true)? {
            let name = format!("{object}/{}", model.links[li].name);
            self.others.extend(m.shells().into_iter().map(|s| (name.clone(), s)));
        }
        self.except.push(object.to_string());
        Ok(())
    }

    /// The scene's solids that are obstacles (above the floor, the task's and the sequence's
    /// objects left out), then the sequence's other objects, each closed shell its own solid.
    pub(crate) fn obstacles(&self) -> Vec<TriMesh> {
        self.named_obstacles().into_iter().map(|o| o.mesh).collect()
    }

    /// [`Workspace::obstacles`] with their names: a scene solid's, an other object's
    /// `<object>/<link>`.
    pub(crate) fn named_obstacles(&self) -> Vec<Obstacle> {
        let mut solids: Vec<Obstacle> = self
            .scene
            .solids_except_all(&self.except)
            .filter(|s| s.mesh.bounds().is_some_and(|(_, top)| top.z > FLOOR_TOP_M))
            .flat_map(|s| s.mesh.shells().into_iter().map(|m| Obstacle { name: s.name.clone(), mesh: m, other: false }))
            .collect();
        solids.extend(self.others.iter().map(|(n, m)| Obstacle { name: n.clone(), mesh: m.clone(), other: true }));
        solids
    }

    /// The bounding boxes of [`Workspace::obstacles`]: one per scene solid (not per shell), then
    /// one per shell of the sequence's other objects.
    pub(crate) fn obstacle_boxes(&self) -> Vec<Aabb> {
        let scene = self
            .scene
            .solids_except_all(&self.except)
            .filter_map(|s| s.mesh.bounds())
            .filter(|(_, top)| top.z > FLOOR_TOP_M);
        scene.chain(self.others.iter().filter_map(|(_, m)| m.bounds())).collect()
    }

    /// `(lo, hi)` grown to cover the sequence's other objects.
    pub(crate) fn covering(&self, (mut lo, mut hi): Aabb) -> Aabb {
        for (_, m) in &self.others {
            if let Some((a, b)) = m.bounds() {
                lo = lo.inf(&a);
                hi = hi.sup(&b);
            }
        }
        (lo, hi)
    }

    /// A pick and place's goal: the rigid object (`mesh`, its `stable` poses) on a surface of the
    /// scene named `to` or `to_<anything>`, in its preferred stable pose turned to its heading
    /// where it rests (`place`), clear of every obstacle and of where it stands. Returns the
    /// surface's name and the pose.
    pub(crate) fn goal_placement(
        &self,
        object: &str,
        mesh: &TriMesh,
        stable: &[StablePose],
        to: &str,
        place: &Isometry3<f64>,
        seed: u64,
    ) -> Result<(String, Isometry3<f64>), WorkspaceError> {
        let scene = self.scene;
        let surfaces: Vec<Surface> = scene
            .surfaces
            .iter()
            .filter(|s| s.name == to || s.name.strip_prefix(to).is_some_and(|r| r.starts_with('_')))
            .cloned()
            .collect();
        if surfaces.is_empty() {
            let names: Vec<&str> = scene.surfaces.iter().map(|s| s.name.as_str()).collect();
            return Err(WorkspaceError::NoSurface {
                scene: scene.name.clone(),
                to: to.to_string(),
                has: if names.is_empty() { "none".into() } else { names.join(", ") },
            });
        }
        // Clear of every solid and of the object where it stands, so the goal is somewhere else.
        let mut obstacles = self.obstacle_boxes();
        obstacles.push(placed_bounds(mesh, place).ok_or_else(|| WorkspaceError::NoGeometry(object.into()))?);
        // The object keeps its heading (its yaw where it rests): the grasps that reach it from the
        // robot's side where it stands (through a cabinet's door, say) face the robot's side at the
        // goal too, where a random yaw would ask the hand to turn the object on the way.
        let heading = place.rotation.euler_angles().2;
        placements_heading(mesh, stable, &surfaces, &obstacles, 1, seed, Some(heading)).into_iter().next().ok_or_else(
            || WorkspaceError::NoRoom { scene: scene.name.clone(), object: object.to_string(), to: to.to_string() },
        )
    }
}

/// The configuration index of `joint`, which must be movable.
pub(crate) fn active_index(model: &Model, object: &str, joint: &str) -> Result<usize, WorkspaceError> {
    let ji = model.joint(joint)?;
    match model.joints[ji].source {
        Source::Active(qi) => Ok(qi),
        _ => Err(WorkspaceError::NotMovable { object: object.to_string(), joint: joint.to_string() }),
    }
}

/// Each link of `model` for which `keep` holds and that has collision geometry: its merged mesh
/// at configuration `q`, placed at `at` in the world.
pub(crate) fn posed_links(
    model: &Model,
    q: &[f64],
    at: &Isometry3<f64>,
    keep: &dyn Fn(usize) -> bool,
) -> Result<Vec<(usize, TriMesh)>, WorkspaceError> {
    let poses = model.fk(q)?;
    let mut out = Vec::new();
    for (li, l) in model.links.iter().enumerate().filter(|(li, _)| keep(*li)) {
        if let Some(mut m) = merge(&l.name, &l.collisions)? {
            m.transform(&(at * poses[li]));
            out.push((li, m));
        }
    }
    Ok(out)
}

/// The bounds of `mesh` placed at `at`.
pub(crate) fn placed_bounds(mesh: &TriMesh, at: &Isometry3<f64>) -> Option<Aabb> {
    let mut m = mesh.clone();
    m.transform(at);
    m.bounds()
}

/// The world bounds of every link of `model` placed at `at`, over the configurations `qs`.
pub(crate) fn swept_bounds(
    model: &Model,
    at: &Isometry3<f64>,
    qs: &[Vec<f64>],
) -> Result<Option<Aabb>, WorkspaceError> {
    let mut lo = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
    let mut hi = -lo;
    for q in qs {
        for (_, m) in posed_links(model, q, at, &|_| true)? {
            if let Some((a, b)) = m.bounds() {
                lo = lo.inf(&a);
                hi = hi.sup(&b);
            }
        }
    }
    Ok(lo.x.is_finite().then_some((lo, hi)))
}
