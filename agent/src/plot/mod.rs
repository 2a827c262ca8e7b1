//! Report plots and contact sheets for the self-training run, drawn straight into
//! [`RgbImage`](odip_env::image::RgbImage)s (save them with `save_png`), with no plotting
//! or font dependency.
//!
//! - [`font`]: an embedded 5×7 bitmap font ([`draw_text`], [`text_width`]);
//! - [`chart`]: line charts of metrics per stage or iteration, with dashed reference lines
//!   for baselines ([`LineChart`], [`Series`], [`RefLine`], [`palette`]);
//! - [`sheet`]: captioned contact-sheet grids of images and title bars ([`grid`], [`titled`]).
pub mod chart;
pub mod font;
pub mod sheet;

pub use chart::{palette, LineChart, RefLine, Series};
pub use font::{draw_text, draw_text_up, text_height, text_width, truncate_to_width};
pub use sheet::{grid, title_bar_height, titled};
