//! The handlers' semantics in process, without a transport: what a crop selects and refuses,
//! which level a budget picks (and how ties break), and what `accuracy_sigma` promises. The
//! conformance suite checks the same over a WebSocket against every host.

use serde_json::{json, Value};

use crate::common;

use common::Harness;

#[test]
fn a_crop_selects_the_bricks_it_touches_and_refuses_what_leaves_the_cube() {
    let mut harness = Harness::new(cube::Shape3::new(150, 100, 70));
    harness.reply(json!({"type": "FileSelect", "file": "cube.fits"}));
    let cube = cube::Cube::open(&harness.path).unwrap();
    let level = cube::Level::FULL;
    // Touching the last voxel of x only, and the whole cube exactly: both fine.
    for crop in [[149u64, 150, 0, 100, 0, 70], [0, 150, 0, 100, 0, 70], [63, 65, 63, 65, 63, 65]] {
        let frames = harness.reply(
            json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "crop": crop, "binary": true}),
        );
        let mut got: Vec<u64> = frames
            .iter()
            .filter(|(h, _)| h["type"] == "Volume")
            .map(|(h, _)| h["brick"].as_u64().unwrap())
            .collect();
        got.sort_unstable();
        let region = cube::Region::from_crop(crop.map(|v| v as usize));
        let expected: Vec<u64> =
            cube.bricks_for_crop(level, &region).unwrap().iter().map(|b| b.0 as u64).collect();
        assert_eq!(got, expected, "crop {crop:?}");
    }
    for crop in [
        json!([0, 151, 0, 100, 0, 70]),
        json!([10, 10, 0, 100, 0, 70]),
        json!([20, 10, 0, 100, 0, 70]),
        json!([0, 150, 0, 100, 70, 71]),
        json!([0, 18446744073709551615u64, 0, 100, 0, 70]),
    ] {
        let request = json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "crop": crop});
        assert_eq!(harness.error_code(request), "bad_crop", "crop {crop}");
    }
    // Malformed crops are field errors.
    let short = json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "crop": [0, 1, 0, 1]});
    assert_eq!(harness.error_code(short), "bad_field");
}

#[test]
fn a_budget_picks_the_finest_level_that_fits_and_ties_keep_the_finer_xy() {
    // 128 × 128 × 256: levels (2, 1) and (1, 4) both hold 1 048 576 voxels.
    let mut harness = Harness::new(cube::Shape3::new(128, 128, 256));
    harness.reply(json!({"type": "FileSelect", "file": "cube.fits"}));
    let level_of = |frames: &[(Value, Vec<u8>)]| {
        let (header, _) = frames.iter().find(|(h, _)| h["type"] == "Volume").expect("a brick");
        (header["level"]["xy"].as_u64().unwrap(), header["level"]["z"].as_u64().unwrap())
    };
    let frames = harness.reply(json!({"type": "Volume", "budget_voxels": 1 << 20, "binary": true}));
    assert_eq!(level_of(&frames), (1, 4), "the tie goes to the smaller XY factor");
    // One voxel less: the next level down, (2, 2) with 524 288.
    let frames =
        harness.reply(json!({"type": "Volume", "budget_voxels": (1 << 20) - 1, "binary": true}));
    assert_eq!(level_of(&frames), (2, 2));
    // The whole cube fits a budget of its own size: full resolution.
    let frames =
        harness.reply(json!({"type": "Volume", "budget_voxels": 128 * 128 * 256, "binary": true}));
    assert_eq!(level_of(&frames), (1, 1));
    // Budgets apply to the crop, not the cube.
    let crop = [0, 64, 0, 64, 0, 64];
    let frames = harness
        .reply(json!({"type": "Volume", "budget_voxels": 1 << 20, "crop": crop, "binary": true}));
    assert_eq!(level_of(&frames), (1, 1));
    let tiny = json!({"type": "Volume", "budget_voxels": 10});
    assert_eq!(harness.error_code(tiny), "limit_exceeded");
}

#[test]
fn accuracy_sigma_bounds_every_error_by_that_many_noise_sigmas() {
    let mut harness = Harness::new(cube::Shape3::new(90, 70, 40));
    let frames = harness.reply(json!({"type": "FileSelect", "file": "cube.fits"}));
    let sigma = frames[0].0["statistics"]["noise_sigma"].as_f64().expect("a noise estimate");
    assert!((0.9..1.1).contains(&sigma), "the synthetic noise is σ = 1; estimated {sigma}");
    let cube = cube::Cube::open(&harness.path).unwrap();
    for (kind, tolerance) in [("zfp", 0.1), ("zfp", 0.5), ("zfp", 2.0), ("sz3", 0.25), ("sz3", 1.0)]
    {
        let frames = harness.reply(json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "binary": true, "codec": {"kind": kind, "mode": "accuracy_sigma", "value": tolerance}}));
        let done = &frames.last().unwrap().0;
        assert_eq!(done["type"], "VolumeDone");
        assert_eq!(done["codec"]["kind"], kind);
        assert_eq!(done["codec"]["mode"], "accuracy");
        assert!((done["codec"]["value"].as_f64().unwrap() - tolerance * sigma).abs() < 1e-9);
        let mut decoder = codec::Decoder::new();
        let mut worst = 0f64;
        for (header, payload) in frames.iter().filter(|(h, _)| h["type"] == "Volume") {
            let id = cube::BrickId(header["brick"].as_u64().unwrap() as u32);
            let region = cube.grid(cube::Level::FULL).unwrap().region_of(id).unwrap();
            let original = cube.read_region(cube::Level::FULL, &region).unwrap();
            let decoded = decoder.decode(payload).unwrap();
            assert_eq!(decoded.kind.name(), kind);
            for (&got, &want) in decoded.values.iter().zip(original.iter()) {
                assert_eq!(got.is_nan(), want.is_nan(), "NaN positions are exact");
                if want.is_finite() {
                    worst = worst.max((got as f64 - want as f64).abs());
                }
            }
        }
        assert!(
            worst <= tolerance * sigma,
            "{kind} {tolerance} σ: an error of {worst} > {}",
            tolerance * sigma
        );
        assert!(
            worst > 0.0,
            "{kind} {tolerance} σ: lossless; the test would not see a loose bound"
        );
    }
    for value in [0.0, -1.0] {
        let request = json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "codec": {"mode": "accuracy_sigma", "value": value}});
        assert_eq!(harness.error_code(request), "bad_field");
    }
}

/// The kinds a host encodes are listed; a kind or mode it lacks is an Error naming what it has,
/// and the connection goes on.
#[test]
fn codec_kinds_are_listed_and_unknown_ones_refused_with_what_there_is() {
    let mut harness = Harness::new(cube::Shape3::new(40, 30, 20));
    let frames = harness.reply(json!({"type": "FileSelect", "file": "cube.fits"}));
    let codecs = &frames[0].0["codecs"];
    assert_eq!(codecs[0]["kind"], "zfp");
    assert_eq!(codecs[1]["kind"], "sz3");
    assert_eq!(codecs[1]["modes"], json!(["accuracy", "accuracy_sigma"]));
    let unknown = harness.reply(json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "codec": {"kind": "lz4", "mode": "accuracy", "value": 1.0}}));
    let message = unknown[0].0["message"].as_str().unwrap();
    assert_eq!(unknown[0].0["code"], "bad_field");
    assert!(message.contains("\"lz4\"") && message.contains("zfp, sz3"), "{message}");
    let no_mode = harness.reply(json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "codec": {"kind": "sz3", "mode": "precision", "value": 12}}));
    let message = no_mode[0].0["message"].as_str().unwrap();
    assert!(
        message.contains("sz3 has no precision mode") && message.contains("accuracy"),
        "{message}"
    );
    let fine = harness.reply(json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "binary": true, "codec": {"kind": "sz3", "mode": "accuracy", "value": 0.5}}));
    assert_eq!(fine.last().unwrap().0["type"], "VolumeDone");
}

/// Cubes with more channels than a 3-D texture holds (2048 on llvmpipe, as in WebGL2): MUSE
/// writes 3681, radio cubes often more than 10 000. Each still shows the whole crop (the
/// renderer without a hardware GPU has no texture limit; with one, such a level falls back to
/// it: asked for wgpu on llvmpipe, the service draws these with the CPU ray caster).
#[test]
fn cubes_with_more_channels_than_a_texture_holds_render() {
    #[cfg(feature = "gpu")]
    let gpu = render::GpuRenderer::shared().is_ok();
    #[cfg(not(feature = "gpu"))]
    let gpu = false;
    let renderers = if gpu {
        vec![render::RendererChoice::Auto, render::RendererChoice::Gpu]
    } else {
        vec![render::RendererChoice::Auto]
    };
    for (shape, renderer) in [cube::Shape3::new(1, 1, 20_000), cube::Shape3::new(9, 7, 3_000)]
        .into_iter()
        .flat_map(|shape| renderers.iter().map(move |&r| (shape, r)))
    {
        let mut harness = Harness::with_renderer(shape, renderer);
        let frames =
            harness.reply(json!({"type": "FileSelect", "file": "cube.fits", "request_id": 1}));
        assert_eq!(frames[0].0["type"], "BigFileDimensions", "{shape}: {}", frames[0].0);
        let centre = [
            (shape.x as f64 - 1.0) / 2.0,
            (shape.y as f64 - 1.0) / 2.0,
            (shape.z as f64 - 1.0) / 2.0,
        ];
        let frames = harness.reply(json!({
            "type": "Image", "request_id": 2, "width": 64, "height": 96, "format": "png",
            "camera": {"position": [centre[0] + 3.0 * shape.z as f64, centre[1], centre[2]],
                       "focal_point": centre, "view_up": [0, 0, 1], "view_angle": 30},
            "transfer_function": {"colors": [[0, 1, 1, 1]], "opacity": [[-5, 0.5], [5, 0.9]]}
        }));
        let (header, _) = frames.last().unwrap();
        assert_eq!(header["type"], "Image", "{shape}: {header}");
        assert_eq!((header["width"].as_u64(), header["height"].as_u64()), (Some(64), Some(96)));
    }
}

/// An Image asking for depth carries, after its PNG, the renderer's depth image: a float32 per
/// pixel, the same in the binary and the text form, equal to what the renderer gives for that
/// view and level; a request without it carries none.
#[test]
fn an_image_may_carry_its_depth_image() {
    let shape = cube::Shape3::new(40, 30, 20);
    // The CPU ray caster, whatever the machine has, so that its depths can be compared bit for bit.
    let mut harness = Harness::with_renderer(shape, render::RendererChoice::Cpu);
    harness.reply(json!({"type": "FileSelect", "file": "cube.fits"}));
    let request = json!({
        "type": "Image", "request_id": 7, "width": 48, "height": 40, "format": "png",
        "depth": true, "binary": true,
        "camera": {"position": [19.5, 14.5, 70], "focal_point": [19.5, 14.5, 9.5],
                   "view_up": [0, 1, 0], "view_angle": 30},
        "transfer_function": {"colors": [[0, 1, 1, 1]], "opacity": [[1, 0], [4, 1]]}
    });
    let frames = harness.reply(request.clone());
    let (header, payload) = frames.last().unwrap();
    assert_eq!(header["type"], "Image", "{header}");
    assert_eq!(header["depth"]["encoding"], "float32_le", "{header}");
    let image_bytes = header["depth"]["image_bytes"].as_u64().unwrap() as usize;
    let png = render::encode::decode(&payload[..image_bytes]).expect("the frame is a PNG");
    assert_eq!((png.width, png.height), (48, 40));
    let depth: Vec<f32> = payload[image_bytes..]
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    assert_eq!(depth.len(), 48 * 40, "one depth per pixel after the image");
    let shown = depth.iter().filter(|d| d.is_finite()).count();
    assert!(shown > 100 && shown < depth.len(), "the sources show, the corners do not: {shown}");

    // What the renderer gives for that view at the level the reply names.
    let cube = cube::Cube::open(&harness.path).unwrap();
    let level = cube::Level::new(
        header["level"]["xy"].as_u64().unwrap() as u32,
        header["level"]["z"].as_u64().unwrap() as u32,
    )
    .unwrap();
    let region = level.region_from_full(&cube::Region::from_crop([0, 40, 0, 30, 0, 20]));
    let values = cube.read_region(level, &region).unwrap();
    let mut render_request = request.clone();
    render_request.as_object_mut().unwrap().remove("binary");
    let scene = render::ImageRequest::from_json(&render_request.to_string())
        .unwrap()
        .to_scene([40, 30, 20])
        .unwrap();
    let volume = render::LevelVolume {
        values: values.view(),
        factors: level.factors().map(|f| f as u32),
        origin: region.start,
    };
    let expected = render::CpuRenderer::new(1 << 26, 1)
        .render(&scene, &volume, None, &render::Cancel::new())
        .unwrap()
        .0;
    let bits = |d: &[f32]| d.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&depth), bits(expected.depth.as_ref().unwrap()));

    // The text form carries the same depths in base64; without `depth`, none.
    let mut text = request.clone();
    text["binary"] = json!(false);
    let frames = harness.reply(text);
    let reply = &frames.last().unwrap().0;
    use base64::Engine;
    let decoded = base64::engine::general_purpose::STANDARD
        .decode(reply["depth_data"].as_str().expect("depth_data"))
        .unwrap();
    assert_eq!(decoded, payload[image_bytes..]);
    let mut plain = request;
    plain.as_object_mut().unwrap().remove("depth");
    let frames = harness.reply(plain);
    let (header, payload) = frames.last().unwrap();
    assert!(header.get("depth").is_none(), "{header}");
    assert!(render::encode::decode(payload).is_ok(), "the payload is the PNG alone");
}

#[test]
fn coordinates_convert_both_ways_and_refuse_what_they_cannot() {
    let mut harness = Harness::new(cube::Shape3::new(40, 30, 20));
    // Before any FileSelect, `file` names the cube; it does not become the selection.
    let points = json!([[0, 0, 0], [19.5, 14.5, 9.5], [39, 29, 19], [1.0e7, 0, 0]]);
    let frames = harness.reply(
        json!({"type": "Coordinates", "request_id": 4, "file": "cube.fits", "pixels": points}),
    );
    let reply = &frames[0].0;
    assert_eq!(reply["type"], "Coordinates", "{reply}");
    assert_eq!(reply["request_id"], 4);
    let names: Vec<&str> =
        reply["axes"].as_array().unwrap().iter().map(|a| a["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["RA---SIN", "DEC--SIN", "FREQ"]);
    assert_eq!(reply["axes"][2]["unit"], "Hz");
    assert_eq!(reply["axes"][2]["voxel"], "z");
    // The handler's answer is the library's (compared with astropy in the cube crate's tests).
    let cube = cube::Cube::open(&harness.path).unwrap();
    let voxels: Vec<[f64; 3]> = serde_json::from_value(points.clone()).unwrap();
    let expected = cube.voxels_to_world(&voxels).unwrap().unwrap();
    let world = reply["world"].as_array().unwrap();
    for (ours, theirs) in world.iter().zip(&expected.points).take(3) {
        let ours: Vec<f64> = serde_json::from_value(ours.clone()).unwrap();
        assert_eq!(&ours, theirs.as_ref().unwrap());
    }
    // Ten million pixels off a SIN image's centre is past its horizon: that point alone.
    assert!(world[3].is_null());
    assert_eq!(reply["failures"].as_array().unwrap().len(), 1);
    assert_eq!(reply["failures"][0]["index"], 3);
    assert!(reply["failures"][0]["reason"].as_str().unwrap().contains("wcslib"), "{reply}");
    assert_eq!(
        harness.error_code(json!({"type": "Coordinates", "pixels": [[0, 0, 0]]})),
        "no_file_selected"
    );

    // Back, on the selection.
    harness.reply(json!({"type": "FileSelect", "file": "cube.fits"}));
    let centre = world[1].clone();
    let frames = harness.reply(json!({"type": "Coordinates", "world": [centre]}));
    let reply = &frames[0].0;
    let back: Vec<f64> = serde_json::from_value(reply["pixels"][0].clone()).unwrap();
    for (value, expected) in back.iter().zip([19.5, 14.5, 9.5]) {
        assert!((value - expected).abs() < 1e-6, "{reply}");
    }
    assert!(reply["world"].is_null());

    // What it refuses, each an Error, and the session goes on.
    for (request, code) in [
        (json!({"type": "Coordinates"}), "bad_field"),
        (json!({"type": "Coordinates", "pixels": [[0, 0, 0]], "world": [[0, 0, 0]]}), "bad_field"),
        (json!({"type": "Coordinates", "pixels": [[0, 0]]}), "bad_field"),
        (json!({"type": "Coordinates", "world": [[1, 2, 3, 4, 5]]}), "bad_field"),
        (
            json!({"type": "Coordinates", "pixels": [[0, 0, 0]], "file": "cube.fits", "file_id": 1}),
            "bad_field",
        ),
        (
            json!({"type": "Coordinates", "pixels": [[0, 0, 0]], "file": "../cube.fits"}),
            "unknown_file",
        ),
        (json!({"type": "Coordinates", "pixels": [[0, 0, 0]], "file_id": 3}), "unknown_file"),
        (json!({"type": "Coordinates", "pixels": vec![[0, 0, 0]; 100_001]}), "limit_exceeded"),
    ] {
        assert_eq!(harness.error_code(request.clone()), code, "{request}");
    }
    let frames = harness.reply(json!({"type": "Coordinates", "pixels": [[1, 1, 1]]}));
    assert_eq!(frames[0].0["type"], "Coordinates");
}
