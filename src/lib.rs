//! fibernet: force transmission in elastic fiber networks.
//!
//! The physics core (`lattice`, `energy`, `sparse`, `solver`, `scene`) is
//! pure and synchronous: it knows nothing of HTTP, SQL or async. The service
//! (`service`) and the command line (`cli`) sit on top of it.

pub mod analysis;
pub mod bench;
pub mod energy;
pub mod lattice;
pub mod placement;
pub mod spec;

/// The code version recorded with every result.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
pub mod cli;
pub mod observer;
pub mod render;
pub mod scene;
pub mod service;
pub mod solver;
pub mod sparse;
