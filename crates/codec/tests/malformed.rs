//! Payloads that are truncated, mislabelled or lie about their lengths are refused with an
//! error; none makes the decoder panic or read out of bounds.

mod common;

use codec::{BrickShape, CodecError, Decoder, Encoder, JsonPayload, Mode, Payload};
use common::{radio, Random};

fn sample(mode: Mode) -> Vec<u8> {
    let shape = BrickShape::new(11, 9, 5);
    let mut values = radio(shape, 1);
    values[3] = f32::NAN;
    values[40] = f32::NEG_INFINITY;
    Encoder::new().encode(&values, shape, mode).unwrap()
}

fn expect_malformed(bytes: &[u8], what: &str) {
    match Decoder::new().decode(bytes) {
        Err(CodecError::Malformed(_) | CodecError::MalformedMode(_) | CodecError::Zfp(_)) => {}
        other => panic!("{what}: expected a refusal, got {other:?}"),
    }
}

fn patch_u32(bytes: &mut [u8], offset: usize, value: u32) {
    bytes[offset..offset + 4].copy_from_slice(&value.to_le_bytes());
}

#[test]
fn every_truncation_is_refused() {
    for mode in [Mode::Precision(12), Mode::Accuracy(1e-2), Mode::Rate(8.0), Mode::Reversible] {
        let payload = sample(mode);
        for length in 0..payload.len() {
            expect_malformed(&payload[..length], &format!("{mode:?} truncated to {length}"));
        }
        Decoder::new().decode(&payload).unwrap();
    }
}

#[test]
fn wrong_headers_are_refused() {
    let payload = sample(Mode::default());
    let mut magic = payload.clone();
    magic[0] = b'X';
    expect_malformed(&magic, "magic");
    let mut version = payload.clone();
    version[4] = 2;
    expect_malformed(&version, "version");
    let mut codec = payload.clone();
    codec[5] = 7;
    expect_malformed(&codec, "codec");
    let mut mode = payload.clone();
    mode[6] = 9;
    expect_malformed(&mode, "mode");
    let mut precision = payload.clone();
    precision[8..16].copy_from_slice(&40f64.to_le_bytes());
    expect_malformed(&precision, "precision 40");
    let mut empty = payload.clone();
    patch_u32(&mut empty, 16, 0);
    expect_malformed(&empty, "zero width");
    let mut huge = payload.clone();
    patch_u32(&mut huge, 16, 100_000);
    patch_u32(&mut huge, 20, 100_000);
    expect_malformed(&huge, "dimensions beyond the limit");
}

#[test]
fn lengths_that_lie_are_refused() {
    let payload = sample(Mode::default());
    for (offset, what) in [
        (28, "NaN run count"),
        (32, "infinity run count"),
        (36, "sign bytes"),
        (40, "stream bytes"),
    ] {
        let original = u32::from_le_bytes(payload[offset..offset + 4].try_into().unwrap());
        for lie in [original.wrapping_add(1), original.wrapping_sub(1), u32::MAX, u32::MAX / 4 + 1]
        {
            let mut bytes = payload.clone();
            patch_u32(&mut bytes, offset, lie);
            expect_malformed(&bytes, &format!("{what} {lie}"));
        }
    }
    // The same lie with bytes added so the total matches: the runs no longer cover the brick.
    let mut longer_mask = payload.clone();
    let nan_runs = u32::from_le_bytes(payload[28..32].try_into().unwrap());
    patch_u32(&mut longer_mask, 28, nan_runs + 2);
    longer_mask.splice(44..44, [5i32, 5].iter().flat_map(|v| v.to_le_bytes()));
    expect_malformed(&longer_mask, "a mask longer than the brick");
    // A stream longer than ZFP can produce for this shape and mode.
    let parsed = Payload::parse(&payload).unwrap();
    let mut padded_stream = parsed.clone();
    padded_stream.stream.resize(1 << 20, 0);
    expect_malformed(&padded_stream.to_binary(), "an over-long stream");
    // A stream cut short but with consistent lengths: ZFP needs more than is there.
    let mut short_stream = parsed;
    short_stream.stream.truncate(short_stream.stream.len() / 3);
    expect_malformed(&short_stream.to_binary(), "a short stream");
}

/// Random corruption anywhere: the decoder may accept a flipped mantissa bit in the stream (it
/// cannot know), but it never panics, and whatever it accepts has the header's shape.
#[test]
fn random_corruption_never_panics() {
    let mut random = Random::new(77);
    for mode in [Mode::Precision(12), Mode::Accuracy(1e-3), Mode::Rate(6.0)] {
        let payload = sample(mode);
        for _ in 0..3000 {
            let mut bytes = payload.clone();
            for _ in 0..1 + random.next_u64() % 4 {
                let index = (random.next_u64() as usize) % bytes.len();
                bytes[index] ^= 1 << (random.next_u64() % 8);
            }
            if let Ok(brick) = Decoder::new().decode(&bytes) {
                assert_eq!(brick.values.len(), brick.shape.voxel_count());
            }
        }
        for _ in 0..300 {
            let mut bytes = payload[..44].to_vec();
            bytes.extend((0..random.next_u64() % 600).map(|_| random.next_u64() as u8));
            let _ = Decoder::new().decode(&bytes);
        }
    }
}

#[test]
fn malformed_json_is_refused() {
    let good = Payload::parse(&sample(Mode::default())).unwrap().to_json();
    let mutate = |change: &dyn Fn(&mut JsonPayload)| {
        let mut json = good.clone();
        change(&mut json);
        Payload::from_json(&json)
    };
    assert!(mutate(&|j| j.data = "not base64!".into()).is_err());
    assert!(mutate(&|j| j.codec = "zstd".into()).is_err());
    assert!(mutate(&|j| j.mode = "best".into()).is_err());
    assert!(mutate(&|j| j.version = 9).is_err());
    assert!(mutate(&|j| j.dimensions = [0, 9, 5]).is_err());
    assert!(mutate(&|j| j.nan_runs = "AAA=".into()).is_err(), "runs that are not whole int32s");
    assert!(mutate(&|j| j.dimensions = [11, 9, 6]).is_err(), "runs that do not cover the brick");
    let parsed = Payload::from_json(&good).unwrap();
    Decoder::new().decode_payload(&parsed).unwrap();
}
