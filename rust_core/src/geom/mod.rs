//! Geometry shared by the pose estimation and the refinement.

pub mod camera;
pub mod closest_grid;
pub mod edges;
pub mod kabsch;
pub mod kdtree;
pub mod raster;
pub mod transform;
