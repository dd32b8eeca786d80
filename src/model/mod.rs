//! Kinematic and geometric models: URDF trees, batched FK, meshes, robots, scaled objects and
//! the augmented kinematic representation (AKR).

pub mod akr;
pub mod fk;
pub mod kinematics;
pub mod mesh;
pub mod object;
pub(crate) mod poses;
pub mod robot;
pub(crate) mod urdf;
