//! The crate's one error type.

/// Why a frame could not be rendered.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// The request is malformed or degenerate; the text names the field.
    #[error("invalid Image request: {0}")]
    Request(String),
}

/// The crate's result type.
pub type Result<T, E = RenderError> = std::result::Result<T, E>;
