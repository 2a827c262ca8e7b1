//! The COCO results format (detections), beside the annotation format of `odip dataset`.
use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::error::{AgentError, Result};

// The annotation-file types live in odip-env, which writes them; the
// evaluator and the detectors read the same definitions.
pub use odip_env::dataset::{CocoAnnotation, CocoCategory, CocoDataset, CocoImage, CocoInfo};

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
