//! Planning: problems over an AKR, IK, trajectory optimisation (CPU and GPU), grasp switching,
//! pick and place and multi-step sequences.

pub(crate) mod away;
pub mod certify;
#[cfg(test)]
pub(crate) mod fixture;
pub mod gpu;
pub(crate) mod ik;
pub mod kernel;
pub(crate) mod lm;
pub mod pair;
pub(crate) mod pick;
pub mod postprocess;
pub mod problem;
pub(crate) mod rescue;
pub(crate) mod sequence;
pub(crate) mod switch;
pub mod task;
pub mod trajectory;
pub mod trajopt;
pub(crate) mod walk;
