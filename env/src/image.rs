//! Plain image buffers and pixel boxes, with PNG output.

use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::error::{EnvError, Result};

/// Row-major RGB8 image.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct RgbImage {
    pub width: u32,
    pub height: u32,
    /// `height * width * 3` bytes.
    pub data: Vec<u8>,
}

impl RgbImage {
    /// A `width`×`height` image filled with `rgb`.
    pub fn filled(width: u32, height: u32, rgb: [u8; 3]) -> Self {
        let data = (0..width * height).flat_map(|_| rgb).collect();
        RgbImage { width, height, data }
    }

    /// Pixel at `(x, y)`.
    pub fn get(&self, x: u32, y: u32) -> [u8; 3] {
        let i = ((y * self.width + x) * 3) as usize;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    /// Sets pixel `(x, y)` if it is inside the image.
    pub fn put(&mut self, x: i64, y: i64, rgb: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as u32) < self.width && (y as u32) < self.height {
            let i = ((y as u32 * self.width + x as u32) * 3) as usize;
            self.data[i..i + 3].copy_from_slice(&rgb);
        }
    }

    /// Bilinear resize to `width`×`height`.
    pub fn resized(&self, width: u32, height: u32) -> RgbImage {
        if width == self.width && height == self.height {
            return self.clone();
        }
        let mut out = vec![0u8; (width * height * 3) as usize];
        let sx = self.width as f32 / width as f32;
        let sy = self.height as f32 / height as f32;
        for y in 0..height {
            let fy = ((y as f32 + 0.5) * sy - 0.5).clamp(0.0, (self.height - 1) as f32);
            let y0 = fy.floor() as u32;
            let y1 = (y0 + 1).min(self.height - 1);
            let ty = fy - y0 as f32;
            for x in 0..width {
                let fx = ((x as f32 + 0.5) * sx - 0.5).clamp(0.0, (self.width - 1) as f32);
                let x0 = fx.floor() as u32;
                let x1 = (x0 + 1).min(self.width - 1);
                let tx = fx - x0 as f32;
                for c in 0..3 {
                    let p = |xx: u32, yy: u32| self.data[((yy * self.width + xx) * 3) as usize + c] as f32;
                    let v = (p(x0, y0) * (1.0 - tx) + p(x1, y0) * tx) * (1.0 - ty) + (p(x0, y1) * (1.0 - tx) + p(x1, y1) * tx) * ty;
                    out[((y * width + x) * 3) as usize + c] = v.round().clamp(0.0, 255.0) as u8;
                }
            }
        }
        RgbImage { width, height, data: out }
    }

    /// Copies `other` into this image with its top-left corner at `(x0, y0)`.
    pub fn blit(&mut self, other: &RgbImage, x0: u32, y0: u32) {
        for y in 0..other.height {
            for x in 0..other.width {
                self.put((x0 + x) as i64, (y0 + y) as i64, other.get(x, y));
            }
        }
    }

    /// Draws the outline of `b` with the given thickness.
    pub fn draw_box(&mut self, b: &PixelBox, rgb: [u8; 3], thickness: i64) {
        let (x0, y0, x1, y1) = (b.x0.floor() as i64, b.y0.floor() as i64, b.x1.ceil() as i64 - 1, b.y1.ceil() as i64 - 1);
        for t in 0..thickness {
            for x in x0..=x1 {
                self.put(x, y0 + t, rgb);
                self.put(x, y1 - t, rgb);
            }
            for y in y0..=y1 {
                self.put(x0 + t, y, rgb);
                self.put(x1 - t, y, rgb);
            }
        }
    }

    /// Writes an 8-bit RGB PNG.
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<()> {
        write_png(path.as_ref(), self.width, self.height, png::ColorType::Rgb, png::BitDepth::Eight, &self.data)
    }

    /// Encodes as PNG bytes.
    pub fn to_png(&self) -> Result<Vec<u8>> {
        encode_png(self.width, self.height, png::ColorType::Rgb, png::BitDepth::Eight, &self.data).map_err(|e| EnvError::Render(format!("png encode: {e}")))
    }
}

/// Metric depth image (camera z, metres; 0 where nothing was hit).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f32>,
}

impl DepthImage {
    /// Depth at `(x, y)`.
    pub fn get(&self, x: u32, y: u32) -> f32 {
        self.data[(y * self.width + x) as usize]
    }

    /// Writes a 16-bit greyscale PNG in millimetres (0 = no hit).
    pub fn save_png_mm(&self, path: impl AsRef<Path>) -> Result<()> {
        let mut bytes = Vec::with_capacity(self.data.len() * 2);
        for d in &self.data {
            let mm = (d * 1000.0).round().clamp(0.0, 65535.0) as u16;
            bytes.extend_from_slice(&mm.to_be_bytes());
        }
        write_png(path.as_ref(), self.width, self.height, png::ColorType::Grayscale, png::BitDepth::Sixteen, &bytes)
    }
}

/// An axis-aligned box in pixel coordinates: `[x0, x1) × [y0, y1)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PixelBox {
    pub x0: f32,
    pub y0: f32,
    pub x1: f32,
    pub y1: f32,
}

impl PixelBox {
    pub fn width(&self) -> f32 {
        (self.x1 - self.x0).max(0.0)
    }
    pub fn height(&self) -> f32 {
        (self.y1 - self.y0).max(0.0)
    }
    pub fn area(&self) -> f32 {
        self.width() * self.height()
    }
    /// Intersection over union with `other` (0 when both are empty).
    pub fn iou(&self, other: &PixelBox) -> f32 {
        let iw = (self.x1.min(other.x1) - self.x0.max(other.x0)).max(0.0);
        let ih = (self.y1.min(other.y1) - self.y0.max(other.y0)).max(0.0);
        let inter = iw * ih;
        let union = self.area() + other.area() - inter;
        if union <= 0.0 {
            0.0
        } else {
            inter / union
        }
    }
    /// Clipped to a `width`×`height` image.
    pub fn clipped(&self, width: u32, height: u32) -> PixelBox {
        let (w, h) = (width as f32, height as f32);
        PixelBox { x0: self.x0.clamp(0.0, w), y0: self.y0.clamp(0.0, h), x1: self.x1.clamp(0.0, w), y1: self.y1.clamp(0.0, h) }
    }
    /// COCO's `[x, y, w, h]`.
    pub fn to_xywh(&self) -> [f32; 4] {
        [self.x0, self.y0, self.width(), self.height()]
    }
    /// `[x0, y0, x1, y1]`.
    pub fn to_xyxy(&self) -> [f32; 4] {
        [self.x0, self.y0, self.x1, self.y1]
    }
}

fn encode_png(width: u32, height: u32, color: png::ColorType, depth: png::BitDepth, data: &[u8]) -> std::result::Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(color);
        enc.set_depth(depth);
        enc.set_compression(png::Compression::Fast);
        let mut w = enc.write_header()?;
        w.write_image_data(data)?;
    }
    Ok(out)
}

fn write_png(path: &Path, width: u32, height: u32, color: png::ColorType, depth: png::BitDepth, data: &[u8]) -> Result<()> {
    let bytes = encode_png(width, height, color, depth, data).map_err(|e| EnvError::Render(format!("png encode {}: {e}", path.display())))?;
    if let Some(dir) = path.parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir).map_err(|e| EnvError::io(dir, e))?;
        }
    }
    std::fs::write(path, bytes).map_err(|e| EnvError::io(path, e))
}
