//! Slice and Spectrum through a session: the reply's framing (binary and base64), its values
//! against the cube's own, the world coordinates against Coordinates', the same bytes by file
//! and by a host's file id, and every bad request answered by an Error naming the field while
//! the session goes on.

use crate::common::Harness;

use std::sync::Arc;

use base64::Engine;
use cube::{Level, MemoryImage, Region};
use serde_json::{json, Value};

const SHAPE: cube::Shape3 = cube::Shape3 { x: 70, y: 45, z: 33 };

fn floats(bytes: &[u8]) -> Vec<f32> {
    bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
}

fn data(harness: &Harness) -> ndarray::Array3<f32> {
    let cube = cube::Cube::open(&harness.path).unwrap();
    cube.read_region(Level::FULL, &Region { start: [0; 3], end: SHAPE.to_array() }).unwrap()
}

fn xz_plane(y: usize) -> Value {
    json!({"type": "Slice", "request_id": 5, "file": "cube.fits", "origin": [0, y, 0],
           "u": [1, 0, 0], "v": [0, 0, 1], "width": SHAPE.x, "height": SHAPE.z})
}

#[test]
fn a_slice_is_the_cubes_plane_in_a_binary_frame_or_base64_with_its_world_axes() {
    let mut harness = Harness::new(SHAPE);
    let data = data(&harness);
    let (header, payload) = harness.reply(xz_plane(20)).pop().unwrap();
    assert_eq!(header["type"], "Slice", "{header}");
    assert_eq!(
        (header["request_id"].as_u64(), header["encoding"].as_str()),
        (Some(5), Some("float32_le"))
    );
    let values = floats(&payload);
    assert_eq!(values.len(), SHAPE.x * SHAPE.z);
    for z in 0..SHAPE.z {
        for x in 0..SHAPE.x {
            let (got, want) = (values[z * SHAPE.x + x], data[(z, 20, x)]);
            assert!(
                got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                "({x}, {z})"
            );
        }
    }
    assert_eq!(
        header["finite"].as_u64().unwrap() as usize,
        values.iter().filter(|v| v.is_finite()).count()
    );
    assert_eq!(header["all_nan"], false);

    // The same values as base64 in a text frame.
    let mut text = xz_plane(20);
    text["binary"] = json!(false);
    let (header, payload) = harness.reply(text).pop().unwrap();
    assert!(payload.is_empty());
    let decoded =
        base64::engine::general_purpose::STANDARD.decode(header["data"].as_str().unwrap()).unwrap();
    assert_eq!(
        floats(&decoded).iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        values.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );

    // Its corners' world coordinates are Coordinates' for those voxels.
    let world = &header["world"];
    let corners = json!([
        [0, 20, 0],
        [SHAPE.x - 1, 20, 0],
        [0, 20, SHAPE.z - 1],
        [SHAPE.x - 1, 20, SHAPE.z - 1]
    ]);
    let (coordinates, _) = harness
        .reply(json!({"type": "Coordinates", "file": "cube.fits", "pixels": corners}))
        .pop()
        .unwrap();
    assert_eq!(world["corners"], coordinates["world"]);
    assert_eq!(world["axes"], coordinates["axes"]);
    assert_eq!(world["along_u"].as_array().unwrap().len(), 17);
    assert_eq!(
        world["along_v_pixels"].as_array().unwrap().last().unwrap(),
        &json!((SHAPE.z - 1) as f64)
    );
}

#[test]
fn a_slice_by_a_hosts_file_id_is_the_same_bytes_as_by_file() {
    let mut harness = Harness::new(SHAPE);
    let spec = cube::synthetic::CubeSpec::radio(SHAPE, 11);
    let image = MemoryImage::new("cube (host)", spec.to_array(), &spec.header_cards());
    harness.session.register_image(4, Arc::new(image)).unwrap();
    harness.reply(json!({"type": "FileSelect", "file_id": 4}));
    let oblique = json!({"type": "Slice", "file": "cube.fits", "origin": [3.5, 2.25, 1.0],
                         "u": [0.8, 0.3, 0.1], "v": [-0.2, 0.5, 0.6], "width": 80, "height": 60});
    let (by_file, file_values) = harness.reply(oblique.clone()).pop().unwrap();
    let mut by_id = oblique;
    by_id.as_object_mut().unwrap().remove("file");
    by_id["file_id"] = json!(4);
    let (header, id_values) = harness.reply(by_id).pop().unwrap();
    assert_eq!(
        (header["file_id"].as_i64(), header["file"].as_str()),
        (Some(4), Some("cube (host)"))
    );
    assert_eq!(id_values, file_values);
    assert_eq!(header["finite"], by_file["finite"]);
}

#[test]
fn a_spectrum_is_the_column_or_the_regions_statistic_with_its_world_values() {
    let mut harness = Harness::new(SHAPE);
    let data = data(&harness);
    let (column, _) = harness
        .reply(json!({"type": "Spectrum", "file": "cube.fits", "x": 35, "y": 22, "request_id": 9}))
        .pop()
        .unwrap();
    assert_eq!(column["type"], "Spectrum", "{column}");
    assert_eq!(
        (column["statistic"].as_str(), column["spaxels"].as_u64()),
        (Some("value"), Some(1))
    );
    for z in 0..SHAPE.z {
        let want = data[(z, 22, 35)];
        let got = &column["values"][z];
        if want.is_finite() {
            // The data's float32 exactly (JSON's decimal round trip is exact to float32).
            assert_eq!(
                got.as_f64().map(|v| (v as f32).to_bits()),
                Some(want.to_bits()),
                "channel {z}"
            );
        } else {
            assert!(got.is_null(), "channel {z}: {got}");
        }
    }
    assert_eq!(column["unit"], "Jy/beam");
    // Each channel's world value is Coordinates' spectral value at that voxel.
    let pixels: Vec<[usize; 3]> = (0..SHAPE.z).map(|z| [35, 22, z]).collect();
    let (coordinates, _) = harness
        .reply(json!({"type": "Coordinates", "file": "cube.fits", "pixels": pixels}))
        .pop()
        .unwrap();
    let z_axis =
        coordinates["axes"].as_array().unwrap().iter().position(|a| a["voxel"] == "z").unwrap();
    for z in 0..SHAPE.z {
        assert_eq!(column["world"][z], coordinates["world"][z][z_axis], "channel {z}");
    }
    assert_eq!(column["spectral_axis"], coordinates["axes"][z_axis]);

    // A box's sum over channels 5..15.
    let (sum, _) = harness
        .reply(json!({"type": "Spectrum", "file": "cube.fits", "region": {"box": [10, 30, 5, 25]},
                      "statistic": "sum", "channels": [5, 15]}))
        .pop()
        .unwrap();
    assert_eq!((sum["channels"].clone(), sum["spaxels"].as_u64()), (json!([5, 15]), Some(400)));
    for (k, z) in (5..15).enumerate() {
        let want: f64 = (5..25)
            .flat_map(|y| (10..30).map(move |x| (x, y)))
            .map(|(x, y)| data[(z, y, x)] as f64)
            .filter(|v| v.is_finite())
            .sum();
        let got = sum["values"][k].as_f64().unwrap();
        assert!((got - want).abs() <= 1e-9 * want.abs().max(1.0), "channel {z}: {got} vs {want}");
    }
    // A self-intersecting polygon is answered, with a note on the rule.
    let (bow_tie, _) = harness
        .reply(json!({"type": "Spectrum", "file": "cube.fits",
                      "region": {"polygon": [[5, 5], [30, 30], [30, 5], [5, 30]]}}))
        .pop()
        .unwrap();
    assert!(bow_tie["note"].as_str().unwrap().contains("even–odd"), "{bow_tie}");
}

#[test]
fn bad_slices_and_spectra_are_refused_naming_the_field_and_the_session_goes_on() {
    let mut harness = Harness::new(SHAPE);
    let slice = |change: &dyn Fn(&mut Value)| {
        let mut request = xz_plane(3);
        change(&mut request);
        request
    };
    let refused = [
        (slice(&|r| r["u"] = json!([0, 0, 0])), "bad_field", "u is zero"),
        (slice(&|r| r["v"] = json!([2, 0, 0])), "bad_field", "parallel"),
        (slice(&|r| r["width"] = json!(0)), "bad_field", "at least 1"),
        (
            slice(&|r| {
                r["width"] = json!(8192);
                r["height"] = json!(4096)
            }),
            "limit_exceeded",
            "4096²",
        ),
        (slice(&|r| r["origin"] = json!([1e12, 0, 0])), "bad_field", "origin"),
        (
            slice(&|r| {
                r.as_object_mut().unwrap().remove("v");
            }),
            "bad_field",
            "v",
        ),
        (slice(&|r| r["file_id"] = json!(3)), "bad_field", "two images"),
    ];
    let spectrum = |fields: Value| {
        let mut request = json!({"type": "Spectrum", "file": "cube.fits"});
        request.as_object_mut().unwrap().extend(fields.as_object().unwrap().clone());
        request
    };
    let refused_spectra = [
        (spectrum(json!({"x": 3.5, "y": 2})), "bad_field", "integers"),
        (spectrum(json!({"x": 3, "y": 200})), "bad_field", "integers"),
        (spectrum(json!({"x": 3})), "bad_field", "one of them"),
        (
            spectrum(json!({"x": 3, "y": 2, "region": {"box": [0, 5, 0, 5]}})),
            "bad_field",
            "one of them",
        ),
        (
            spectrum(json!({"region": {"box": [0, 5, 0, 5], "ellipse": [3, 3, 1, 1, 0]}})),
            "bad_field",
            "exactly one",
        ),
        (spectrum(json!({"region": {"box": [5, 5, 0, 5]}})), "bad_field", "empty"),
        (spectrum(json!({"region": {"box": [500, 600, 0, 5]}})), "bad_field", "no spaxel"),
        (spectrum(json!({"region": {"ellipse": [3, 3, 0, 1, 0]}})), "bad_field", "semi-axes"),
        (spectrum(json!({"region": {"polygon": [[0, 0], [5, 5]]}})), "bad_field", "three vertices"),
        (
            spectrum(json!({"region": {"polygon": vec![[1.0, 1.0]; 10_001]}})),
            "limit_exceeded",
            "10000",
        ),
        (spectrum(json!({"x": 3, "y": 2, "channels": [10, 10]})), "bad_field", "channels"),
        (spectrum(json!({"x": 3, "y": 2, "channels": [0, 34]})), "bad_field", "channels"),
        (spectrum(json!({"x": 3, "y": 2, "statistic": "median"})), "bad_field", "median"),
    ];
    for (request, code, says) in refused.into_iter().chain(refused_spectra) {
        let (reply, _) = harness.reply(request.clone()).pop().unwrap();
        assert_eq!(
            (reply["type"].as_str(), reply["code"].as_str()),
            (Some("Error"), Some(code)),
            "{request}: {reply}"
        );
        let message = reply["message"].as_str().unwrap();
        assert!(message.contains(says), "{request}: {message} (should say {says:?})");
    }
    // A plane that misses the cube is answered, all NaN, saying so.
    let (missed, values) =
        harness.reply(slice(&|r| r["origin"] = json!([0, 900, 0]))).pop().unwrap();
    assert_eq!((missed["all_nan"].as_bool(), missed["bricks"].as_u64()), (Some(true), Some(0)));
    assert!(floats(&values).iter().all(|v| v.is_nan()));
    // Without a selection, a request naming neither file nor id is refused; then it works.
    assert_eq!(harness.error_code(json!({"type": "Spectrum", "x": 1, "y": 1})), "no_file_selected");
    let (reply, _) = harness.reply(xz_plane(4)).pop().unwrap();
    assert_eq!(reply["type"], "Slice");
}

/// A one-plane image (a 47 × 37 moment map a host made) is drawn as a plane, from above and
/// obliquely: its still differs from the still of the same image blanked (which shows the
/// background alone, as every still of such an image did), and Slice serves its plane exactly.
#[test]
fn a_one_plane_image_is_drawn_as_a_plane_and_sliced() {
    let mut harness = Harness::with_renderer(SHAPE, render::RendererChoice::Cpu);
    let moment = ndarray::Array3::from_shape_fn((1, 37, 47), |(_, y, x)| {
        let r2 = (x as f32 - 20.0).powi(2) + (y as f32 - 15.0).powi(2);
        if r2 > 300.0 {
            f32::NAN
        } else {
            12.0 * (-r2 / 80.0).exp()
        }
    });
    let blank = moment.mapv(|_| f32::NAN);
    let header = cube::synthetic::CubeSpec::radio(cube::Shape3::new(47, 37, 1), 3).header_cards();
    harness
        .session
        .register_image(1, Arc::new(MemoryImage::new("moment", moment.clone(), &header)))
        .unwrap();
    harness.session.register_image(2, Arc::new(MemoryImage::new("blank", blank, &header))).unwrap();
    for file_id in [1, 2] {
        let (reply, _) =
            harness.reply(json!({"type": "FileSelect", "file_id": file_id})).pop().unwrap();
        assert_eq!(reply["dimensions"], json!([47, 37, 1]), "{reply}");
    }
    let still = |harness: &mut Harness, file_id: i64, camera: Value| {
        let request = json!({"type": "Image", "file_id": file_id, "width": 96, "height": 80, "format": "png",
                             "binary": true, "camera": camera,
                             "transfer_function": {"colors": [[0, 0, 0, 1], [12, 1, 0.8, 0.2]], "opacity": [[0, 0.2], [6, 0.9]]}});
        let (header, png) = harness.reply(request).pop().unwrap();
        assert_eq!(header["type"], "Image", "{header}");
        png
    };
    for camera in [
        json!({"position": [23, 18, 90], "focal_point": [23, 18, 0], "view_up": [0, 1, 0]}),
        json!({"position": [80, -30, 50], "focal_point": [23, 18, 0], "view_up": [0, 0, 1]}),
    ] {
        assert_ne!(
            still(&mut harness, 1, camera.clone()),
            still(&mut harness, 2, camera),
            "the plane is not drawn"
        );
    }
    let (header, values) = harness
        .reply(json!({"type": "Slice", "file_id": 1, "origin": [0, 0, 0], "u": [1, 0, 0], "v": [0, 1, 0],
                      "width": 47, "height": 37}))
        .pop()
        .unwrap();
    assert_eq!(header["type"], "Slice", "{header}");
    let got = floats(&values);
    for (got, want) in got.iter().zip(moment.iter()) {
        assert!(got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()));
    }
}
