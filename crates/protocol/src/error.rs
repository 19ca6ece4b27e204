//! The protocol's errors: each becomes an `Error` message naming the request and the problem.

use serde::Serialize;

/// What went wrong with a request, by the code a client can act on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// The frame is not a JSON object (or not UTF-8).
    BadJson,
    /// `type` is missing or names no request this server knows.
    UnknownType,
    /// A field is missing, of the wrong type, or out of its range.
    BadField,
    /// The inbound frame exceeds the size limit.
    TooLarge,
    /// The file or folder does not exist inside the served root, or the name tries to leave it.
    UnknownFile,
    /// The file exists but cannot be read as a cube (damaged, unsupported).
    BadFile,
    /// A Volume or Image request came before any FileSelect succeeded.
    NoFileSelected,
    /// The level is not on the cube's ladder.
    UnknownLevel,
    /// The crop box is empty or leaves the cube.
    BadCrop,
    /// A brick id past the end of the level's grid.
    UnknownBrick,
    /// More bricks, pixels or requests in flight than the documented limits allow.
    LimitExceeded,
    /// The frame could not be rendered (no GPU adapter, device error).
    RenderFailed,
    /// A Movie was stopped by a newer Image or Movie request.
    Cancelled,
    /// Anything else: a read or encode failure on the server.
    Internal,
}

/// A failed request.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct ProtocolError {
    /// The code.
    pub code: ErrorCode,
    /// A sentence for people: which field, file or limit, and why.
    pub message: String,
}

impl ProtocolError {
    /// An error with `code` and `message`.
    pub fn new(code: ErrorCode, message: impl Into<String>) -> Self {
        Self { code, message: message.into() }
    }
}

impl ProtocolError {
    /// The error of a request that named the host's image `file_id`: the message names it.
    pub fn for_file_id(mut self, file_id: i64) -> Self {
        self.message = format!("file_id {file_id}: {}", self.message);
        self
    }

    /// As [`ProtocolError::for_file_id`] when the request named an id (and the message does
    /// not name it already).
    pub(crate) fn naming(self, file_id: Option<i64>) -> Self {
        match file_id {
            Some(id) if !self.message.starts_with("file_id ") => self.for_file_id(id),
            _ => self,
        }
    }
}

impl From<cube::CubeError> for ProtocolError {
    fn from(error: cube::CubeError) -> Self {
        use cube::CubeError as E;
        let code = match &error {
            E::UnknownLevel { .. } => ErrorCode::UnknownLevel,
            E::UnknownBrick { .. } => ErrorCode::UnknownBrick,
            E::RegionOutside { .. } => ErrorCode::BadCrop,
            E::Io { .. }
            | E::Fits { .. }
            | E::Hdf5 { .. }
            | E::UnknownFormat { .. }
            | E::Invalid { .. } => ErrorCode::BadFile,
        };
        Self::new(code, error.to_string())
    }
}

impl From<codec::CodecError> for ProtocolError {
    fn from(error: codec::CodecError) -> Self {
        match error {
            codec::CodecError::InvalidParameters(message) => {
                Self::new(ErrorCode::BadField, format!("codec: {message}"))
            }
            other => Self::new(ErrorCode::Internal, other.to_string()),
        }
    }
}

impl From<render::RenderError> for ProtocolError {
    fn from(error: render::RenderError) -> Self {
        match error {
            render::RenderError::Request(message) => Self::new(ErrorCode::BadField, message),
            other => Self::new(ErrorCode::RenderFailed, other.to_string()),
        }
    }
}

/// The crate's result type.
pub type Result<T, E = ProtocolError> = std::result::Result<T, E>;
