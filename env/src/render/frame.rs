//! A rendered frame: RGB, metric depth and instance ids, read back to the CPU.

use std::path::Path;

use crate::error::{EnvError, Result};

/// One rendered image with its per-pixel depth and instance ids, all row-major
/// with `width * height` pixels, row 0 at the top of the image.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    /// sRGB-encoded RGB8, `height * width * 3` bytes.
    pub rgb: Vec<u8>,
    /// Camera-frame z in metres (not the distance along the ray); `0.0` where
    /// nothing is hit.
    pub depth: Vec<f32>,
    /// `instance_id` of the visible instance, `0` for background.
    pub ids: Vec<u32>,
}

impl Frame {
    /// Index of pixel `(u, v)` (column, row) into `depth` and `ids`.
    pub fn index(&self, u: u32, v: u32) -> usize {
        v as usize * self.width as usize + u as usize
    }

    /// The tight box (pixels, `x1`/`y1` exclusive) of the pixels showing `instance_id`,
    /// or `None` when none does. Ground truth: for evaluation only.
    pub fn instance_box(&self, instance_id: u32) -> Option<crate::image::PixelBox> {
        let w = self.width as usize;
        let (mut x0, mut y0, mut x1, mut y1, mut any) = (usize::MAX, usize::MAX, 0, 0, false);
        for (p, _) in self.ids.iter().enumerate().filter(|(_, &id)| id == instance_id) {
            let (x, y) = (p % w, p / w);
            (x0, y0, x1, y1, any) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y), true);
        }
        any.then_some(crate::image::PixelBox { x0: x0 as f32, y0: y0 as f32, x1: x1 as f32 + 1.0, y1: y1 as f32 + 1.0 })
    }

    /// Writes the RGB image as an 8-bit RGB PNG.
    pub fn save_rgb_png(&self, path: impl AsRef<Path>) -> Result<()> {
        write_png(path.as_ref(), self.width, self.height, png::ColorType::Rgb, png::BitDepth::Eight, &self.rgb)
    }

    /// Writes the depth image as a 16-bit greyscale PNG: a pixel holds
    /// `round(depth / max_depth * 65535)` clamped to `[0, 65535]`, so 0 is
    /// background (or depth 0) and 65535 is `max_depth` metres or farther.
    /// Depth in metres is `value / 65535 * max_depth`.
    pub fn save_depth_png(&self, path: impl AsRef<Path>, max_depth: f32) -> Result<()> {
        if !(max_depth.is_finite() && max_depth > 0.0) {
            return Err(EnvError::invalid("max_depth", max_depth, "must be a finite number > 0"));
        }
        let scale = 65535.0 / max_depth;
        let mut bytes = Vec::with_capacity(self.depth.len() * 2);
        for &d in &self.depth {
            let v = (d * scale).round().clamp(0.0, 65535.0) as u16;
            bytes.extend_from_slice(&v.to_be_bytes());
        }
        write_png(path.as_ref(), self.width, self.height, png::ColorType::Grayscale, png::BitDepth::Sixteen, &bytes)
    }
}

fn write_png(path: &Path, w: u32, h: u32, color: png::ColorType, depth: png::BitDepth, data: &[u8]) -> Result<()> {
    let file = std::fs::File::create(path).map_err(|e| EnvError::io(path, e))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(color);
    enc.set_depth(depth);
    let to_io = |e: png::EncodingError| EnvError::io(path, std::io::Error::other(e.to_string()));
    let mut writer = enc.write_header().map_err(to_io)?;
    writer.write_image_data(data).map_err(to_io)?;
    writer.finish().map_err(to_io)
}
