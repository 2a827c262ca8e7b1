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
}

pub type Result<T> = std::result::Result<T, AgentError>;
