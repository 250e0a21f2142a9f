//! fibernet: force transmission in elastic fiber networks.
//!
//! The physics core (`lattice`, `energy`, `hinge`, `sparse`, `solver`, `scene`,
//! `analysis`) is pure and synchronous: it knows nothing of HTTP, SQL or
//! async. The service (`service`), the command line (`cli`), the pictures
//! (`render`) and the benchmark (`bench`) sit on top of it.

// Numerical kernels index several arrays by one node/dof index; iterator
// chains would hide that. `!(x > 0.0)` is deliberate: it is true for NaN.
#![allow(
    clippy::needless_range_loop,
    clippy::neg_cmp_op_on_partial_ord,
    clippy::too_many_arguments
)]

pub mod analysis;
pub mod bench;
pub mod cli;
pub mod energy;
mod factor;
pub mod hinge;
pub mod lattice;
pub mod observer;
pub mod ordering;
mod pair;
pub mod placement;
pub mod render;
pub mod scene;
pub mod service;
pub mod solver;
pub mod sparse;
pub mod spec;
pub mod study;
mod supernodal;

/// The code version recorded with every result.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// The commit the binary was built from (12 hex digits; `build.rs`), with
/// `-dirty` appended when its sources differed from that commit; None when
/// built outside a git checkout. The version alone does not change with
/// every commit that changes numbers; this does.
pub const COMMIT: Option<&str> = option_env!("FIBERNET_COMMIT");

include!("commit_inputs.rs");
