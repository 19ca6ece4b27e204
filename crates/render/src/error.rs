//! The crate's one error type.

/// Why a frame could not be rendered.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// The request is malformed or degenerate; the text names the field.
    #[error("invalid Image request: {0}")]
    Request(String),
    /// No usable GPU device, or the device refused what was asked (the text says what).
    #[error("GPU: {0}")]
    Gpu(String),
    /// A call into the GPU failed.
    #[error("GPU: {what}: {source}")]
    GpuCall {
        /// What was being done.
        what: String,
        /// wgpu's error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The GPU device was lost (a driver reset, a removed or hung GPU, or destroyed): this
    /// renderer draws nothing more, and [`crate::Renderer`] draws on the CPU from then on.
    #[error("GPU: the device was lost ({0})")]
    DeviceLost(String),
    /// A volume texture that a cached render relied on was evicted before the frame started
    /// (another frame needed the room); [`crate::GpuRenderer::render_cached`] turns this into
    /// "not cached", so callers see it only from lower-level calls.
    #[error("GPU: the volume texture was evicted while the frame was prepared")]
    Evicted,
    /// The CPU ray caster failed (a bug: the text says where).
    #[error("CPU renderer: {0}")]
    Cpu(String),
    /// The frame was cancelled by its caller before it was finished.
    #[error("the frame was cancelled")]
    Cancelled,
    /// The frame could not be encoded or decoded.
    #[error("image encoding: {0}")]
    Encode(String),
}

/// The crate's result type.
pub type Result<T, E = RenderError> = std::result::Result<T, E>;
