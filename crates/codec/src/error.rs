//! The crate's one error type.

/// Why a brick could not be encoded or a payload decoded.
#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    /// The parameters asked for are outside what the mode allows.
    #[error("invalid codec parameters: {0}")]
    InvalidParameters(String),
    /// The values handed in do not match the shape.
    #[error("a brick of {shape} needs {expected} values, got {got}")]
    WrongLength {
        /// The shape, as text.
        shape: String,
        /// Values the shape needs.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// A payload that is truncated, inconsistent or not a brick payload at all.
    #[error("malformed brick payload: {0}")]
    Malformed(String),
    /// A JSON payload field that is not base64.
    #[error("malformed brick payload: {field} is not base64: {source}")]
    NotBase64 {
        /// The field.
        field: String,
        /// Why.
        source: base64::DecodeError,
    },
    /// A payload header whose mode and parameter are not a mode the codec has.
    #[error("malformed brick payload: {0}")]
    MalformedMode(#[source] Box<CodecError>),
    /// ZFP itself failed (for example a stream that ends before its last block).
    #[error("ZFP {0}")]
    Zfp(String),
    /// SZ3's compressor failed.
    #[error("{0}")]
    Sz3(String),
}

/// The crate's result type.
pub type Result<T, E = CodecError> = std::result::Result<T, E>;
