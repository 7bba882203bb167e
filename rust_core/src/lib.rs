//! binsight's geometry core. Pure Rust; the Python bindings live behind the `python` feature.

pub mod bop;
pub mod camera;
pub mod geom;
pub mod icp;
pub mod kabsch;
pub mod metrics;
pub mod error;
pub mod images;
pub mod scene;

#[cfg(feature = "python")]
mod py;
#[cfg(feature = "python")]
mod py_algo;
