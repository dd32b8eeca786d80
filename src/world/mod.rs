//! The things a robot meets: procedural articulated and rigid objects, kitchens, scene files and
//! grasps.

pub(crate) mod grasp;
pub mod kitchen;
pub mod placement;
pub mod procgen;
pub mod rigid;
pub mod scene;
pub(crate) mod workspace;
