//! The wgpu ray caster against the CPU reference on synthetic scenes (on Mesa's lavapipe in CI).
//! `scripts/test` installs lavapipe and sets `CVOL_REQUIRE_GPU=1`, so there a missing adapter is
//! a failure; elsewhere these tests say they were not run.

use std::sync::Arc;

use crate::common;

use common::{cameras, scene, volumes};

use render::reference::render as reference;
use render::{psnr, GpuRenderer, ImageRequest, LevelVolume, Scene};

fn gpu() -> Option<Arc<GpuRenderer>> {
    match GpuRenderer::shared() {
        Ok(renderer) => Some(renderer),
        Err(error) => {
            assert!(
                std::env::var_os("CVOL_REQUIRE_GPU").is_none(),
                "CVOL_REQUIRE_GPU is set but: {error}"
            );
            eprintln!("no GPU adapter ({error}): GPU tests not run");
            None
        }
    }
}

#[test]
fn gpu_frames_match_the_reference_within_40_db() {
    let Some(gpu) = gpu() else { return };
    eprintln!("adapter: {}", gpu.adapter);
    common::frames_match_the_reference_within_40_db("gpu", |scene, volume| {
        gpu.render(scene, volume, None).unwrap().0
    });
}

#[test]
fn a_cached_volume_is_not_uploaded_again() {
    let Some(gpu) = gpu() else { return };
    let (_, values) = volumes().remove(0);
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
    let scene = scene(cameras()[0].1.clone(), serde_json::json!({}));
    let key = render::VolumeKey { data: 9_999, xy: 1, z: 1, start: [0; 3], extent: [51, 45, 37] };
    let (first, timings) = gpu.render(&scene, &volume, Some(key)).unwrap();
    // Look at one frame the way a user would: through a real PNG decoder.
    let png = render::encode::encode(&first, render::ImageFormat::Png, 100).unwrap();
    std::fs::create_dir_all(concat!(env!("CARGO_MANIFEST_DIR"), "/../../target/test-output"))
        .unwrap();
    std::fs::write(concat!(env!("CARGO_MANIFEST_DIR"), "/../../target/test-output/blob.png"), &png)
        .unwrap();
    assert_eq!(render::encode::decode(&png).unwrap(), first);
    let jpeg = render::encode::encode(&first, render::ImageFormat::Jpeg, 95).unwrap();
    let decoded = render::encode::decode(&jpeg).unwrap();
    assert_eq!((decoded.width, decoded.height), (96, 80));
    assert!(psnr(&decoded, &first) > 35.0, "JPEG at quality 95: {:.1} dB", psnr(&decoded, &first));
    assert!(timings.upload > std::time::Duration::ZERO);
    let (second, timings) = gpu.render(&scene, &volume, Some(key)).unwrap();
    assert_eq!(timings.upload, std::time::Duration::ZERO, "the second frame uploads nothing");
    assert_eq!(first, second, "the same scene gives the same frame");
    assert!(gpu.cached_bytes() >= (51 * 45 * 37 * 4) as u64);
}

#[test]
fn a_coarse_level_is_placed_where_its_voxels_are() {
    let Some(gpu) = gpu() else { return };
    let (_, values) = volumes().remove(0);
    // Level (2, 2) of the blob, by the NaN-ignoring mean.
    let coarse = common::halve(&values);
    let level = LevelVolume { values: coarse.view(), factors: [2, 2, 2], origin: [0, 0, 0] };
    let scene = scene(cameras()[0].1.clone(), serde_json::json!({}));
    let (frame, _) = gpu.render(&scene, &level, None).unwrap();
    let expected = reference(&scene, &level, 0.05);
    assert!(psnr(&frame, &expected) >= 40.0, "{:.1} dB", psnr(&frame, &expected));
    let full = reference(
        &scene,
        &LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] },
        0.05,
    );
    assert!(
        psnr(&frame, &full) >= 30.0,
        "coarse against full resolution: {:.1} dB",
        psnr(&frame, &full)
    );
}

/// Empty-space skipping changes nothing: samples stay on the same grid and every sample it
/// skips is transparent in composite, or cannot raise the maximum in MIP (the block ranges
/// include the interpolation apron).
#[test]
fn skipping_empty_space_gives_the_same_frame() {
    let Some(gpu) = gpu() else { return };
    let (_, values) = volumes().remove(2);
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
    for (mode, threshold) in [
        ("composite", 0.5),
        ("composite", 3.0),
        ("composite", 6.0),
        ("mip", -1.0),
        ("mip", 3.0),
        ("mip", 6.0),
    ] {
        let mut scene = scene(cameras()[0].1.clone(), serde_json::json!({"mode": mode}));
        let request: ImageRequest = serde_json::from_value(serde_json::json!({
            "width": 96, "height": 80,
            "camera": cameras()[0].1.clone(),
            "transfer_function": {"colors": [[0, 0, 0, 1], [10, 1, 1, 1]], "opacity": [[threshold, 0], [10, 0.6]]}
        }))
        .unwrap();
        scene.transfer = request.to_scene([51, 45, 37]).unwrap().transfer;
        let (skipped, _) = gpu.render_with(&scene, &volume, None, true).unwrap();
        let (marched, _) = gpu.render_with(&scene, &volume, None, false).unwrap();
        let differing = skipped.rgba.iter().zip(&marched.rgba).filter(|(a, b)| a != b).count();
        assert_eq!(differing, 0, "{mode}, threshold {threshold}: {differing} bytes differ");
        assert!(
            skipped.rgba.chunks(4).any(|p| p[0] > 30),
            "{mode}, threshold {threshold}: the source shows"
        );
    }
}

/// The renderer keeps the last frame's pixel buffers and skip words for the next frame: a frame
/// with another transfer function, mode or size must be exactly what a renderer starting afresh
/// draws (frames without a key reuse nothing of the skip words).
#[test]
fn reused_frame_buffers_never_show_the_last_frame() {
    let Some(gpu) = gpu() else { return };
    let (_, values) = volumes().remove(2);
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
    let key = render::VolumeKey { data: 9_998, xy: 1, z: 1, start: [0; 3], extent: [51, 45, 37] };
    let camera = cameras()[0].1.clone();
    // Each threshold below the one before: skip words kept from a higher threshold would skip
    // what the lower one shows.
    let threshold = |mode: &str, low: f64| serde_json::json!({"mode": mode, "transfer_function": {"colors": [[0, 1, 1, 1]], "opacity": [[low, 0], [low + 5.0, 0.9]]}});
    let frames = [
        threshold("composite", 20.0),
        threshold("composite", 6.0),
        threshold("composite", 1.5),
        threshold("mip", 6.0),
        threshold("mip", 1.5),
        threshold("composite", 6.0),
        serde_json::json!({"mode": "composite", "width": 64, "height": 48}),
        serde_json::json!({"mode": "composite"}),
    ];
    // All keyed frames in a row first: a frame without a key clears the kept skip words.
    let scenes: Vec<Scene> =
        frames.iter().map(|extra| scene(camera.clone(), extra.clone())).collect();
    let reused: Vec<render::Frame> =
        scenes.iter().map(|scene| gpu.render(scene, &volume, Some(key)).unwrap().0).collect();
    for ((scene, reused), extra) in scenes.iter().zip(reused).zip(&frames) {
        let (fresh, _) = gpu.render(scene, &volume, None).unwrap();
        assert_eq!((reused.width, reused.height), (scene.width, scene.height));
        assert!(reused == fresh, "{extra}: the frame differs from one drawn afresh");
    }
}

#[test]
fn gpu_depth_images_match_the_reference() {
    let Some(gpu) = gpu() else { return };
    common::depths_match_the_reference("gpu", |scene, volume| {
        let frame = gpu.render(scene, volume, None).unwrap().0;
        let plain = Scene { depth: false, ..scene.clone() };
        let without = gpu.render(&plain, volume, None).unwrap().0;
        assert_eq!(frame.rgba, without.rgba, "the depth image changed the frame");
        frame
    });
}

/// A renderer of its own (the shared one serves the other tests of this process).
fn own_gpu() -> Option<Arc<GpuRenderer>> {
    gpu()?;
    Some(Arc::new(GpuRenderer::new(1 << 30).expect("a second device on the same adapter")))
}

/// The frame the CPU ray caster draws of `scene`: what a renderer that lost its GPU must give.
fn cpu_frame(scene: &Scene, volume: &LevelVolume) -> render::Frame {
    let cpu = render::Renderer::shared(render::RendererChoice::Cpu, 1 << 30).unwrap();
    cpu.render(scene, volume, None, &render::Cancel::default()).unwrap().0
}

#[test]
fn a_device_lost_between_frames_is_survived_on_the_cpu() {
    let Some(gpu) = own_gpu() else { return };
    let (_, values) = volumes().remove(0);
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
    let scene = scene(cameras()[0].1.clone(), serde_json::json!({}));
    let key = render::VolumeKey { data: 4_242, xy: 1, z: 1, start: [0; 3], extent: [51, 45, 37] };
    let renderer = render::Renderer::Gpu(Arc::clone(&gpu));
    let cancel = render::Cancel::default();
    assert!(renderer.is_gpu());
    renderer.render(&scene, &volume, Some(key), &cancel).unwrap();

    gpu.lose_device();
    // The GPU renderer itself refuses, naming the loss, without touching the device again.
    let refused = gpu.render(&scene, &volume, Some(key)).unwrap_err();
    assert!(matches!(refused, render::RenderError::DeviceLost(_)), "{refused}");
    // Through the process's renderer: drawn by the CPU ray caster, frame after frame.
    assert!(!renderer.is_gpu(), "{}", renderer.name());
    assert!(renderer.name().contains("lost"), "{}", renderer.name());
    let expected = cpu_frame(&scene, &volume);
    for _ in 0..2 {
        let (frame, _) = renderer.render(&scene, &volume, Some(key), &cancel).unwrap();
        assert_eq!(frame, expected);
    }
    // The GPU's texture is gone with its device: the cached path asks for the voxels (or
    // finds the CPU's copy of them), and never draws zeros.
    match renderer.render_cached(&scene, key, &cancel).unwrap() {
        None => {}
        Some((frame, _)) => assert_eq!(frame, expected),
    }
    assert!(renderer.can_hold([51, 45, 37]));
    // What the lost device held is let go: it can never be drawn again.
    assert_eq!(gpu.cached_bytes(), 0, "the lost GPU still holds its textures");
}

#[test]
fn a_device_lost_during_a_frame_is_that_frame_drawn_on_the_cpu() {
    let (_, values) = volumes().remove(1);
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
    let scene = scene(cameras()[1].1.clone(), serde_json::json!({"mode": "mip"}));
    // The GPU renderer alone: the frame is refused, naming the loss.
    let Some(gpu) = own_gpu() else { return };
    gpu.lose_device_mid_frame();
    let refused = gpu.render(&scene, &volume, None).unwrap_err();
    assert!(matches!(refused, render::RenderError::DeviceLost(_)), "{refused}");
    // Through the process's renderer: the interrupted frame itself arrives, from the CPU.
    let Some(gpu) = own_gpu() else { return };
    let renderer = render::Renderer::Gpu(Arc::clone(&gpu));
    gpu.lose_device_mid_frame();
    let (frame, _) = renderer.render(&scene, &volume, None, &render::Cancel::default()).unwrap();
    assert_eq!(frame, cpu_frame(&scene, &volume), "the interrupted frame, drawn on the CPU");
    assert!(!renderer.is_gpu());
}

/// A plane (a crop one channel thick) through the process's renderer on the GPU is drawn by the
/// plane rule, the CPU ray caster's frame byte for byte: wgpu would march no sample through a
/// box without depth.
#[test]
fn a_plane_on_the_gpu_renderer_is_the_cpu_rule() {
    if gpu().is_none() {
        return;
    }
    let renderer = render::Renderer::shared(render::RendererChoice::Gpu, 1 << 28).unwrap();
    let (_, values) = volumes().remove(2);
    let slab = values.slice(ndarray::s![20..21, .., ..]);
    let volume = LevelVolume { values: slab, factors: [1, 1, 1], origin: [0, 0, 20] };
    let scene = scene(
        serde_json::json!({"position": [80, -30, 70], "focal_point": [25, 22, 20], "view_up": [0, 0, 1], "view_angle": 35}),
        serde_json::json!({"crop": [0, 51, 0, 45, 20, 21], "depth": true}),
    );
    let cancel = render::Cancel::new();
    let (drawn, _) = renderer.render(&scene, &volume, None, &cancel).unwrap();
    let (cpu, _) = render::CpuRenderer::shared().render(&scene, &volume, None, &cancel).unwrap();
    assert_eq!(drawn.rgba, cpu.rgba);
    assert_eq!(drawn.depth, cpu.depth);
    assert!(drawn.rgba.chunks(4).any(|p| p[..3] != [13, 13, 26]), "the plane is not drawn");
}

/// Isosurfaces on the wgpu ray caster: the depths are the trilinear field's exact crossing as
/// the CPU ray caster's are (`iso.rs`), and nested translucent surfaces look as the CPU draws
/// them.
#[test]
fn gpu_isosurfaces_are_the_exact_crossing_and_the_cpus_picture() {
    let Some(gpu) = gpu() else { return };
    crate::iso::depths_are_the_exact_crossing("gpu", |scene, volume| {
        gpu.render(scene, volume, None).unwrap().0
    });
    let values = crate::iso::sphere_field();
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
    let cpu = render::CpuRenderer::shared();
    for (name, camera) in crate::iso::cameras() {
        let scene = crate::iso::scene(
            &camera,
            serde_json::json!([
                [5.0, 1.0, 0.3, 0.2, 0.9],
                [9.0, 0.2, 0.6, 1.0, 0.35],
                [14.0, 0.9, 0.9, 0.9, 0.2]
            ]),
        );
        let (expected, _) = cpu.render(&scene, &volume, None, &render::Cancel::new()).unwrap();
        let (frame, _) = gpu.render(&scene, &volume, None).unwrap();
        common::assert_within_40_db(&format!("gpu iso nested {name}"), &frame, &expected);
    }
}

/// A mask's sources on the wgpu ray caster, every way they are shown, against the reference.
#[test]
fn gpu_masked_frames_match_the_reference_within_40_db() {
    let Some(gpu) = gpu() else { return };
    let (values, labels) = crate::masks::cube();
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
    let labels = Arc::new(render::LabelVolume::new(labels.view()));
    for (camera_name, camera) in cameras() {
        for (style, extra) in crate::masks::styles() {
            let scene = crate::masks::masked_scene(camera.clone(), extra, &labels);
            let expected = reference(&scene, &volume, 0.05);
            let (frame, _) = gpu.render(&scene, &volume, None).unwrap();
            let what = format!("gpu mask {style}, {camera_name}");
            common::assert_within_40_db(&what, &frame, &expected);
        }
    }
}
