//! Payloads written by the Rust encoder at test time, each with what the Rust decoder makes of
//! it: the voxels (bit for bit) or its refusal. The WebAssembly decoder (in Node) and the same C
//! decoder built natively under AddressSanitizer must agree with it on every one.

#![allow(dead_code)]

use std::path::Path;

use codec::{BrickShape, Codec, Decoder, Encoder, Kind, Mode};

/// One payload and the Rust decoder's verdict.
pub struct Case {
    pub name: String,
    pub payload: Vec<u8>,
    /// The Rust decoder's output, or None when it refuses the payload.
    pub decoded: Option<Vec<f32>>,
    /// Its error message when it refuses.
    pub error: Option<String>,
}

/// A small deterministic generator (xorshift), so the cases are the same on every run.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    pub fn uniform(&mut self) -> f32 {
        (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }
    pub fn normal(&mut self) -> f32 {
        let (u, v) = (self.uniform().max(1e-7), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f32::consts::TAU * v).cos()
    }
}

/// A radio-like brick: noise (σ = 1 mJy-ish), a Gaussian source, and optional blanks.
pub fn radio_brick(shape: BrickShape, seed: u64) -> Vec<f32> {
    let mut rng = Rng::new(seed);
    let (cx, cy, cz) = (shape.nx as f32 * 0.4, shape.ny as f32 * 0.6, shape.nz as f32 * 0.5);
    let mut values = Vec::with_capacity(shape.voxel_count());
    for z in 0..shape.nz {
        for y in 0..shape.ny {
            for x in 0..shape.nx {
                let r2 =
                    (x as f32 - cx).powi(2) + (y as f32 - cy).powi(2) + (z as f32 - cz).powi(2);
                values.push(1e-3 * rng.normal() + 0.02 * (-r2 / 40.0).exp());
            }
        }
    }
    values
}

pub enum Blanks {
    None,
    /// A NaN strip along x at the brick's low y edge, and scattered NaN spaxels.
    NanStrip,
    /// Scattered +Inf and -Inf and NaN.
    Mixed,
    /// Every voxel NaN.
    AllNan,
    /// Every voxel infinite, alternating signs.
    AllInfinite,
}

pub fn blank(values: &mut [f32], shape: BrickShape, blanks: &Blanks, seed: u64) {
    let mut rng = Rng::new(seed ^ 0xb1a4);
    match blanks {
        Blanks::None => {}
        Blanks::NanStrip => {
            for z in 0..shape.nz {
                for x in 0..shape.nx {
                    values[x + shape.nx * shape.ny * z] = f32::NAN;
                }
            }
            for _ in 0..values.len() / 50 + 1 {
                let spaxel = (rng.next() as usize) % (shape.nx * shape.ny);
                for z in 0..shape.nz {
                    values[spaxel + shape.nx * shape.ny * z] = f32::NAN;
                }
            }
        }
        Blanks::Mixed => {
            for value in values.iter_mut() {
                match rng.next() % 23 {
                    0 => *value = f32::NAN,
                    1 => *value = f32::INFINITY,
                    2 => *value = f32::NEG_INFINITY,
                    _ => {}
                }
            }
        }
        Blanks::AllNan => values.fill(f32::NAN),
        Blanks::AllInfinite => {
            for (i, value) in values.iter_mut().enumerate() {
                *value = if i % 3 == 0 { f32::NEG_INFINITY } else { f32::INFINITY };
            }
        }
    }
}

fn verdict(decoder: &mut Decoder, name: String, payload: Vec<u8>) -> Case {
    match decoder.decode(&payload) {
        Ok(brick) => Case { name, payload, decoded: Some(brick.values), error: None },
        Err(error) => Case { name, payload, decoded: None, error: Some(error.to_string()) },
    }
}

/// Valid payloads: every mode, every kind of mask, edge shapes.
pub fn valid_cases() -> Vec<Case> {
    let shapes = [
        BrickShape::new(64, 64, 64),
        BrickShape::new(1, 1, 1),
        BrickShape::new(5, 3, 64),
        BrickShape::new(63, 64, 17),
        BrickShape::new(2, 64, 1),
        BrickShape::new(37, 11, 5),
    ];
    let modes = [
        Mode::Precision(12),
        Mode::Precision(1),
        Mode::Precision(32),
        Mode::Accuracy(1e-4),
        Mode::Accuracy(0.5),
        Mode::Rate(8.0),
        Mode::Rate(0.5),
        Mode::Rate(64.0),
        Mode::Reversible,
    ];
    let blanks =
        [Blanks::None, Blanks::NanStrip, Blanks::Mixed, Blanks::AllNan, Blanks::AllInfinite];
    let mut encoder = Encoder::new();
    let mut decoder = Decoder::new();
    let mut cases = Vec::new();
    for (s, shape) in shapes.iter().enumerate() {
        for (m, mode) in modes.iter().enumerate() {
            for (b, blanking) in blanks.iter().enumerate() {
                // Every mode with every mask on the full brick; the edge shapes with a subset.
                if s > 0 && (m + b) % 3 != 0 {
                    continue;
                }
                let seed = (s * 100 + m * 10 + b) as u64;
                let mut values = radio_brick(*shape, seed);
                blank(&mut values, *shape, blanking, seed);
                let payload = encoder.encode(&values, *shape, *mode).expect("encodes");
                let name =
                    format!("{}x{}x{}-{}-{}-{b}", shape.nx, shape.ny, shape.nz, mode.name(), m);
                let case = verdict(&mut decoder, name, payload);
                assert!(case.decoded.is_some(), "{}: {:?}", case.name, case.error);
                cases.push(case);
            }
        }
    }
    // SZ3: every shape and mask at a noise-like bound, and a tight one (where SZ3 may fall back
    // to its lossless layout).
    for (s, shape) in shapes.iter().enumerate() {
        for (b, blanking) in blanks.iter().enumerate() {
            for tolerance in [0.5, 1e-4] {
                let seed = (500 + s * 10 + b) as u64;
                let mut values = radio_brick(*shape, seed);
                blank(&mut values, *shape, blanking, seed);
                let codec = Codec { kind: Kind::Sz3, mode: Mode::Accuracy(tolerance) };
                let payload = encoder.encode(&values, *shape, codec).expect("encodes");
                let name = format!("{}x{}x{}-sz3-{tolerance}-{b}", shape.nx, shape.ny, shape.nz);
                let case = verdict(&mut decoder, name, payload);
                assert!(case.decoded.is_some(), "{}: {:?}", case.name, case.error);
                cases.push(case);
            }
        }
    }
    // A masked cube's brick: many runs, which travel zstd-compressed (flag 1).
    let striped = striped_sz3_payload(&mut encoder);
    assert_eq!(striped[7], 1);
    let case = verdict(&mut decoder, "striped-sz3-compressed-runs".into(), striped);
    assert!(case.decoded.is_some(), "{:?}", case.error);
    cases.push(case);
    cases
}

fn sz3(tolerance: f64) -> Codec {
    Codec { kind: Kind::Sz3, mode: Mode::Accuracy(tolerance) }
}

/// An SZ3 payload of a brick blanked in stripes, as a masked cube's are.
fn striped_sz3_payload(encoder: &mut Encoder) -> Vec<u8> {
    let shape = BrickShape::new(64, 32, 8);
    let mut values = radio_brick(shape, 77);
    for (i, v) in values.iter_mut().enumerate() {
        if (i / 64) % 3 == 0 && i % 64 < 40 {
            *v = f32::NAN;
        }
    }
    encoder.encode(&values, shape, sz3(0.5)).unwrap()
}

fn set_u32(payload: &mut [u8], offset: usize, value: u32) {
    payload[offset..offset + 4].copy_from_slice(&value.to_le_bytes());
}

fn set_f64(payload: &mut [u8], offset: usize, value: f64) {
    payload[offset..offset + 8].copy_from_slice(&value.to_le_bytes());
}

/// Payloads the protocol says a decoder refuses, one per rule of "Limits and errors", each
/// checked to be refused by the Rust decoder.
pub fn malformed_cases() -> Vec<Case> {
    let shape = BrickShape::new(16, 8, 8);
    let mut values = radio_brick(shape, 7);
    blank(&mut values, shape, &Blanks::Mixed, 7);
    let mut encoder = Encoder::new();
    let good = encoder.encode(&values, shape, Mode::Precision(12)).unwrap();
    let clean = encoder.encode(&radio_brick(shape, 8), shape, Mode::Precision(12)).unwrap();
    let mut decoder = Decoder::new();
    let mut cases = Vec::new();
    let mut add = |name: &str, payload: Vec<u8>| {
        let case = verdict(&mut decoder, format!("bad-{name}"), payload);
        assert!(case.decoded.is_none(), "the Rust decoder accepts {}", case.name);
        cases.push(case);
    };
    let edit = |change: &dyn Fn(&mut Vec<u8>)| {
        let mut payload = good.clone();
        change(&mut payload);
        payload
    };
    add("empty", Vec::new());
    add("short", good[..43].to_vec());
    add("magic", edit(&|p| p[0] = b'X'));
    add("version", edit(&|p| p[4] = 2));
    add("codec", edit(&|p| p[5] = 0));
    add("mode-0", edit(&|p| p[6] = 0));
    add("mode-5", edit(&|p| p[6] = 5));
    add("precision-0", edit(&|p| set_f64(p, 8, 0.0)));
    add("precision-33", edit(&|p| set_f64(p, 8, 33.0)));
    add("precision-fraction", edit(&|p| set_f64(p, 8, 12.5)));
    add("precision-nan", edit(&|p| set_f64(p, 8, f64::NAN)));
    add(
        "accuracy-0",
        edit(&|p| {
            p[6] = 2;
            set_f64(p, 8, 0.0)
        }),
    );
    add(
        "accuracy-negative",
        edit(&|p| {
            p[6] = 2;
            set_f64(p, 8, -1.0)
        }),
    );
    add(
        "accuracy-infinite",
        edit(&|p| {
            p[6] = 2;
            set_f64(p, 8, f64::INFINITY)
        }),
    );
    add(
        "rate-0",
        edit(&|p| {
            p[6] = 3;
            set_f64(p, 8, 0.0)
        }),
    );
    add(
        "rate-65",
        edit(&|p| {
            p[6] = 3;
            set_f64(p, 8, 65.0)
        }),
    );
    add("zero-extent", edit(&|p| set_u32(p, 20, 0)));
    add(
        "too-many-voxels",
        edit(&|p| {
            set_u32(p, 16, 257);
            set_u32(p, 20, 256);
            set_u32(p, 24, 256)
        }),
    );
    add(
        "overflowing-extents",
        edit(&|p| {
            set_u32(p, 16, u32::MAX);
            set_u32(p, 20, u32::MAX);
            set_u32(p, 24, u32::MAX)
        }),
    );
    add("lengths-long", edit(&|p| p.push(0)));
    add(
        "lengths-short",
        edit(&|p| {
            p.pop();
        }),
    );
    add("lengths-overflow", edit(&|p| set_u32(p, 40, u32::MAX)));
    add("nan-count-huge", edit(&|p| set_u32(p, 28, u32::MAX)));
    // The first NaN run made negative, then too long, then too short.
    add("run-negative", edit(&|p| p[44..48].copy_from_slice(&(-1i32).to_le_bytes())));
    add(
        "runs-over",
        edit(&|p| {
            let run = i32::from_le_bytes(p[44..48].try_into().unwrap());
            p[44..48].copy_from_slice(&(run + 5000).to_le_bytes())
        }),
    );
    add(
        "runs-under",
        edit(&|p| {
            let run = i32::from_le_bytes(p[44..48].try_into().unwrap());
            p[44..48].copy_from_slice(&(run - 1).max(0).to_le_bytes());
            if run == 0 {
                p[48..52].copy_from_slice(&0i32.to_le_bytes());
            }
        }),
    );
    add(
        "signs-missing",
        edit(&|p| {
            let signs = u32::from_le_bytes(p[36..40].try_into().unwrap());
            set_u32(p, 36, signs - 1);
            p.pop();
        }),
    );
    // A NaN run list and an infinity run list that both flag voxel 0 (a clean brick's header
    // given one run pair each).
    // Voxel 0 flagged NaN by the NaN runs and infinite by the infinity runs (a clean brick's
    // header given one run list of each).
    add("nan-and-infinite", {
        let mut p = clean[..44].to_vec();
        let rest = shape.voxel_count() as i32 - 1;
        set_u32(&mut p, 28, 3);
        set_u32(&mut p, 32, 3);
        set_u32(&mut p, 36, 1);
        for run in [0i32, 1, rest, 0, 1, rest] {
            p.extend_from_slice(&run.to_le_bytes());
        }
        p.extend_from_slice(&clean[44..]);
        p.push(0);
        p
    });
    add("stream-too-long", {
        let mut p = clean.clone();
        let bytes = u32::from_le_bytes(p[40..44].try_into().unwrap()) as usize;
        let extra = shape.voxel_count() * 8 + 64 - bytes;
        p.extend(std::iter::repeat_n(0xa5, extra));
        set_u32(&mut p, 40, (bytes + extra) as u32);
        p
    });
    add("stream-truncated", {
        let mut p = clean[..44 + 40].to_vec();
        set_u32(&mut p, 40, 40);
        p
    });
    add("stream-empty", {
        let mut p = clean[..44].to_vec();
        set_u32(&mut p, 40, 0);
        p
    });
    // SZ3: the kinds and modes it lacks, and its own stream cut, lying and corrupted where the
    // payload header cannot see it (our SZ3 decoder must).
    let sz3_good = encoder.encode(&radio_brick(shape, 9), shape, sz3(0.5)).unwrap();
    let sz3_edit = |change: &dyn Fn(&mut Vec<u8>)| {
        let mut payload = sz3_good.clone();
        change(&mut payload);
        payload
    };
    let sz3_stream = u32::from_le_bytes(sz3_good[40..44].try_into().unwrap()) as usize;
    add("kind-3", edit(&|p| p[5] = 3));
    add(
        "sz3-precision",
        sz3_edit(&|p| {
            p[6] = 1;
            set_f64(p, 8, 12.0);
        }),
    );
    add("zfp-labelled-sz3", edit(&|p| p[5] = 2));
    for cut in [1, 8, 16, sz3_stream / 2, sz3_stream - 20, sz3_stream - 1] {
        add(&format!("sz3-cut-{cut}"), {
            let mut p = sz3_good[..44 + sz3_stream - cut].to_vec();
            set_u32(&mut p, 40, (sz3_stream - cut) as u32);
            p
        });
    }
    let striped = striped_sz3_payload(&mut encoder);
    let striped_edit = |change: &dyn Fn(&mut Vec<u8>)| {
        let mut payload = striped.clone();
        change(&mut payload);
        payload
    };
    add("runs-frame-broken", striped_edit(&|p| p[44] ^= 0xff));
    add(
        "runs-count-lies",
        striped_edit(&|p| {
            let runs = u32::from_le_bytes(p[28..32].try_into().unwrap());
            set_u32(p, 28, runs - 2);
        }),
    );
    add("zfp-flag", edit(&|p| p[7] = 1));
    add("flag-2", sz3_edit(&|p| p[7] = 2));
    add("sz3-magic", sz3_edit(&|p| p[44] ^= 0xff));
    add("sz3-data-version", sz3_edit(&|p| p[46] ^= 1));
    add("sz3-data-length", sz3_edit(&|p| p[52] ^= 0x10));
    add("sz3-larger-brick", sz3_edit(&|p| set_u32(p, 16, 17)));
    add("sz3-raw-length", sz3_edit(&|p| p[61] = 0x7f));
    add(
        "sz3-config-size",
        sz3_edit(&|p| {
            // The config follows the data, whose length is the stream's third field.
            let data = u64::from_le_bytes(p[52..60].try_into().unwrap()) as usize;
            p[44 + 16 + data] ^= 2;
        }),
    );
    cases
}

/// Valid payloads with random bytes changed or cut: whatever the Rust decoder says of each,
/// accepting (then with which voxels) or refusing, the other decoders must say too.
pub fn mutated_cases(count: usize) -> Vec<Case> {
    let mut encoder = Encoder::new();
    let mut decoder = Decoder::new();
    let mut rng = Rng::new(2026);
    let sources: Vec<Vec<u8>> = [
        (BrickShape::new(16, 16, 8), Mode::Precision(10), Blanks::Mixed),
        (BrickShape::new(5, 3, 9), Mode::Accuracy(1e-3), Blanks::NanStrip),
        (BrickShape::new(8, 8, 8), Mode::Rate(6.0), Blanks::None),
        (BrickShape::new(12, 4, 4), Mode::Reversible, Blanks::Mixed),
    ]
    .iter()
    .map(|(shape, mode, blanks)| (*shape, Codec::from(*mode), blanks))
    .chain([
        (BrickShape::new(16, 16, 8), sz3(0.5), &Blanks::Mixed),
        (BrickShape::new(33, 9, 5), sz3(0.1), &Blanks::None),
    ])
    .enumerate()
    .map(|(i, (shape, codec, blanks))| {
        let mut values = radio_brick(shape, 40 + i as u64);
        blank(&mut values, shape, blanks, 40 + i as u64);
        encoder.encode(&values, shape, codec).unwrap()
    })
    .collect();
    (0..count)
        .map(|index| {
            let mut payload = sources[index % sources.len()].clone();
            match rng.next() % 4 {
                // Bytes of the stream and mask changed (mostly still well-formed)
                0 | 1 => {
                    for _ in 0..1 + rng.next() % 4 {
                        let at = (rng.next() as usize) % payload.len();
                        payload[at] ^= 1 << (rng.next() % 8);
                    }
                }
                // A header byte changed
                2 => {
                    let at = (rng.next() as usize) % 44;
                    payload[at] = rng.next() as u8;
                }
                // Cut, with the stream length told the truth about it
                _ => {
                    let cut = (rng.next() as usize) % 64 + 1;
                    let stream = u32::from_le_bytes(payload[40..44].try_into().unwrap());
                    if stream as usize > cut {
                        let signs =
                            u32::from_le_bytes(payload[36..40].try_into().unwrap()) as usize;
                        let tail = payload.split_off(payload.len() - signs);
                        payload.truncate(payload.len() - cut);
                        payload.extend(tail);
                        set_u32(&mut payload, 40, stream - cut as u32);
                    }
                }
            }
            verdict(&mut decoder, format!("mutated-{index}"), payload)
        })
        .collect()
}

/// Writes the cases as files: NAME.payload, NAME.f32 (the Rust decoder's voxels, little-endian)
/// or NAME.error, and index.json listing them.
pub fn write_cases(dir: &Path, cases: &[Case]) {
    std::fs::create_dir_all(dir).unwrap();
    let mut index = Vec::new();
    for case in cases {
        std::fs::write(dir.join(format!("{}.payload", case.name)), &case.payload).unwrap();
        if let Some(values) = &case.decoded {
            let json = codec::Payload::parse(&case.payload).unwrap().to_json();
            std::fs::write(
                dir.join(format!("{}.json", case.name)),
                serde_json::to_string(&json).unwrap(),
            )
            .unwrap();
            let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_bits().to_le_bytes()).collect();
            std::fs::write(dir.join(format!("{}.f32", case.name)), bytes).unwrap();
        }
        index.push(serde_json::json!({
            "name": case.name,
            "valid": case.decoded.is_some(),
            "error": case.error,
        }));
    }
    std::fs::write(dir.join("index.json"), serde_json::to_string(&index).unwrap()).unwrap();
}
