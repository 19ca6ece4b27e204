//! Helpers shared by the renderer tests: the synthetic scenes both ray casters are judged on.
#![allow(dead_code)]

use ndarray::Array3;
use render::{ImageRequest, Scene};

/// Level (2, 2) of `values`: the mean over 2 × 2 × 2 voxels, edge cells over what they have.
/// (The test volumes hold no NaN, so a plain mean is the NaN-ignoring one.)
pub fn halve(values: &Array3<f32>) -> Array3<f32> {
    let (nz, ny, nx) = values.dim();
    Array3::from_shape_fn((nz.div_ceil(2), ny.div_ceil(2), nx.div_ceil(2)), |(z, y, x)| {
        let (mut sum, mut count) = (0f32, 0);
        for dz in 0..2 {
            for dy in 0..2 {
                for dx in 0..2 {
                    if let Some(v) = values.get((2 * z + dz, 2 * y + dy, 2 * x + dx)) {
                        sum += v;
                        count += 1;
                    }
                }
            }
        }
        sum / count as f32
    })
}

/// Asserts that `frame` is within 40 dB of `expected`, the images left in target/test-output
/// when it is not.
pub fn assert_within_40_db(what: &str, frame: &render::Frame, expected: &render::Frame) {
    let quality = render::psnr(frame, expected);
    if quality < 40.0 {
        save_failure(what, frame, expected);
    }
    assert!(quality >= 40.0, "{what}: {quality:.1} dB (images in target/test-output)");
}

/// Writes the frame, the reference and their amplified difference where a failing comparison
/// can be looked at.
pub fn save_failure(what: &str, got: &render::Frame, expected: &render::Frame) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/test-output");
    std::fs::create_dir_all(&dir).unwrap();
    let name: String =
        what.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '-' }).collect();
    for (suffix, frame) in [
        ("got", got.clone()),
        ("reference", expected.clone()),
        ("difference", render::encode::difference(got, expected)),
    ] {
        let png = render::encode::encode(&frame, render::ImageFormat::Png, 100).unwrap();
        std::fs::write(dir.join(format!("{name}-{suffix}.png")), png).unwrap();
    }
}

pub fn noise(x: usize, y: usize, z: usize, seed: u64) -> f32 {
    let mut h = (x as u64) | ((y as u64) << 20) | ((z as u64) << 40) | (seed << 60);
    h = (h ^ (h >> 33)).wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    h = (h ^ (h >> 33)).wrapping_mul(0xC4CE_B9FE_1A85_EC53);
    ((h >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
}

/// The synthetic scenes of the issue, each `[z][y][x]`.
pub fn volumes() -> Vec<(&'static str, Array3<f32>)> {
    let (nz, ny, nx) = (37, 45, 51);
    let blob = Array3::from_shape_fn((nz, ny, nx), |(z, y, x)| {
        let r2 = (x as f32 - 25.0).powi(2) + (y as f32 - 22.0).powi(2) + (z as f32 - 18.0).powi(2);
        10.0 * (-r2 / 60.0).exp()
    });
    let disk = Array3::from_shape_fn((nz, ny, nx), |(z, y, x)| {
        let r2 = (x as f32 - 25.0).powi(2) + (z as f32 - 18.0).powi(2);
        let thickness = (y as f32 - 22.0).abs();
        if r2 < 200.0 && thickness < 1.5 {
            8.0
        } else {
            0.0
        }
    });
    let source_in_noise = Array3::from_shape_fn((nz, ny, nx), |(z, y, x)| {
        let r2 = (x as f32 - 30.0).powi(2) + (y as f32 - 15.0).powi(2) + (z as f32 - 20.0).powi(2);
        noise(x, y, z, 1) + 9.0 * (-r2 / 12.0).exp()
    });
    let mut blanked = source_in_noise.clone();
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                if (x as f32 - 25.0).powi(2) + (y as f32 - 22.0).powi(2) > 400.0 {
                    blanked[(z, y, x)] = f32::NAN;
                }
            }
        }
    }
    vec![
        ("gaussian blob", blob),
        ("thin disk", disk),
        ("noise and a source", source_in_noise),
        ("NaN spaxels", blanked),
    ]
}

pub fn scene(camera: serde_json::Value, extra: serde_json::Value) -> Scene {
    let mut request = serde_json::json!({
        "width": 96, "height": 80,
        "camera": camera,
        "transfer_function": {
            "colors": [[0, 0, 0, 0.5], [4, 0.2, 0.6, 1], [10, 1, 1, 0.8]],
            "opacity": [[1.5, 0], [10, 0.5]]
        },
        "background": [0.05, 0.05, 0.1]
    });
    for (key, value) in extra.as_object().unwrap() {
        request[key] = value.clone();
    }
    let request: ImageRequest = serde_json::from_value(request).unwrap();
    request.to_scene([51, 45, 37]).unwrap()
}

pub fn cameras() -> Vec<(&'static str, serde_json::Value)> {
    vec![
        (
            "perspective",
            serde_json::json!({"position": [70, 60, 95], "focal_point": [25, 22, 18], "view_up": [0, 1, 0], "view_angle": 30}),
        ),
        (
            "edge-on",
            serde_json::json!({"position": [25, 22, 110], "focal_point": [25, 22, 18], "view_up": [0, 0.2, 1], "view_angle": 25}),
        ),
        (
            "parallel",
            serde_json::json!({"position": [-40, 22, 18], "focal_point": [25, 22, 18], "view_up": [0, 1, 0], "parallel": true, "parallel_scale": 30}),
        ),
    ]
}

/// Every synthetic volume, camera, mode and crop drawn by `draw` (labelled `renderer` in
/// failures) must match the CPU reference at a fine step within 40 dB and show the source.
pub fn frames_match_the_reference_within_40_db(
    renderer: &str,
    draw: impl Fn(&Scene, &render::LevelVolume) -> render::Frame,
) {
    for (name, values) in volumes() {
        let volume =
            render::LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
        for (camera_name, camera) in cameras() {
            for mode in ["composite", "mip"] {
                for crop in [None, Some([10u64, 40, 5, 45, 0, 30])] {
                    let extra = match crop {
                        None => serde_json::json!({"mode": mode}),
                        Some(crop) => serde_json::json!({"mode": mode, "crop": crop}),
                    };
                    let scene = scene(camera.clone(), extra);
                    let expected = render::reference::render(&scene, &volume, 0.05);
                    let frame = draw(&scene, &volume);
                    let what = format!("{renderer} {name}, {camera_name}, {mode}, crop {crop:?}");
                    assert_within_40_db(&what, &frame, &expected);
                    // Two blank frames would match perfectly: each must show the source on
                    // at least 1 % of its pixels (pixels unlike the corner, the background).
                    let shown = |f: &render::Frame| {
                        f.rgba.chunks(4).filter(|p| p[..3] != f.rgba[..3]).count() * 100
                            >= f.rgba.len() / 4
                    };
                    assert!(shown(&expected), "{what}: the reference frame is blank");
                    assert!(shown(&frame), "{what}: the frame is blank");
                }
            }
        }
    }
}

/// The depth images `draw` gives (labelled `renderer` in failures) against the CPU reference's
/// at a fine step, on every synthetic volume and camera, composite and MIP (MIP on the volumes
/// without plateaus, where "the nearest sample of the maximum" is defined up to rounding only):
/// on at least 98 % of the pixels both say whether something is shown, and where both do, they
/// agree within two of the renderer's steps (its samples and the reference's fall up to a step
/// apart, each jittered within its own step).
pub fn depths_match_the_reference(
    renderer: &str,
    draw: impl Fn(&Scene, &render::LevelVolume) -> render::Frame,
) {
    for (name, values) in volumes() {
        let volume =
            render::LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
        for (camera_name, camera) in cameras() {
            for mode in ["composite", "mip"] {
                if mode == "mip" && name == "thin disk" {
                    continue;
                }
                // Opaque enough to be reached inside the sources (a MIP maximum is half opaque
                // from 3.25 on), transparent in the noise.
                let extra = serde_json::json!({"mode": mode, "depth": true, "transfer_function": {
                    "colors": [[0, 0, 0, 0.5], [10, 1, 1, 0.8]], "opacity": [[1.5, 0], [5, 1]]}});
                let scene = scene(camera.clone(), extra);
                let what = format!("{renderer} depth, {name}, {camera_name}, {mode}");
                let expected = render::reference::render(&scene, &volume, 0.05);
                let frame = draw(&scene, &volume);
                let (got, want) = (frame.depth.expect(&what), expected.depth.expect(&what));
                assert_eq!(got.len(), want.len(), "{what}: one depth per pixel");
                let shown = want.iter().filter(|d| d.is_finite()).count();
                assert!(shown >= 50, "{what}: the reference shows too little ({shown} pixels)");
                let disagree =
                    got.iter().zip(&want).filter(|(g, w)| g.is_finite() != w.is_finite()).count();
                let tolerance = 2.0 * 0.5;
                let far = got
                    .iter()
                    .zip(&want)
                    .filter(|(g, w)| g.is_finite() && w.is_finite() && (*g - *w).abs() > tolerance)
                    .count();
                assert!(
                    (disagree + far) * 50 <= want.len(),
                    "{what}: {disagree} pixels disagree on whether something is shown, {far} \
                     are more than {tolerance} apart, of {}",
                    want.len()
                );
                assert!(
                    got.iter().all(|d| !d.is_nan() && *d > 0.0),
                    "{what}: a NaN or non-positive depth"
                );
            }
        }
    }
}
