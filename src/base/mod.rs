//! What every domain library uses: the seeded random generator, poses as seven numbers, named
//! in-memory files, and whether a process still runs (for temp files killed runs left).

pub mod files;
pub mod pose;
pub(crate) mod process;
pub mod rng;
