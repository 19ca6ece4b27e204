//! libzfp with nothing around it — finite values only, no mask, no payload header — through
//! the crate's one libzfp wrapper (`zfp.rs`): the baseline `cvol-bench codec` holds the codec
//! to. Not part of the codec's interface.

use crate::error::{CodecError, Result};
use crate::zfp::Zfp;
use crate::{BrickShape, Mode};

/// One reused stream and field, and one output buffer of the largest stream size.
pub struct PlainZfp {
    zfp: Zfp,
    buffer: Vec<u8>,
}

impl Default for PlainZfp {
    fn default() -> Self {
        Self::new()
    }
}

impl PlainZfp {
    /// A new stream.
    pub fn new() -> Self {
        Self { zfp: Zfp::new(), buffer: Vec::new() }
    }

    /// The largest stream `mode` can produce for `shape`: what a stream given to
    /// [`PlainZfp::decompress`] must be padded to.
    pub fn padded_size(&mut self, shape: BrickShape, mode: Mode) -> usize {
        self.zfp.configure(mode, shape)
    }

    /// Compresses `values` (finite, `shape`'s voxels) into the buffer; the stream's length.
    pub fn compress(&mut self, values: &[f32], shape: BrickShape, mode: Mode) -> Result<usize> {
        check_voxels(values.len(), shape)?;
        let capacity = self.zfp.configure(mode, shape);
        if self.buffer.len() < capacity {
            self.buffer.resize(capacity, 0);
        }
        // SAFETY: the buffer holds `capacity` bytes, the largest stream for this configuration,
        // and `values` holds the configured shape's voxels (checked above).
        unsafe { self.zfp.compress_raw(values, self.buffer.as_mut_ptr(), self.buffer.len()) }
    }

    /// The first `length` bytes of the buffer: the stream the last `compress` wrote.
    pub fn stream(&self, length: usize) -> &[u8] {
        &self.buffer[..length.min(self.buffer.len())]
    }

    /// Decompresses `stream`, padded with zeros to [`PlainZfp::padded_size`], into `values`.
    pub fn decompress(
        &mut self,
        stream: &mut [u8],
        values: &mut [f32],
        shape: BrickShape,
        mode: Mode,
    ) -> Result<usize> {
        check_voxels(values.len(), shape)?;
        let capacity = self.zfp.configure(mode, shape);
        if stream.len() < capacity {
            return Err(CodecError::Zfp(format!(
                "a stream of {} bytes must be padded to {capacity}",
                stream.len()
            )));
        }
        self.zfp.decompress(stream, values)
    }

    /// Compresses `values` and decompresses the result into `out`, from the buffer itself.
    pub fn round_trip(
        &mut self,
        values: &[f32],
        out: &mut [f32],
        shape: BrickShape,
        mode: Mode,
    ) -> Result<()> {
        self.compress(values, shape, mode)?;
        check_voxels(out.len(), shape)?;
        self.zfp.decompress(&mut self.buffer, out).map(drop)
    }
}

fn check_voxels(len: usize, shape: BrickShape) -> Result<()> {
    if len != shape.nx * shape.ny * shape.nz {
        return Err(CodecError::Zfp(format!("{len} values for a {shape:?} brick")));
    }
    Ok(())
}
