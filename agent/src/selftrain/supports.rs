//! How the robot picks the `k` supports of a category it pseudo-labels and is scored with.
//!
//! Algorithm 1 samples `k` supports at random ([`SupportChoice::Random`]). One draw of
//! three close-ups moves a round's validation AP by up to 10 points
//! (`docs/selftraining.md`): some views (the gripper over the object, a face that looks
//! like another category's) make poor supports. [`SupportChoice::Validated`] lets the
//! model say which views serve it: each candidate support, as a 1-shot query, should find
//! the robot's own one-shot boxes on the MOA images of *other* GORs of its category. The
//! `k` candidates with the highest mean score of those boxes are the supports. It reads
//! no ground truth: the one-shot box is the robot's label of the object it released.
//! The few-shot baseline chooses among its own annotated crops the same way, with its
//! fine-tune images' boxes as the references.
use odip_env::image::RgbImage;
use odip_env::Category;
use rand::seq::IndexedRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

use super::db::GorEntry;
use crate::detect::data::{crop_support, images_to_tensor};
use crate::detect::{iou, FewShotModel, ImageSet};
use crate::error::{AgentError, Result};

/// The rule that picks a category's `k` supports.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SupportChoice {
    /// `k` of the category's supports at random (Algorithm 1 as published).
    #[default]
    Random,
    /// The `k` best of up to `candidates` supports drawn at random, each scored by the
    /// model on up to `references` one-shot boxes of other GORs (the cost is
    /// `candidates × references` detector heads a category).
    Validated { candidates: usize, references: usize },
}

impl SupportChoice {
    /// For serde's `skip_serializing_if`: presets stored before the choice existed
    /// drew at random, and serialise as they did.
    pub fn is_random(&self) -> bool {
        *self == SupportChoice::Random
    }
    /// Errors naming the field when a validated choice cannot pick `k` supports.
    pub fn validate(&self, k: usize) -> Result<()> {
        match *self {
            SupportChoice::Validated { candidates, references } if candidates < k || references == 0 => Err(AgentError::Data(format!(
                "support_choice: candidates = {candidates}, references = {references} (need candidates >= k = {k} and at least one reference)"
            ))),
            _ => Ok(()),
        }
    }
}

impl std::str::FromStr for SupportChoice {
    type Err = AgentError;
    /// `random`, `validated` (the presets' [`VALIDATED_SUPPORTS`](super::preset::VALIDATED_SUPPORTS))
    /// or `validated:CANDIDATES:REFERENCES`.
    fn from_str(v: &str) -> Result<SupportChoice> {
        let bad = || AgentError::Data(format!("support choice {v:?}: expected random, validated or validated:CANDIDATES:REFERENCES"));
        let num = |s: &str| s.parse::<usize>().map_err(|_| bad());
        match v.split(':').collect::<Vec<_>>().as_slice() {
            ["random"] => Ok(SupportChoice::Random),
            ["validated"] => Ok(super::preset::VALIDATED_SUPPORTS),
            ["validated", c, r] => Ok(SupportChoice::Validated { candidates: num(c)?, references: num(r)? }),
            _ => Err(bad()),
        }
    }
}

/// A support candidate or a reference box, with the index of the GOR (or image) it came
/// from: a candidate is never scored on a reference of its own source.
struct Sourced<'a, T> {
    source: usize,
    item: &'a T,
}

/// `k` supports of `category` from the GORs' close-ups, by `choice`, judged by `model`
/// (the labeller when pseudo-labelling, the round's model when it is scored). One
/// choice; [`SupportChooser`] makes several with the same model and GORs.
pub fn choose_supports(
    model: &FewShotModel,
    gors: &[GorEntry],
    category: Category,
    k: usize,
    choice: SupportChoice,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<RgbImage>> {
    SupportChooser::new(model, gors).choose(category, k, choice, rng)
}

/// Several [`choose_supports`] with one model and one set of GORs (a round's scoring
/// draws): the model's score of a candidate on a reference is computed once and kept,
/// so a draw that meets a pair again (every draw, while a category's close-ups and GORs
/// fit within the limits) does not run the detector for it. The choices are those of
/// [`choose_supports`], to the bit.
pub struct SupportChooser<'a> {
    model: &'a FewShotModel,
    gors: &'a [GorEntry],
    /// `(category, candidate, reference)` → the candidate's score of that one-shot box;
    /// candidates and references by their place in the category's lists.
    scores: PairScores,
}

/// Kept pair scores of [`validated`], by `(category id, candidate, reference)`.
type PairScores = HashMap<(u32, usize, usize), f32>;

impl<'a> SupportChooser<'a> {
    pub fn new(model: &'a FewShotModel, gors: &'a [GorEntry]) -> Self {
        SupportChooser { model, gors, scores: HashMap::new() }
    }

    /// `k` supports of `category` by `choice` (see [`choose_supports`]).
    pub fn choose(&mut self, category: Category, k: usize, choice: SupportChoice, rng: &mut ChaCha8Rng) -> Result<Vec<RgbImage>> {
        let mine: Vec<(usize, &GorEntry)> = self.gors.iter().enumerate().filter(|(_, g)| g.category == category).collect();
        let views: Vec<Sourced<RgbImage>> = mine.iter().flat_map(|(i, g)| g.supports.iter().map(move |s| Sourced { source: *i, item: s })).collect();
        let SupportChoice::Validated { candidates, references } = choice else {
            return Ok(views.choose_multiple(rng, k.min(views.len())).map(|v| v.item.clone()).collect());
        };
        let refs: Vec<(usize, &RgbImage, [f32; 4])> = mine.iter().map(|(i, g)| (*i, &g.moa, g.one_shot.to_xyxy())).collect();
        let limits = Limits { k, candidates, references };
        validated(self.model, &views, &refs, category.coco_id(), limits, rng, &mut self.scores)
    }
}

/// `k` support crops of category `category_id` from the annotated boxes of `set` (short
/// side at least `min_px`), by `choice`, judged by `model` on the other images' boxes of
/// that category; `None` when `set` has no such box. `Random` is
/// [`SupportSet::sample`](crate::detect::SupportSet::sample)'s draw for one category.
#[allow(clippy::too_many_arguments)]
pub fn choose_crops(
    model: &FewShotModel,
    set: &ImageSet,
    category_id: u32,
    k: usize,
    min_px: f64,
    choice: SupportChoice,
    rng: &mut ChaCha8Rng,
) -> Result<Option<Vec<RgbImage>>> {
    let size = model.net.config().support_size;
    let mut boxes: Vec<(usize, [f64; 4])> = Vec::new();
    for i in 0..set.images.len() {
        for a in set.annotations(i) {
            if a.category_id == category_id && !a.is_ignored() && a.bbox[2].min(a.bbox[3]) >= min_px {
                boxes.push((i, a.bbox));
            }
        }
    }
    if boxes.is_empty() {
        return Ok(None);
    }
    let crops: Vec<RgbImage> = boxes.iter().map(|(i, b)| crop_support(&set.images[*i], *b, size)).collect();
    let views: Vec<Sourced<RgbImage>> = boxes.iter().zip(&crops).map(|((i, _), c)| Sourced { source: *i, item: c }).collect();
    let SupportChoice::Validated { candidates, references } = choice else {
        return Ok(Some(views.choose_multiple(rng, k.min(views.len())).map(|v| v.item.clone()).collect()));
    };
    let refs: Vec<(usize, &RgbImage, [f32; 4])> =
        boxes.iter().map(|(i, b)| (*i, &set.images[*i], [b[0] as f32, b[1] as f32, (b[0] + b[2]) as f32, (b[1] + b[3]) as f32])).collect();
    validated(model, &views, &refs, category_id, Limits { k, candidates, references }, rng, &mut PairScores::new()).map(Some)
}

/// How many supports a validated choice keeps, of how many candidates, judged on how
/// many references.
struct Limits {
    k: usize,
    candidates: usize,
    references: usize,
}

/// The `k` best of up to `candidates` views drawn from `views`, each scored by its mean
/// best score (IoU ≥ 0.5) on up to `references` boxes of `refs` drawn at random, a view
/// scored only on references of other sources. Ties keep the draw's order. A pair
/// already in `scores` (the same `views` and `refs`) is not computed again.
fn validated(
    model: &FewShotModel,
    views: &[Sourced<RgbImage>],
    refs: &[(usize, &RgbImage, [f32; 4])],
    category_id: u32,
    lim: Limits,
    rng: &mut ChaCha8Rng,
    scores: &mut PairScores,
) -> Result<Vec<RgbImage>> {
    // by index: a slice's draw depends on its length alone, so these are the draws of
    // the views and references themselves
    let cands: Vec<usize> = (0..views.len()).collect::<Vec<_>>().choose_multiple(rng, lim.candidates.min(views.len())).copied().collect();
    let picked: Vec<usize> = (0..refs.len()).collect::<Vec<_>>().choose_multiple(rng, lim.references.min(refs.len())).copied().collect();
    let cfg = model.net.config();
    // query features of a reference, computed when a pair first needs them
    let mut qfs: HashMap<usize, candle_core::Tensor> = HashMap::new();
    let mut scored: Vec<(f32, &RgbImage)> = Vec::with_capacity(cands.len());
    for &c in &cands {
        let view = &views[c];
        // the pairs of this candidate not scored yet: one support pass, their heads
        let todo: Vec<usize> = picked.iter().copied().filter(|&r| refs[r].0 != view.source && !scores.contains_key(&(category_id, c, r))).collect();
        if !todo.is_empty() {
            let sf = model.net.support_features(&images_to_tensor(&[view.item], cfg.support_size)?)?;
            for r in todo {
                let (_, image, one_shot) = refs[r];
                let qf = match qfs.entry(r) {
                    std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
                    std::collections::hash_map::Entry::Vacant(e) => e.insert(model.net.query_features(&images_to_tensor(&[image], cfg.query_size)?)?),
                };
                let dets = model.net.detect_features(qf, &sf, 1, category_id, image.width, image.height)?;
                scores.insert((category_id, c, r), dets.iter().filter(|d| iou(&d.bbox, &one_shot) >= 0.5).map(|d| d.score).fold(0.0, f32::max));
            }
        }
        // the mean over the references in the draw's order (the same sum every time)
        let (mut sum, mut n) = (0f32, 0usize);
        for &r in picked.iter().filter(|&&r| refs[r].0 != view.source) {
            sum += scores[&(category_id, c, r)];
            n += 1;
        }
        // a view with no reference of another source (one GOR so far) scores 0: the
        // draw's order decides among such views
        scored.push((if n > 0 { sum / n as f32 } else { 0.0 }, view.item));
    }
    // stable: equal scores keep the draw's order
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    Ok(scored.into_iter().take(lim.k).map(|s| s.1.clone()).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use odip_env::image::PixelBox;
    use rand::SeedableRng;

    /// A grey image with a red square of side `side` at (`x`, `y`).
    fn scene(size: u32, x: u32, y: u32, side: u32) -> RgbImage {
        let mut im = RgbImage::filled(size, size, [120, 120, 120]);
        for yy in y..y + side {
            for xx in x..x + side {
                let i = ((yy * size + xx) * 3) as usize;
                im.data[i..i + 3].copy_from_slice(&[200, 30, 30]);
            }
        }
        im
    }

    fn gor(id: i64, x: u32, supports: Vec<RgbImage>) -> GorEntry {
        let b = PixelBox { x0: x as f32, y0: 100.0, x1: (x + 48) as f32, y1: 148.0 };
        let moa = scene(256, x, 100, 48);
        GorEntry {
            id,
            stage: 1,
            category: Category::Cube,
            idx: id as usize,
            seed: 0,
            attempts: 1,
            resets: 0,
            udo: moa.clone(),
            moa,
            one_shot: b,
            pick: None,
            supports,
        }
    }

    #[test]
    fn validated_supports_are_the_views_that_find_the_robots_own_boxes() {
        let f0 = FewShotModel::shipped_base().unwrap();
        let object = scene(64, 8, 8, 48);
        let blank = RgbImage::filled(64, 64, [120, 120, 120]);
        // every GOR: two blank views, then one of the object
        let gors: Vec<GorEntry> = (0..4).map(|i| gor(i, 20 + 50 * i as u32, vec![blank.clone(), blank.clone(), object.clone()])).collect();
        let choice = SupportChoice::Validated { candidates: 12, references: 4 };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let chosen = choose_supports(&f0, &gors, Category::Cube, 3, choice, &mut rng).unwrap();
        assert_eq!(chosen.len(), 3);
        assert!(chosen.iter().all(|c| *c == object), "a blank view was chosen over the object's");
        // at random, the same seed draws some blank views
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let random = choose_supports(&f0, &gors, Category::Cube, 3, SupportChoice::Random, &mut rng).unwrap();
        assert!(random.contains(&blank), "the random draw of this seed holds a blank view");
        // no support of another category, and fewer views than k: all of them
        assert!(choose_supports(&f0, &gors, Category::Can, 3, choice, &mut rng).unwrap().is_empty());
        let one = [gor(9, 20, vec![object.clone()])];
        assert_eq!(choose_supports(&f0, &one, Category::Cube, 3, choice, &mut rng).unwrap().len(), 1);
    }

    #[test]
    fn a_validated_choice_needs_enough_candidates_and_a_reference() {
        assert!(SupportChoice::Random.validate(3).is_ok());
        assert!(SupportChoice::Validated { candidates: 40, references: 8 }.validate(3).is_ok());
        let e = SupportChoice::Validated { candidates: 2, references: 8 }.validate(3).unwrap_err().to_string();
        assert!(e.contains("candidates = 2") && e.contains("k = 3"), "{e}");
        assert!(SupportChoice::Validated { candidates: 40, references: 0 }.validate(3).is_err());
        assert_eq!("random".parse::<SupportChoice>().unwrap(), SupportChoice::Random);
        assert_eq!("validated".parse::<SupportChoice>().unwrap(), crate::selftrain::preset::VALIDATED_SUPPORTS);
        assert_eq!("validated:4:2".parse::<SupportChoice>().unwrap(), SupportChoice::Validated { candidates: 4, references: 2 });
        assert!("validated:4".parse::<SupportChoice>().unwrap_err().to_string().contains("\"validated:4\""));
    }
}
