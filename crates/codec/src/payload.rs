//! The self-describing brick payload, as a binary frame and as JSON fields.
//!
//! Binary layout, version 1, every number little-endian (`docs/protocol.md` is the
//! authoritative description):
//!
//! | offset | bytes | field |
//! |---|---|---|
//! | 0 | 4 | magic `CVBK` |
//! | 4 | 1 | version, 1 |
//! | 5 | 1 | codec kind, 1 = ZFP, 2 = SZ3 |
//! | 6 | 1 | mode: 1 precision, 2 accuracy, 3 rate, 4 reversible |
//! | 7 | 1 | flags: 0, or (SZ3 only) 1 = the run lists are one zstd frame |
//! | 8 | 8 | parameter, f64 (bits of precision, tolerance, bits per value, or 0) |
//! | 16 | 12 | nx, ny, nz, u32 each (x fastest) |
//! | 28 | 4 | NaN run count `n` (int32 entries) |
//! | 32 | 4 | infinity run count `m` (int32 entries) |
//! | 36 | 4 | infinity sign bytes `s` |
//! | 40 | 4 | ZFP stream bytes `b` |
//! | 44 | 4·n | NaN runs, int32 |
//! | 44 + 4n | 4·m | infinity runs, int32 |
//! | 44 + 4(n+m) | b | ZFP stream (no ZFP header), or SZ3's stream (whole, its own header) |
//! | 44 + 4(n+m) + b | s | infinity sign bits |
//!
//! The payload is exactly `44 + 4(n+m) + b + s` bytes; anything else is rejected. With flag 1
//! the `4(n+m)` bytes of runs travel as one zstd frame of `k` bytes (`k` is what the payload's
//! length leaves for it), which must inflate to exactly those bytes: a masked cube's runs are a
//! large share of an SZ3 brick (0.9 of 1.9 bits per voxel on NGC4047) and compress severalfold.

use base64::Engine;
use serde::{Deserialize, Serialize};

use crate::error::{CodecError, Result};
use crate::mask::NonFiniteMask;
use crate::{BrickShape, Codec, Kind, Mode};

/// Bytes of the fixed header.
pub const HEADER_BYTES: usize = 44;
const MAGIC: &[u8; 4] = b"CVBK";
/// The payload version this crate writes and reads.
pub const VERSION: u8 = 1;
/// Byte 7: the run lists are one zstd frame (SZ3 payloads only).
const FLAG_RUNS_ZSTD: u8 = 1;

/// A payload's content, owned.
#[derive(Clone, Debug, PartialEq)]
pub struct Payload {
    /// The codec family of its stream.
    pub kind: Kind,
    /// The brick's extent.
    pub shape: BrickShape,
    /// How it was compressed.
    pub mode: Mode,
    /// Where its non-finite voxels are.
    pub mask: NonFiniteMask,
    /// The headerless ZFP stream.
    pub stream: Vec<u8>,
}

fn read_u32(bytes: &[u8], offset: usize) -> u32 {
    u32::from_le_bytes(bytes[offset..offset + 4].try_into().expect("4 bytes"))
}

fn read_i32_list(bytes: &[u8]) -> Vec<i32> {
    bytes.chunks_exact(4).map(|c| i32::from_le_bytes(c.try_into().expect("4 bytes"))).collect()
}

impl Payload {
    /// Writes the binary form, appending to `out`.
    pub fn write_binary(&self, out: &mut Vec<u8>) {
        if self.kind == Kind::Sz3 {
            write_header_compressed_runs(out, self.shape, self.mode, &self.mask, self.stream.len());
        } else {
            write_header(out, self.kind, self.shape, self.mode, &self.mask, self.stream.len());
        }
        out.extend_from_slice(&self.stream);
        out.extend_from_slice(&self.mask.infinity_signs);
    }

    /// The binary form.
    pub fn to_binary(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER_BYTES + self.mask.size_bytes() + self.stream.len());
        self.write_binary(&mut out);
        out
    }

    /// Parses and checks a binary payload (the ZFP stream itself is checked when decoded).
    pub fn parse(bytes: &[u8]) -> Result<Payload> {
        let (header, stream) = parse_borrowed(bytes)?;
        Ok(Payload {
            kind: header.kind,
            shape: header.shape,
            mode: header.mode,
            mask: header.mask,
            stream: stream.to_vec(),
        })
    }

    /// The same content as JSON fields, binary parts in standard base64.
    pub fn to_json(&self) -> JsonPayload {
        let engine = base64::engine::general_purpose::STANDARD;
        let list = |runs: &[i32]| {
            engine.encode(runs.iter().flat_map(|r| r.to_le_bytes()).collect::<Vec<u8>>())
        };
        JsonPayload {
            version: VERSION,
            codec: self.kind.name().into(),
            mode: self.mode.name().into(),
            parameter: self.mode.parameter(),
            dimensions: [self.shape.nx as u32, self.shape.ny as u32, self.shape.nz as u32],
            nan_runs: list(&self.mask.nan_runs),
            infinity_runs: list(&self.mask.infinity_runs),
            infinity_signs: engine.encode(&self.mask.infinity_signs),
            data: engine.encode(&self.stream),
        }
    }

    /// Reads and checks the JSON form.
    pub fn from_json(json: &JsonPayload) -> Result<Payload> {
        if json.version != VERSION {
            return Err(CodecError::Malformed(format!(
                "version {} (this reader knows {VERSION})",
                json.version
            )));
        }
        let kind = Kind::from_name(&json.codec).map_err(|_| {
            CodecError::Malformed(format!(
                "codec {:?} is not one this decoder reads (\"zfp\", \"sz3\")",
                json.codec
            ))
        })?;
        let mode = Mode::from_name(&json.mode, json.parameter)?;
        Codec { kind, mode }.validate().map_err(|e| CodecError::MalformedMode(Box::new(e)))?;
        let [nx, ny, nz] = json.dimensions;
        let shape = BrickShape::checked(nx, ny, nz)?;
        let engine = base64::engine::general_purpose::STANDARD;
        let bytes = |field: &str, text: &str| {
            engine
                .decode(text)
                .map_err(|source| CodecError::NotBase64 { field: field.into(), source })
        };
        let list = |field: &str, text: &str| -> Result<Vec<i32>> {
            let raw = bytes(field, text)?;
            if raw.len() % 4 != 0 {
                return Err(CodecError::Malformed(format!(
                    "{field} is {} bytes, not whole int32s",
                    raw.len()
                )));
            }
            Ok(read_i32_list(&raw))
        };
        let mask = NonFiniteMask {
            nan_runs: list("nan_runs", &json.nan_runs)?,
            infinity_runs: list("infinity_runs", &json.infinity_runs)?,
            infinity_signs: bytes("infinity_signs", &json.infinity_signs)?,
        };
        mask.validate(shape.voxel_count())?;
        Ok(Payload { kind, shape, mode, mask, stream: bytes("data", &json.data)? })
    }
}

/// A payload's header and mask, with the stream left in place.
pub(crate) struct Header {
    pub(crate) kind: Kind,
    pub(crate) shape: BrickShape,
    pub(crate) mode: Mode,
    pub(crate) mask: NonFiniteMask,
}

/// Parses and checks a binary payload without copying its stream.
pub(crate) fn parse_borrowed(bytes: &[u8]) -> Result<(Header, &[u8])> {
    if bytes.len() < HEADER_BYTES {
        return Err(CodecError::Malformed(format!(
            "{} bytes is shorter than the {HEADER_BYTES}-byte header",
            bytes.len()
        )));
    }
    if &bytes[0..4] != MAGIC {
        return Err(CodecError::Malformed(format!("magic {:02x?} is not CVBK", &bytes[0..4])));
    }
    if bytes[4] != VERSION {
        return Err(CodecError::Malformed(format!(
            "version {} (this reader knows {VERSION})",
            bytes[4]
        )));
    }
    let kind = Kind::from_wire(bytes[5])?;
    let flags = bytes[7];
    if flags & !FLAG_RUNS_ZSTD != 0 || (flags != 0 && kind != Kind::Sz3) {
        return Err(CodecError::Malformed(format!(
            "flags {flags} (0, or 1 for an SZ3 payload's compressed runs)"
        )));
    }
    let parameter = f64::from_le_bytes(bytes[8..16].try_into().expect("8 bytes"));
    let mode = Mode::from_wire(bytes[6], parameter)?;
    Codec { kind, mode }.validate().map_err(|e| CodecError::MalformedMode(Box::new(e)))?;
    let shape = BrickShape::checked(read_u32(bytes, 16), read_u32(bytes, 20), read_u32(bytes, 24))?;
    let nan_count = read_u32(bytes, 28) as u64;
    let infinity_count = read_u32(bytes, 32) as u64;
    let sign_bytes = read_u32(bytes, 36) as u64;
    let stream_bytes = read_u32(bytes, 40) as u64;
    // Computed in u64 so that lengths chosen to overflow cannot wrap around.
    let run_bytes = 4 * (nan_count + infinity_count);
    let fixed = HEADER_BYTES as u64 + stream_bytes + sign_bytes;
    let packed_runs = if flags & FLAG_RUNS_ZSTD != 0 {
        // Whatever the payload leaves between the header and the stream.
        (bytes.len() as u64).checked_sub(fixed).filter(|&k| k > 0).ok_or_else(|| {
            CodecError::Malformed(format!(
                "the header's lengths add up to {fixed} bytes before the runs, the payload has {}",
                bytes.len()
            ))
        })?
    } else {
        run_bytes
    };
    let expected = fixed + packed_runs;
    if expected != bytes.len() as u64 {
        return Err(CodecError::Malformed(format!(
            "the header's lengths add up to {expected} bytes, the payload has {}",
            bytes.len()
        )));
    }
    let mut offset = HEADER_BYTES;
    let mut take = |length: u64| {
        let slice = &bytes[offset..offset + length as usize];
        offset += length as usize;
        slice
    };
    let packed = take(packed_runs);
    let inflated;
    let runs = if flags & FLAG_RUNS_ZSTD != 0 {
        inflated = inflate_runs(packed, run_bytes, shape.voxel_count())?;
        &inflated[..]
    } else {
        packed
    };
    let (nan_bytes, infinity_bytes) = runs.split_at(4 * nan_count as usize);
    let nan_runs = read_i32_list(nan_bytes);
    let infinity_runs = read_i32_list(infinity_bytes);
    let stream = take(stream_bytes);
    let infinity_signs = take(sign_bytes).to_vec();
    let mask = NonFiniteMask { nan_runs, infinity_runs, infinity_signs };
    mask.validate(shape.voxel_count())?;
    Ok((Header { kind, shape, mode, mask }, stream))
}

/// The run lists from their zstd frame: exactly `run_bytes`, which two run lists over the brick
/// cannot exceed (each at most one run per voxel and one more), checked before allocating.
fn inflate_runs(packed: &[u8], run_bytes: u64, voxels: usize) -> Result<Vec<u8>> {
    let most = 8 * (voxels as u64 + 1);
    if run_bytes > most {
        return Err(CodecError::Malformed(format!(
            "{} runs for a brick of {voxels} voxels",
            run_bytes / 4
        )));
    }
    match zstd::zstd_safe::get_frame_content_size(packed) {
        Ok(Some(size)) if size == run_bytes => {}
        Ok(size) => {
            return Err(CodecError::Malformed(format!(
                "the compressed runs inflate to {size:?} bytes, the header says {run_bytes}"
            )))
        }
        Err(_) => {
            return Err(CodecError::Malformed("the compressed runs are not a zstd frame".into()))
        }
    }
    let inflated = zstd::bulk::decompress(packed, run_bytes as usize)
        .map_err(|e| CodecError::Malformed(format!("the compressed runs: {e}")))?;
    if inflated.len() as u64 != run_bytes {
        return Err(CodecError::Malformed(format!(
            "the compressed runs inflate to {} bytes, the header says {run_bytes}",
            inflated.len()
        )));
    }
    Ok(inflated)
}

/// An SZ3 payload's header and its run lists, compressed with zstd where that is smaller (flag
/// 1), else as [`write_header`] writes them; the caller appends the stream and signs.
pub(crate) fn write_header_compressed_runs(
    out: &mut Vec<u8>,
    shape: BrickShape,
    mode: Mode,
    mask: &NonFiniteMask,
    stream_bytes: usize,
) {
    let raw: Vec<u8> =
        mask.nan_runs.iter().chain(&mask.infinity_runs).flat_map(|r| r.to_le_bytes()).collect();
    let packed = if raw.is_empty() { None } else { zstd::bulk::compress(&raw, 19).ok() };
    match packed {
        Some(packed) if packed.len() < raw.len() => {
            let start = out.len();
            write_header(out, Kind::Sz3, shape, mode, &NonFiniteMask::default(), stream_bytes);
            // The run counts are the lists', the flag says how they travel.
            out[start + 7] = FLAG_RUNS_ZSTD;
            out[start + 28..start + 32]
                .copy_from_slice(&(mask.nan_runs.len() as u32).to_le_bytes());
            out[start + 32..start + 36]
                .copy_from_slice(&(mask.infinity_runs.len() as u32).to_le_bytes());
            out[start + 36..start + 40]
                .copy_from_slice(&(mask.infinity_signs.len() as u32).to_le_bytes());
            out.extend_from_slice(&packed);
        }
        _ => write_header(out, Kind::Sz3, shape, mode, mask, stream_bytes),
    }
}

/// Writes the 44-byte header and the two run lists; the caller appends the stream and signs.
pub(crate) fn write_header(
    out: &mut Vec<u8>,
    kind: Kind,
    shape: BrickShape,
    mode: Mode,
    mask: &NonFiniteMask,
    stream_bytes: usize,
) {
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[VERSION, kind.wire_code(), mode.wire_code(), 0]);
    out.extend_from_slice(&mode.parameter().to_le_bytes());
    for extent in [shape.nx, shape.ny, shape.nz] {
        out.extend_from_slice(&(extent as u32).to_le_bytes());
    }
    for count in
        [mask.nan_runs.len(), mask.infinity_runs.len(), mask.infinity_signs.len(), stream_bytes]
    {
        out.extend_from_slice(&(count as u32).to_le_bytes());
    }
    for run in mask.nan_runs.iter().chain(&mask.infinity_runs) {
        out.extend_from_slice(&run.to_le_bytes());
    }
}

/// The JSON form of a payload, for text frames.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JsonPayload {
    /// Payload version, 1.
    pub version: u8,
    /// The codec kind, `"zfp"` or `"sz3"`.
    pub codec: String,
    /// `"precision"`, `"accuracy"`, `"rate"` or `"reversible"`.
    pub mode: String,
    /// The mode's parameter (0 for reversible).
    pub parameter: f64,
    /// `[nx, ny, nz]`, x fastest.
    pub dimensions: [u32; 3],
    /// NaN runs: base64 of little-endian int32s (empty string: no NaN).
    pub nan_runs: String,
    /// Infinity runs, likewise.
    pub infinity_runs: String,
    /// Infinity sign bits, base64.
    pub infinity_signs: String,
    /// The stream (ZFP's or SZ3's), base64.
    pub data: String,
}
