//! The one error type of `odip-agent`.
use thiserror::Error;

#[derive(Debug, Error)]
pub enum AgentError {
    /// A point cloud that is empty or holds non-finite values.
    #[error("invalid point cloud: {0}")]
    InvalidCloud(String),
    /// An error from the cell.
    #[error(transparent)]
    Env(#[from] odip_env::EnvError),
    /// A file that cannot be read or written (the message names the path).
    #[error("i/o: {0}")]
    Io(String),
    /// A run folder whose database another open run holds (the message names the
    /// folder and the holder); see [`crate::selftrain::RunLock`].
    #[error("busy: {0}")]
    Busy(String),
    /// A dataset, results file or checkpoint whose content is malformed or inconsistent.
    #[error("bad data: {0}")]
    Data(String),
    /// A detector configuration or input that does not fit the model (sizes, shots).
    #[error("detector: {0}")]
    Detector(String),
    /// A grasp policy name that is not one of [`crate::grasp::BUILTIN`].
    #[error("unknown grasp policy {0:?}; known: {known}", known = crate::grasp::BUILTIN.join(", "))]
    UnknownPolicy(String),
    /// An error from the tensor library.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

pub type Result<T> = std::result::Result<T, AgentError>;
