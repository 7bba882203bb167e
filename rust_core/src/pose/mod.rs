//! Pose estimation from multi-view keypoint heatmaps: candidates fused across views, detections
//! associated into objects, RANSAC over the candidates, ICP on the filtered cloud, confidence.

pub mod associate;
pub mod fusion;
pub mod icp;
pub mod labels;
pub mod pipeline;
pub mod ransac;
pub mod score;
