//! The brick codec of carta-volume: ZFP compression of 3-D float32 bricks with the positions of
//! NaN and ±Inf carried exactly beside the stream, in a self-describing payload.
//!
//! An [`Encoder`] turns a brick (values x fastest, with its [`BrickShape`]) into a payload: a
//! small versioned header, a [`NonFiniteMask`] and a headerless ZFP stream ([`payload`] has the
//! byte layout). Non-finite values never reach ZFP: in every 4³ block they are replaced by the
//! mean of the block's finite values before compression, and the mask puts them back after
//! decompression, so NaN blanks and infinities survive bit for bit whatever the mode. A
//! [`Decoder`] reverses it, refusing (never panicking on) payloads that are truncated, lie about
//! their lengths or would make ZFP read past the stream. Both keep their ZFP stream and scratch
//! buffers between calls; [`encode_bricks`] spreads many bricks over a thread pool.
//!
//! Two codec families ([`Kind`]): ZFP, with its modes — fixed precision (the default, as CARTA
//! uses), fixed accuracy, fixed rate and reversible (lossless); [`Mode::error_bound`] states what
//! each guarantees — and SZ3 (interpolation predictor, absolute bound: every finite voxel within
//! the accuracy τ), a third to a tenth of ZFP's bytes at the same bound on noise-dominated cubes.
//! SZ3 compresses with the library itself (built for float32 3-D only) and decodes with a
//! decoder of its stream written here to refuse what it cannot read: C shared with the
//! browser's WebAssembly build (`sz3/`).
//!
//! Mask labels (a source finder's integers per voxel) travel beside a brick losslessly:
//! [`encode_labels`], one width byte and a zstd frame.
//!
//! The codec knows bricks only as arrays with a shape: it must not know files, levels, sockets
//! or how payloads travel.
//!
//! ```
//! use codec::{BrickShape, Decoder, Encoder, Mode};
//! let shape = BrickShape::new(5, 4, 3);
//! let mut values: Vec<f32> = (0..shape.voxel_count()).map(|i| (i as f32).sin()).collect();
//! values[7] = f32::NAN;
//! let payload = Encoder::new().encode(&values, shape, Mode::Precision(16))?;
//! let decoded = Decoder::new().decode(&payload)?;
//! assert!(decoded.values[7].is_nan());
//! assert!((decoded.values[8] - values[8]).abs() < 1e-3);
//! # Ok::<(), codec::CodecError>(())
//! ```
#![deny(missing_docs)]

#[doc(hidden)]
pub mod baseline;
mod error;
mod fill;
mod labels;
mod mask;
pub mod payload;
mod sz3;
mod zfp;

// Only the C of `sz3/` calls zstd; this keeps zstd-sys's library in the link.
extern crate zstd_sys as _;

use rayon::prelude::*;
use serde::Serialize;

pub use error::{CodecError, Result};
pub use labels::{decode_labels, encode_labels};
pub use mask::NonFiniteMask;
pub use payload::{JsonPayload, Payload, HEADER_BYTES};

/// Largest brick the decoder accepts, in voxels (256³): a header cannot make it allocate more.
pub const MAX_VOXELS: usize = 256 * 256 * 256;

/// The extent of a brick, x fastest.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub struct BrickShape {
    /// Voxels along x, the fastest axis.
    pub nx: usize,
    /// Voxels along y.
    pub ny: usize,
    /// Voxels along z.
    pub nz: usize,
}

impl BrickShape {
    /// A shape from its extents.
    pub const fn new(nx: usize, ny: usize, nz: usize) -> Self {
        Self { nx, ny, nz }
    }

    /// Number of voxels.
    pub const fn voxel_count(self) -> usize {
        self.nx * self.ny * self.nz
    }

    /// A shape read from the wire: every extent at least 1, at most [`MAX_VOXELS`] in all.
    pub fn checked(nx: u32, ny: u32, nz: u32) -> Result<Self> {
        // Checked: three u32 extents can overflow even u64, and a wrapped product that passed
        // this test would let ZFP write a huge brick into a small buffer.
        let voxels = (nx as u64).checked_mul(ny as u64).and_then(|xy| xy.checked_mul(nz as u64));
        if nx == 0 || ny == 0 || nz == 0 || voxels.is_none_or(|v| v > MAX_VOXELS as u64) {
            return Err(CodecError::Malformed(format!(
                "dimensions {nx}×{ny}×{nz} are empty or larger than {MAX_VOXELS} voxels"
            )));
        }
        Ok(Self::new(nx as usize, ny as usize, nz as usize))
    }
}

impl std::fmt::Display for BrickShape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}×{}×{}", self.nx, self.ny, self.nz)
    }
}

/// A codec family: how a payload's stream is compressed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// ZFP (every [`Mode`]): CARTA's frontend decodes it already; the default.
    #[default]
    Zfp,
    /// SZ3, interpolation predictor, absolute error bound ([`Mode::Accuracy`] only): a third to
    /// a tenth of ZFP's bytes at the same bound on noise-dominated cubes
    /// (`docs/benchmarks.md`). Its stream is SZ3's own (SZ3 3.3's decoders read it); ours, the
    /// one every client runs, checks every length before it reads.
    Sz3,
}

impl Kind {
    /// Every kind this codec encodes and decodes.
    pub const ALL: [Kind; 2] = [Kind::Zfp, Kind::Sz3];

    /// The kind's name on the wire.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Zfp => "zfp",
            Kind::Sz3 => "sz3",
        }
    }

    /// A kind from its wire name.
    pub fn from_name(name: &str) -> Result<Self> {
        Kind::ALL.into_iter().find(|k| k.name() == name).ok_or_else(|| {
            CodecError::InvalidParameters(format!("unknown codec kind {name:?} (zfp or sz3)"))
        })
    }

    /// The modes the kind has, by wire name.
    pub fn mode_names(self) -> &'static [&'static str] {
        match self {
            Kind::Zfp => &["precision", "accuracy", "rate", "reversible"],
            Kind::Sz3 => &["accuracy"],
        }
    }

    pub(crate) fn wire_code(self) -> u8 {
        match self {
            Kind::Zfp => 1,
            Kind::Sz3 => 2,
        }
    }

    pub(crate) fn from_wire(code: u8) -> Result<Self> {
        match code {
            1 => Ok(Kind::Zfp),
            2 => Ok(Kind::Sz3),
            other => Err(CodecError::Malformed(format!(
                "codec kind {other} is not one this decoder reads (1 ZFP, 2 SZ3)"
            ))),
        }
    }
}

/// A kind and its mode: everything an encoder needs to know.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Codec {
    /// The family.
    pub kind: Kind,
    /// Its mode and parameter.
    #[serde(flatten)]
    pub mode: Mode,
}

impl From<Mode> for Codec {
    /// A ZFP mode.
    fn from(mode: Mode) -> Self {
        Codec { kind: Kind::Zfp, mode }
    }
}

impl Codec {
    /// Checks the mode is one the kind has, with a parameter it accepts.
    pub fn validate(self) -> Result<Self> {
        let mode = self.mode.validate()?;
        if !self.kind.mode_names().contains(&mode.name()) {
            return Err(CodecError::InvalidParameters(format!(
                "codec {} has no {} mode (it has {})",
                self.kind.name(),
                mode.name(),
                self.kind.mode_names().join(", ")
            )));
        }
        Ok(Codec { kind: self.kind, mode })
    }
}

/// A ZFP compression mode with its parameter.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(tag = "mode", content = "value", rename_all = "snake_case")]
pub enum Mode {
    /// Fixed precision: this many bit planes (1–32) of each block's transform coefficients.
    Precision(u32),
    /// Fixed accuracy: every finite voxel within this absolute tolerance (> 0).
    Accuracy(f64),
    /// Fixed rate: this many bits per voxel (0 < rate ≤ 64), so every brick of a shape has the
    /// same size.
    Rate(f64),
    /// Lossless.
    Reversible,
}

impl Default for Mode {
    /// Fixed precision 12, the 2021 prototype's choice and between CARTA's still (11) and
    /// beyond its animation (9) settings; see `docs/benchmarks.md` for the trade-off.
    fn default() -> Self {
        Mode::Precision(12)
    }
}

impl Mode {
    /// Checks the parameter is one ZFP accepts for float32 data.
    pub fn validate(self) -> Result<Self> {
        let ok = match self {
            Mode::Precision(bits) => (1..=32).contains(&bits),
            Mode::Accuracy(tolerance) => tolerance.is_finite() && tolerance > 0.0,
            Mode::Rate(bits) => bits.is_finite() && bits > 0.0 && bits <= 64.0,
            Mode::Reversible => true,
        };
        if ok {
            Ok(self)
        } else {
            Err(CodecError::InvalidParameters(format!(
                "{self:?}: precision must be 1–32 bits, accuracy a positive tolerance, rate 0–64 bits per voxel"
            )))
        }
    }

    /// The mode's name on the wire.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Precision(_) => "precision",
            Mode::Accuracy(_) => "accuracy",
            Mode::Rate(_) => "rate",
            Mode::Reversible => "reversible",
        }
    }

    /// The mode's parameter as a number (0 for reversible).
    pub fn parameter(self) -> f64 {
        match self {
            Mode::Precision(bits) => bits as f64,
            Mode::Accuracy(value) | Mode::Rate(value) => value,
            Mode::Reversible => 0.0,
        }
    }

    /// A mode from its wire name and parameter.
    pub fn from_name(name: &str, parameter: f64) -> Result<Self> {
        let mode = match name {
            "precision" => {
                if parameter.fract() != 0.0 || !(0.0..=u32::MAX as f64).contains(&parameter) {
                    return Err(CodecError::InvalidParameters(format!(
                        "precision {parameter} is not a whole number of bits"
                    )));
                }
                Mode::Precision(parameter as u32)
            }
            "accuracy" => Mode::Accuracy(parameter),
            "rate" => Mode::Rate(parameter),
            "reversible" => Mode::Reversible,
            other => {
                return Err(CodecError::InvalidParameters(format!(
                    "unknown mode {other:?} (precision, accuracy, rate or reversible)"
                )))
            }
        };
        mode.validate()
    }

    pub(crate) fn wire_code(self) -> u8 {
        match self {
            Mode::Precision(_) => 1,
            Mode::Accuracy(_) => 2,
            Mode::Rate(_) => 3,
            Mode::Reversible => 4,
        }
    }

    pub(crate) fn from_wire(code: u8, parameter: f64) -> Result<Self> {
        let name = match code {
            1 => "precision",
            2 => "accuracy",
            3 => "rate",
            4 => "reversible",
            other => return Err(CodecError::Malformed(format!("mode {other} is not 1–4"))),
        };
        Mode::from_name(name, parameter).map_err(|error| CodecError::MalformedMode(Box::new(error)))
    }

    /// The largest absolute error this mode allows for a finite voxel whose 4³ ZFP block has
    /// largest finite magnitude `block_max_abs`, or `None` when the mode gives no per-voxel bound
    /// (fixed rate). Non-finite voxels are always exact.
    ///
    /// - accuracy τ: τ (ZFP's guarantee), unless the block's dynamic range exceeds what ZFP's
    ///   32-bit block-floating-point conversion holds: then `2^(e - 23)`, the float32 precision
    ///   of the block's largest magnitude (a single huge outlier ruins its block in every lossy
    ///   mode; the tests include one);
    /// - precision p: `2^(e - min(p, 25) + 7)`, where `e` is the block's common exponent
    ///   (`2^(e-1) <= block_max_abs < 2^e`): about `2^(8-p)` of the block's largest magnitude.
    ///   Measured over random, smooth and radio-like blocks for p = 4…32, the worst error was
    ///   `2^(e - p + 6.02)`; the margin makes the bound safe, not tight (typical errors are far
    ///   smaller: `docs/benchmarks.md` gives RMS figures). Above 25 bits the float32 rounding
    ///   of ZFP's block-floating-point conversion dominates, hence the `min`;
    /// - reversible: 0.
    pub fn error_bound(self, block_max_abs: f32) -> Option<f64> {
        match self {
            Mode::Accuracy(tolerance) => {
                let exponent = (block_max_abs.abs() as f64).log2().floor() as i32 + 1;
                Some(tolerance.max(if block_max_abs == 0.0 {
                    0.0
                } else {
                    2f64.powi(exponent - 23)
                }))
            }
            Mode::Reversible => Some(0.0),
            Mode::Rate(_) => None,
            Mode::Precision(bits) => {
                if block_max_abs == 0.0 {
                    return Some(0.0);
                }
                let exponent = (block_max_abs.abs() as f64).log2().floor() as i32 + 1;
                Some(2f64.powi(exponent - bits.min(25) as i32 + 7))
            }
        }
    }
}

/// Compresses bricks; keeps its ZFP stream and scratch buffers between calls. One per thread.
pub struct Encoder {
    zfp: zfp::Zfp,
    filled: Vec<f32>,
}

impl Default for Encoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Encoder {
    /// A new encoder.
    pub fn new() -> Self {
        Self { zfp: zfp::Zfp::new(), filled: Vec::new() }
    }

    /// The binary payload of one brick (a [`Mode`] alone is ZFP's).
    pub fn encode(
        &mut self,
        values: &[f32],
        shape: BrickShape,
        codec: impl Into<Codec>,
    ) -> Result<Vec<u8>> {
        let mut out = Vec::new();
        self.encode_into(values, shape, codec, &mut out)?;
        Ok(out)
    }

    /// Appends the binary payload of one brick to `out` (the codec writes straight into it).
    pub fn encode_into(
        &mut self,
        values: &[f32],
        shape: BrickShape,
        codec: impl Into<Codec>,
        out: &mut Vec<u8>,
    ) -> Result<()> {
        let Codec { kind, mode } = codec.into().validate()?;
        if values.len() != shape.voxel_count() || shape.voxel_count() == 0 {
            return Err(CodecError::WrongLength {
                shape: shape.to_string(),
                expected: shape.voxel_count(),
                got: values.len(),
            });
        }
        let mask::Scan { mask, dirty_blocks } = mask::scan(values, shape);
        let input = if dirty_blocks.is_empty() {
            values
        } else {
            fill::fill_non_finite(values, shape, &dirty_blocks, &mut self.filled);
            &self.filled[..]
        };
        let start = out.len();
        if kind == Kind::Sz3 {
            let Mode::Accuracy(bound) = mode else {
                unreachable!("validated: SZ3 is accuracy only")
            };
            payload::write_header_compressed_runs(out, shape, mode, &mask, 0);
            let written = sz3::encode(input, shape, bound, out)?;
            out.extend_from_slice(&mask.infinity_signs);
            out[start + 40..start + 44].copy_from_slice(&(written as u32).to_le_bytes());
            return Ok(());
        }
        let maximum = self.zfp.configure(mode, shape);
        out.reserve(HEADER_BYTES + mask.size_bytes() + maximum);
        payload::write_header(out, kind, shape, mode, &mask, 0);
        let stream_start = out.len();
        // ZFP writes straight into the spare capacity (no zero fill of up to a MiB per brick).
        let spare = &mut out.spare_capacity_mut()[..maximum];
        // SAFETY: `spare` is `maximum` bytes of allocated capacity, the most ZFP writes.
        let written = unsafe { self.zfp.compress_raw(input, spare.as_mut_ptr().cast(), maximum)? };
        // SAFETY: ZFP initialised the first `written` bytes of the spare capacity.
        unsafe { out.set_len(stream_start + written) };
        out.extend_from_slice(&mask.infinity_signs);
        // The stream length is known only now: patch it into the header.
        out[start + 40..start + 44].copy_from_slice(&(written as u32).to_le_bytes());
        Ok(())
    }

    /// The payload as a value (for the JSON form).
    pub fn encode_payload(
        &mut self,
        values: &[f32],
        shape: BrickShape,
        codec: impl Into<Codec>,
    ) -> Result<Payload> {
        Payload::parse(&self.encode(values, shape, codec)?)
    }
}

/// A decoded brick.
#[derive(Clone, Debug, PartialEq)]
pub struct DecodedBrick {
    /// Its extent.
    pub shape: BrickShape,
    /// The codec family it was compressed with.
    pub kind: Kind,
    /// The mode it was compressed with.
    pub mode: Mode,
    /// Its values, x fastest, NaN and ±Inf where they were.
    pub values: Vec<f32>,
}

/// Decompresses payloads; keeps its ZFP stream and a padded stream buffer between calls.
pub struct Decoder {
    zfp: zfp::Zfp,
    /// The last stream, followed by zeros to the largest size any mode can produce.
    padded: Vec<u8>,
    /// Bytes at the start of `padded` that may be non-zero.
    dirty: usize,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    /// A new decoder.
    pub fn new() -> Self {
        Self { zfp: zfp::Zfp::new(), padded: Vec::new(), dirty: 0 }
    }

    /// Decodes a binary payload.
    pub fn decode(&mut self, bytes: &[u8]) -> Result<DecodedBrick> {
        let (header, stream) = payload::parse_borrowed(bytes)?;
        let mut values = vec![0f32; header.shape.voxel_count()];
        self.decode_parts(&header, stream, &mut values)?;
        Ok(DecodedBrick { shape: header.shape, kind: header.kind, mode: header.mode, values })
    }

    /// Decodes a binary payload into `values`, which must hold its voxel count; returns the
    /// payload's shape.
    pub fn decode_binary_into(&mut self, bytes: &[u8], values: &mut [f32]) -> Result<BrickShape> {
        let (header, stream) = payload::parse_borrowed(bytes)?;
        self.decode_parts(&header, stream, values)?;
        Ok(header.shape)
    }

    /// Decodes a parsed payload (from either form).
    pub fn decode_payload(&mut self, payload: &Payload) -> Result<DecodedBrick> {
        let mut values = vec![0f32; payload.shape.voxel_count()];
        self.decode_into(payload, &mut values)?;
        Ok(DecodedBrick { shape: payload.shape, kind: payload.kind, mode: payload.mode, values })
    }

    /// Decodes a parsed payload into `values`, which must hold its voxel count.
    pub fn decode_into(&mut self, payload: &Payload, values: &mut [f32]) -> Result<()> {
        let header = payload::Header {
            kind: payload.kind,
            shape: payload.shape,
            mode: payload.mode,
            mask: payload.mask.clone(),
        };
        self.decode_parts(&header, &payload.stream, values)
    }

    fn decode_parts(
        &mut self,
        header: &payload::Header,
        stream: &[u8],
        values: &mut [f32],
    ) -> Result<()> {
        let shape = header.shape;
        if values.len() != shape.voxel_count() {
            return Err(CodecError::WrongLength {
                shape: shape.to_string(),
                expected: shape.voxel_count(),
                got: values.len(),
            });
        }
        if header.kind == Kind::Sz3 {
            sz3::decode(stream, shape, values)?;
            header.mask.apply(values);
            return Ok(());
        }
        let maximum = self.zfp.configure(header.mode, shape);
        if stream.len() > maximum {
            return Err(CodecError::Malformed(format!(
                "a {} stream of {} bytes is longer than ZFP can produce for {shape} ({maximum})",
                header.mode.name(),
                stream.len()
            )));
        }
        // Zero padding to the maximum size (rounded to whole 64-bit words) bounds what ZFP can
        // read, whatever the stream's bits say. ZFP never writes to it, so past the last
        // stream's end the buffer is still zero: only the part the previous stream occupied
        // beyond this one needs clearing.
        let padded_length = maximum.next_multiple_of(8) + 8;
        if self.padded.len() < padded_length {
            self.padded.resize(padded_length, 0);
        }
        if self.dirty > stream.len() {
            self.padded[stream.len()..self.dirty].fill(0);
        }
        self.padded[..stream.len()].copy_from_slice(stream);
        self.dirty = stream.len();
        let consumed = self.zfp.decompress(&mut self.padded[..padded_length], values)?;
        if consumed > stream.len().next_multiple_of(8) {
            return Err(CodecError::Malformed(format!(
                "the ZFP stream is {} bytes but decoding it needed {consumed}: it is truncated",
                stream.len()
            )));
        }
        header.mask.apply(values);
        Ok(())
    }
}

/// The values ZFP is given for a brick: non-finite voxels replaced as the codec does (see the
/// crate documentation). For baselines and tests that call libzfp themselves.
pub fn zfp_input(values: &[f32], shape: BrickShape) -> Vec<f32> {
    let mut out = Vec::new();
    let scan = mask::scan(values, shape);
    fill::fill_non_finite(values, shape, &scan.dirty_blocks, &mut out);
    out
}

thread_local! {
    static ENCODER: std::cell::RefCell<Encoder> = std::cell::RefCell::new(Encoder::new());
}

/// Encodes many bricks on the rayon pool (one reusable [`Encoder`] per worker thread), in order.
pub fn encode_bricks(
    bricks: &[(&[f32], BrickShape)],
    codec: impl Into<Codec>,
) -> Result<Vec<Vec<u8>>> {
    let codec = codec.into();
    bricks
        .par_iter()
        .map(|(values, shape)| {
            ENCODER.with(|encoder| encoder.borrow_mut().encode(values, *shape, codec))
        })
        .collect()
}
