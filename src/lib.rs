//! automoma: a content-hashed build graph that turns robot descriptions, articulated objects and
//! scenes into datasets of whole-body mobile-manipulation trajectories.
//!
//! A pipeline file ([`pipeline`]) expands ([`plan`]) into a DAG of artefacts ([`graph`]), each
//! produced by a stage ([`stage`]) and keyed by a blake3 digest of what it depends on ([`key`]).
//! The executor ([`exec`]) builds what the cache ([`cache`]) lacks, in parallel. See
//! `ARCHITECTURE.md` for the map and the invariants.

pub mod akr;
pub mod bench;
pub mod cache;
pub mod collision;
pub mod dataset;
pub mod esdf;
pub mod exec;
pub mod fk;
pub mod gpu;
pub mod graph;
pub mod grasp;
pub mod ik;
pub mod key;
pub mod kinematics;
pub mod kitchen;
pub mod lerobot;
pub mod mcap_log;
pub mod mesh;
pub mod object;
pub mod pick;
pub mod pipeline;
pub mod plan;
pub mod problem;
pub mod procgen;
pub mod progress;
pub mod release;
pub mod render;
pub mod rigid;
pub mod rng;
pub mod robot;
pub mod scene;
pub mod sequence;
pub mod spheres;
pub mod stage;
pub mod switch;
pub mod trajopt;
