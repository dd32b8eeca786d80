//! Collision geometry: fitted spheres, signed distance fields, the planner's collision model and
//! the exact solids that certify what it plans.

pub mod collision;
pub mod esdf;
pub mod exact;
pub mod spheres;
