//! Round trips through every mode and brick kind, the error contract of each mode, the two
//! payload forms, determinism and parallel encoding.

use crate::common;

use codec::{encode_bricks, BrickShape, Decoder, Encoder, JsonPayload, Mode, Payload};
use common::{block_max_abs, radio, random, smooth};

const MODES: [Mode; 8] = [
    Mode::Precision(8),
    Mode::Precision(12),
    Mode::Precision(20),
    Mode::Accuracy(1e-3),
    Mode::Accuracy(0.5),
    Mode::Rate(4.0),
    Mode::Rate(12.0),
    Mode::Reversible,
];

/// Decodes `values` through both payload forms and checks the mode's contract: non-finite
/// voxels exact, finite voxels within [`Mode::error_bound`] of their block.
fn check_round_trip(what: &str, values: &[f32], shape: BrickShape, mode: Mode) {
    let mut encoder = Encoder::new();
    let binary =
        encoder.encode(values, shape, mode).unwrap_or_else(|e| panic!("{what} {mode:?}: {e}"));
    let decoded = Decoder::new().decode(&binary).unwrap_or_else(|e| panic!("{what} {mode:?}: {e}"));
    assert_eq!(decoded.shape, shape);
    assert_eq!(decoded.mode, mode);

    // The JSON form, through real JSON text, decodes to the same values.
    let json_text = serde_json::to_string(&Payload::parse(&binary).unwrap().to_json()).unwrap();
    let json: JsonPayload = serde_json::from_str(&json_text).unwrap();
    let from_json = Decoder::new().decode_payload(&Payload::from_json(&json).unwrap()).unwrap();
    assert_eq!(
        from_json.values.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        decoded.values.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        "{what} {mode:?}: JSON and binary forms decode alike"
    );

    let limits = block_max_abs(values, shape);
    for (index, (&original, &got)) in values.iter().zip(&decoded.values).enumerate() {
        if !original.is_finite() {
            assert_eq!(
                got.to_bits(),
                original.to_bits(),
                "{what} {mode:?}: non-finite voxel {index} must be exact"
            );
            continue;
        }
        assert!(got.is_finite(), "{what} {mode:?}: voxel {index} decoded to {got}");
        if let Some(bound) = mode.error_bound(limits[index]) {
            let error = (got as f64 - original as f64).abs();
            assert!(
                error <= bound,
                "{what} {mode:?}: voxel {index}: {original} decoded as {got}, error {error:e} > bound {bound:e}"
            );
        }
    }
    if let Mode::Rate(bits) = mode {
        // Fixed rate: every 4³ block takes exactly `bits` bits per voxel.
        let blocks = shape.nx.div_ceil(4) * shape.ny.div_ceil(4) * shape.nz.div_ceil(4);
        let stream = Payload::parse(&binary).unwrap().stream.len();
        assert_eq!(
            stream,
            (blocks * 64 * bits as usize).div_ceil(64) * 8,
            "{what}: rate stream size"
        );
    }
}

#[test]
fn every_size_from_one_voxel_to_a_full_brick_round_trips() {
    let sizes = [
        (1, 1, 1),
        (5, 5, 5),
        (11, 7, 3),
        (63, 64, 5),
        (64, 11, 63),
        (1, 64, 1),
        (4, 4, 4),
        (64, 64, 64),
    ];
    for (nx, ny, nz) in sizes {
        let shape = BrickShape::new(nx, ny, nz);
        for mode in MODES {
            check_round_trip(&format!("smooth {shape}"), &smooth(shape), shape, mode);
            check_round_trip(&format!("radio {shape}"), &radio(shape, 3), shape, mode);
        }
    }
}

#[test]
fn blanks_infinities_constants_and_outliers_round_trip() {
    let shape = BrickShape::new(63, 11, 5);
    let n = shape.voxel_count();
    let base = radio(shape, 9);
    let mut cases: Vec<(&str, Vec<f32>)> = vec![
        ("all NaN", vec![f32::NAN; n]),
        ("constant", vec![-7.25; n]),
        ("all zero", vec![0.0; n]),
        ("random", random(shape, 4)),
    ];
    let mut half = base.clone();
    half[..n / 2].fill(f32::NAN);
    cases.push(("half NaN", half));
    let mut isolated = base.clone();
    for index in (17..n).step_by(97) {
        isolated[index] = f32::NAN;
    }
    cases.push(("isolated NaN", isolated));
    let mut infinities = base.clone();
    infinities[0] = f32::INFINITY;
    infinities[5] = f32::NEG_INFINITY;
    infinities[n - 1] = f32::INFINITY;
    infinities[200..260].fill(f32::NEG_INFINITY);
    infinities[300] = f32::NAN;
    cases.push(("±Inf and NaN", infinities));
    let mut outlier = base.clone();
    outlier[1234] = 3.0e30;
    cases.push(("huge outlier", outlier));
    let mut blank_spaxels = base;
    for z in 0..shape.nz {
        for x in 0..20 {
            blank_spaxels[(z * shape.ny + 3) * shape.nx + x] = f32::NAN;
        }
    }
    cases.push(("NaN spaxels", blank_spaxels));
    for (what, values) in &cases {
        for mode in MODES {
            check_round_trip(what, values, shape, mode);
        }
    }
}

/// A NaN must not cost its block's finite neighbours accuracy: with the mean fill, the finite
/// voxels of a half-NaN block decode as well as without the NaNs.
#[test]
fn the_mean_fill_keeps_the_finite_neighbours_of_blanks_accurate() {
    let shape = BrickShape::new(64, 64, 16);
    let clean = radio(shape, 21);
    let mut blanked = clean.clone();
    for (index, value) in blanked.iter_mut().enumerate() {
        if index % 2 == 0 {
            *value = f32::NAN;
        }
    }
    let max_error = |values: &[f32]| {
        let decoded = Decoder::new()
            .decode(&Encoder::new().encode(values, shape, Mode::Precision(12)).unwrap())
            .unwrap();
        values
            .iter()
            .zip(&decoded.values)
            .filter(|(v, _)| v.is_finite())
            .map(|(v, d)| (v - d).abs())
            .fold(0f32, f32::max)
    };
    let (with_blanks, without) = (max_error(&blanked), max_error(&clean));
    assert!(
        with_blanks <= 2.0 * without,
        "finite voxels next to blanks: max error {with_blanks} vs {without} without blanks"
    );
}

#[test]
fn encoding_is_deterministic_and_parallel_encoding_matches_serial() {
    let shapes =
        [BrickShape::new(64, 64, 64), BrickShape::new(5, 64, 11), BrickShape::new(64, 1, 63)];
    let bricks: Vec<(Vec<f32>, BrickShape)> = (0..12)
        .map(|i| {
            let shape = shapes[i % shapes.len()];
            let mut values = radio(shape, i as u64);
            values[i * 7] = f32::NAN;
            (values, shape)
        })
        .collect();
    let refs: Vec<(&[f32], BrickShape)> = bricks.iter().map(|(v, s)| (v.as_slice(), *s)).collect();
    let parallel = encode_bricks(&refs, Mode::default()).unwrap();
    let mut encoder = Encoder::new();
    for ((values, shape), payload) in bricks.iter().zip(&parallel) {
        let first = encoder.encode(values, *shape, Mode::default()).unwrap();
        let again = Encoder::new().encode(values, *shape, Mode::default()).unwrap();
        assert_eq!(&first, payload, "parallel and serial encodings are identical");
        assert_eq!(first, again, "a fresh encoder gives the same bytes");
    }
}

#[test]
fn invalid_parameters_and_lengths_are_refused() {
    let shape = BrickShape::new(4, 4, 4);
    let values = smooth(shape);
    let mut encoder = Encoder::new();
    for mode in [
        Mode::Precision(0),
        Mode::Precision(33),
        Mode::Accuracy(0.0),
        Mode::Accuracy(f64::NAN),
        Mode::Rate(-1.0),
        Mode::Rate(65.0),
    ] {
        assert!(encoder.encode(&values, shape, mode).is_err(), "{mode:?}");
    }
    assert!(encoder.encode(&values[1..], shape, Mode::default()).is_err());
    assert!(encoder.encode(&[], BrickShape::new(0, 4, 4), Mode::default()).is_err());
    assert!(Mode::from_name("lossless", 0.0).is_err());
    assert!(Mode::from_name("precision", 12.5).is_err());
    assert_eq!(Mode::from_name("precision", 12.0).unwrap(), Mode::Precision(12));
}
