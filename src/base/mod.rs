//! What every domain library uses: the seeded random generator, poses as seven numbers and named
//! in-memory files.

pub mod files;
pub mod pose;
pub mod rng;
