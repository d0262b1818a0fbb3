//! Umbrella crate of the sensorless salient-PMSM workspace.
//!
//! It re-exports the workspace's libraries under one name and hosts the top-level `examples/` and
//! `benches/`. Each library is also usable alone from crates.io; see the workspace README for the map.

pub use pmsm_model;
