//! Dataset generators: the paper's test and fine-tune sets, and base-category
//! scenes for pretraining, deterministic from a seed (image `i` depends only
//! on `(seed, i)`, so any thread count gives the same files).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

use super::coco::{CocoAnnotation, CocoDataset, CocoImage};
use crate::cell::layout::{self, Table};
use crate::cell::{CellConfig, GroundTruth, Randomization, Scene};
use crate::error::{EnvError, Result};
use crate::image::RgbImage;
use crate::objects::Category;

/// Which dataset.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DatasetKind {
    /// YCB2D-like test scenes: 10–12 objects of a main novel category plus
    /// 0–2 of each other novel category, piled.
    Ycb2d,
    /// Dense-YCB2D-like: the main category's dense pile (20–22 cubes, 18–20
    /// cans, 16–18 boxes or bottles) plus 0–1 of each other novel category.
    DenseYcb2d,
    /// Fine-tune images for the baselines: 4–7 novel objects of mixed
    /// categories, loosely spread, fully annotated.
    Finetune,
    /// Base categories only (for pretraining): 6–12 base objects, piled loosely.
    Base,
    /// Pretraining on 16 categories: as `Base`, each object drawn from the
    /// eight base categories and the eight [`Category::EXTRA`] shapes.
    Pretrain,
}

impl DatasetKind {
    pub fn name(self) -> &'static str {
        match self {
            DatasetKind::Ycb2d => "ycb2d",
            DatasetKind::DenseYcb2d => "dense-ycb2d",
            DatasetKind::Finetune => "finetune",
            DatasetKind::Base => "base",
            DatasetKind::Pretrain => "pretrain",
        }
    }

    pub fn from_name(s: &str) -> Result<Self> {
        match s {
            "ycb2d" => Ok(DatasetKind::Ycb2d),
            "dense-ycb2d" => Ok(DatasetKind::DenseYcb2d),
            "finetune" => Ok(DatasetKind::Finetune),
            "base" => Ok(DatasetKind::Base),
            "pretrain" => Ok(DatasetKind::Pretrain),
            _ => Err(EnvError::invalid("dataset kind", s, "must be one of ycb2d, dense-ycb2d, finetune, base, pretrain")),
        }
    }

    /// The objects of scene `rng` draws, and the side of the drop region.
    fn draw(self, rng: &mut ChaCha8Rng) -> (Vec<Category>, f32) {
        let novel = Category::NOVEL;
        let main = novel[rng.random_range(0..4)];
        let mut v = Vec::new();
        match self {
            DatasetKind::Ycb2d | DatasetKind::DenseYcb2d => {
                let (n, extra) = if self == DatasetKind::Ycb2d { (rng.random_range(10..=12), 2) } else {
                    let (lo, hi) = main.dense_pile_range();
                    (rng.random_range(lo..=hi), 1)
                };
                v.extend(std::iter::repeat_n(main, n));
                for &o in novel.iter().filter(|&&o| o != main) {
                    let k = rng.random_range(0..=extra);
                    v.extend(std::iter::repeat_n(o, k));
                }
                (v, layout::PILE_REGION)
            }
            DatasetKind::Finetune => {
                for _ in 0..rng.random_range(4..=7) {
                    v.push(novel[rng.random_range(0..4)]);
                }
                (v, 0.26)
            }
            DatasetKind::Base => {
                for _ in 0..rng.random_range(6..=12) {
                    v.push(Category::BASE[rng.random_range(0..Category::BASE.len())]);
                }
                (v, 0.24)
            }
            DatasetKind::Pretrain => {
                let pool: Vec<Category> = Category::BASE.iter().chain(&Category::EXTRA).copied().collect();
                for _ in 0..rng.random_range(6..=12) {
                    v.push(pool[rng.random_range(0..pool.len())]);
                }
                (v, 0.24)
            }
        }
    }
}

/// Renders one scene of `kind` from `(seed, index)`: its image and annotations.
pub fn generate_scene(scene: &mut Scene, config: &CellConfig, kind: DatasetKind, seed: u64, index: u64) -> Result<(RgbImage, GroundTruth)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15).rotate_left(17));
    let (objects, region) = kind.draw(&mut rng);
    scene.clear(config.image_size, config.focal_256, &config.randomization, &mut rng);
    scene.drop_pile(&objects, Table::N, region, 0.02, &mut rng);
    scene.remove_fallen();
    let frame = scene.render_table(Table::N)?;
    let truth = GroundTruth::from_frame(scene, Table::N, &frame, &scene.cameras[0]);
    Ok((RgbImage { width: frame.width, height: frame.height, data: frame.rgb }, truth))
}

/// Writes `n` images of `kind` to `out/images/` and `out/annotations.json`,
/// on `threads` threads (each with its own scene). `progress` is called
/// with the number of images done.
pub fn generate(kind: DatasetKind, n: usize, seed: u64, image_size: u32, threads: usize, out: &Path, progress: &(dyn Fn(usize) + Sync)) -> Result<CocoDataset> {
    let config = CellConfig { image_size, randomization: Randomization::default(), ..Default::default() };
    config.validate()?;
    let images_dir = out.join("images");
    std::fs::create_dir_all(&images_dir).map_err(|e| EnvError::io(&images_dir, e))?;
    let threads = threads.clamp(1, 16).min(n.max(1));
    let done = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<Result<Vec<(u64, GroundTruth)>>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let (config, images_dir, done) = (&config, &images_dir, &done);
                s.spawn(move || -> Result<Vec<(u64, GroundTruth)>> {
                    let mut scene = Scene::new(config.physics.clone(), config.gripper.clone(), config.image_size, config.focal_256)?;
                    let mut out = Vec::new();
                    for i in (t..n).step_by(threads) {
                        let (img, truth) = generate_scene(&mut scene, config, kind, seed, i as u64)?;
                        img.save_png(images_dir.join(format!("{i:06}.png")))?;
                        out.push((i as u64, truth));
                        progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
                    }
                    Ok(out)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Err(EnvError::State("a generator thread panicked".into())))).collect()
    });
    let mut all: Vec<(u64, GroundTruth)> = Vec::with_capacity(n);
    for r in results {
        all.extend(r?);
    }
    all.sort_by_key(|(i, _)| *i);
    let mut ds = CocoDataset::new(kind.name(), seed);
    if kind == DatasetKind::Pretrain {
        ds.categories = super::coco::categories_of(&Category::EVERY);
    }
    for (i, truth) in all {
        ds.images.push(CocoImage { id: i, file_name: format!("images/{i:06}.png"), width: truth.width, height: truth.height });
        for inst in &truth.instances {
            let Some(b) = inst.tight_box else { continue };
            let crowd = inst.heavily_occluded as u8;
            ds.annotations.push(CocoAnnotation {
                id: ds.annotations.len() as u64 + 1,
                image_id: i,
                category_id: inst.category.coco_id(),
                bbox: b.to_xywh().map(f64::from),
                area: Some(inst.visible_pixels as f64),
                iscrowd: crowd,
                ignore: crowd,
                visibility: Some(inst.visibility as f64),
                amodal_bbox: Some(inst.amodal_box.to_xywh().map(f64::from)),
            });
        }
    }
    ds.save(out.join("annotations.json"))?;
    Ok(ds)
}
