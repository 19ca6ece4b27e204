//! The CPU reference renderer and the request it renders: geometry, transfer function,
//! opacity correction, NaN, crop, level choice, and refusals of degenerate requests.

use crate::common;

use ndarray::Array3;
use render::geometry::world_step;
use render::reference::render;
use render::{choose_level, psnr, ImageRequest, LevelVolume, RenderMode, Scene};

const CUBE: [u64; 3] = [33, 29, 21];

fn blob() -> Array3<f32> {
    Array3::from_shape_fn((21, 29, 33), |(z, y, x)| {
        let r2 = (x as f32 - 16.0).powi(2) + (y as f32 - 14.0).powi(2) + (z as f32 - 10.0).powi(2);
        10.0 * (-r2 / 18.0).exp()
    })
}

fn request(extra: serde_json::Value) -> ImageRequest {
    let mut base = serde_json::json!({
        "type": "Image", "width": 48, "height": 40, "mode": "composite",
        "camera": {"position": [16, 14, 80], "focal_point": [16, 14, 10], "view_up": [0, 1, 0], "view_angle": 30},
        "transfer_function": {
            "colors": [[0, 0, 0, 1], [5, 1, 0.5, 0], [10, 1, 1, 1]],
            "opacity": [[0.5, 0], [10, 0.4]],
            "unit_distance": 1
        }
    });
    for (key, value) in extra.as_object().unwrap() {
        base[key] = value.clone();
    }
    serde_json::from_value(base).expect("a valid request")
}

fn scene(extra: serde_json::Value) -> Scene {
    request(extra).to_scene(CUBE).expect("a renderable scene")
}

fn full(values: &Array3<f32>) -> LevelVolume<'_> {
    LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] }
}

fn pixel(frame: &render::Frame, column: u32, row: u32) -> [u8; 3] {
    let i = ((row * frame.width + column) * 4) as usize;
    [frame.rgba[i], frame.rgba[i + 1], frame.rgba[i + 2]]
}

#[test]
fn the_blob_is_centred_and_the_background_shows_around_it() {
    let values = blob();
    let scene = scene(serde_json::json!({"background": [0, 0, 0.2]}));
    let frame = render(&scene, &full(&values), 0.1);
    let centre = pixel(&frame, 24, 20);
    let corner = pixel(&frame, 0, 0);
    assert_eq!(corner, [0, 0, 51], "corners miss the volume: background");
    assert!(centre[0] > 150, "the blob's centre is bright and red-ish: {centre:?}");
    // Symmetric about the view axis (the blob is centred on it).
    assert_eq!(pixel(&frame, 24 - 6, 20), pixel(&frame, 24 + 5, 20), "left/right symmetry");
}

#[test]
fn a_camera_looking_away_shows_only_the_background() {
    let values = blob();
    let scene = scene(serde_json::json!({
        "camera": {"position": [16, 14, 80], "focal_point": [16, 14, 200], "view_up": [0, 1, 0]},
        "background": [0.25, 0.5, 0.75]
    }));
    let frame = render(&scene, &full(&values), 0.2);
    assert!(frame.rgba.chunks(4).all(|p| p == [64, 128, 191, 255]));
}

#[test]
fn opacity_correction_keeps_the_image_when_the_step_changes() {
    let values = blob();
    let scene = scene(serde_json::json!({}));
    let fine = render(&scene, &full(&values), 0.02);
    for step in [0.5, 0.25, 0.125] {
        let frame = render(&scene, &full(&values), step);
        let quality = psnr(&frame, &fine);
        assert!(quality >= 40.0, "step {step}: {quality:.1} dB against step 0.02");
    }
}

#[test]
fn nan_voxels_are_transparent_in_composite_and_ignored_in_mip() {
    let mut values = blob();
    // Blank a slab in front of the blob (towards the camera at +z): it must not hide it.
    values.slice_mut(ndarray::s![14..21, .., ..]).fill(f32::NAN);
    let mut clean = blob();
    clean.slice_mut(ndarray::s![14..21, .., ..]).fill(0.0);
    for mode in ["composite", "mip"] {
        let scene = scene(serde_json::json!({"mode": mode}));
        let blanked = render(&scene, &full(&values), 0.05);
        let zeroed = render(&scene, &full(&clean), 0.05);
        // Zero is below the opacity ramp, so NaN-as-transparent looks like zero here.
        assert!(psnr(&blanked, &zeroed) >= 40.0, "{mode}: {:.1} dB", psnr(&blanked, &zeroed));
    }
    let all_nan = Array3::from_elem((21, 29, 33), f32::NAN);
    let scene = scene(serde_json::json!({"mode": "mip", "background": [0.1, 0.2, 0.3]}));
    let frame = render(&scene, &full(&all_nan), 0.2);
    assert!(
        frame.rgba.chunks(4).all(|p| p == [26, 51, 77, 255]),
        "an all-NaN volume shows the background"
    );
}

#[test]
fn mip_maps_the_maximum_through_the_transfer_function() {
    let values = blob();
    // Odd sizes put the centre pixel's ray exactly through the blob's peak.
    let scene = scene(serde_json::json!({"mode": "mip", "width": 49, "height": 41}));
    assert_eq!(scene.mode, RenderMode::Mip);
    let frame = render(&scene, &full(&values), 0.05);
    // Through the centre the maximum is the peak, 10: colour white at opacity 0.4 over black.
    let centre = pixel(&frame, 24, 20);
    let expected = (0.4f64 * 255.0).round() as u8;
    for channel in centre {
        assert!((channel as i32 - expected as i32).abs() <= 2, "{centre:?}");
    }
}

#[test]
fn a_crop_removes_what_it_leaves_out() {
    let values = blob();
    let scene = scene(serde_json::json!({"crop": [0, 8, 0, 29, 0, 21], "background": [0, 0, 0]}));
    let frame = render(&scene, &full(&values), 0.1);
    let centre = pixel(&frame, 24, 20);
    assert_eq!(centre, [0, 0, 0], "the blob is outside the crop");
}

#[test]
fn parallel_projection_is_independent_of_distance() {
    let values = blob();
    let near = scene(
        serde_json::json!({"camera": {"position": [16, 14, 40], "focal_point": [16, 14, 10], "view_up": [0, 1, 0], "parallel": true, "parallel_scale": 15}}),
    );
    let far = scene(
        serde_json::json!({"camera": {"position": [16, 14, 400], "focal_point": [16, 14, 10], "view_up": [0, 1, 0], "parallel": true, "parallel_scale": 15}}),
    );
    let (a, b) = (render(&near, &full(&values), 0.1), render(&far, &full(&values), 0.1));
    assert!(psnr(&a, &b) >= 45.0, "{:.1} dB", psnr(&a, &b));
}

#[test]
fn a_coarser_level_renders_nearly_the_same_picture_when_the_camera_is_far() {
    let values = blob();
    let coarse_values = common::halve(&values);
    // At 180 world units from the nearest voxels a pixel covers 2.4 voxels.
    let far = scene(
        serde_json::json!({"camera": {"position": [16, 14, 200], "focal_point": [16, 14, 10], "view_up": [0, 1, 0]}}),
    );
    assert_eq!(
        choose_level(&far, &[1, 2, 4], &[1, 2]),
        (2, 2),
        "far away, a voxel of level (2, 2) is smaller than a pixel"
    );
    let near = scene(
        serde_json::json!({"camera": {"position": [16, 14, 40], "focal_point": [16, 14, 10], "view_up": [0, 1, 0]}}),
    );
    assert_eq!(choose_level(&near, &[1, 2, 4], &[1, 2]), (1, 1));
    let coarse =
        LevelVolume { values: coarse_values.view(), factors: [2, 2, 2], origin: [0, 0, 0] };
    let step = world_step(&far, &coarse);
    let a = render(&far, &coarse, step);
    let b = render(&far, &full(&values), world_step(&far, &full(&values)));
    assert!(psnr(&a, &b) >= 30.0, "{:.1} dB", psnr(&a, &b));
}

#[test]
fn degenerate_requests_are_refused_with_the_field_named() {
    let cases = [
        (serde_json::json!({"width": 0}), "1 pixel"),
        (serde_json::json!({"width": 9000}), "at most"),
        (serde_json::json!({"width": 5000, "height": 5000}), "at most"),
        (serde_json::json!({"quality": 0}), "quality"),
        (
            serde_json::json!({"camera": {"position": [1, 2, 3], "focal_point": [1, 2, 3], "view_up": [0, 1, 0]}}),
            "coincide",
        ),
        (
            serde_json::json!({"camera": {"position": [0, 0, 10], "focal_point": [0, 0, 0], "view_up": [0, 0, 1]}}),
            "view_up",
        ),
        (
            serde_json::json!({"camera": {"position": [0, 0, 10], "focal_point": [0, 0, 0], "view_up": [0, 0, 0]}}),
            "view_up",
        ),
        (
            serde_json::json!({"camera": {"position": [0, 0, 10], "focal_point": [0, 0, 0], "view_up": [0, 1, 0], "view_angle": 180}}),
            "view_angle",
        ),
        (
            serde_json::json!({"camera": {"position": [0, 0, 10], "focal_point": [0, 0, 0], "view_up": [0, 1, 0], "parallel": true, "parallel_scale": 0}}),
            "parallel_scale",
        ),
        (serde_json::json!({"spacing": [1, 0, 1]}), "spacing"),
        (serde_json::json!({"crop": [0, 40, 0, 29, 0, 21]}), "crop"),
        (serde_json::json!({"crop": [5, 5, 0, 29, 0, 21]}), "crop"),
        (serde_json::json!({"background": [2, 0, 0]}), "background"),
        (
            serde_json::json!({"transfer_function": {"colors": [], "opacity": [[0, 1]]}}),
            "at least one",
        ),
        (
            serde_json::json!({"transfer_function": {"colors": [[5, 1, 1, 1], [1, 0, 0, 0]], "opacity": [[0, 1]]}}),
            "sorted",
        ),
        (
            serde_json::json!({"transfer_function": {"colors": [[0, 1, 1, 1]], "opacity": [[5, 1], [1, 0]]}}),
            "sorted",
        ),
        (
            serde_json::json!({"transfer_function": {"colors": [[0, 2, 1, 1]], "opacity": [[0, 1]]}}),
            "colour point",
        ),
        (
            serde_json::json!({"transfer_function": {"colors": [[0, 1, 1, 1]], "opacity": [[0, 1]], "unit_distance": 0}}),
            "unit_distance",
        ),
        (serde_json::json!({"step": 0}), "step"),
        (serde_json::json!({"lod_factor": -1}), "lod_factor"),
        (serde_json::json!({"type": "Volume"}), "type"),
    ];
    for (change, expected) in cases {
        let error = request(change.clone())
            .to_scene(CUBE)
            .expect_err(&format!("{change} must be refused"))
            .to_string();
        assert!(error.contains(expected), "{change}: {error}");
    }
    // NaN cannot be written in JSON; a camera made of nulls or a wrong type is a parse error.
    let text = r#"{"width": 4, "height": 4, "camera": {"position": [0, 0, null], "focal_point": [0, 0, 0], "view_up": [0, 1, 0]}, "transfer_function": {"colors": [[0, 1, 1, 1]], "opacity": [[0, 1]]}}"#;
    assert!(ImageRequest::from_json(text)
        .unwrap_err()
        .to_string()
        .contains("not a valid Image request"));
    assert!(ImageRequest::from_json(r#"{"width": "wide"}"#).is_err());
    assert!(ImageRequest::from_json(
        &text.replace("\"width\": 4,", "\"width\": 4, \"unknown\": 1,")
    )
    .is_err());
}

/// A wall of emission (10 for z ≤ 12, nothing past z = 13) seen face on from z = 80: in
/// composite, opacity 0.4 per unit at 10 reaches one half within 1.36 units of the wall's
/// face, so every pixel's depth lies between the ramp's start (67) and 68 + 1.36; in MIP (the
/// function's last point at 9, 0.8 opaque) the wall's plateau is drawn alike from 9 on, and
/// the depth is the first sample there, 67.9 within a step; a maximum less than half opaque is
/// no depth at all. The
/// depth is along the view direction, so a parallel view gives every pixel the same one.
#[test]
fn the_depth_image_finds_a_wall_where_it_is() {
    let values = Array3::from_shape_fn((21, 29, 33), |(z, _, _)| if z <= 12 { 10.0 } else { 0.0 });
    for (projection, camera) in [
        (
            "parallel",
            serde_json::json!({"position": [16, 14, 80], "focal_point": [16, 14, 10],
            "view_up": [0, 1, 0], "parallel": true, "parallel_scale": 8}),
        ),
        (
            "perspective",
            serde_json::json!({"position": [16, 14, 80], "focal_point": [16, 14, 10],
            "view_up": [0, 1, 0], "view_angle": 10}),
        ),
    ] {
        for (mode, last, top) in [("composite", 10, 0.4), ("mip", 9, 0.8)] {
            let transfer =
                serde_json::json!({"colors": [[0, 1, 1, 1]], "opacity": [[0.5, 0], [last, top]]});
            let scene = scene(serde_json::json!({"camera": camera, "mode": mode, "depth": true,
                "transfer_function": transfer}));
            let step = 0.05;
            let frame = render(&scene, &full(&values), step);
            let depth = frame.depth.as_ref().expect("a depth image was asked for");
            assert_eq!(depth.len(), 48 * 40);
            let (low, high) = match mode {
                "composite" => (67.0, 68.0 + 0.6f64.ln().recip() * 0.5f64.ln() + step),
                _ => (67.9 - 1e-4, 67.9 + step + 1e-4),
            };
            for (pixel, &d) in depth.iter().enumerate() {
                assert!(
                    (low..=high).contains(&(d as f64)),
                    "{projection} {mode}: pixel {pixel}'s depth {d} is not in {low}–{high}"
                );
            }
            // Asking for depth changes no pixel.
            let plain = render(
                &request(serde_json::json!({"camera": camera, "mode": mode,
                "transfer_function": transfer}))
                .to_scene(CUBE)
                .unwrap(),
                &full(&values),
                step,
            );
            assert_eq!(plain.rgba, frame.rgba, "{projection} {mode}");
            assert!(plain.depth.is_none());
        }
    }
    // Opacity that never reaches one half: nothing is shown at any depth (composite: a wall
    // one voxel thin, 0.01 per unit; MIP: a maximum 0.4 opaque).
    let thin = Array3::from_shape_fn((21, 29, 33), |(z, _, _)| if z == 12 { 10.0 } else { 0.0 });
    for (mode, top) in [("composite", 0.01), ("mip", 0.4)] {
        let faint = scene(serde_json::json!({"depth": true, "mode": mode,
            "transfer_function": {"colors": [[0, 1, 1, 1]], "opacity": [[0.5, 0], [10, top]]}}));
        let frame = render(&faint, &full(&thin), 0.05);
        assert!(frame.rgba.chunks(4).any(|p| p[0] > 0), "{mode}: the wall shows");
        assert!(frame.depth.unwrap().iter().all(|d| d.is_infinite() && *d > 0.0), "{mode}");
    }
}
