//! binsight's geometry core, pure Rust; the Python bindings live behind the `python` feature.
//!
//! - [`geom`]: rigid transforms, cameras, Kabsch, a kd-tree, rasterisation and image edges.
//! - [`pose`]: multi-view keypoint fusion, association, RANSAC, ICP, the per-scene pipeline and
//!   its confidence score.
//! - [`refine`]: poses polished against each view's sensor depth and image edges.
//! - [`metrics`]: BOP pose errors, matching and precision-recall; [`error_matrix`]: the
//!   capped estimate × ground-truth errors (MSSD, MSPD, ADD) of BOP's protocol.
//!
//! The bindings (`python`) depend on these modules, never the reverse.

// Functions fit on a screen; the threshold lives in the workspace's clippy.toml.
#![warn(clippy::too_many_lines)]

pub mod error;
pub mod error_matrix;
#[cfg(feature = "fuzzing")]
pub mod fuzzing;
pub mod geom;
pub mod metrics;
pub mod panic_guard;
pub mod pose;
pub mod refine;
#[cfg(test)]
mod synth;

#[cfg(feature = "python")]
mod python;
