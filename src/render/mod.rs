//! Pictures: strain and cluster maps of the network, the paper's plots, and
//! a terminal progress bar. Every picture is hand-written SVG, a pure
//! function of plain data (node pairs, strains, displacements, points), so
//! the CLI and the service draw the same picture from the same numbers.
//! `job` draws a job's pictures from its stored documents, `sweep` a
//! sweep's plots from its result document; `png` rasterises any of them
//! (resvg, with an embedded font: no system fonts).
//!
//! Geometry conventions follow SPEC.md §1: node positions are the reference
//! positions plus the displacement when one is given, every bond vector is
//! the minimum image, and a bond crossing the periodic boundary is drawn as
//! its two clipped half-segments (one `<path>` with two sub-paths), never as
//! a line across the picture.

pub mod colour;
pub mod job;
pub mod maps;
pub mod plots;
pub mod png;
pub mod progress;
pub mod svg;
pub mod sweep;

pub use colour::{diverging, sequential, Rgb};
pub use maps::{
    cluster_map, interaction_map, node_map, strain_map, DipoleMark, MapInput, NodeClass,
    NodeMapOptions, StrainMapOptions,
};
pub use plots::{
    cluster_size_plot, decay_plot, heat_map, histogram_plot, interaction_plot, DecayData,
    HistogramBin,
};
