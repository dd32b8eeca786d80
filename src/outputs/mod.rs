//! What leaves automoma: the Parquet dataset, LeRobot and MCAP exports, renders and releases.

pub mod dataset;
pub mod episodes;
pub(crate) mod foxglove;
pub(crate) mod hdf5;
pub(crate) mod lerobot;
pub(crate) mod mcap_log;
pub mod parquet;
pub mod release;
pub mod render;
pub(crate) mod rerender;
pub(crate) mod stats;
pub mod synthetic;
pub mod tables;
pub mod video;
pub mod writer;
pub(crate) mod zarr;
