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
use crate::objects::{Category, Looks};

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
    /// The procedural universe's categories `first..first + count`
    /// ([`Category::Universe`]), for pretraining on many categories. Half the scenes
    /// are dense single-category trays on the N-table (10–16 objects of one
    /// category and 0–2 of each of two others, as a pile the robot picks from), half
    /// sparse tables of 4–8 objects of distinct categories on the B-table.
    /// `owned_looks`: the percentage of categories that own their looks
    /// ([`Looks::Owned`]); 0 (every instance drawn anew) unless
    /// [`DatasetKind::with_owned_looks`] sets it.
    Universe { first: u16, count: u16, owned_looks: u8 },
}

impl DatasetKind {
    pub fn name(self) -> &'static str {
        match self {
            DatasetKind::Ycb2d => "ycb2d",
            DatasetKind::DenseYcb2d => "dense-ycb2d",
            DatasetKind::Finetune => "finetune",
            DatasetKind::Base => "base",
            DatasetKind::Pretrain => "pretrain",
            DatasetKind::Universe { .. } => "universe",
        }
    }

    /// The universe's categories `first..first + count`; the range must lie within
    /// `0..Category::UNIVERSE_SIZE` and hold at least two categories.
    pub fn universe(first: u32, count: u32) -> Result<Self> {
        let size = Category::UNIVERSE_SIZE as u32;
        if count < 2 || count > size {
            return Err(EnvError::invalid("universe categories", count, format!("must be 2 to {size}")));
        }
        if first.checked_add(count).is_none_or(|end| end > size) {
            return Err(EnvError::invalid("universe first category", first, format!("first + categories ({count}) must be at most {size}")));
        }
        Ok(DatasetKind::Universe { first: first as u16, count: count as u16, owned_looks: 0 })
    }

    /// A universe dataset in which `percent` % of the categories own their looks
    /// ([`Looks::Owned`]); an error for other kinds or a percentage above 100.
    pub fn with_owned_looks(self, percent: u32) -> Result<Self> {
        match self {
            DatasetKind::Universe { first, count, .. } if percent <= 100 => Ok(DatasetKind::Universe { first, count, owned_looks: percent as u8 }),
            DatasetKind::Universe { .. } => Err(EnvError::invalid("owned looks", percent, "must be a percentage, 0 to 100")),
            _ => Err(EnvError::invalid("owned looks", percent, format!("apply to universe datasets only, not {}", self.name()))),
        }
    }

    /// The looks a scene of this kind gives universe objects.
    fn looks(self) -> Looks {
        match self {
            DatasetKind::Universe { owned_looks, .. } if owned_looks > 0 => Looks::Owned { share: owned_looks as f32 / 100.0 },
            _ => Looks::PerInstance,
        }
    }

    /// The categories a dataset of this kind lists.
    pub fn categories(self) -> Vec<Category> {
        match self {
            DatasetKind::Pretrain => Category::EVERY.to_vec(),
            DatasetKind::Universe { first, count, .. } => (first..first + count).map(Category::Universe).collect(),
            _ => Category::ALL.to_vec(),
        }
    }

    pub fn from_name(s: &str) -> Result<Self> {
        match s {
            "ycb2d" => Ok(DatasetKind::Ycb2d),
            "dense-ycb2d" => Ok(DatasetKind::DenseYcb2d),
            "finetune" => Ok(DatasetKind::Finetune),
            "base" => Ok(DatasetKind::Base),
            "pretrain" => Ok(DatasetKind::Pretrain),
            "universe" => Err(EnvError::invalid("dataset kind", s, "needs its categories: DatasetKind::universe(first, count)")),
            _ => Err(EnvError::invalid("dataset kind", s, "must be one of ycb2d, dense-ycb2d, finetune, base, pretrain, universe")),
        }
    }

    /// The objects of scene `rng` draws, and the side of the drop region.
    fn draw(self, rng: &mut ChaCha8Rng) -> (Vec<Category>, f32) {
        let novel = Category::NOVEL;
        let main = novel[rng.random_range(0..4)];
        let mut v = Vec::new();
        match self {
            DatasetKind::Ycb2d | DatasetKind::DenseYcb2d => {
                let (n, extra) = if self == DatasetKind::Ycb2d {
                    (rng.random_range(10..=12), 2)
                } else {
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
            DatasetKind::Universe { first, count, .. } => {
                let pick = |rng: &mut ChaCha8Rng| Category::Universe(first + rng.random_range(0..count));
                let main = pick(rng);
                v = vec![main; rng.random_range(10..=16)];
                for _ in 0..2 {
                    let other = pick(rng);
                    let k = rng.random_range(0..=2);
                    v.extend(std::iter::repeat_n(other, k));
                }
                (v, layout::PILE_REGION)
            }
        }
    }
}

/// Renders one scene of `kind` from `(seed, index)`: its image and annotations.
pub fn generate_scene(scene: &mut Scene, config: &CellConfig, kind: DatasetKind, seed: u64, index: u64) -> Result<(RgbImage, GroundTruth)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15).rotate_left(17));
    scene.set_looks(kind.looks());
    if let DatasetKind::Universe { first, count, .. } = kind {
        return universe_scene(scene, config, first, count, &mut rng);
    }
    let (objects, region) = kind.draw(&mut rng);
    scene.clear(config.image_size, config.focal_256, &config.randomization, &mut rng);
    scene.drop_pile(&objects, Table::N, region, 0.02, &mut rng);
    scene.remove_fallen();
    let frame = scene.render_table(Table::N)?;
    let truth = GroundTruth::from_frame(scene, Table::N, &frame, &scene.cameras[0]);
    Ok((RgbImage { width: frame.width, height: frame.height, data: frame.rgb }, truth))
}

/// A universe scene: a dense tray on the N-table or a sparse B-table (see
/// [`DatasetKind::Universe`]).
fn universe_scene(scene: &mut Scene, config: &CellConfig, first: u16, count: u16, rng: &mut ChaCha8Rng) -> Result<(RgbImage, GroundTruth)> {
    let dense = rng.random_bool(0.5);
    let table = if dense { Table::N } else { Table::B };
    let objects = if dense {
        DatasetKind::Universe { first, count, owned_looks: 0 }.draw(rng).0
    } else {
        let k = rng.random_range(4..=8usize).min(count as usize);
        let mut ids: Vec<u16> = Vec::with_capacity(k);
        while ids.len() < k {
            let c = first + rng.random_range(0..count);
            if !ids.contains(&c) {
                ids.push(c);
            }
        }
        ids.into_iter().map(Category::Universe).collect()
    };
    scene.clear(config.image_size, config.focal_256, &config.randomization, rng);
    if dense {
        scene.drop_pile(&objects, table, layout::PILE_REGION, 0.02, rng);
    } else {
        scene.scatter(&objects, table, 0.13, 0.008, rng);
    }
    scene.remove_fallen();
    let frame = scene.render_table(table)?;
    let truth = GroundTruth::from_frame(scene, table, &frame, &scene.cameras[table as usize]);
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
    if matches!(kind, DatasetKind::Pretrain | DatasetKind::Universe { .. }) {
        ds.categories = super::coco::categories_of(&kind.categories());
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
                position_only: false,
            });
        }
    }
    ds.save(out.join("annotations.json"))?;
    Ok(ds)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn owned_looks_are_a_universe_percentage() {
        let u = DatasetKind::universe(0, 10).unwrap();
        assert_eq!(u.looks(), Looks::PerInstance);
        assert_eq!(u.with_owned_looks(0).unwrap().looks(), Looks::PerInstance);
        assert_eq!(u.with_owned_looks(50).unwrap().looks(), Looks::Owned { share: 0.5 });
        let e = u.with_owned_looks(101).unwrap_err().to_string();
        assert!(e.contains("101") && e.contains("percentage"), "{e}");
        let e = DatasetKind::Base.with_owned_looks(50).unwrap_err().to_string();
        assert!(e.contains("50") && e.contains("base"), "{e}");
        assert_eq!(u.with_owned_looks(50).unwrap().categories(), u.categories());
    }
}
