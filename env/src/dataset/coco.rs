//! COCO detection files: the one definition the generators write and the
//! agent's evaluator and detectors read (it re-exports these types).
//!
//! Boxes are `[x, y, w, h]` in pixels. Beyond COCO's fields, annotations may
//! carry `ignore`, `visibility` and `amodal_bbox`; instances that are heavily
//! occluded have `iscrowd = 1` and `ignore = 1`, so both pycocotools (which
//! reads `iscrowd`) and our evaluator leave them out of AP. Optional fields
//! may be absent, so files from other tools read too.

use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::error::{EnvError, Result};
use crate::objects::Category;

/// One image entry of a COCO annotation file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CocoImage {
    pub id: u64,
    pub file_name: String,
    pub width: u32,
    pub height: u32,
}

/// One ground-truth instance. `bbox` is `[x, y, w, h]` in pixels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CocoAnnotation {
    pub id: u64,
    pub image_id: u64,
    pub category_id: u32,
    pub bbox: [f64; 4],
    /// Area used for the COCO area ranges (odip writes the visible mask
    /// area); `w * h` of `bbox` when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub area: Option<f64>,
    /// 1 for heavily occluded instances: detections on them are neither rewarded nor punished.
    #[serde(default)]
    pub iscrowd: u8,
    /// 1 to ignore the instance in evaluation; treated exactly like `iscrowd`.
    #[serde(default)]
    pub ignore: u8,
    /// Visible fraction of the instance, in `[0, 1]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub visibility: Option<f64>,
    /// Box of the projected 3D hull, occlusion ignored.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub amodal_bbox: Option<[f64; 4]>,
    /// odip's training only: the box says where an object is, not its exact extent (a
    /// pseudo-label). It trains a detector's heat map, not its box offset and size.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub position_only: bool,
}

impl CocoAnnotation {
    /// The area COCO evaluation uses: the `area` field, else `w * h`.
    pub fn eval_area(&self) -> f64 {
        self.area.unwrap_or(self.bbox[2] * self.bbox[3])
    }
    /// Whether evaluation ignores this instance (`iscrowd` or `ignore` set).
    pub fn is_ignored(&self) -> bool {
        self.iscrowd != 0 || self.ignore != 0
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CocoCategory {
    pub id: u32,
    pub name: String,
    #[serde(default)]
    pub supercategory: String,
}

/// Where a dataset came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CocoInfo {
    pub description: String,
    pub version: String,
    #[serde(default)]
    pub kind: String,
    #[serde(default)]
    pub seed: u64,
}

/// A whole COCO annotation file (`annotations.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CocoDataset {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub info: Option<CocoInfo>,
    pub images: Vec<CocoImage>,
    pub annotations: Vec<CocoAnnotation>,
    pub categories: Vec<CocoCategory>,
}

impl CocoDataset {
    /// An empty dataset listing every odip category (novel ones first).
    pub fn new(kind: &str, seed: u64) -> Self {
        CocoDataset {
            info: Some(CocoInfo { description: "odip synthetic cell images".into(), version: env!("CARGO_PKG_VERSION").into(), kind: kind.into(), seed }),
            images: Vec::new(),
            annotations: Vec::new(),
            categories: categories(),
        }
    }

    /// Reads `path`.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let p = path.as_ref();
        let text = std::fs::read_to_string(p).map_err(|e| EnvError::io(p, e))?;
        serde_json::from_str(&text).map_err(|e| EnvError::invalid(p.display().to_string(), "file", format!("not a COCO detection file: {e}")))
    }

    /// Writes `path` as JSON.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let p = path.as_ref();
        let text = serde_json::to_string(self).map_err(|e| EnvError::invalid("dataset", "json", e.to_string()))?;
        std::fs::write(p, text).map_err(|e| EnvError::io(p, e))
    }

    /// Annotations of image `image_id`, in file order.
    pub fn annotations_of(&self, image_id: u64) -> impl Iterator<Item = &CocoAnnotation> {
        self.annotations.iter().filter(move |a| a.image_id == image_id)
    }

    /// Name of category `id`, or its number as text.
    pub fn category_name(&self, id: u32) -> String {
        self.categories.iter().find(|c| c.id == id).map(|c| c.name.clone()).unwrap_or_else(|| id.to_string())
    }
}

/// COCO categories of the cell's twelve categories, ids from [`Category::coco_id`].
pub fn categories() -> Vec<CocoCategory> {
    categories_of(&Category::ALL)
}

/// COCO categories of `list`: supercategory `novel`, `base` or `extra`, and for a
/// universe category its shape family (`universe/lathe`, …), which training reads to
/// draw hard negatives from the same family.
pub fn categories_of(list: &[Category]) -> Vec<CocoCategory> {
    list.iter()
        .map(|&c| {
            let sup = match c {
                Category::Universe(i) => format!("universe/{}", crate::objects::universe_spec(i).family.name()),
                _ if c.is_novel() => "novel".into(),
                _ if c.is_extra() => "extra".into(),
                _ => "base".into(),
            };
            CocoCategory { id: c.coco_id(), name: c.name().into(), supercategory: sup }
        })
        .collect()
}
