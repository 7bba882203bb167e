//! BOP images: 8-bit masks and 16-bit depth as PNG, float32 depth (mm) as single-channel EXR.

use crate::bop::write_atomic;
use crate::error::{CoreError, Result};
use image::{DynamicImage, ImageBuffer, ImageFormat, Luma};
use std::io::Cursor;
use std::path::Path;

/// A single-channel image stored row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Plane<T> {
    pub width: usize,
    pub height: usize,
    pub data: Vec<T>,
}

impl<T: Copy> Plane<T> {
    pub fn new(width: usize, height: usize, data: Vec<T>) -> Result<Self> {
        if data.len() != width * height {
            return Err(CoreError::input(
                "data",
                format!(
                    "{} values for a {width}x{height} image ({} expected)",
                    data.len(),
                    width * height
                ),
            ));
        }
        Ok(Plane {
            width,
            height,
            data,
        })
    }

    pub fn at(&self, x: usize, y: usize) -> T {
        self.data[y * self.width + x]
    }
}

fn open_image(path: &Path) -> Result<DynamicImage> {
    let name = path.display().to_string();
    if !path.exists() {
        return Err(CoreError::missing(name));
    }
    let bytes = std::fs::read(path).map_err(|e| CoreError::io(&name, e))?;
    image::load_from_memory_with_format(&bytes, ImageFormat::Png)
        .map_err(|e| CoreError::format(name, "", format!("not a readable PNG: {e}")))
}

/// An 8-bit single-channel PNG (BOP masks: 0 or 255).
pub fn read_png_u8(path: &Path) -> Result<Plane<u8>> {
    match open_image(path)? {
        DynamicImage::ImageLuma8(img) => {
            let (w, h) = img.dimensions();
            Plane::new(w as usize, h as usize, img.into_raw())
        }
        other => Err(CoreError::format(
            path.display().to_string(),
            "",
            format!(
                "expected an 8-bit single-channel PNG, got {:?}",
                other.color()
            ),
        )),
    }
}

/// A 16-bit single-channel PNG (BOP depth: value x depth_scale = mm).
pub fn read_png_u16(path: &Path) -> Result<Plane<u16>> {
    match open_image(path)? {
        DynamicImage::ImageLuma16(img) => {
            let (w, h) = img.dimensions();
            Plane::new(w as usize, h as usize, img.into_raw())
        }
        other => Err(CoreError::format(
            path.display().to_string(),
            "",
            format!(
                "expected a 16-bit single-channel PNG, got {:?}",
                other.color()
            ),
        )),
    }
}

fn encode_png(img: DynamicImage, path: &Path) -> Result<()> {
    let mut buf = Cursor::new(Vec::new());
    img.write_to(&mut buf, ImageFormat::Png)
        .map_err(|e| CoreError::io(path.display().to_string(), e))?;
    write_atomic(path, buf.get_ref())
}

pub fn write_png_u8(path: &Path, plane: &Plane<u8>) -> Result<()> {
    let img = ImageBuffer::<Luma<u8>, Vec<u8>>::from_raw(
        plane.width as u32,
        plane.height as u32,
        plane.data.clone(),
    )
    .ok_or_else(|| CoreError::input("data", "size mismatch"))?;
    encode_png(DynamicImage::ImageLuma8(img), path)
}

pub fn write_png_u16(path: &Path, plane: &Plane<u16>) -> Result<()> {
    let img = ImageBuffer::<Luma<u16>, Vec<u16>>::from_raw(
        plane.width as u32,
        plane.height as u32,
        plane.data.clone(),
    )
    .ok_or_else(|| CoreError::input("data", "size mismatch"))?;
    encode_png(DynamicImage::ImageLuma16(img), path)
}

/// Channel names tried, in order, when an EXR has several channels (Blender writes R, G, B or V;
/// OpenCV writes Y for a single plane).
const DEPTH_CHANNELS: [&str; 5] = ["Y", "Z", "V", "R", "depth"];

/// A float32 depth map in mm from an EXR file.
pub fn read_exr_f32(path: &Path) -> Result<Plane<f32>> {
    use exr::prelude::*;
    let name = path.display().to_string();
    if !path.exists() {
        return Err(CoreError::missing(name));
    }
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .map_err(|e| CoreError::format(&name, "", format!("not a readable EXR: {e}")))?;
    let layer = image.layer_data;
    let (w, h) = (layer.size.width(), layer.size.height());
    let channels = &layer.channel_data.list;
    let pick = if channels.len() == 1 {
        Some(&channels[0])
    } else {
        DEPTH_CHANNELS.iter().find_map(|want| {
            channels.iter().find(|c| {
                let n = c.name.to_string();
                n.rsplit('.').next() == Some(*want)
            })
        })
    };
    let ch = pick.ok_or_else(|| {
        let names: Vec<String> = channels.iter().map(|c| c.name.to_string()).collect();
        CoreError::format(
            &name,
            "channels",
            format!("no depth channel among {names:?} (want one of {DEPTH_CHANNELS:?})"),
        )
    })?;
    let data: Vec<f32> = ch.sample_data.values_as_f32().collect();
    Plane::new(w, h, data).map_err(|e| CoreError::format(name, "size", e.msg))
}

/// A float32 single-channel EXR ("Y"), losslessly compressed.
pub fn write_exr_f32(path: &Path, plane: &Plane<f32>) -> Result<()> {
    use exr::prelude::*;
    let name = path.display().to_string();
    if plane.data.len() != plane.width * plane.height {
        return Err(CoreError::input("data", "size mismatch"));
    }
    let channel = AnyChannel::new("Y", FlatSamples::F32(plane.data.clone()));
    let mut list = SmallVec::<[AnyChannel<FlatSamples>; 4]>::new();
    list.push(channel);
    let layer = Layer::new(
        (plane.width, plane.height),
        LayerAttributes::default(),
        Encoding::SMALL_LOSSLESS,
        AnyChannels::sort(list),
    );
    let img = Image::from_layer(layer);
    let file_name = path
        .file_name()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{file_name}.tmp{}.exr", std::process::id()));
    img.write()
        .to_file(&tmp)
        .map_err(|e| CoreError::io(&name, e))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        CoreError::io(name, e)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exr_round_trip_is_exact() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("d.exr");
        let data: Vec<f32> = (0..12).map(|i| 650.0 + i as f32 * 0.125).collect();
        let plane = Plane::new(4, 3, data).unwrap();
        write_exr_f32(&p, &plane).unwrap();
        assert_eq!(read_exr_f32(&p).unwrap(), plane);
    }

    #[test]
    fn png16_round_trip_is_exact() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("d.png");
        let plane = Plane::new(3, 2, vec![0u16, 1, 65535, 7000, 12, 9]).unwrap();
        write_png_u16(&p, &plane).unwrap();
        assert_eq!(read_png_u16(&p).unwrap(), plane);
    }

    #[test]
    fn png8_read_as_16_bit_is_an_error() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("m.png");
        write_png_u8(&p, &Plane::new(2, 2, vec![0u8, 255, 255, 0]).unwrap()).unwrap();
        let e = read_png_u16(&p).unwrap_err();
        assert!(e.to_string().contains("16-bit"));
    }

    #[test]
    fn truncated_png_is_a_format_error() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("m.png");
        write_png_u8(&p, &Plane::new(8, 8, vec![255u8; 64]).unwrap()).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        let e = read_png_u8(&p).unwrap_err();
        assert_eq!(e.kind, crate::error::ErrorKind::Format);
    }
}
