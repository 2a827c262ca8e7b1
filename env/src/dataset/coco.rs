//! COCO detection files (the subset odip writes and reads).
//!
//! Boxes are `[x, y, w, h]` in pixels. Beyond COCO's fields, annotations
//! carry `ignore`, `visibility` and `amodal_bbox`; instances that are
//! heavily occluded have `iscrowd = 1` and `ignore = 1`, so both pycocotools
//! (which reads `iscrowd`) and our evaluator leave them out of AP.

use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::error::{EnvError, Result};
use crate::objects::Category;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CocoImage {
    pub id: u64,
    pub file_name: String,
    pub width: u32,
    pub height: u32,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CocoAnnotation {
    pub id: u64,
    pub image_id: u64,
    pub category_id: u32,
    pub bbox: [f32; 4],
    /// Visible mask area in pixels.
    pub area: f32,
    pub iscrowd: u8,
    #[serde(default)]
    pub ignore: u8,
    #[serde(default)]
    pub visibility: f32,
    #[serde(default)]
    pub amodal_bbox: Option<[f32; 4]>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CocoCategory {
    pub id: u32,
    pub name: String,
    pub supercategory: String,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CocoInfo {
    pub description: String,
    pub version: String,
    #[serde(default)]
    pub kind: String,
    #[serde(default)]
    pub seed: u64,
}

/// A COCO detection dataset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CocoDataset {
    pub info: CocoInfo,
    pub images: Vec<CocoImage>,
    pub annotations: Vec<CocoAnnotation>,
    pub categories: Vec<CocoCategory>,
}

impl CocoDataset {
    /// An empty dataset listing every odip category (novel ones first).
    pub fn new(kind: &str, seed: u64) -> Self {
        CocoDataset {
            info: CocoInfo { description: "odip synthetic cell images".into(), version: env!("CARGO_PKG_VERSION").into(), kind: kind.into(), seed },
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

    /// Writes `path` (pretty-printed JSON).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let p = path.as_ref();
        let text = serde_json::to_string(self).map_err(|e| EnvError::invalid("dataset", "json", e.to_string()))?;
        std::fs::write(p, text).map_err(|e| EnvError::io(p, e))
    }
}

/// COCO categories of every odip category, ids from [`Category::coco_id`].
pub fn categories() -> Vec<CocoCategory> {
    Category::ALL
        .iter()
        .map(|c| CocoCategory { id: c.coco_id(), name: c.name().into(), supercategory: if c.is_novel() { "novel".into() } else { "base".into() } })
        .collect()
}
