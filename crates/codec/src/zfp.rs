//! The one place that calls libzfp: a reusable stream and field, 3-D float32, x fastest, no ZFP
//! header in the stream (as CARTA sends its 2-D tiles; the payload header carries the shape and
//! mode instead).

use std::os::raw::c_void;

use crate::error::{CodecError, Result};
use crate::{BrickShape, Mode};

/// The calls of libzfp 1.0 (`zfp.h`, `zfp/bitstream.h`) the codec makes, declared as the headers
/// do; `build.rs` compiles the library itself. The stream, field and bit stream are opaque.
#[allow(non_camel_case_types)]
mod ffi {
    use std::os::raw::{c_double, c_int, c_uint, c_void};

    #[repr(C)]
    pub struct zfp_stream {
        _opaque: [u8; 0],
    }
    #[repr(C)]
    pub struct zfp_field {
        _opaque: [u8; 0],
    }
    #[repr(C)]
    pub struct bitstream {
        _opaque: [u8; 0],
    }
    /// `zfp_type`, a C enum.
    pub type zfp_type = c_int;
    pub const ZFP_TYPE_FLOAT: zfp_type = 3;

    extern "C" {
        pub fn zfp_stream_open(stream: *mut bitstream) -> *mut zfp_stream;
        pub fn zfp_stream_close(stream: *mut zfp_stream);
        pub fn zfp_field_alloc() -> *mut zfp_field;
        pub fn zfp_field_free(field: *mut zfp_field);
        pub fn zfp_field_set_type(field: *mut zfp_field, kind: zfp_type) -> zfp_type;
        pub fn zfp_field_set_pointer(field: *mut zfp_field, pointer: *mut c_void);
        pub fn zfp_field_set_size_3d(field: *mut zfp_field, nx: usize, ny: usize, nz: usize);
        pub fn zfp_stream_set_precision(stream: *mut zfp_stream, precision: c_uint) -> c_uint;
        pub fn zfp_stream_set_accuracy(stream: *mut zfp_stream, tolerance: c_double) -> c_double;
        pub fn zfp_stream_set_rate(
            stream: *mut zfp_stream,
            rate: c_double,
            kind: zfp_type,
            dims: c_uint,
            align: c_int,
        ) -> c_double;
        pub fn zfp_stream_set_reversible(stream: *mut zfp_stream);
        pub fn zfp_stream_maximum_size(stream: *const zfp_stream, field: *const zfp_field)
            -> usize;
        pub fn zfp_stream_set_bit_stream(stream: *mut zfp_stream, bits: *mut bitstream);
        pub fn zfp_stream_rewind(stream: *mut zfp_stream);
        pub fn zfp_compress(stream: *mut zfp_stream, field: *const zfp_field) -> usize;
        pub fn zfp_decompress(stream: *mut zfp_stream, field: *mut zfp_field) -> usize;
        pub fn stream_open(buffer: *mut c_void, bytes: usize) -> *mut bitstream;
        pub fn stream_close(bits: *mut bitstream);
    }
}

/// A ZFP stream and field, opened once and reused for every brick.
pub(crate) struct Zfp {
    stream: *mut ffi::zfp_stream,
    field: *mut ffi::zfp_field,
}

// SAFETY: the pointers are owned by this value and only used through `&mut self`.
unsafe impl Send for Zfp {}

impl Zfp {
    pub(crate) fn new() -> Self {
        // SAFETY: plain allocations; checked for null below.
        let (stream, field) =
            unsafe { (ffi::zfp_stream_open(std::ptr::null_mut()), ffi::zfp_field_alloc()) };
        assert!(!stream.is_null() && !field.is_null(), "libzfp could not allocate a stream");
        // SAFETY: the field was just allocated and is not null (asserted).
        unsafe { ffi::zfp_field_set_type(field, ffi::ZFP_TYPE_FLOAT) };
        Self { stream, field }
    }

    /// Sets mode and shape for the next call; returns the largest stream these can produce.
    pub(crate) fn configure(&mut self, mode: Mode, shape: BrickShape) -> usize {
        // SAFETY: stream and field are valid; the setters only store parameters.
        unsafe {
            match mode {
                Mode::Precision(bits) => {
                    ffi::zfp_stream_set_precision(self.stream, bits);
                }
                Mode::Accuracy(tolerance) => {
                    ffi::zfp_stream_set_accuracy(self.stream, tolerance);
                }
                Mode::Rate(bits) => {
                    ffi::zfp_stream_set_rate(self.stream, bits, ffi::ZFP_TYPE_FLOAT, 3, 0);
                }
                Mode::Reversible => ffi::zfp_stream_set_reversible(self.stream),
            }
            ffi::zfp_field_set_size_3d(self.field, shape.nx, shape.ny, shape.nz);
            ffi::zfp_stream_maximum_size(self.stream, self.field)
        }
    }

    /// Compresses `values` into the `capacity` bytes at `out`. Returns the stream's length.
    ///
    /// # Safety
    /// `out` must be valid for writes of `capacity` bytes, and `capacity` at least the size
    /// `configure` returned; `values` must hold the configured shape's voxels.
    pub(crate) unsafe fn compress_raw(
        &mut self,
        values: &[f32],
        out: *mut u8,
        capacity: usize,
    ) -> Result<usize> {
        // SAFETY: as the caller promised; ZFP only reads `values` and writes at most the
        // maximum stream size.
        unsafe {
            ffi::zfp_field_set_pointer(self.field, values.as_ptr() as *mut c_void);
            let bits = ffi::stream_open(out.cast(), capacity);
            ffi::zfp_stream_set_bit_stream(self.stream, bits);
            ffi::zfp_stream_rewind(self.stream);
            let written = ffi::zfp_compress(self.stream, self.field);
            ffi::zfp_stream_set_bit_stream(self.stream, std::ptr::null_mut());
            ffi::stream_close(bits);
            if written == 0 {
                return Err(CodecError::Zfp("compression produced no stream".into()));
            }
            Ok(written)
        }
    }

    /// Decompresses `stream` (which must be padded with zeros to the size `configure` returned,
    /// so that even a corrupt stream cannot make ZFP read past it) into `values`. Returns the
    /// bytes ZFP consumed.
    pub(crate) fn decompress(&mut self, stream: &mut [u8], values: &mut [f32]) -> Result<usize> {
        // SAFETY: `values` holds the configured shape's voxels; `stream` is at least the maximum
        // stream size for the configured mode, which bounds what ZFP reads.
        unsafe {
            ffi::zfp_field_set_pointer(self.field, values.as_mut_ptr().cast());
            let bits = ffi::stream_open(stream.as_mut_ptr().cast(), stream.len());
            ffi::zfp_stream_set_bit_stream(self.stream, bits);
            ffi::zfp_stream_rewind(self.stream);
            let consumed = ffi::zfp_decompress(self.stream, self.field);
            ffi::zfp_stream_set_bit_stream(self.stream, std::ptr::null_mut());
            ffi::stream_close(bits);
            if consumed == 0 {
                return Err(CodecError::Zfp("could not decode the stream".into()));
            }
            Ok(consumed)
        }
    }
}

impl Drop for Zfp {
    fn drop(&mut self) {
        // SAFETY: allocated in `new`, freed once.
        unsafe {
            ffi::zfp_field_free(self.field);
            ffi::zfp_stream_close(self.stream);
        }
    }
}
