//! Source-finder masks through the wire: FileSelect with a mask (a file of the root or a host's
//! image), Sources (each source as `cube::measure_sources` measures it, which the cube tests
//! check against scipy, with its centroid's world coordinates as Coordinates gives them), labels
//! beside each Volume brick in both framings, and every bad mask refused with why while the
//! session goes on.

use crate::common;

use std::sync::Arc;

use common::Harness;
use cube::synthetic::CubeSpec;
use cube::{Cube, Level, MemoryImage, Shape3};
use serde_json::{json, Value};

const SHAPE: Shape3 = Shape3 { x: 97, y: 70, z: 41 };
const LABELS: [i64; 3] = [4, 900, 65_537];

/// The harness's cube, with `mask.fits` (BITPIX 32) labelling its sources beside it.
fn harness_with_mask() -> (Harness, CubeSpec) {
    let harness = Harness::new(SHAPE);
    let spec = CubeSpec::radio(SHAPE, 11);
    let labels = spec.source_labels(&LABELS, 2.0);
    spec.write_mask_fits(&harness.dir.path().join("mask.fits"), &labels, 32).unwrap();
    (harness, spec)
}

fn expect_error(harness: &mut Harness, request: Value, code: &str, words: &[&str]) {
    let frames = harness.reply(request.clone());
    let reply = &frames.last().unwrap().0;
    assert_eq!(reply["type"], "Error", "{request}: {reply}");
    assert_eq!(reply["code"], code, "{request}: {reply}");
    let message = reply["message"].as_str().unwrap();
    for word in words {
        assert!(message.contains(word), "{request}: {message:?} lacks {word:?}");
    }
}

fn sources_match(reply: &Value, data: &Cube, mask: &Cube) {
    let measured = cube::measure_sources(data, mask, &|| false).unwrap().unwrap();
    let rows = reply["sources"].as_array().unwrap();
    assert_eq!(rows.len(), measured.sources.len(), "{reply}");
    assert_eq!(reply["labelled_voxels"], measured.labelled_voxels);
    for (row, source) in rows.iter().zip(&measured.sources) {
        assert_eq!(row["id"], source.id);
        assert_eq!(row["voxels"], source.voxels);
        // serde_json's parser may miss the last bit of a float (its `float_roundtrip` is off).
        let near = |value: &Value, expected: f64| {
            (value.as_f64().unwrap() - expected).abs() <= 1e-13 * expected.abs().max(1.0)
        };
        assert!(near(&row["sum"], source.sum), "{row}");
        assert_eq!(row["bbox"], json!(source.bbox));
        assert_eq!(row["channels"], source.channels);
        let centroid = source.centroid.unwrap();
        assert!((0..3).all(|a| near(&row["centroid"][a], centroid[a])), "{row}");
        let world = data.voxels_to_world(&[centroid]).unwrap().unwrap();
        let expected = world.points[0].as_ref().unwrap();
        assert!(expected.iter().enumerate().all(|(a, &w)| near(&row["world"][a], w)), "{row}");
    }
    assert_eq!(reply["axes"][2]["voxel"], "z");
}

fn dims_of(header: &Value) -> usize {
    header["dimensions"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as usize).product()
}

#[test]
fn sources_and_labels_come_from_a_mask_of_the_root_or_of_the_host() {
    let (mut harness, spec) = harness_with_mask();
    let frames =
        harness.reply(json!({"type": "FileSelect", "file": "cube.fits", "mask": "mask.fits"}));
    let selected = &frames[0].0;
    assert_eq!(selected["mask"], json!({"file": "mask.fits", "format": "fits"}), "{selected}");
    let data = Cube::open(&harness.path).unwrap();
    let mask = Cube::open(harness.dir.path().join("mask.fits")).unwrap();

    let frames = harness.reply(json!({"type": "Sources", "request_id": 5}));
    let reply = &frames[0].0;
    assert_eq!(reply["type"], "Sources", "{reply}");
    assert_eq!(reply["request_id"], 5);
    assert_eq!(reply["mask"], "mask.fits");
    let ids: Vec<u64> =
        reply["sources"].as_array().unwrap().iter().map(|s| s["id"].as_u64().unwrap()).collect();
    assert_eq!(ids, vec![4, 900, 65_537]);
    sources_match(reply, &data, &mask);
    // The world coordinates are the Coordinates reply's for the same voxel.
    let centroid = reply["sources"][1]["centroid"].clone();
    let converted = harness.reply(json!({"type": "Coordinates", "pixels": [centroid]}));
    assert_eq!(converted[0].0["world"][0], reply["sources"][1]["world"]);

    // Labels beside each brick, in a binary frame and in JSON, at a coarse level too.
    for (binary, level) in [(true, Level { xy: 2, z: 1 }), (false, Level::FULL)] {
        let frames = harness
            .reply(json!({"type": "Volume", "level": {"xy": level.xy, "z": level.z},
                                          "binary": binary, "labels": true}));
        let bricks = &frames[..frames.len() - 1];
        assert_eq!(bricks.len(), if level == Level::FULL { 4 } else { 1 });
        let mut labelled = 0;
        for (header, payload) in bricks {
            let labels = &header["labels"];
            let bytes = labels["bytes"].as_u64().unwrap() as usize;
            let payload = if binary {
                // The brick's own payload still decodes: the labels follow it.
                let brick = &payload[..payload.len() - bytes];
                assert_eq!(
                    codec::Decoder::new().decode(brick).unwrap().values.len(),
                    dims_of(header)
                );
                payload[payload.len() - bytes..].to_vec()
            } else {
                use base64::Engine;
                base64::engine::general_purpose::STANDARD
                    .decode(labels["data"].as_str().unwrap())
                    .unwrap()
            };
            assert_eq!(payload.len(), bytes);
            let origin: Vec<usize> = header["origin"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_u64().unwrap() as usize)
                .collect();
            let dims: Vec<usize> = header["dimensions"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_u64().unwrap() as usize)
                .collect();
            let region = cube::Region {
                start: [origin[0], origin[1], origin[2]],
                end: [origin[0] + dims[0], origin[1] + dims[1], origin[2] + dims[2]],
            };
            let expected = mask.read_level_labels(level, &region).unwrap();
            let decoded = codec::decode_labels(&payload, expected.len()).unwrap();
            assert_eq!(decoded, expected.as_slice().unwrap(), "{header}");
            labelled += decoded.iter().filter(|&&l| l != 0).count();
        }
        assert!(labelled > 0, "level {level:?}");
    }
    let frames =
        harness.reply(json!({"type": "Volume", "level": {"xy": 2, "z": 1}, "binary": true}));
    assert!(frames[0].0.get("labels").is_none(), "labels only when asked for");

    // A still with the sources in their colours differs from the plain one, and each is
    // repeatable; without a mask selected it is refused.
    let image = |mask: Option<Value>| {
        let mut request = json!({"type": "Image", "width": 64, "height": 48, "format": "png", "binary": true,
            "camera": {"position": [48, 31, 150], "focal_point": [48, 31, 20], "view_up": [0, 1, 0]},
            "transfer_function": {"colors": [[0, 1, 1, 1]], "opacity": [[2, 0], [10, 0.9]]}});
        if let Some(mask) = mask {
            request["mask"] = mask;
        }
        request
    };
    let plain = harness.reply(image(None));
    let masked = harness.reply(image(Some(json!({"dim": 0.1}))));
    assert_eq!(masked[0].0["type"], "Image", "{}", masked[0].0);
    assert_ne!(plain[0].1, masked[0].1, "the mask changes the still");
    assert_eq!(harness.reply(image(Some(json!({"dim": 0.1}))))[0].1, masked[0].1);
    expect_error(&mut harness, image(Some(json!({"dim": 2}))), "bad_field", &["mask.dim"]);

    // The same mask as a host's image: the same sources.
    let labels = spec.source_labels(&LABELS, 2.0).mapv(|v| v as f32);
    let image = MemoryImage::new("mask (host)", labels, &spec.header_cards());
    harness.session.register_image(7, Arc::new(image)).unwrap();
    let frames =
        harness.reply(json!({"type": "FileSelect", "file": "cube.fits", "mask_file_id": 7}));
    assert_eq!(frames[0].0["mask"]["file_id"], 7, "{}", frames[0].0);
    let frames = harness.reply(json!({"type": "Sources"}));
    let (host_mask, _release) = Cube::from_host(Arc::new(MemoryImage::new(
        "again",
        spec.source_labels(&LABELS, 2.0).mapv(|v| v as f32),
        &spec.header_cards(),
    )))
    .unwrap();
    sources_match(&frames[0].0, &data, &host_mask);
}

#[test]
fn bad_masks_are_refused_with_why_and_the_session_goes_on() {
    let (mut harness, _) = harness_with_mask();
    let dir = harness.dir.path().to_path_buf();
    // Another grid: a mask of another shape, and one elsewhere on the sky.
    let other = CubeSpec::radio(Shape3::new(96, 70, 41), 11);
    other.write_mask_fits(&dir.join("small.fits"), &other.source_labels(&LABELS, 2.0), 16).unwrap();
    expect_error(
        &mut harness,
        json!({"type": "FileSelect", "file": "cube.fits", "mask": "small.fits"}),
        "bad_field",
        &["mask small.fits", "96", "grid"],
    );
    expect_error(
        &mut harness,
        json!({"type": "FileSelect", "file": "cube.fits", "mask": "../mask.fits"}),
        "unknown_file",
        &["../mask.fits"],
    );
    expect_error(
        &mut harness,
        json!({"type": "FileSelect", "file": "cube.fits", "mask": "mask.fits", "mask_file_id": 3}),
        "bad_field",
        &["two masks"],
    );
    expect_error(
        &mut harness,
        json!({"type": "FileSelect", "file": "cube.fits", "mask_file_id": 3}),
        "unknown_file",
        &["mask_file_id", "file_id 3"],
    );
    // Without a mask: Sources and labels say how to give one.
    harness.reply(json!({"type": "FileSelect", "file": "cube.fits"}));
    expect_error(
        &mut harness,
        json!({"type": "Sources"}),
        "bad_field",
        &["without a mask", "\"mask\""],
    );
    expect_error(
        &mut harness,
        json!({"type": "Volume", "level": {"xy": 2, "z": 1}, "labels": true}),
        "bad_field",
        &["Volume: labels", "without a mask"],
    );
    // A float cube as its own mask is on the grid, but its values are not labels.
    harness.reply(json!({"type": "FileSelect", "file": "cube.fits", "mask": "cube.fits"}));
    expect_error(
        &mut harness,
        json!({"type": "Sources"}),
        "bad_file",
        &["cube.fits", "not an integer label"],
    );
    expect_error(
        &mut harness,
        json!({"type": "Volume", "level": {"xy": 2, "z": 1}, "labels": true}),
        "bad_file",
        &["not an integer label"],
    );
    // An empty mask: no source, said so.
    let spec = CubeSpec::radio(SHAPE, 11);
    spec.write_mask_fits(&dir.join("empty.fits"), &ndarray::Array3::zeros((41, 70, 97)), 8)
        .unwrap();
    harness.reply(json!({"type": "FileSelect", "file": "cube.fits", "mask": "empty.fits"}));
    let frames = harness.reply(json!({"type": "Sources"}));
    assert_eq!(frames[0].0["sources"], json!([]), "{}", frames[0].0);
    assert!(frames[0].0["notes"][0].as_str().unwrap().contains("no source"));
    // And the session still works.
    let frames =
        harness.reply(json!({"type": "FileSelect", "file": "cube.fits", "mask": "mask.fits"}));
    assert_eq!(frames[0].0["type"], "BigFileDimensions");
    let frames = harness.reply(json!({"type": "Sources"}));
    assert_eq!(frames[0].0["sources"].as_array().unwrap().len(), 3);
}
