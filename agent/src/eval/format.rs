//! The COCO annotation and results formats, as `odip dataset` writes them.
use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::error::{AgentError, Result};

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
    /// Area used for the COCO area ranges; `w * h` of `bbox` when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub area: Option<f64>,
    /// 1 for heavily occluded instances: detections on them are neither rewarded nor punished.
    #[serde(default)]
    pub iscrowd: u8,
    /// 1 to ignore the instance in evaluation; treated exactly like `iscrowd`.
    #[serde(default)]
    pub ignore: u8,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub visibility: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub amodal_bbox: Option<[f64; 4]>,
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

/// A whole COCO annotation file (`annotations.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CocoDataset {
    pub images: Vec<CocoImage>,
    pub annotations: Vec<CocoAnnotation>,
    pub categories: Vec<CocoCategory>,
}

impl CocoDataset {
    /// Reads a COCO annotation file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| AgentError::Io(format!("{}: {e}", path.display())))?;
        serde_json::from_str(&text).map_err(|e| AgentError::Data(format!("{}: {e}", path.display())))
    }
    /// Writes it as JSON.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        write_json(path.as_ref(), self)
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

/// One detection in the COCO results format.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CocoDetection {
    pub image_id: u64,
    pub category_id: u32,
    /// `[x, y, w, h]` in pixels.
    pub bbox: [f64; 4],
    pub score: f64,
}

/// Reads a COCO results file (a JSON list of detections).
pub fn load_detections(path: impl AsRef<Path>) -> Result<Vec<CocoDetection>> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| AgentError::Io(format!("{}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| AgentError::Data(format!("{}: {e}", path.display())))
}

pub(crate) fn write_json<T: Serialize + ?Sized>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string(value).map_err(|e| AgentError::Data(format!("json: {e}")))?;
    std::fs::write(path, text).map_err(|e| AgentError::Io(format!("{}: {e}", path.display())))
}
