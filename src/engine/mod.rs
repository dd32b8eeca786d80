//! The build engine: keys, the cache, the DAG, the executor and the stage abstraction. It knows
//! nothing of robots: a stage is a named, versioned function from input files to output files.

pub mod cache;
mod contain;
pub mod exec;
pub mod graph;
pub mod key;
pub(crate) mod progress;
pub mod stage;
