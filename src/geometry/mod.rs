//! Collision geometry: fitted spheres, signed distance fields and the planner's collision model.

pub mod collision;
pub mod esdf;
pub mod spheres;
