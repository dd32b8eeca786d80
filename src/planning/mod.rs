//! Planning: problems over an AKR, IK, trajectory optimisation (CPU and GPU), grasp switching,
//! pick and place and multi-step sequences.

pub mod gpu;
pub mod ik;
pub mod pick;
pub mod problem;
pub mod sequence;
pub mod switch;
pub mod trajopt;
