//! `odip dataset`: COCO datasets from the cell.

use std::path::PathBuf;

use indicatif::{ProgressBar, ProgressStyle};
use odip_env::dataset::{generate, DatasetKind};

use super::names::{name, DatasetName};

#[derive(clap::Args)]
pub struct DatasetArgs {
    /// Which dataset.
    pub kind: DatasetName,
    /// `universe`: how many generated categories (u<first> onwards), 2 to 4096.
    #[arg(long, default_value_t = 1000)]
    pub categories: u32,
    /// `universe`: the first generated category's id (held-out sets use a range of
    /// their own, e.g. --first 4000 --categories 96).
    #[arg(long, default_value_t = 0)]
    pub first: u32,
    /// `universe`: the percentage of categories that own a few looks drawn once from
    /// the appearance bank (as the named categories own their palettes), so that their
    /// supports and instances look alike; 0, every instance drawn anew, by default.
    #[arg(long, default_value_t = 0)]
    pub owned_looks: u32,
    /// Number of images.
    #[arg(long, default_value_t = 100)]
    pub n: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder (gets annotations.json and images/).
    #[arg(long)]
    pub out: PathBuf,
    /// Image side, pixels.
    #[arg(long, default_value_t = 256)]
    pub image_size: u32,
    /// Worker threads (each its own scene); the files do not depend on it.
    #[arg(long, default_value_t = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1))]
    pub threads: usize,
}

pub fn run(a: DatasetArgs) -> anyhow::Result<()> {
    let kind = if a.kind == DatasetName::Universe {
        DatasetKind::universe(a.first, a.categories)?.with_owned_looks(a.owned_looks)?
    } else {
        DatasetKind::from_name(&name(a.kind))?
    };
    if a.kind == DatasetName::Universe && a.out.join("annotations.json").exists() {
        anyhow::bail!("{} already holds a dataset (annotations.json); choose another --out or remove it", a.out.display());
    }
    if a.kind != DatasetName::Universe && a.owned_looks != 0 {
        anyhow::bail!("--owned-looks {} applies to universe datasets only, not {}", a.owned_looks, name(a.kind));
    }
    let bar = ProgressBar::new(a.n as u64);
    bar.set_style(ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} {per_sec} ETA {eta}")?.progress_chars("=> "));
    bar.set_message(kind.name());
    let t = std::time::Instant::now();
    let ds = generate(kind, a.n, a.seed, a.image_size, a.threads, &a.out, &|done| bar.set_position(done as u64))?;
    bar.finish();
    let secs = t.elapsed().as_secs_f64();
    println!(
        "{}: {} images, {} annotations ({} marked heavily occluded) in {:.1} s ({:.1} images/s) -> {}",
        kind.name(),
        ds.images.len(),
        ds.annotations.len(),
        ds.annotations.iter().filter(|a| a.iscrowd == 1).count(),
        secs,
        ds.images.len() as f64 / secs,
        a.out.join("annotations.json").display()
    );
    Ok(())
}
