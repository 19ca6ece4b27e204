//! The one place that calls the SZ3 kind's C: SZ3's compressor (`sz3/cvol_sz3_encode.cpp`) and
//! our decoder of its stream (`sz3/cvol_sz3_decode.c`, the file the browser compiles too).

use std::os::raw::c_char;

use crate::error::{CodecError, Result};
use crate::BrickShape;

const MESSAGE_BYTES: usize = 256;

extern "C" {
    fn cvol_sz3_encode_bound(nx: usize, ny: usize, nz: usize) -> usize;
    fn cvol_sz3_encode(
        values: *const f32,
        nx: usize,
        ny: usize,
        nz: usize,
        bound: f64,
        out: *mut u8,
        capacity: usize,
        message: *mut c_char,
    ) -> usize;
    fn cvol_sz3_decode(
        stream: *const u8,
        length: usize,
        nx: usize,
        ny: usize,
        nz: usize,
        out: *mut f32,
        message: *mut c_char,
    ) -> i32;
}

fn message(buffer: &[u8; MESSAGE_BYTES]) -> String {
    let end = buffer.iter().position(|&b| b == 0).unwrap_or(MESSAGE_BYTES);
    String::from_utf8_lossy(&buffer[..end]).into_owned()
}

/// Appends SZ3's stream of `values` (finite, x fastest), every value within `bound`.
pub(crate) fn encode(
    values: &[f32],
    shape: BrickShape,
    bound: f64,
    out: &mut Vec<u8>,
) -> Result<usize> {
    debug_assert_eq!(values.len(), shape.voxel_count());
    // SAFETY: a pure function of the shape.
    let capacity = unsafe { cvol_sz3_encode_bound(shape.nx, shape.ny, shape.nz) };
    let start = out.len();
    out.reserve(capacity);
    let mut text = [0u8; MESSAGE_BYTES];
    // SAFETY: `values` holds the shape's voxels; the spare capacity is `capacity` bytes, the most
    // the encoder writes (it checks); `text` is the message buffer's size.
    let written = unsafe {
        cvol_sz3_encode(
            values.as_ptr(),
            shape.nx,
            shape.ny,
            shape.nz,
            bound,
            out.spare_capacity_mut().as_mut_ptr().cast(),
            capacity,
            text.as_mut_ptr().cast(),
        )
    };
    if written == 0 || written > capacity {
        return Err(CodecError::Sz3(message(&text)));
    }
    // SAFETY: the encoder initialised the first `written` bytes of the spare capacity.
    unsafe { out.set_len(start + written) };
    Ok(written)
}

/// Decodes SZ3's stream of a brick of `shape` into `values` (its voxel count).
pub(crate) fn decode(stream: &[u8], shape: BrickShape, values: &mut [f32]) -> Result<()> {
    assert_eq!(values.len(), shape.voxel_count(), "the caller sizes the output");
    let mut text = [0u8; MESSAGE_BYTES];
    // SAFETY: the decoder reads at most `stream.len()` bytes, writes at most the shape's voxels
    // into `values` (which holds them) and a NUL-terminated message into `text`.
    let status = unsafe {
        cvol_sz3_decode(
            stream.as_ptr(),
            stream.len(),
            shape.nx,
            shape.ny,
            shape.nz,
            values.as_mut_ptr(),
            text.as_mut_ptr().cast(),
        )
    };
    if status == 0 {
        Ok(())
    } else {
        Err(CodecError::Malformed(message(&text)))
    }
}
