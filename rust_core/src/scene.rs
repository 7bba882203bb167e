//! One BOP scene folder read without Python: cameras, ground truth, depth maps and masks,
//! with every image checked against the others' size.

use crate::bop::{self, GtInfo, GtPose, SceneCamera};
use crate::error::{CoreError, Result};
use crate::images::{self, Plane};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone)]
pub struct Scene {
    pub dir: PathBuf,
    pub cameras: BTreeMap<u32, SceneCamera>,
    pub gt: BTreeMap<u32, Vec<GtPose>>,
    pub gt_info: Option<BTreeMap<u32, Vec<GtInfo>>>,
}

pub fn depth_path(dir: &Path, im_id: u32) -> PathBuf {
    dir.join("depth").join(format!("{im_id:06}.png"))
}

pub fn depth_gt_path(dir: &Path, im_id: u32) -> PathBuf {
    dir.join("depth_gt").join(format!("{im_id:06}.exr"))
}

pub fn mask_path(dir: &Path, im_id: u32, gt_idx: usize, visib: bool) -> PathBuf {
    let sub = if visib { "mask_visib" } else { "mask" };
    dir.join(sub).join(format!("{im_id:06}_{gt_idx:06}.png"))
}

/// Reads the scene's JSON files and checks that they agree with each other.
pub fn load_scene(dir: &Path) -> Result<Scene> {
    let cams_path = dir.join("scene_camera.json");
    let cameras = bop::read_scene_camera(&cams_path)?;
    if cameras.is_empty() {
        return Err(CoreError::format(
            cams_path.display().to_string(),
            "",
            "no images",
        ));
    }
    let gt_path = dir.join("scene_gt.json");
    let gt = bop::read_scene_gt(&gt_path)?;
    for id in gt.keys() {
        if !cameras.contains_key(id) {
            return Err(CoreError::format(
                gt_path.display().to_string(),
                id.to_string(),
                "image id not in scene_camera.json",
            ));
        }
    }
    let info_path = dir.join("scene_gt_info.json");
    let gt_info = if info_path.exists() {
        let info = bop::read_scene_gt_info(&info_path)?;
        for (id, entries) in &info {
            let n = gt.get(id).map(|v| v.len()).unwrap_or(0);
            if entries.len() != n {
                return Err(CoreError::format(
                    info_path.display().to_string(),
                    id.to_string(),
                    format!("{} entries but scene_gt.json has {n}", entries.len()),
                ));
            }
        }
        Some(info)
    } else {
        None
    };
    Ok(Scene {
        dir: dir.to_path_buf(),
        cameras,
        gt,
        gt_info,
    })
}

impl Scene {
    fn camera(&self, im_id: u32) -> Result<&SceneCamera> {
        self.cameras.get(&im_id).ok_or_else(|| {
            CoreError::input(
                "im_id",
                format!("image {im_id} not in {}", self.dir.display()),
            )
        })
    }

    /// Sensor depth in mm (0 = invalid), from depth/ and the image's depth_scale.
    pub fn depth_mm(&self, im_id: u32) -> Result<Plane<f32>> {
        let cam = self.camera(im_id)?;
        let raw = images::read_png_u16(&depth_path(&self.dir, im_id))?;
        let s = cam.depth_scale as f32;
        let data = raw.data.iter().map(|&v| v as f32 * s).collect();
        Plane::new(raw.width, raw.height, data)
    }

    /// Ideal depth in mm from depth_gt/ (float32 EXR).
    pub fn depth_gt_mm(&self, im_id: u32) -> Result<Plane<f32>> {
        self.camera(im_id)?;
        images::read_exr_f32(&depth_gt_path(&self.dir, im_id))
    }

    pub fn mask(&self, im_id: u32, gt_idx: usize, visib: bool) -> Result<Plane<u8>> {
        self.camera(im_id)?;
        images::read_png_u8(&mask_path(&self.dir, im_id, gt_idx, visib))
    }

    /// Reads every depth map and mask of the scene and checks that their sizes agree.
    /// Returns (width, height).
    pub fn check_images(&self) -> Result<(usize, usize)> {
        let mut size: Option<(usize, usize, PathBuf)> = None;
        let mut check = |w: usize, h: usize, p: PathBuf| -> Result<()> {
            match &size {
                None => size = Some((w, h, p)),
                Some((w0, h0, p0)) if (*w0, *h0) != (w, h) => {
                    return Err(CoreError::format(
                        p.display().to_string(),
                        "size",
                        format!("{w}x{h}, but {} is {w0}x{h0}", p0.display()),
                    ))
                }
                _ => {}
            }
            Ok(())
        };
        for &im_id in self.cameras.keys() {
            let d = self.depth_mm(im_id)?;
            check(d.width, d.height, depth_path(&self.dir, im_id))?;
            let gp = depth_gt_path(&self.dir, im_id);
            if gp.exists() {
                let g = images::read_exr_f32(&gp)?;
                check(g.width, g.height, gp)?;
            }
            let n = self.gt.get(&im_id).map(|v| v.len()).unwrap_or(0);
            for gt_idx in 0..n {
                for visib in [false, true] {
                    let p = mask_path(&self.dir, im_id, gt_idx, visib);
                    let m = images::read_png_u8(&p)?;
                    check(m.width, m.height, p)?;
                }
            }
        }
        size.map(|(w, h, _)| (w, h))
            .ok_or_else(|| CoreError::format(self.dir.display().to_string(), "", "no images"))
    }
}
