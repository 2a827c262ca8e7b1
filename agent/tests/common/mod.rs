//! A synthetic COCO dataset for detector tests: coloured squares on a noisy grey
//! background. Category 1 red, 2 blue, 3 green (ids as cube, can, box).
#![allow(dead_code)]
use odip_agent::detect::ImageSet;
use odip_agent::eval::{CocoAnnotation, CocoCategory, CocoDataset, CocoImage};
use odip_env::image::RgbImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub const COLOURS: [[u8; 3]; 3] = [[220, 40, 40], [40, 60, 220], [40, 200, 60]];

/// `n` images of `size`², each with 1–`max_objects` non-overlapping squares of side
/// `size/8 .. size/4`; every fifth object is marked `iscrowd` when `with_crowd`.
pub fn squares(n: usize, size: u32, max_objects: usize, seed: u64, with_crowd: bool) -> ImageSet {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut coco = CocoDataset {
        categories: (1..=3).map(|id| CocoCategory { id, name: format!("c{id}"), supercategory: "novel".into() }).collect(),
        ..Default::default()
    };
    let mut images = Vec::new();
    for i in 0..n {
        let mut img = RgbImage::filled(size, size, [128, 128, 128]);
        for p in img.data.iter_mut() {
            *p = (*p as i32 + rng.random_range(-12..=12)) as u8;
        }
        let mut placed: Vec<[f64; 4]> = Vec::new();
        let k = rng.random_range(1..=max_objects);
        for _ in 0..50 {
            if placed.len() == k {
                break;
            }
            let s = rng.random_range(size / 8..=size / 4) as f64;
            let (x, y) = (rng.random_range(0.0..size as f64 - s).floor(), rng.random_range(0.0..size as f64 - s).floor());
            let b = [x, y, s, s];
            if placed.iter().any(|p| x < p[0] + p[2] + 2.0 && p[0] < x + s + 2.0 && y < p[1] + p[3] + 2.0 && p[1] < y + s + 2.0) {
                continue;
            }
            placed.push(b);
            let cat = rng.random_range(1..=3u32);
            for yy in y as u32..(y + s) as u32 {
                for xx in x as u32..(x + s) as u32 {
                    img.put(xx as i64, yy as i64, COLOURS[cat as usize - 1]);
                }
            }
            let id = coco.annotations.len() as u64 + 1;
            let crowd = with_crowd && id.is_multiple_of(5);
            coco.annotations.push(CocoAnnotation {
                id,
                image_id: i as u64 + 1,
                category_id: cat,
                bbox: b,
                area: Some(s * s),
                iscrowd: crowd as u8,
                ignore: 0,
                visibility: Some(1.0),
                amodal_bbox: Some(b),
                position_only: false,
            });
        }
        coco.images.push(CocoImage { id: i as u64 + 1, file_name: format!("images/{i:06}.png"), width: size, height: size });
        images.push(img);
    }
    ImageSet::from_parts(coco, images)
}

/// Writes `set` in the `odip dataset` layout under `dir`.
pub fn write(set: &ImageSet, dir: &std::path::Path) {
    std::fs::create_dir_all(dir.join("images")).unwrap();
    set.coco.save(dir.join("annotations.json")).unwrap();
    for (im, px) in set.coco.images.iter().zip(&set.images) {
        px.save_png(dir.join(&im.file_name)).unwrap();
    }
}

pub fn tmp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("odip-agent-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}
