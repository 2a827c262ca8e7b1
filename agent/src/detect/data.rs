//! Datasets in the format `odip dataset` writes (`DIR/annotations.json` + `DIR/images/*.png`),
//! image tensors, support crops and seeded augmentation.
use candle_core::{Device, Tensor};
use odip_env::image::RgbImage;
use rand::Rng;
use std::path::{Path, PathBuf};

use crate::error::{AgentError, Result};
use crate::eval::{CocoAnnotation, CocoDataset};

/// A COCO dataset with its images decoded in memory (256² RGB8 is 192 KiB an image).
#[derive(Clone, Debug)]
pub struct ImageSet {
    pub coco: CocoDataset,
    /// `images[i]` is the pixels of `coco.images[i]`.
    pub images: Vec<RgbImage>,
    pub dir: PathBuf,
}

/// Decodes a PNG file (RGB8, RGBA8, grey 8) into RGB8.
pub fn read_png(path: &Path) -> Result<RgbImage> {
    let bytes = std::fs::read(path).map_err(|e| AgentError::Io(format!("{}: {e}", path.display())))?;
    decode_png(&bytes).map_err(|e| AgentError::Io(format!("{}: {e}", path.display())))
}

/// Decodes PNG bytes (RGB8, RGBA8, grey 8, grey+alpha 8; 16-bit stripped) into RGB8.
pub fn decode_png(bytes: &[u8]) -> Result<RgbImage> {
    let bad = |e: String| AgentError::Data(format!("PNG: {e}"));
    let mut dec = png::Decoder::new(std::io::Cursor::new(bytes));
    dec.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = dec.read_info().map_err(|e| bad(e.to_string()))?;
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).map_err(|e| bad(e.to_string()))?;
    let px = (info.width * info.height) as usize;
    let data: Vec<u8> = match info.color_type {
        png::ColorType::Rgb => buf[..px * 3].to_vec(),
        png::ColorType::Rgba => buf[..px * 4].chunks(4).flat_map(|c| [c[0], c[1], c[2]]).collect(),
        png::ColorType::Grayscale => buf[..px].iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => buf[..px * 2].chunks(2).flat_map(|c| [c[0], c[0], c[0]]).collect(),
        other => return Err(bad(format!("unsupported PNG colour type {other:?}"))),
    };
    Ok(RgbImage { width: info.width, height: info.height, data })
}

impl ImageSet {
    /// Reads `dir/annotations.json` and every image it lists.
    pub fn load(dir: impl AsRef<Path>) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        let coco = CocoDataset::load(dir.join("annotations.json"))?;
        let images = coco.images.iter().map(|im| read_png(&dir.join(&im.file_name))).collect::<Result<Vec<_>>>()?;
        for (im, px) in coco.images.iter().zip(&images) {
            if (px.width, px.height) != (im.width, im.height) {
                return Err(AgentError::Data(format!(
                    "{}: image {} is {}x{}, annotations say {}x{}",
                    dir.display(),
                    im.file_name,
                    px.width,
                    px.height,
                    im.width,
                    im.height
                )));
            }
        }
        Ok(ImageSet { coco, images, dir })
    }
    /// An in-memory set (tests, synthetic data).
    pub fn from_parts(coco: CocoDataset, images: Vec<RgbImage>) -> Self {
        ImageSet { coco, images, dir: PathBuf::new() }
    }
    /// Annotations of the `i`-th image.
    pub fn annotations(&self, i: usize) -> Vec<&CocoAnnotation> {
        self.coco.annotations_of(self.coco.images[i].id).collect()
    }
    /// Sorted category ids of the `categories` list.
    pub fn category_ids(&self) -> Vec<u32> {
        let mut c: Vec<u32> = self.coco.categories.iter().map(|c| c.id).collect();
        c.sort();
        c
    }
}

/// Normalised `(B, 3, size, size)` tensor of images resized to `size`²:
/// `(v / 255 - 0.5) / 0.25`.
pub fn images_to_tensor(images: &[&RgbImage], size: usize) -> Result<Tensor> {
    let n = size * size;
    let mut v = vec![0f32; images.len() * 3 * n];
    for (b, im) in images.iter().enumerate() {
        let r = im.resized(size as u32, size as u32);
        for (p, px) in r.data.chunks(3).enumerate() {
            for c in 0..3 {
                v[(b * 3 + c) * n + p] = (px[c] as f32 / 255.0 - 0.5) / 0.25;
            }
        }
    }
    Ok(Tensor::from_vec(v, (images.len(), 3, size, size), &Device::Cpu)?)
}

/// A square support crop around `bbox` (xywh): side `1.2·max(w, h)` (at least 8 px),
/// centred on the box, zero outside the image, resized to `size`².
pub fn crop_support(img: &RgbImage, bbox: [f64; 4], size: usize) -> RgbImage {
    crop_support_margin(img, bbox, 1.2, size)
}

/// [`crop_support`] with a side of `margin·max(w, h)` (scale augmentation).
pub fn crop_support_margin(img: &RgbImage, bbox: [f64; 4], margin: f64, size: usize) -> RgbImage {
    let side = (margin * bbox[2].max(bbox[3])).max(8.0);
    let (cx, cy) = (bbox[0] + bbox[2] / 2.0, bbox[1] + bbox[3] / 2.0);
    let (x0, y0) = ((cx - side / 2.0).round() as i64, (cy - side / 2.0).round() as i64);
    let s = side.round() as u32;
    let mut out = RgbImage::filled(s, s, [0, 0, 0]);
    for y in 0..s {
        for x in 0..s {
            let (sx, sy) = (x0 + x as i64, y0 + y as i64);
            if sx >= 0 && sy >= 0 && (sx as u32) < img.width && (sy as u32) < img.height {
                out.put(x as i64, y as i64, img.get(sx as u32, sy as u32));
            }
        }
    }
    out.resized(size as u32, size as u32)
}

/// Mirrors an image left–right.
pub fn flip_horizontal(img: &RgbImage) -> RgbImage {
    let mut out = img.clone();
    let w = img.width as usize;
    for y in 0..img.height as usize {
        for x in 0..w {
            let (d, s) = ((y * w + x) * 3, (y * w + w - 1 - x) * 3);
            out.data[d..d + 3].copy_from_slice(&img.data[s..s + 3]);
        }
    }
    out
}

/// Colour jitter: brightness, contrast and saturation each scaled by a factor drawn
/// uniformly from `[1 - strength, 1 + strength]`.
pub fn color_jitter(img: &RgbImage, strength: f32, rng: &mut impl Rng) -> RgbImage {
    let mut f = || 1.0 + strength * (2.0 * rng.random::<f32>() - 1.0);
    let (b, c, s) = (f(), f(), f());
    let mean = img.data.iter().map(|&v| v as f32).sum::<f32>() / img.data.len().max(1) as f32;
    let mut out = img.clone();
    for (o, px) in out.data.chunks_mut(3).zip(img.data.chunks(3)) {
        let grey = 0.299 * px[0] as f32 + 0.587 * px[1] as f32 + 0.114 * px[2] as f32;
        for k in 0..3 {
            let v = grey + s * (px[k] as f32 - grey);
            let v = mean + c * (v - mean);
            o[k] = (v * b).round().clamp(0.0, 255.0) as u8;
        }
    }
    out
}

/// Rotates every pixel's hue by `turns` (a rotation of the chroma plane of YIQ; grey
/// stays grey, brightness is kept).
pub fn hue_rotate(img: &RgbImage, turns: f32) -> RgbImage {
    let (sn, cs) = (turns * std::f32::consts::TAU).sin_cos();
    let mut out = img.clone();
    for (o, px) in out.data.chunks_mut(3).zip(img.data.chunks(3)) {
        let [r, g, b] = [px[0] as f32, px[1] as f32, px[2] as f32];
        let y = 0.299 * r + 0.587 * g + 0.114 * b;
        let i = 0.596 * r - 0.274 * g - 0.322 * b;
        let q = 0.211 * r - 0.523 * g + 0.312 * b;
        let (i, q) = (i * cs - q * sn, i * sn + q * cs);
        let rgb = [y + 0.956 * i + 0.621 * q, y - 0.272 * i - 0.647 * q, y - 1.106 * i + 1.703 * q];
        for k in 0..3 {
            o[k] = rgb[k].round().clamp(0.0, 255.0) as u8;
        }
    }
    out
}

/// The image in grey (luma), as three equal channels.
pub fn greyscale(img: &RgbImage) -> RgbImage {
    let mut out = img.clone();
    for (o, px) in out.data.chunks_mut(3).zip(img.data.chunks(3)) {
        let y = (0.299 * px[0] as f32 + 0.587 * px[1] as f32 + 0.114 * px[2] as f32).round().clamp(0.0, 255.0) as u8;
        o.copy_from_slice(&[y, y, y]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hue_rotation_keeps_grey_and_turns_red_to_blue_and_green() {
        let mut img = RgbImage::filled(2, 1, [128, 128, 128]);
        img.put(1, 0, [200, 30, 30]);
        assert_eq!(hue_rotate(&img, 0.0).data, img.data);
        let third = hue_rotate(&img, 1.0 / 3.0);
        assert!(third.get(0, 0).iter().all(|&c| (c as i32 - 128).abs() <= 1), "{:?}", third.get(0, 0));
        // a third of a turn either way: red becomes blue one way and green the other
        let (p, q) = (third.get(1, 0), hue_rotate(&img, -1.0 / 3.0).get(1, 0));
        assert!(p[2] > p[0] && p[2] > p[1], "+1/3 turn: red -> blue-ish, got {p:?}");
        assert!(q[1] > q[0] && q[1] > q[2], "-1/3 turn: red -> green-ish, got {q:?}");
        // there and back, on a colour that no channel clips on the way
        let soft = RgbImage::filled(1, 1, [150, 100, 90]);
        let back = hue_rotate(&hue_rotate(&soft, 0.2), -0.2);
        assert!(back.data.iter().zip(&soft.data).all(|(a, b)| (*a as i32 - *b as i32).abs() <= 2), "{:?}", back.data);
        let g = greyscale(&img);
        assert_eq!(g.get(1, 0), [81, 81, 81], "0.299·200 + 0.587·30 + 0.114·30 = 80.8");
    }

    #[test]
    fn crop_support_is_the_margin_crop_at_1_2() {
        let mut img = RgbImage::filled(40, 40, [0, 0, 0]);
        for x in 10..20 {
            img.put(x, 15, [255, 0, 0]);
        }
        let b = [10.0, 12.0, 10.0, 6.0];
        assert_eq!(crop_support(&img, b, 16).data, crop_support_margin(&img, b, 1.2, 16).data);
        assert_ne!(crop_support(&img, b, 16).data, crop_support_margin(&img, b, 2.0, 16).data);
    }
}
