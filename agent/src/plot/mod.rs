//! Report plots and contact sheets for the self-training run.
//!
//! - [`chart`]: line charts of metrics per stage or iteration, with dashed reference lines
//!   for baselines ([`LineChart`], [`Series`], [`RefLine`], [`palette`]), drawn with
//!   `plotters` in an embedded DejaVu Sans, to pixels or SVG;
//! - [`sheet`]: captioned contact-sheet grids of images and title bars ([`grid`], [`titled`]),
//!   drawn straight into [`RgbImage`](odip_env::image::RgbImage)s;
//! - [`font`]: the 5×7 bitmap font of the sheets' captions ([`draw_text`], [`text_width`]);
//! - [`line`]: pixel lines for pictures that are not charts.
pub mod chart;
pub mod font;
pub mod line;
pub mod sheet;

pub use chart::{palette, LineChart, RefLine, Series};
pub use font::{draw_text, draw_text_up, text_height, text_width, truncate_to_width};
pub use sheet::{grid, title_bar_height, titled};
