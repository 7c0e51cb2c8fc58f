//! The map and the rules every CoordField process shares: plane geometry, seeded random
//! streams, the seeded city (roads, buildings, landmarks: the gazetteer), its occupancy grid
//! and geodesic distance fields, the scenario schema (fleet, tasks, traffic, field, planner
//! parameters) and latency histograms.
//!
//! Both the simulator (`world`) and each UAV's agent (`uav-agent`) depend on this crate, and
//! the agent depends on nothing of the simulator: what a UAV knows of the world is this
//! prior (the map, read once) plus what reaches it over IPC.
//!
//! **Architecture invariant:** everything here is pure. No I/O, no clock, no global state;
//! randomness only from seeded [`rng::Rng`] streams. Parsing a scenario takes text; reading
//! the file is the caller's job.

pub mod charging;
pub mod city;
pub mod geom;
pub mod grid;
pub mod hist;
pub mod rng;
pub mod scenario;
