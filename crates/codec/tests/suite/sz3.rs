//! The SZ3 kind through the codec's real path (Encoder → payload → Decoder): every finite voxel
//! within the bound on the kinds of brick a cube holds, non-finite voxels exact, odd shapes, the
//! lossless fallback; and pysz (PyPI, SZ3's own decoder) decodes the streams inside our payloads
//! to the same bits as our decoder. `scripts/test` installs pysz and sets `CVOL_REQUIRE_PYSZ=1`,
//! so in the suite a missing pysz is a failure; elsewhere the test says it was not run.

use crate::common;

use std::process::Command;

use codec::{BrickShape, Codec, Decoder, Encoder, Kind, Mode, Payload};
use common::{radio, random, smooth};

fn sz3(tolerance: f64) -> Codec {
    Codec { kind: Kind::Sz3, mode: Mode::Accuracy(tolerance) }
}

const SHAPES: [BrickShape; 6] = [
    BrickShape::new(64, 64, 64),
    BrickShape::new(37, 23, 11),
    BrickShape::new(1, 1, 1),
    BrickShape::new(64, 1, 5),
    BrickShape::new(2, 3, 4),
    BrickShape::new(33, 64, 17),
];

/// The bricks of a cube: smooth emission, noise with a source, random values, a blanked one
/// (NaN spaxels, a blank channel, ±Inf), and a constant.
fn bricks(shape: BrickShape, seed: u64) -> Vec<(&'static str, Vec<f32>)> {
    let mut blanked = radio(shape, seed + 1);
    for (index, value) in blanked.iter_mut().enumerate() {
        let (x, y, z) =
            (index % shape.nx, index / shape.nx % shape.ny, index / (shape.nx * shape.ny));
        if (x + 2 * y) % 7 == 0 || z == shape.nz / 2 {
            *value = f32::NAN;
        }
    }
    if blanked.len() > 3 {
        blanked[1] = f32::INFINITY;
        blanked[2] = f32::NEG_INFINITY;
    }
    vec![
        ("smooth", smooth(shape)),
        ("radio", radio(shape, seed)),
        ("random", random(shape, seed)),
        ("blanked", blanked),
        ("constant", vec![2.5; shape.voxel_count()]),
    ]
}

fn same_non_finite(original: f32, decoded: f32) -> bool {
    original.to_bits() == decoded.to_bits() || (original.is_nan() && decoded.is_nan())
}

#[test]
fn every_finite_voxel_is_within_the_bound_and_blanks_are_exact() {
    let mut encoder = Encoder::new();
    let mut decoder = Decoder::new();
    for (s, shape) in SHAPES.into_iter().enumerate() {
        for (name, values) in bricks(shape, s as u64) {
            for tolerance in [1.0, 0.25, 1e-3] {
                let payload = encoder.encode(&values, shape, sz3(tolerance)).unwrap();
                let decoded = decoder.decode(&payload).unwrap();
                assert_eq!((decoded.kind, decoded.shape), (Kind::Sz3, shape));
                assert_eq!(decoded.mode, Mode::Accuracy(tolerance));
                for (i, (&original, &got)) in values.iter().zip(&decoded.values).enumerate() {
                    if original.is_finite() {
                        let error = (original as f64 - got as f64).abs();
                        assert!(
                            error <= tolerance,
                            "{name} {shape} τ={tolerance}: voxel {i} off by {error}"
                        );
                    } else {
                        assert!(same_non_finite(original, got), "{name} {shape}: voxel {i} {got}");
                    }
                }
            }
        }
    }
}

#[test]
fn sz3_is_smaller_than_zfp_at_the_same_bound_on_noise() {
    // Not the benchmark (docs/benchmarks.md has that): a guard that the kind is the one chosen.
    let shape = BrickShape::new(64, 64, 64);
    let values = radio(shape, 3);
    let mut encoder = Encoder::new();
    let zfp = encoder.encode(&values, shape, Mode::Accuracy(1.0)).unwrap().len();
    let ours = encoder.encode(&values, shape, sz3(1.0)).unwrap().len();
    assert!(ours * 3 < zfp, "SZ3 {ours} bytes, ZFP {zfp}");
}

#[test]
fn sz3_has_the_accuracy_mode_only() {
    let shape = BrickShape::new(4, 4, 4);
    let values = vec![1.0; 64];
    for mode in [Mode::Precision(12), Mode::Rate(8.0), Mode::Reversible] {
        let error = Encoder::new()
            .encode(&values, shape, Codec { kind: Kind::Sz3, mode })
            .unwrap_err()
            .to_string();
        assert!(error.contains("codec sz3 has no") && error.contains("accuracy"), "{error}");
    }
}

#[test]
fn the_json_form_names_the_kind_and_round_trips() {
    let shape = BrickShape::new(37, 23, 11);
    let values = radio(shape, 5);
    let payload = Encoder::new().encode_payload(&values, shape, sz3(0.5)).unwrap();
    let json = payload.to_json();
    assert_eq!(json.codec, "sz3");
    let back = Payload::from_json(&json).unwrap();
    assert_eq!(back, payload);
    let decoded = Decoder::new().decode_payload(&back).unwrap();
    assert_eq!(decoded.kind, Kind::Sz3);
}

fn pysz_available() -> bool {
    Command::new("python3")
        .args(["-c", "import pysz, numpy"])
        .output()
        .is_ok_and(|o| o.status.success())
}

#[test]
fn pysz_decodes_our_streams_to_the_same_values() {
    if !pysz_available() {
        assert!(
            std::env::var_os("CVOL_REQUIRE_PYSZ").is_none(),
            "CVOL_REQUIRE_PYSZ is set but python3 cannot import pysz and numpy"
        );
        eprintln!("pysz is not installed: interoperability not checked (scripts/test installs it)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut encoder = Encoder::new();
    let mut decoder = Decoder::new();
    let mut cases = 0;
    for (s, shape) in SHAPES.into_iter().enumerate() {
        for (name, values) in bricks(shape, 10 + s as u64) {
            for tolerance in [1.0, 0.25] {
                let payload = encoder.encode(&values, shape, sz3(tolerance)).unwrap();
                let decoded = decoder.decode(&payload).unwrap();
                let case = format!("{name}-{}x{}x{}-{tolerance}", shape.nx, shape.ny, shape.nz);
                std::fs::write(dir.path().join(format!("{case}.payload")), &payload).unwrap();
                let expected: Vec<u8> =
                    decoded.values.iter().flat_map(|v| v.to_le_bytes()).collect();
                std::fs::write(dir.path().join(format!("{case}.expected")), expected).unwrap();
                cases += 1;
            }
        }
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/interop/pysz_decode.py");
    let output = Command::new("python3").arg(script).arg(dir.path()).output().unwrap();
    let report = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "pysz disagrees:\n{report}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(report.contains(&format!("{cases} passed, 0 failed")), "{report}");
    // Both stream layouts our decoder reads: interpolation (2) and SZ3's lossless fallback (4).
    let algorithms = report.lines().find(|l| l.starts_with("algorithms:")).unwrap_or_default();
    assert!(algorithms.contains(" 2 ") && algorithms.contains(" 4 "), "{algorithms}");
}
