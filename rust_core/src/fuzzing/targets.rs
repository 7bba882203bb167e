//! One function per fuzz target; counts are bounded so that one input runs in milliseconds.

use super::input::Src;
use crate::error_matrix::{error_matrix, MatrixError};
use crate::geom::camera::{depth_to_world, Camera};
use crate::geom::kabsch::{kabsch, rigid_fit};
use crate::geom::raster::{rasterize as raster, Instance};
use crate::geom::transform::{orthonormalize, rotation_angle, Pose};
use crate::metrics::{self, ContinuousSymmetry, ErrorType};
use crate::pose::fusion::{Candidate, CropBox, Detection, Heatmaps, ViewMode};
use crate::pose::icp::{icp as icp_align, IcpParams, Kernel, ModelIndex};
use crate::pose::pipeline::{estimate_poses, PipelineParams};
use crate::refine::{refine_depth, DepthRefineParams, DepthView, Mesh};
use nalgebra::Matrix3;

/// A target: bytes in, nothing out; it must not panic.
pub type Target = fn(&[u8]);

/// One view's images for the refinement: width, height, depth, grey.
type Images = (usize, usize, Vec<f32>, Option<Vec<f32>>);

/// Every target by name, as `fuzz/fuzz_targets/NAME.rs` and `fuzz/corpus/NAME/` call them.
pub const TARGETS: &[(&str, Target)] = &[
    ("geometry", geometry),
    ("rasterize", rasterize),
    ("metrics", metrics),
    ("icp", icp),
    ("pipeline", pipeline),
    ("refine", refine),
];

/// Kabsch, cameras and depth back-projection (scene_camera.json's K and pose, a depth PNG).
pub fn geometry(data: &[u8]) {
    let mut s = Src::new(data);
    let (src, dst) = (s.vecs(8), s.vecs(8));
    let w = s.flag().then(|| s.nums(8));
    let _ = kabsch(&src, &dst, w.as_deref());
    let _ = rigid_fit(&src, &dst, w.as_deref());
    let _ = rotation_angle(&orthonormalize(&Matrix3::from_fn(|_, _| s.num())));
    let size = (s.count(24), s.count(24));
    let Ok(cam) = Camera::new(s.intrinsics(), s.pose(), Some(size)) else {
        return;
    };
    let p = s.vec3();
    let _ = (cam.project(&p), cam.sees(&p));
    let depth = s.nums(size.0 * size.1 + 1);
    let mask: Option<Vec<bool>> = s
        .flag()
        .then(|| (0..depth.len()).map(|_| s.flag()).collect());
    let _ = depth_to_world(
        &cam,
        &depth,
        size.0,
        size.1,
        mask.as_deref(),
        (s.num(), s.num()),
    );
}

fn mesh_arrays(s: &mut Src) -> (Vec<[f64; 3]>, Vec<[usize; 3]>) {
    let v: Vec<[f64; 3]> = s.vecs(12).iter().map(|p| [p.x, p.y, p.z + 400.0]).collect();
    let n = s.count(12);
    let f = (0..n)
        .map(|_| [s.count(13), s.count(13), s.count(13)])
        .collect();
    (v, f)
}

/// The z-buffer (a model PLY's vertices and faces, K, the image size).
pub fn rasterize(data: &[u8]) {
    let mut s = Src::new(data);
    let meshes: Vec<_> = (0..1 + s.count(2)).map(|_| mesh_arrays(&mut s)).collect();
    let inst: Vec<Instance> = meshes
        .iter()
        .map(|(v, f)| Instance {
            vertices: v,
            faces: f,
        })
        .collect();
    let k = s.intrinsics();
    let (w, h, amodal) = (s.count(40), s.count(40), s.flag());
    let _ = raster(&k, &inst, w, h, amodal);
}

fn symmetries(s: &mut Src) -> Vec<Pose> {
    let discrete: Vec<_> = (0..s.count(3)).map(|_| s.pose().to_matrix4()).collect();
    let continuous: Vec<_> = (0..s.count(1))
        .map(|_| ContinuousSymmetry {
            axis: s.vec3(),
            offset: s.vec3(),
        })
        .collect();
    let step = if s.flag() { s.num() } else { 0.1 };
    metrics::symmetry_transforms(&discrete, &continuous, step).unwrap_or_default()
}

/// Pose errors, matching and precision-recall (models_info.json's symmetries, scene_gt.json's poses).
pub fn metrics(data: &[u8]) {
    let mut s = Src::new(data);
    let syms = symmetries(&mut s);
    let pts = s.vecs(16);
    let (est, gt) = (s.pose(), s.pose());
    for kind in [
        ErrorType::Add,
        ErrorType::Adi,
        ErrorType::AddSym,
        ErrorType::Mssd,
    ] {
        let _ = metrics::pose_error(kind, &est, &gt, &pts, &syms);
    }
    let ests: Vec<Pose> = (0..s.count(4)).map(|_| s.pose()).collect();
    let gts: Vec<Pose> = (0..s.count(4)).map(|_| s.pose()).collect();
    let cap = s.num();
    for kind in [
        MatrixError::Mssd,
        MatrixError::Mspd(s.intrinsics()),
        MatrixError::Table(ErrorType::Adi),
    ] {
        let _ = error_matrix(kind, &ests, &gts, &pts, &syms, cap);
    }
    let scores = s.nums(6);
    let errors: Vec<Vec<f64>> = (0..s.count(6)).map(|_| s.nums(4)).collect();
    let thresholds = s.nums(4);
    let _ = metrics::match_poses(&scores, &errors, &thresholds);
    let tp: Vec<bool> = (0..s.count(6)).map(|_| s.flag()).collect();
    let _ = metrics::precision_recall(&scores, &tp, s.count(8));
}

fn model(s: &mut Src) -> Option<ModelIndex> {
    let (points, normals) = (s.vecs(24), s.vecs(24));
    ModelIndex::new(points, normals).ok()
}

fn icp_params(s: &mut Src) -> IcpParams {
    let kernel = [Kernel::L2, Kernel::Huber, Kernel::Tukey][s.count(2)];
    IcpParams {
        max_iterations: s.count(12),
        max_corr_dist: s.num(),
        min_corr_dist: s.num(),
        shrink: s.num(),
        kernel,
        kernel_scale: s.num(),
        eps_rotation: s.num(),
        eps_translation: s.num(),
        inlier_dist: s.num(),
        min_inlier_fraction: s.num(),
        max_points: s.count(64),
        coarse_points: s.count(64),
    }
}

/// ICP of a model (a PLY's points and normals) onto a scene cloud (depth images).
pub fn icp(data: &[u8]) {
    let mut s = Src::new(data);
    let Some(m) = model(&mut s) else { return };
    let scene = s.vecs(48);
    let init = s.pose();
    let _ = icp_align(&m, &scene, &init, &icp_params(&mut s));
}

fn camera(s: &mut Src) -> Option<Camera> {
    let size = (1 + s.count(31), 1 + s.count(31));
    Camera::new(s.intrinsics(), s.pose(), s.flag().then_some(size)).ok()
}

fn detection<'a>(s: &mut Src, k: usize) -> Detection<'a> {
    let (h, w) = (1 + s.count(4), 1 + s.count(4));
    let data: Vec<f32> = (0..k * h * w).map(|_| s.num() as f32).collect();
    let crop = CropBox {
        x0: s.num(),
        y0: s.num(),
        sx: s.num(),
        sy: s.num(),
    };
    let heatmaps = match Heatmaps::new(k, h, w, data, crop) {
        Ok(hm) => hm,
        Err(_) => Heatmaps::new(
            k,
            h,
            w,
            vec![0.5f32; k * h * w],
            CropBox {
                x0: 0.0,
                y0: 0.0,
                sx: 1.0,
                sy: 1.0,
            },
        )
        .expect("a valid heatmap"),
    };
    let candidates = (0..s.count(8))
        .map(|_| Candidate {
            kp: s.count(k),
            p: s.vec3() + nalgebra::Vector3::new(0.0, 0.0, 500.0),
            pixel: s.count(h * w) as u32,
            src: s.vec3(),
        })
        .collect();
    Detection {
        view: s.count(3),
        heatmaps,
        candidates,
    }
}

fn pipeline_params(s: &mut Src) -> PipelineParams {
    let mut p = PipelineParams {
        assoc_radius: s.num(),
        eps: s.num(),
        views: [ViewMode::Detected, ViewMode::AllViews][usize::from(s.flag())],
        cloud_keep_fraction: s.num(),
        twins: (0..s.count(1)).map(|_| s.pose()).collect(),
        ..PipelineParams::default()
    };
    p.ransac.iterations = s.count(40);
    p.ransac.top_k = s.count(3);
    p.ransac.inlier_radius = s.num();
    p.icp.max_iterations = s.count(6);
    // Read last, so that the corpus's earlier inputs keep their meaning.
    p.icp_first_iterations = s.count(4);
    p.icp_finalists = s.count(2);
    p
}

/// The per-scene method on network outputs (heatmaps, vote candidates) and cameras.
pub fn pipeline(data: &[u8]) {
    let mut s = Src::new(data);
    let cams: Vec<Camera> = (0..1 + s.count(2)).filter_map(|_| camera(&mut s)).collect();
    let k = 1 + s.count(3);
    let dets: Vec<Detection> = (0..s.count(5)).map(|_| detection(&mut s, k)).collect();
    let kps = s.vecs(4);
    let Some(m) = model(&mut s) else { return };
    let syms: Vec<Pose> = std::iter::once(Pose::identity())
        .chain((0..s.count(2)).map(|_| s.pose()))
        .collect();
    let _ = estimate_poses(&cams, &dets, &kps, &m, &syms, &pipeline_params(&mut s));
}

fn refine_params(s: &mut Src) -> DepthRefineParams {
    DepthRefineParams {
        iterations: s.count(4),
        tau_start: s.num(),
        tau_end: s.num(),
        edge_weight: s.num(),
        search_steps: s.count(2),
        search_shift_mm: s.nums(2),
        search_refine_each: s.flag(),
        keep_last_supported: s.flag(),
        ..DepthRefineParams::default()
    }
}

/// The depth and outline refinement (a mesh, depth and grey images, poses).
pub fn refine(data: &[u8]) {
    let mut s = Src::new(data);
    let (v, f) = mesh_arrays(&mut s);
    let Ok(mesh) = Mesh::new(v, f) else { return };
    let cams: Vec<Camera> = (0..1 + s.count(1)).filter_map(|_| camera(&mut s)).collect();
    let images: Vec<Images> = cams
        .iter()
        .map(|_| {
            let (w, h) = (1 + s.count(15), 1 + s.count(15));
            let n = w * h + usize::from(s.byte() == 0);
            let depth = (0..n).map(|_| (s.num() + 400.0) as f32).collect();
            let gray = s
                .flag()
                .then(|| (0..w * h).map(|_| s.num() as f32).collect());
            (w, h, depth, gray)
        })
        .collect();
    let views: Vec<DepthView> = cams
        .iter()
        .zip(&images)
        .map(|(cam, (w, h, d, g))| DepthView {
            cam,
            width: *w,
            height: *h,
            depth: d,
            gray: g.as_deref(),
        })
        .collect();
    let poses: Vec<Pose> = (0..s.count(2)).map(|_| s.pose()).collect();
    let _ = refine_depth(&mesh, &views, &poses, &refine_params(&mut s));
}
