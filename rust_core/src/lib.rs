//! binsight's geometry core. Pure Rust; the Python bindings live behind the `python` feature.

pub mod bop;
pub mod camera;
pub mod depth_refine;
pub mod edges;
pub mod error;
pub mod fusion;
pub mod geom;
pub mod icp;
pub mod images;
pub mod kabsch;
pub mod kdtree;
pub mod metrics;
pub mod pipeline;
pub mod ransac;
pub mod raster;
pub mod scene;
pub mod score;
#[cfg(test)]
mod synth;

#[cfg(feature = "python")]
mod py;
#[cfg(feature = "python")]
mod py_algo;
