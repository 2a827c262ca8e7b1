//! An embedded 5×7 bitmap font for labels on report plots and contact sheets.
//!
//! Every printable ASCII character (32..=126) has a glyph; anything else draws as a
//! small box. Glyphs are 5 px wide and 7 px tall with 1 px between characters, and are
//! scaled by an integer factor (each font pixel becomes a `scale`×`scale` square).
//! There are no descenders: `g`, `p`, `q`, `y` and `j` sit inside the 7 rows.

use odip_env::image::RgbImage;

/// Width of a glyph in font pixels.
pub const GLYPH_WIDTH: u32 = 5;
/// Height of a glyph (and of a line of text) in font pixels.
pub const GLYPH_HEIGHT: u32 = 7;
/// Horizontal distance from one character to the next, in font pixels.
pub const ADVANCE: u32 = GLYPH_WIDTH + 1;

/// Glyph drawn for characters outside ASCII 32..=126.
const UNKNOWN: [u8; 7] = [0b00000, 0b11111, 0b10001, 0b10001, 0b10001, 0b11111, 0b00000];

/// Glyphs for ASCII 32..=126, one byte per row from the top; bit 4 is the leftmost column.
#[rustfmt::skip]
const GLYPHS: [[u8; 7]; 95] = [
    [0b00000, 0b00000, 0b00000, 0b00000, 0b00000, 0b00000, 0b00000], // ' '
    [0b00100, 0b00100, 0b00100, 0b00100, 0b00100, 0b00000, 0b00100], // !
    [0b01010, 0b01010, 0b01010, 0b00000, 0b00000, 0b00000, 0b00000], // "
    [0b01010, 0b01010, 0b11111, 0b01010, 0b11111, 0b01010, 0b01010], // #
    [0b00100, 0b01111, 0b10100, 0b01110, 0b00101, 0b11110, 0b00100], // $
    [0b11000, 0b11001, 0b00010, 0b00100, 0b01000, 0b10011, 0b00011], // %
    [0b01100, 0b10010, 0b10100, 0b01000, 0b10101, 0b10010, 0b01101], // &
    [0b00100, 0b00100, 0b01000, 0b00000, 0b00000, 0b00000, 0b00000], // '
    [0b00010, 0b00100, 0b01000, 0b01000, 0b01000, 0b00100, 0b00010], // (
    [0b01000, 0b00100, 0b00010, 0b00010, 0b00010, 0b00100, 0b01000], // )
    [0b00000, 0b00100, 0b10101, 0b01110, 0b10101, 0b00100, 0b00000], // *
    [0b00000, 0b00100, 0b00100, 0b11111, 0b00100, 0b00100, 0b00000], // +
    [0b00000, 0b00000, 0b00000, 0b00000, 0b01100, 0b00100, 0b01000], // ,
    [0b00000, 0b00000, 0b00000, 0b11111, 0b00000, 0b00000, 0b00000], // -
    [0b00000, 0b00000, 0b00000, 0b00000, 0b00000, 0b01100, 0b01100], // .
    [0b00000, 0b00001, 0b00010, 0b00100, 0b01000, 0b10000, 0b00000], // /
    [0b01110, 0b10001, 0b10011, 0b10101, 0b11001, 0b10001, 0b01110], // 0
    [0b00100, 0b01100, 0b00100, 0b00100, 0b00100, 0b00100, 0b01110], // 1
    [0b01110, 0b10001, 0b00001, 0b00010, 0b00100, 0b01000, 0b11111], // 2
    [0b11111, 0b00010, 0b00100, 0b00010, 0b00001, 0b10001, 0b01110], // 3
    [0b00010, 0b00110, 0b01010, 0b10010, 0b11111, 0b00010, 0b00010], // 4
    [0b11111, 0b10000, 0b11110, 0b00001, 0b00001, 0b10001, 0b01110], // 5
    [0b00110, 0b01000, 0b10000, 0b11110, 0b10001, 0b10001, 0b01110], // 6
    [0b11111, 0b00001, 0b00010, 0b00100, 0b01000, 0b01000, 0b01000], // 7
    [0b01110, 0b10001, 0b10001, 0b01110, 0b10001, 0b10001, 0b01110], // 8
    [0b01110, 0b10001, 0b10001, 0b01111, 0b00001, 0b00010, 0b01100], // 9
    [0b00000, 0b01100, 0b01100, 0b00000, 0b01100, 0b01100, 0b00000], // :
    [0b00000, 0b01100, 0b01100, 0b00000, 0b01100, 0b00100, 0b01000], // ;
    [0b00010, 0b00100, 0b01000, 0b10000, 0b01000, 0b00100, 0b00010], // <
    [0b00000, 0b00000, 0b11111, 0b00000, 0b11111, 0b00000, 0b00000], // =
    [0b01000, 0b00100, 0b00010, 0b00001, 0b00010, 0b00100, 0b01000], // >
    [0b01110, 0b10001, 0b00001, 0b00010, 0b00100, 0b00000, 0b00100], // ?
    [0b01110, 0b10001, 0b00001, 0b01101, 0b10101, 0b10101, 0b01110], // @
    [0b01110, 0b10001, 0b10001, 0b10001, 0b11111, 0b10001, 0b10001], // A
    [0b11110, 0b10001, 0b10001, 0b11110, 0b10001, 0b10001, 0b11110], // B
    [0b01110, 0b10001, 0b10000, 0b10000, 0b10000, 0b10001, 0b01110], // C
    [0b11100, 0b10010, 0b10001, 0b10001, 0b10001, 0b10010, 0b11100], // D
    [0b11111, 0b10000, 0b10000, 0b11110, 0b10000, 0b10000, 0b11111], // E
    [0b11111, 0b10000, 0b10000, 0b11110, 0b10000, 0b10000, 0b10000], // F
    [0b01110, 0b10001, 0b10000, 0b10111, 0b10001, 0b10001, 0b01111], // G
    [0b10001, 0b10001, 0b10001, 0b11111, 0b10001, 0b10001, 0b10001], // H
    [0b01110, 0b00100, 0b00100, 0b00100, 0b00100, 0b00100, 0b01110], // I
    [0b00111, 0b00010, 0b00010, 0b00010, 0b00010, 0b10010, 0b01100], // J
    [0b10001, 0b10010, 0b10100, 0b11000, 0b10100, 0b10010, 0b10001], // K
    [0b10000, 0b10000, 0b10000, 0b10000, 0b10000, 0b10000, 0b11111], // L
    [0b10001, 0b11011, 0b10101, 0b10101, 0b10001, 0b10001, 0b10001], // M
    [0b10001, 0b10001, 0b11001, 0b10101, 0b10011, 0b10001, 0b10001], // N
    [0b01110, 0b10001, 0b10001, 0b10001, 0b10001, 0b10001, 0b01110], // O
    [0b11110, 0b10001, 0b10001, 0b11110, 0b10000, 0b10000, 0b10000], // P
    [0b01110, 0b10001, 0b10001, 0b10001, 0b10101, 0b10010, 0b01101], // Q
    [0b11110, 0b10001, 0b10001, 0b11110, 0b10100, 0b10010, 0b10001], // R
    [0b01111, 0b10000, 0b10000, 0b01110, 0b00001, 0b00001, 0b11110], // S
    [0b11111, 0b00100, 0b00100, 0b00100, 0b00100, 0b00100, 0b00100], // T
    [0b10001, 0b10001, 0b10001, 0b10001, 0b10001, 0b10001, 0b01110], // U
    [0b10001, 0b10001, 0b10001, 0b10001, 0b10001, 0b01010, 0b00100], // V
    [0b10001, 0b10001, 0b10001, 0b10101, 0b10101, 0b10101, 0b01010], // W
    [0b10001, 0b10001, 0b01010, 0b00100, 0b01010, 0b10001, 0b10001], // X
    [0b10001, 0b10001, 0b10001, 0b01010, 0b00100, 0b00100, 0b00100], // Y
    [0b11111, 0b00001, 0b00010, 0b00100, 0b01000, 0b10000, 0b11111], // Z
    [0b01110, 0b01000, 0b01000, 0b01000, 0b01000, 0b01000, 0b01110], // [
    [0b00000, 0b10000, 0b01000, 0b00100, 0b00010, 0b00001, 0b00000], // backslash
    [0b01110, 0b00010, 0b00010, 0b00010, 0b00010, 0b00010, 0b01110], // ]
    [0b00100, 0b01010, 0b10001, 0b00000, 0b00000, 0b00000, 0b00000], // ^
    [0b00000, 0b00000, 0b00000, 0b00000, 0b00000, 0b00000, 0b11111], // _
    [0b01000, 0b00100, 0b00010, 0b00000, 0b00000, 0b00000, 0b00000], // `
    [0b00000, 0b00000, 0b01110, 0b00001, 0b01111, 0b10001, 0b01111], // a
    [0b10000, 0b10000, 0b10110, 0b11001, 0b10001, 0b10001, 0b11110], // b
    [0b00000, 0b00000, 0b01110, 0b10000, 0b10000, 0b10001, 0b01110], // c
    [0b00001, 0b00001, 0b01101, 0b10011, 0b10001, 0b10001, 0b01111], // d
    [0b00000, 0b00000, 0b01110, 0b10001, 0b11111, 0b10000, 0b01110], // e
    [0b00110, 0b01001, 0b01000, 0b11100, 0b01000, 0b01000, 0b01000], // f
    [0b00000, 0b00000, 0b01111, 0b10001, 0b01111, 0b00001, 0b01110], // g
    [0b10000, 0b10000, 0b10110, 0b11001, 0b10001, 0b10001, 0b10001], // h
    [0b00100, 0b00000, 0b01100, 0b00100, 0b00100, 0b00100, 0b01110], // i
    [0b00010, 0b00000, 0b00110, 0b00010, 0b00010, 0b10010, 0b01100], // j
    [0b10000, 0b10000, 0b10010, 0b10100, 0b11000, 0b10100, 0b10010], // k
    [0b01100, 0b00100, 0b00100, 0b00100, 0b00100, 0b00100, 0b01110], // l
    [0b00000, 0b00000, 0b11010, 0b10101, 0b10101, 0b10001, 0b10001], // m
    [0b00000, 0b00000, 0b10110, 0b11001, 0b10001, 0b10001, 0b10001], // n
    [0b00000, 0b00000, 0b01110, 0b10001, 0b10001, 0b10001, 0b01110], // o
    [0b00000, 0b00000, 0b11110, 0b10001, 0b11110, 0b10000, 0b10000], // p
    [0b00000, 0b00000, 0b01111, 0b10001, 0b01111, 0b00001, 0b00001], // q
    [0b00000, 0b00000, 0b10110, 0b11001, 0b10000, 0b10000, 0b10000], // r
    [0b00000, 0b00000, 0b01110, 0b10000, 0b01110, 0b00001, 0b11110], // s
    [0b01000, 0b01000, 0b11100, 0b01000, 0b01000, 0b01001, 0b00110], // t
    [0b00000, 0b00000, 0b10001, 0b10001, 0b10001, 0b10011, 0b01101], // u
    [0b00000, 0b00000, 0b10001, 0b10001, 0b10001, 0b01010, 0b00100], // v
    [0b00000, 0b00000, 0b10001, 0b10001, 0b10101, 0b10101, 0b01010], // w
    [0b00000, 0b00000, 0b10001, 0b01010, 0b00100, 0b01010, 0b10001], // x
    [0b00000, 0b00000, 0b10001, 0b10001, 0b01111, 0b00001, 0b01110], // y
    [0b00000, 0b00000, 0b11111, 0b00010, 0b00100, 0b01000, 0b11111], // z
    [0b00010, 0b00100, 0b00100, 0b01000, 0b00100, 0b00100, 0b00010], // {
    [0b00100, 0b00100, 0b00100, 0b00100, 0b00100, 0b00100, 0b00100], // |
    [0b01000, 0b00100, 0b00100, 0b00010, 0b00100, 0b00100, 0b01000], // }
    [0b00000, 0b00000, 0b01000, 0b10101, 0b00010, 0b00000, 0b00000], // ~
];

/// The rows of `c`'s glyph (the box glyph for characters without one).
fn glyph(c: char) -> &'static [u8; 7] {
    match c {
        ' '..='~' => &GLYPHS[c as usize - 32],
        _ => &UNKNOWN,
    }
}

/// Calls `f(dx, dy)` for every inked pixel of `text` laid out on one line at `scale`,
/// relative to the top-left corner of the text's box.
fn for_each_ink(text: &str, scale: u32, mut f: impl FnMut(i64, i64)) {
    let s = i64::from(scale.max(1));
    for (i, c) in text.chars().enumerate() {
        let x0 = i as i64 * i64::from(ADVANCE) * s;
        for (row, bits) in glyph(c).iter().enumerate() {
            for col in 0..GLYPH_WIDTH {
                if bits & (1 << (GLYPH_WIDTH - 1 - col)) != 0 {
                    let (px, py) = (x0 + i64::from(col) * s, row as i64 * s);
                    for dy in 0..s {
                        for dx in 0..s {
                            f(px + dx, py + dy);
                        }
                    }
                }
            }
        }
    }
}

/// Draws `text` on one line with its top-left corner at `(x, y)`, each font pixel a
/// `scale`×`scale` square (`scale` 0 counts as 1). Pixels outside `img` are clipped.
pub fn draw_text(img: &mut RgbImage, x: i64, y: i64, text: &str, rgb: [u8; 3], scale: u32) {
    for_each_ink(text, scale, |dx, dy| img.put(x + dx, y + dy, rgb));
}

/// Draws `text` rotated a quarter turn anticlockwise, so that it reads bottom to top
/// (a y-axis label). `(x, y)` is the top-left corner of the rotated box, which is
/// [`text_height`] wide and [`text_width`] tall.
pub fn draw_text_up(img: &mut RgbImage, x: i64, y: i64, text: &str, rgb: [u8; 3], scale: u32) {
    let w = i64::from(text_width(text, scale));
    for_each_ink(text, scale, |dx, dy| img.put(x + dy, y + w - 1 - dx, rgb));
}

/// Width in pixels of `text` drawn at `scale`: from the first glyph's left edge to the
/// last glyph's right edge (no trailing spacing); 0 for the empty string.
pub fn text_width(text: &str, scale: u32) -> u32 {
    let n = text.chars().count() as u32;
    if n == 0 {
        0
    } else {
        (n * ADVANCE - 1) * scale.max(1)
    }
}

/// Height in pixels of a line of text at `scale`.
pub fn text_height(scale: u32) -> u32 {
    GLYPH_HEIGHT * scale.max(1)
}

/// `text` shortened so that it is at most `max_width` pixels wide at `scale`, ending
/// in `...` when something was cut (or just cut, when not even the dots fit).
pub fn truncate_to_width(text: &str, max_width: u32, scale: u32) -> String {
    if text_width(text, scale) <= max_width {
        return text.to_string();
    }
    let per_char = ADVANCE * scale.max(1);
    // Characters that fit: n glyphs need n * per_char - scale pixels.
    let fit = ((max_width + scale.max(1)) / per_char) as usize;
    if fit > 3 {
        text.chars().take(fit - 3).chain("...".chars()).collect()
    } else {
        text.chars().take(fit).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const WHITE: [u8; 3] = [255, 255, 255];
    const INK: [u8; 3] = [10, 20, 30];

    /// `(x0, y0, x1, y1)` inclusive bounds of the pixels that are not `bg`.
    fn ink_bounds(img: &RgbImage, bg: [u8; 3]) -> Option<(u32, u32, u32, u32)> {
        let mut b: Option<(u32, u32, u32, u32)> = None;
        for y in 0..img.height {
            for x in 0..img.width {
                if img.get(x, y) != bg {
                    b = Some(match b {
                        None => (x, y, x, y),
                        Some((x0, y0, x1, y1)) => (x0.min(x), y0.min(y), x1.max(x), y1.max(y)),
                    });
                }
            }
        }
        b
    }

    #[test]
    fn text_lands_in_its_box_and_width_matches() {
        for scale in 1..=3 {
            let mut img = RgbImage::filled(200, 60, WHITE);
            // H and M are inked in their first and last columns and first and last rows.
            let text = "HM 0x:H";
            draw_text(&mut img, 7, 11, text, INK, scale);
            let (x0, y0, x1, y1) = ink_bounds(&img, WHITE).expect("text drew nothing");
            assert_eq!((x0, y0), (7, 11), "scale {scale}");
            assert_eq!(x1 - x0 + 1, text_width(text, scale), "scale {scale}");
            assert_eq!(y1 - y0 + 1, text_height(scale), "scale {scale}");
            // Only the requested colour is used.
            assert!(img.data.chunks(3).all(|p| p == WHITE || p == INK));
        }
    }

    #[test]
    fn rotated_text_occupies_the_transposed_box() {
        let mut img = RgbImage::filled(40, 80, WHITE);
        let text = "HMH";
        draw_text_up(&mut img, 5, 9, text, INK, 2);
        let (x0, y0, x1, y1) = ink_bounds(&img, WHITE).unwrap();
        assert_eq!((x0, y0), (5, 9));
        assert_eq!(x1 - x0 + 1, text_height(2));
        assert_eq!(y1 - y0 + 1, text_width(text, 2));
        // The text reads bottom to top: the first H's left stem is the bottom row.
        let bottom: Vec<bool> = (x0..=x1).map(|x| img.get(x, y1) == INK).collect();
        assert!(bottom.iter().all(|&b| b), "bottom row should be H's full left stem");
    }

    #[test]
    fn every_printable_glyph_has_ink_and_is_distinct() {
        for c in '!'..='~' {
            assert!(glyph(c).iter().any(|&r| r != 0), "{c:?} is blank");
            assert!(glyph(c).iter().all(|&r| r < 32), "{c:?} is wider than 5");
        }
        for a in '!'..='~' {
            for b in '!'..a {
                assert_ne!(glyph(a), glyph(b), "{a:?} and {b:?} look the same");
            }
        }
        assert!(GLYPHS[0].iter().all(|&r| r == 0), "space is blank");
    }

    #[test]
    fn unknown_characters_draw_a_box() {
        assert_eq!(text_width("é", 1), text_width("e", 1));
        let mut img = RgbImage::filled(10, 10, WHITE);
        draw_text(&mut img, 0, 0, "é", INK, 1);
        assert_eq!(ink_bounds(&img, WHITE), Some((0, 1, 4, 5)));
        assert_eq!(img.get(2, 3), WHITE, "the box is hollow");
    }

    #[test]
    fn clipped_and_degenerate_input_is_fine() {
        let mut img = RgbImage::filled(8, 8, WHITE);
        draw_text(&mut img, -20, -3, "clipped text", INK, 2);
        draw_text(&mut img, 1_000_000, 5, "far away", INK, 1);
        draw_text(&mut img, 0, 0, "", INK, 1);
        assert_eq!(text_width("", 3), 0);
        assert_eq!(text_width("a", 0), text_width("a", 1));
        let mut empty = RgbImage::filled(0, 0, WHITE);
        draw_text(&mut empty, 0, 0, "x", INK, 1);
    }

    #[test]
    fn truncation_fits() {
        assert_eq!(truncate_to_width("short", 100, 1), "short");
        let t = truncate_to_width("a rather long caption", 60, 1);
        assert!(text_width(&t, 1) <= 60 && t.ends_with("..."), "{t:?}");
        assert_eq!(text_width(&t, 1), 59, "uses the room there is");
        assert_eq!(truncate_to_width("abcdef", 11, 1), "ab");
        assert_eq!(truncate_to_width("abcdef", 3, 1), "");
        for w in 0..80 {
            for s in 1..3 {
                assert!(text_width(&truncate_to_width("truncate me, please", w, s), s) <= w);
            }
        }
    }

    /// The specimen inks every line in its colour; `ODIP_PLOT_PNG=1 cargo test -p
    /// odip-agent --lib plot` also writes it to the temp dir to look at.
    #[test]
    fn example_png_shows_what_it_draws() {
        let lines: Vec<String> = (32u8..=126).collect::<Vec<u8>>().chunks(24).map(|c| c.iter().map(|&b| b as char).collect()).collect();
        let mut img = RgbImage::filled(420, 160, WHITE);
        let mut y = 6;
        for line in &lines {
            draw_text(&mut img, 6, y, line, [0, 0, 0], 2);
            y += 22;
        }
        draw_text(&mut img, 6, y, "AP50 = 0.734 (stage 3/5) [few-shot] +12.5% <ok?> #7 & 'x' \"y\"!", [30, 60, 160], 1);
        draw_text(&mut img, 6, y + 12, "The quick brown fox jumps over the lazy dog; unknown: \u{e9}\u{3bb}", [0, 0, 0], 1);
        draw_text_up(&mut img, 404, 6, "rotated AP", [160, 30, 30], 1);
        let count =
            |img: &RgbImage, rgb: [u8; 3]| (0..img.height).flat_map(|y| (0..img.width).map(move |x| (x, y))).filter(|&(x, y)| img.get(x, y) == rgb).count();
        assert!(count(&img, [0, 0, 0]) > 2000, "the specimen's black lines are inked");
        assert!(count(&img, [30, 60, 160]) > 100 && count(&img, [160, 30, 30]) > 30, "the coloured and the rotated line are inked");
        if std::env::var("ODIP_PLOT_PNG").as_deref() == Ok("1") {
            img.save_png(std::env::temp_dir().join("plot_check_font.png")).unwrap();
        }
    }
}
