//! A brick of mask labels (integers, 0 for no source), lossless: one byte giving the width every
//! label fits (0 when the brick holds none, 1, 2 or 4 bytes), then, unless 0, one zstd frame of
//! the labels little-endian, x fastest. A source finder's mask is mostly zeros and long runs of
//! one label, which zstd takes to a few hundred bytes per 64³ brick.

use crate::error::{CodecError, Result};

/// zstd's level for labels: its default; higher levels gain little on runs of one value.
const LEVEL: i32 = 3;

/// The payload of `labels` (x fastest).
pub fn encode_labels(labels: &[u32]) -> Vec<u8> {
    let largest = labels.iter().copied().max().unwrap_or(0);
    let width: usize = match largest {
        0 => return vec![0],
        1..=0xff => 1,
        0x100..=0xffff => 2,
        _ => 4,
    };
    let mut raw = Vec::with_capacity(labels.len() * width);
    for label in labels {
        raw.extend_from_slice(&label.to_le_bytes()[..width]);
    }
    let mut payload = vec![width as u8];
    payload.extend(zstd::bulk::compress(&raw, LEVEL).expect("zstd compresses any bytes"));
    payload
}

/// The `count` labels of a payload [`encode_labels`] wrote; a payload of another length or
/// width is refused.
pub fn decode_labels(payload: &[u8], count: usize) -> Result<Vec<u32>> {
    let bad = |why: String| CodecError::Malformed(format!("labels: {why}"));
    let (&width, frame) = payload.split_first().ok_or_else(|| bad("an empty payload".into()))?;
    let width = usize::from(width);
    if width == 0 {
        return if frame.is_empty() {
            Ok(vec![0; count])
        } else {
            Err(bad(format!("{} bytes after a width of 0", frame.len())))
        };
    }
    if ![1, 2, 4].contains(&width) {
        return Err(bad(format!("a width of {width} bytes (1, 2 or 4)")));
    }
    if count > crate::MAX_VOXELS {
        return Err(bad(format!("{count} labels, more than a brick holds")));
    }
    let raw = zstd::bulk::decompress(frame, count * width)
        .map_err(|error| bad(format!("not a zstd frame of {} bytes: {error}", count * width)))?;
    if raw.len() != count * width {
        return Err(bad(format!("{} bytes for {count} labels of {width}", raw.len())));
    }
    Ok(raw
        .chunks_exact(width)
        .map(|bytes| {
            let mut word = [0u8; 4];
            word[..width].copy_from_slice(bytes);
            u32::from_le_bytes(word)
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_survive_every_width_and_damage_is_refused() {
        for largest in [0u32, 200, 60_000, 2_147_483_647] {
            let labels: Vec<u32> = (0..64 * 64 * 64)
                .map(|i| if i % 7 == 0 { largest - (i as u32 % 3).min(largest) } else { 0 })
                .collect();
            let payload = encode_labels(&labels);
            assert_eq!(decode_labels(&payload, labels.len()).unwrap(), labels, "{largest}");
            assert!(payload.len() < labels.len() / 8, "{largest}: {} bytes", payload.len());
            if largest > 0 {
                assert!(decode_labels(&payload, labels.len() - 1).is_err());
                assert!(decode_labels(&payload[..payload.len() / 2], labels.len()).is_err());
                let mut wrong = payload.clone();
                wrong[0] = 3;
                assert!(decode_labels(&wrong, labels.len()).is_err());
            }
        }
        assert!(decode_labels(&[], 8).is_err());
        assert!(decode_labels(&[0, 1], 8).is_err());
    }
}
