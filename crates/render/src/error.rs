//! The crate's one error type.

/// Why a frame could not be rendered.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// The request is malformed or degenerate; the text names the field.
    #[error("invalid Image request: {0}")]
    Request(String),
    /// No usable GPU device, or the device failed.
    #[error("GPU: {0}")]
    Gpu(String),
    /// The frame could not be encoded or decoded.
    #[error("image encoding: {0}")]
    Encode(String),
}

/// The crate's result type.
pub type Result<T, E = RenderError> = std::result::Result<T, E>;
