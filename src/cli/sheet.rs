//! Contact sheets: UDO | supports | MOA with boxes, one row per GOR.

use odip_env::cell::GroundTruth;
use odip_env::image::RgbImage;
use odip_env::GorRecord;

/// Colour of the one-shot box (the robot's own label).
pub const ONE_SHOT: [u8; 3] = [40, 230, 60];
/// Colour of ground-truth boxes (evaluation only).
pub const TRUTH: [u8; 3] = [235, 40, 40];

/// One row: the UDO image, the supports (each scaled to half the table image
/// height, in two rows), and the MOA image with the one-shot box in green and
/// the ground-truth boxes of `moa_truth` in red.
pub fn row(rec: &GorRecord, moa_truth: Option<&GroundTruth>) -> RgbImage {
    let h = rec.udo_rgb.height;
    let s = h / 2;
    let cols = rec.supports.len().div_ceil(2) as u32;
    let gap = 4;
    let w = rec.udo_rgb.width + gap + cols * s + gap + rec.moa_rgb.width;
    let mut out = RgbImage::filled(w, h, [255; 3]);
    let mut udo = rec.udo_rgb.clone();
    if let Some(b) = &rec.pick_box {
        udo.draw_box(b, ONE_SHOT, 2);
    }
    out.blit(&udo, 0, 0);
    for (i, sup) in rec.supports.iter().enumerate() {
        let (c, r) = (i as u32 / 2, i as u32 % 2);
        out.blit(&sup.resized(s, s), rec.udo_rgb.width + gap + c * s, r * s);
    }
    let mut moa = rec.moa_rgb.clone();
    if let Some(t) = moa_truth {
        for inst in &t.instances {
            if let Some(b) = inst.tight_box {
                moa.draw_box(&b, TRUTH, 1);
            }
        }
    }
    moa.draw_box(&rec.one_shot_box, ONE_SHOT, 2);
    out.blit(&moa, rec.udo_rgb.width + gap + cols * s + gap, 0);
    out
}

/// Stacks rows vertically with a gap.
pub fn stack(rows: &[RgbImage]) -> RgbImage {
    let w = rows.iter().map(|r| r.width).max().unwrap_or(1);
    let h: u32 = rows.iter().map(|r| r.height + 4).sum::<u32>().max(1);
    let mut out = RgbImage::filled(w, h, [255; 3]);
    let mut y = 0;
    for r in rows {
        out.blit(r, 0, y);
        y += r.height + 4;
    }
    out
}
