//! A small, exact binary encoding of what a training job takes and returns when it runs
//! in another process ([`super::remote`]): little-endian integers, floats as their bits
//! (NaN and every last bit survive), byte strings with their length. Images go as their
//! raw pixels, so a round's GORs cost their size and no codec time.
use odip_env::image::{PixelBox, RgbImage};
use odip_env::Category;

use super::db::GorEntry;
use crate::detect::{Detection, ImageSet};
use crate::error::{AgentError, Result};

/// Appends values to a byte buffer.
#[derive(Default)]
pub struct Writer {
    pub buf: Vec<u8>,
}

impl Writer {
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    pub fn u32(&mut self, v: u32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn u64(&mut self, v: u64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn i64(&mut self, v: i64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f32(&mut self, v: f32) {
        self.u32(v.to_bits());
    }
    pub fn f64(&mut self, v: f64) {
        self.u64(v.to_bits());
    }
    pub fn bytes(&mut self, v: &[u8]) {
        self.u64(v.len() as u64);
        self.buf.extend_from_slice(v);
    }
    pub fn str(&mut self, v: &str) {
        self.bytes(v.as_bytes());
    }
    pub fn image(&mut self, im: &RgbImage) {
        self.u32(im.width);
        self.u32(im.height);
        self.bytes(&im.data);
    }
    pub fn pixel_box(&mut self, b: &PixelBox) {
        for v in [b.x0, b.y0, b.x1, b.y1] {
            self.f32(v);
        }
    }
    /// An optional value: a flag byte (0 / 1), then the value when there is one.
    pub fn opt_pixel_box(&mut self, b: Option<&PixelBox>) {
        self.u8(b.is_some() as u8);
        if let Some(b) = b {
            self.pixel_box(b);
        }
    }
    pub fn opt_f32(&mut self, v: Option<f32>) {
        self.u8(v.is_some() as u8);
        if let Some(v) = v {
            self.f32(v);
        }
    }
    pub fn detections(&mut self, d: &[Detection]) {
        self.u64(d.len() as u64);
        for d in d {
            for v in d.bbox {
                self.f32(v);
            }
            self.f32(d.score);
            self.u32(d.category_id);
        }
    }
}

/// Reads values back in the order a [`Writer`] wrote them; every read checks the length.
pub struct Reader<'a> {
    buf: &'a [u8],
    what: &'a str,
}

impl<'a> Reader<'a> {
    /// A reader of `buf`, named `what` in its errors.
    pub fn new(buf: &'a [u8], what: &'a str) -> Self {
        Reader { buf, what }
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        if self.buf.len() < n {
            return Err(AgentError::Data(format!("{}: truncated ({} bytes left, {n} needed)", self.what, self.buf.len())));
        }
        let (a, b) = self.buf.split_at(n);
        self.buf = b;
        Ok(a)
    }
    pub fn u8(&mut self) -> Result<u8> {
        Ok(self.take(1)?[0])
    }
    pub fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().expect("4 bytes")))
    }
    pub fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().expect("8 bytes")))
    }
    pub fn i64(&mut self) -> Result<i64> {
        Ok(i64::from_le_bytes(self.take(8)?.try_into().expect("8 bytes")))
    }
    pub fn f32(&mut self) -> Result<f32> {
        Ok(f32::from_bits(self.u32()?))
    }
    pub fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_bits(self.u64()?))
    }
    /// A length or count (a `u64` that must fit a `usize`).
    pub fn count(&mut self) -> Result<usize> {
        let n = self.u64()?;
        usize::try_from(n).map_err(|_| AgentError::Data(format!("{}: length {n} out of range", self.what)))
    }
    pub fn bytes(&mut self) -> Result<&'a [u8]> {
        let n = self.count()?;
        self.take(n)
    }
    pub fn str(&mut self) -> Result<&'a str> {
        let what = self.what;
        std::str::from_utf8(self.bytes()?).map_err(|e| AgentError::Data(format!("{what}: {e}")))
    }
    pub fn image(&mut self) -> Result<RgbImage> {
        let (width, height) = (self.u32()?, self.u32()?);
        let data = self.bytes()?.to_vec();
        if data.len() != width as usize * height as usize * 3 {
            return Err(AgentError::Data(format!("{}: an image of {width}x{height} holds {} bytes", self.what, data.len())));
        }
        Ok(RgbImage { width, height, data })
    }
    pub fn pixel_box(&mut self) -> Result<PixelBox> {
        Ok(PixelBox { x0: self.f32()?, y0: self.f32()?, x1: self.f32()?, y1: self.f32()? })
    }
    pub fn opt_pixel_box(&mut self) -> Result<Option<PixelBox>> {
        Ok(if self.u8()? == 1 { Some(self.pixel_box()?) } else { None })
    }
    pub fn opt_f32(&mut self) -> Result<Option<f32>> {
        Ok(if self.u8()? == 1 { Some(self.f32()?) } else { None })
    }
    pub fn detections(&mut self) -> Result<Vec<Detection>> {
        let n = self.count()?;
        (0..n).map(|_| Ok(Detection { bbox: [self.f32()?, self.f32()?, self.f32()?, self.f32()?], score: self.f32()?, category_id: self.u32()? })).collect()
    }
    /// Fails unless everything was read.
    pub fn finish(&self) -> Result<()> {
        if self.buf.is_empty() {
            Ok(())
        } else {
            Err(AgentError::Data(format!("{}: {} bytes left over", self.what, self.buf.len())))
        }
    }
}

/// GOR entries as bytes (what a round job reads of the database).
pub fn encode_gors(gors: &[GorEntry]) -> Vec<u8> {
    let mut w = Writer::default();
    w.u64(gors.len() as u64);
    for g in gors {
        w.i64(g.id);
        w.u64(g.stage as u64);
        w.str(g.category.name());
        w.u64(g.idx as u64);
        w.u64(g.seed);
        w.u64(g.attempts as u64);
        w.u64(g.resets as u64);
        w.image(&g.udo);
        w.image(&g.moa);
        w.pixel_box(&g.one_shot);
        w.opt_pixel_box(g.pick.as_ref());
        w.u64(g.supports.len() as u64);
        for s in &g.supports {
            w.image(s);
        }
    }
    w.buf
}

/// The inverse of [`encode_gors`].
pub fn decode_gors(bytes: &[u8]) -> Result<Vec<GorEntry>> {
    let mut r = Reader::new(bytes, "GOR bytes");
    let n = r.count()?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let id = r.i64()?;
        let stage = r.count()?;
        let name = r.str()?;
        let category = Category::from_name(name).map_err(|e| AgentError::Data(format!("GOR bytes: {e}")))?;
        let (idx, seed, attempts, resets) = (r.count()?, r.u64()?, r.count()?, r.count()?);
        let (udo, moa, one_shot) = (r.image()?, r.image()?, r.pixel_box()?);
        let pick = r.opt_pixel_box()?;
        let k = r.count()?;
        let supports = (0..k).map(|_| r.image()).collect::<Result<Vec<_>>>()?;
        out.push(GorEntry { id, stage, category, idx, seed, attempts, resets, udo, moa, one_shot, pick, supports });
    }
    r.finish()?;
    Ok(out)
}

/// An image set as bytes: its COCO JSON and its images' pixels (the folder is not kept).
pub fn encode_image_set(set: &ImageSet) -> Result<Vec<u8>> {
    let mut w = Writer::default();
    w.str(&serde_json::to_string(&set.coco).map_err(|e| AgentError::Data(e.to_string()))?);
    w.u64(set.images.len() as u64);
    for im in &set.images {
        w.image(im);
    }
    Ok(w.buf)
}

/// The inverse of [`encode_image_set`].
pub fn decode_image_set(bytes: &[u8]) -> Result<ImageSet> {
    let mut r = Reader::new(bytes, "image-set bytes");
    let coco = serde_json::from_str(r.str()?).map_err(|e| AgentError::Data(format!("image-set bytes: {e}")))?;
    let n = r.count()?;
    let images = (0..n).map(|_| r.image()).collect::<Result<Vec<_>>>()?;
    r.finish()?;
    Ok(ImageSet::from_parts(coco, images))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gors_and_detections_round_trip_exactly_and_truncation_is_named() {
        let img = |w: u32, v: u8| RgbImage { width: w, height: 2, data: vec![v; w as usize * 6] };
        let b = PixelBox { x0: 0.1, y0: f32::NAN, x1: 3.0, y1: -0.0 };
        let g = GorEntry {
            id: 7,
            stage: 2,
            category: Category::Bottle,
            idx: 1,
            seed: u64::MAX,
            attempts: 3,
            resets: 0,
            udo: img(3, 1),
            moa: img(4, 2),
            one_shot: b,
            pick: None,
            supports: vec![img(2, 9), img(1, 8)],
        };
        let bytes = encode_gors(std::slice::from_ref(&g));
        let back = decode_gors(&bytes).unwrap();
        assert_eq!(back.len(), 1);
        let h = &back[0];
        assert_eq!((h.id, h.stage, h.category, h.idx, h.seed, h.attempts, h.resets), (7, 2, Category::Bottle, 1, u64::MAX, 3, 0));
        assert_eq!((&h.udo, &h.moa, &h.supports, h.pick), (&g.udo, &g.moa, &g.supports, None));
        assert!(h.one_shot.y0.is_nan() && h.one_shot.y1.to_bits() == (-0.0f32).to_bits());
        let e = decode_gors(&bytes[..bytes.len() - 1]).unwrap_err().to_string();
        assert!(e.contains("GOR bytes: truncated"), "{e}");
        let d = vec![Detection { bbox: [1.5, 2.0, 3.25, 4.0], score: 0.1 + 0.2, category_id: 3 }];
        let mut w = Writer::default();
        w.detections(&d);
        let mut r = Reader::new(&w.buf, "dets");
        assert_eq!(r.detections().unwrap(), d);
        r.finish().unwrap();
    }
}
