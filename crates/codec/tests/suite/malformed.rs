//! Payloads that are truncated, mislabelled or lie about their lengths are refused with an
//! error; none makes the decoder panic or read out of bounds.

use crate::common;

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

fn sz3_sample() -> Vec<u8> {
    let shape = BrickShape::new(37, 21, 9);
    let mut values = radio(shape, 4);
    values[3] = f32::NAN;
    values[40] = f32::NEG_INFINITY;
    sz3_payload(&values, shape)
}

fn sz3_payload(values: &[f32], shape: BrickShape) -> Vec<u8> {
    let codec = codec::Codec { kind: codec::Kind::Sz3, mode: Mode::Accuracy(0.5) };
    Encoder::new().encode(values, shape, codec).unwrap()
}

/// Where the stream starts and how long it is, from the header: it ends where the sign bits
/// start (the runs before it may be one zstd frame).
fn stream_span(payload: &[u8]) -> (usize, usize) {
    let word = |at: usize| u32::from_le_bytes(payload[at..at + 4].try_into().unwrap()) as usize;
    (payload.len() - word(36) - word(40), word(40))
}

/// The SZ3 stream cut short at every length, the header told the truth about the cut: each is
/// refused by our SZ3 decoder with what it found missing.
#[test]
fn every_truncated_sz3_stream_is_refused_with_a_reason() {
    let payload = sz3_sample();
    let (start, length) = stream_span(&payload);
    for cut in 0..length {
        let mut bytes = payload[..start + cut].to_vec();
        bytes.extend_from_slice(&payload[start + length..]);
        patch_u32(&mut bytes, 40, cut as u32);
        match Decoder::new().decode(&bytes) {
            Err(CodecError::Malformed(message)) => {
                assert!(message.contains("SZ3") || message.contains("SZ"), "cut {cut}: {message}")
            }
            other => panic!("cut {cut} of {length}: expected a refusal, got {other:?}"),
        }
    }
}

/// A payload of a kind the decoder does not know, a ZFP stream labelled SZ3, an SZ3 payload
/// with a mode SZ3 lacks, and one whose header claims more voxels than its stream holds.
#[test]
fn mislabelled_sz3_payloads_are_refused() {
    let payload = sz3_sample();
    let mut unknown = payload.clone();
    unknown[5] = 3;
    match Decoder::new().decode(&unknown) {
        Err(CodecError::Malformed(message)) => {
            assert!(message.contains("codec kind 3") && message.contains("SZ3"), "{message}")
        }
        other => panic!("kind 3: {other:?}"),
    }
    let mut zfp_as_sz3 = sample(Mode::Accuracy(0.5));
    zfp_as_sz3[5] = 2;
    match Decoder::new().decode(&zfp_as_sz3) {
        Err(CodecError::Malformed(message)) => assert!(message.contains("SZ3"), "{message}"),
        other => panic!("ZFP labelled SZ3: {other:?}"),
    }
    let mut precision = payload.clone();
    precision[6] = 1;
    precision[8..16].copy_from_slice(&12f64.to_le_bytes());
    expect_malformed(&precision, "SZ3 with a precision mode");
    // Without blanks, so that the (empty) mask fits any size and the stream is what refuses.
    let mut larger = sz3_payload(&radio(BrickShape::new(37, 21, 9), 5), BrickShape::new(37, 21, 9));
    patch_u32(&mut larger, 16, 38);
    match Decoder::new().decode(&larger) {
        Err(CodecError::Malformed(message)) => {
            assert!(message.contains("x of 37") && message.contains("38"), "{message}")
        }
        other => panic!("a brick larger than the stream: {other:?}"),
    }
}

/// Bit flips anywhere in an SZ3 payload: refused or decoded to the header's shape, never a
/// panic (ASan runs the same C under `crates/web`'s sanitizer test and the fuzz harness).
#[test]
fn random_corruption_of_sz3_payloads_never_panics() {
    let mut random = Random::new(91);
    let payload = sz3_sample();
    let (start, length) = stream_span(&payload);
    let mut refused = 0;
    for round in 0..3000 {
        let mut bytes = payload.clone();
        for _ in 0..1 + random.next_u64() % 4 {
            // Half the flips inside SZ3's own stream, where the header cannot catch them.
            let index = if round % 2 == 0 {
                start + (random.next_u64() as usize) % length
            } else {
                (random.next_u64() as usize) % bytes.len()
            };
            bytes[index] ^= 1 << (random.next_u64() % 8);
        }
        match Decoder::new().decode(&bytes) {
            Ok(brick) => assert_eq!(brick.values.len(), brick.shape.voxel_count()),
            Err(_) => refused += 1,
        }
    }
    // A flipped bit in the codes or an unpredictable value decodes (nothing can tell); flips in
    // lengths, the tree and the headers are refused.
    assert!(refused > 300, "only {refused} of 3000 corrupted payloads refused");
}

/// A masked SZ3 brick's runs travel as one zstd frame (flag 1); a frame that lies or is broken,
/// and the flag on a ZFP payload, are refused.
#[test]
fn compressed_runs_are_checked() {
    let shape = BrickShape::new(64, 64, 16);
    let mut values = radio(shape, 6);
    for (i, v) in values.iter_mut().enumerate() {
        if (i / 64 + i / 4096) % 3 == 0 && i % 64 < 40 {
            *v = f32::NAN;
        }
    }
    let payload = sz3_payload(&values, shape);
    assert_eq!(payload[7], 1, "many runs: compressed");
    let runs = u32::from_le_bytes(payload[28..32].try_into().unwrap()) as usize;
    let (start, length) = stream_span(&payload);
    assert!(start - 44 < 4 * runs / 3, "{} bytes of runs packed into {}", 4 * runs, start - 44);
    let decoded = Decoder::new().decode(&payload).unwrap();
    for (want, got) in values.iter().zip(&decoded.values) {
        assert_eq!(want.is_nan(), got.is_nan());
    }
    let expect = |bytes: &[u8], needle: &str| match Decoder::new().decode(bytes) {
        Err(CodecError::Malformed(message)) => assert!(message.contains(needle), "{message}"),
        other => panic!("{needle}: {other:?}"),
    };
    let mut fewer = payload.clone();
    patch_u32(&mut fewer, 28, runs as u32 - 2);
    expect(&fewer, "inflate to");
    let mut broken = payload.clone();
    broken[44] ^= 0xff; // the frame's magic
    expect(&broken, "not a zstd frame");
    let mut cut = payload[..start - 1].to_vec();
    cut.extend_from_slice(&payload[start..start + length]);
    expect(&cut, "compressed runs");
    let mut zfp = sample(Mode::Accuracy(0.5));
    zfp[7] = 1;
    expect(&zfp, "flags 1");
    let mut unknown_flag = payload.clone();
    unknown_flag[7] = 2;
    expect(&unknown_flag, "flags 2");
}
