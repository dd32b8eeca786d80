//! Planning: problems over an AKR, IK, trajectory optimisation (CPU and GPU), grasp switching,
//! pick and place and multi-step sequences.

pub mod gpu;
pub mod ik;
pub mod pair;
pub mod pick;
pub mod postprocess;
pub mod problem;
pub mod sequence;
pub mod switch;
pub mod task;
pub mod trajectory;
pub mod trajopt;
