//! Fuzz targets over the core's entry points (feature `fuzzing`): each takes raw bytes, decodes
//! them into the inputs the Python binding passes through (arrays read from BOP files, network
//! outputs, parameters) and calls the core, which must return a value or an error, never panic.
//! `rust_core/fuzz` runs them under libFuzzer (nightly); `tests/fuzz_corpora.rs` replays the
//! committed corpora on stable. The core holds no file readers (Python reads the files), so these
//! are the readers' next stop: every value a damaged file can put in an array reaches them.

mod input;
mod targets;

pub use targets::{geometry, icp, metrics, pipeline, rasterize, refine, Target, TARGETS};
