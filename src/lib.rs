//! automoma: a content-hashed build graph that turns robot descriptions, articulated objects and
//! scenes into datasets of whole-body mobile-manipulation trajectories.
//!
//! A pipeline file ([`pipeline`]) expands ([`plan`]) into a DAG of artefacts ([`graph`]), each
//! produced by a stage ([`stage`]) and keyed by a blake3 digest of what it depends on ([`key`]).
//! The executor ([`exec`]) builds what the cache ([`cache`]) lacks, in parallel. See
//! `ARCHITECTURE.md` for the map and the invariants.

pub mod base;
pub mod cli;
pub mod engine;
pub mod geometry;
pub mod model;
pub mod outputs;
pub mod pipeline;
pub mod plan;
pub mod planning;
pub mod stages;
pub mod world;
