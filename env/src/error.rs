//! The one error type of `odip-env`.
//!
//! Every fallible call of the crate returns [`Result`]. Messages name the
//! offending field and value, so a caller (or a Python user, through the
//! bindings) can tell what to change without reading the source. An error
//! returned by [`crate::Cell::step`] or [`crate::Cell::reset`] leaves the cell
//! exactly as it was before the call.

use thiserror::Error;

/// What went wrong in the cell.
#[derive(Debug, Error)]
pub enum EnvError {
    /// A field of an action, a config or an option has a value the cell cannot use.
    /// `field` is the dotted path of the field (`"action.width"`), `value` its value as
    /// given, `reason` what a valid value looks like.
    #[error("invalid {field} = {value}: {reason}")]
    InvalidValue { field: String, value: String, reason: String },

    /// A category name that is not one of the cell's categories.
    #[error("unknown category {name:?}; known categories: {known}")]
    UnknownCategory { name: String, known: String },

    /// The GPU (or Mesa's software Vulkan driver) could not be opened, or a
    /// render call failed. On a machine without a GPU install
    /// `mesa-vulkan-drivers` (Vulkan) or `libegl-mesa0` (GL).
    #[error("renderer: {0}")]
    Render(String),

    /// A mesh file could not be read or parsed.
    #[error("mesh {path}: {reason}")]
    Mesh { path: String, reason: String },

    /// `step` was called before `reset`, or after the episode ended.
    #[error("{0}")]
    State(String),

    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

/// `Result` with [`EnvError`].
pub type Result<T> = std::result::Result<T, EnvError>;

impl EnvError {
    /// Builds [`EnvError::InvalidValue`].
    pub fn invalid(field: impl Into<String>, value: impl std::fmt::Display, reason: impl Into<String>) -> Self {
        EnvError::InvalidValue { field: field.into(), value: value.to_string(), reason: reason.into() }
    }

    /// Builds [`EnvError::Io`] for `path`.
    pub fn io(path: impl AsRef<std::path::Path>, source: std::io::Error) -> Self {
        EnvError::Io { path: path.as_ref().display().to_string(), source }
    }
}

/// Checks that `v` is finite, naming `field` otherwise.
pub fn ensure_finite(field: &str, v: f32) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(EnvError::invalid(field, v, "must be a finite number"))
    }
}
