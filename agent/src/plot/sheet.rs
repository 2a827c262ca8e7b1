//! Contact sheets: many small images (camera views, support crops, detections of the
//! self-training run) in one captioned grid, and title bars above any image.

use odip_env::image::RgbImage;

use super::font::{draw_text, text_height, text_width, truncate_to_width};

/// Space between tiles and around the sheet, in pixels.
pub const GAP: u32 = 4;
/// Height of the caption strip under each tile, in pixels.
pub const CAPTION_HEIGHT: u32 = 12;

const SHEET_BACKGROUND: [u8; 3] = [88, 88, 88];
const CAPTION_TEXT: [u8; 3] = [240, 240, 240];
const TITLE_BACKGROUND: [u8; 3] = [36, 36, 36];
const TITLE_TEXT: [u8; 3] = [255, 255, 255];

/// A contact sheet of `tiles`, `columns` to a row (at least 1, at most the number of
/// tiles), on a grey background with [`GAP`] pixels between and around the tiles.
///
/// Each image is resized to `tile_size`×`tile_size` (stretched if it is not square) and
/// its caption is centred in a [`CAPTION_HEIGHT`] strip under it, cut to the tile width.
/// The sheet is `c * tile_size + (c + 1) * GAP` wide and
/// `r * (tile_size + CAPTION_HEIGHT) + (r + 1) * GAP` tall for `c` columns and `r` rows.
pub fn grid(tiles: &[(RgbImage, String)], columns: usize, tile_size: u32) -> RgbImage {
    let cols = columns.clamp(1, tiles.len().max(1));
    let rows = tiles.len().div_ceil(cols);
    let cell_h = tile_size + CAPTION_HEIGHT;
    let width = cols as u32 * tile_size + (cols as u32 + 1) * GAP;
    let height = rows as u32 * cell_h + (rows as u32 + 1) * GAP;
    let mut sheet = RgbImage::filled(width, height, SHEET_BACKGROUND);
    for (i, (img, caption)) in tiles.iter().enumerate() {
        let x = GAP + (i % cols) as u32 * (tile_size + GAP);
        let y = GAP + (i / cols) as u32 * (cell_h + GAP);
        if img.width > 0 && img.height > 0 && tile_size > 0 {
            sheet.blit(&img.resized(tile_size, tile_size), x, y);
        }
        let caption = truncate_to_width(caption, tile_size, 1);
        let cx = i64::from(x) + (i64::from(tile_size) - i64::from(text_width(&caption, 1))) / 2;
        let cy = i64::from(y + tile_size) + (i64::from(CAPTION_HEIGHT) - i64::from(text_height(1))) / 2;
        draw_text(&mut sheet, cx, cy, &caption, CAPTION_TEXT, 1);
    }
    sheet
}

/// `img` with a dark title bar above it carrying `title` (white, centred; scale 2 when
/// it fits, else scale 1, cut to the width). The bar is [`title_bar_height`] tall.
pub fn titled(img: &RgbImage, title: &str) -> RgbImage {
    let bar = title_bar_height();
    let mut out = RgbImage::filled(img.width, img.height + bar, TITLE_BACKGROUND);
    out.blit(img, 0, bar);
    let room = img.width.saturating_sub(2 * GAP);
    let scale = if text_width(title, 2) <= room { 2 } else { 1 };
    let title = truncate_to_width(title, room, scale);
    let x = (i64::from(img.width) - i64::from(text_width(&title, scale))) / 2;
    let y = (i64::from(bar) - i64::from(text_height(scale))) / 2;
    draw_text(&mut out, x, y, &title, TITLE_TEXT, scale);
    out
}

/// Height of the bar [`titled`] adds.
pub fn title_bar_height() -> u32 {
    text_height(2) + 2 * 6
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tile(rgb: [u8; 3], w: u32, h: u32) -> RgbImage {
        RgbImage::filled(w, h, rgb)
    }

    /// Pixels of colour `rgb` in the top `rows` rows of `img`.
    fn pixels_of(img: &RgbImage, rgb: [u8; 3], rows: u32) -> Vec<(u32, u32)> {
        (0..rows.min(img.height)).flat_map(|y| (0..img.width).map(move |x| (x, y))).filter(|&(x, y)| img.get(x, y) == rgb).collect()
    }

    #[test]
    fn grid_has_the_expected_size_and_tiles_in_place() {
        let colors = [[200, 0, 0], [0, 200, 0], [0, 0, 200], [200, 200, 0], [0, 200, 200]];
        let tiles: Vec<(RgbImage, String)> = colors.iter().enumerate().map(|(i, &c)| (tile(c, 40 + 10 * i as u32, 30), format!("tile {i}"))).collect();
        let sheet = grid(&tiles, 3, 32);
        assert_eq!(sheet.width, 3 * 32 + 4 * GAP);
        assert_eq!(sheet.height, 2 * (32 + CAPTION_HEIGHT) + 3 * GAP);
        for (i, &c) in colors.iter().enumerate() {
            let x = GAP + (i as u32 % 3) * (32 + GAP);
            let y = GAP + (i as u32 / 3) * (32 + CAPTION_HEIGHT + GAP);
            for (dx, dy) in [(0, 0), (31, 0), (0, 31), (31, 31), (16, 16)] {
                assert_eq!(sheet.get(x + dx, y + dy), c, "tile {i} at +({dx}, {dy})");
            }
            // Gaps stay grey; captions put light text under the tile.
            assert_eq!(sheet.get(x - 1, y), SHEET_BACKGROUND);
            let caption_px = (y + 32..y + 32 + CAPTION_HEIGHT).flat_map(|yy| (x..x + 32).map(move |xx| (xx, yy)));
            assert!(caption_px.into_iter().any(|(xx, yy)| sheet.get(xx, yy) == CAPTION_TEXT), "tile {i} has no caption");
        }
        // The sixth cell is empty.
        assert_eq!(sheet.get(GAP + 2 * (32 + GAP) + 16, GAP + 32 + CAPTION_HEIGHT + GAP + 16), SHEET_BACKGROUND);
    }

    #[test]
    fn long_captions_are_cut_to_the_tile() {
        let tiles = vec![(tile([0, 0, 0], 8, 8), "a caption far too long for a small tile".to_string()); 2];
        let sheet = grid(&tiles, 2, 40);
        // Caption pixels never reach into the gap between the tiles.
        for y in GAP + 40..GAP + 40 + CAPTION_HEIGHT {
            for x in GAP + 40..2 * GAP + 40 {
                assert_eq!(sheet.get(x, y), SHEET_BACKGROUND, "caption spills at ({x}, {y})");
            }
        }
    }

    #[test]
    fn columns_are_clamped_and_empty_input_is_fine() {
        let tiles = vec![(tile([9, 9, 9], 5, 5), String::new()); 2];
        assert_eq!(grid(&tiles, 10, 16).width, 2 * 16 + 3 * GAP, "no more columns than tiles");
        assert_eq!(grid(&tiles, 0, 16).width, 16 + 2 * GAP, "0 columns means 1");
        let empty = grid(&[], 4, 16);
        assert_eq!((empty.width, empty.height), (16 + 2 * GAP, GAP));
        let odd = vec![(RgbImage::default(), "zero-size".to_string()), (tile([1, 2, 3], 1, 1), "é".to_string())];
        let sheet = grid(&odd, 2, 0);
        assert_eq!(sheet.height, CAPTION_HEIGHT + 2 * GAP);
        assert_eq!(grid(&odd, 1, 8).get(GAP, GAP + 8 + CAPTION_HEIGHT + GAP), [1, 2, 3]);
    }

    #[test]
    fn titled_adds_a_bar_with_text() {
        let img = tile([0, 120, 0], 300, 50);
        let t = titled(&img, "stage 3: detections");
        let bar = title_bar_height();
        assert_eq!((t.width, t.height), (300, 50 + bar));
        assert_eq!(t.get(0, bar), [0, 120, 0]);
        assert_eq!(t.get(299, bar + 49), [0, 120, 0]);
        let text = pixels_of(&t, TITLE_TEXT, bar);
        assert!(!text.is_empty());
        let (x0, x1) = (text.iter().map(|p| p.0).min().unwrap(), text.iter().map(|p| p.0).max().unwrap());
        assert_eq!(x1 - x0 + 1, text_width("stage 3: detections", 2), "scale 2 title fits");
        assert!((i64::from(x0) - i64::from(299 - x1)).abs() <= 1, "centred");
        // Narrow images get a smaller, cut title; zero-size images still work.
        let narrow = titled(&tile([0, 0, 0], 100, 10), "a rather long title");
        assert_eq!(narrow.height, 10 + bar);
        let lit = pixels_of(&narrow, TITLE_TEXT, bar);
        assert!(!lit.is_empty() && lit.iter().all(|p| p.0 >= GAP && p.0 < 100 - GAP), "cut title stays inside the bar's margins");
        assert_eq!(titled(&RgbImage::default(), "x").height, bar);
    }

    /// The example sheet holds every tile's colour and its title; `ODIP_PLOT_PNG=1 cargo
    /// test -p odip-agent --lib plot` also writes it to the temp dir to look at.
    #[test]
    fn example_png_shows_what_it_draws() {
        let tiles: Vec<(RgbImage, String)> = (0..7u32)
            .map(|i| {
                let (w, h) = (64 + 16 * i, 48);
                let mut img = RgbImage::filled(w, h, [250, 250, 245]);
                for y in 0..h {
                    for x in 0..w {
                        if (x / 8 + y / 8 + i) % 2 == 0 {
                            img.put(i64::from(x), i64::from(y), super::super::chart::palette(i as usize));
                        }
                    }
                }
                (img, format!("object_{i:02} score 0.{}", 90 - 7 * i))
            })
            .collect();
        let sheet = titled(&grid(&tiles, 4, 96), "Stage 2: support crops");
        let count =
            |img: &RgbImage, rgb: [u8; 3]| (0..img.height).flat_map(|y| (0..img.width).map(move |x| (x, y))).filter(|&(x, y)| img.get(x, y) == rgb).count();
        for i in 0..7 {
            assert!(count(&sheet, super::super::chart::palette(i)) > 500, "tile {i}'s colour is on the sheet");
        }
        assert!(count(&sheet, TITLE_TEXT) > 50, "the title is drawn");
        if std::env::var("ODIP_PLOT_PNG").as_deref() == Ok("1") {
            sheet.save_png(std::env::temp_dir().join("plot_check_sheet.png")).unwrap();
        }
    }
}
