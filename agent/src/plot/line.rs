//! Pixel lines straight into an [`RgbImage`], for pictures that are not charts (the grasp
//! evaluation's gripper outlines).

use odip_env::image::RgbImage;

/// A `w` px wide line (Bresenham with a `w`×`w` brush) from `a` to `b`, putting only pixels `keep` accepts.
pub(crate) fn thick_line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), rgb: [u8; 3], w: i64, keep: impl Fn(i64, i64) -> bool) {
    let (mut x, mut y) = (a.0.round() as i64, a.1.round() as i64);
    let (x1, y1) = (b.0.round() as i64, b.1.round() as i64);
    let (dx, dy) = ((x1 - x).abs(), -(y1 - y).abs());
    let (sx, sy) = (if x < x1 { 1 } else { -1 }, if y < y1 { 1 } else { -1 });
    let mut err = dx + dy;
    loop {
        for (ox, oy) in (0..w).flat_map(|oy| (0..w).map(move |ox| (ox, oy))) {
            if keep(x + ox, y + oy) {
                img.put(x + ox, y + oy, rgb);
            }
        }
        if x == x1 && y == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}
