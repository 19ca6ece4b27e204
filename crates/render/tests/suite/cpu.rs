//! The native CPU ray caster against the CPU reference on the scenes the wgpu one is judged on,
//! plus what only it does: exact skipping by cells, the AVX2 and scalar group tests giving the
//! same frame, volumes past any texture limit, cancellation and frames sharing its threads.

use crate::common;

use std::sync::Arc;
use std::time::{Duration, Instant};

use common::{cameras, volumes};
use ndarray::Array3;
use render::reference::render as reference;
use render::{
    even_pixels, psnr, Cancel, CpuRenderer, Frame, ImageRequest, LevelVolume, Pixels, RenderError,
    Scene,
};

fn cpu() -> Arc<CpuRenderer> {
    CpuRenderer::shared()
}

#[test]
fn cpu_frames_match_the_reference_within_40_db() {
    let cpu = cpu();
    common::frames_match_the_reference_within_40_db("cpu", |scene, volume| {
        cpu.render(scene, volume, None, &Cancel::new()).unwrap().0
    });
}

/// Noise around a bright source, thresholds from below the noise to above the source, both
/// modes: skipping by blocks and cells is exact, so the frame matches the reference as closely
/// at a threshold in the noise (where nearly every sample is tested) as far above it.
#[test]
fn thresholds_in_the_noise_match_the_reference() {
    let cpu = cpu();
    let (_, values) = volumes().remove(2);
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
    for (mode, threshold) in [
        ("composite", -0.5),
        ("composite", 0.3),
        ("composite", 0.8),
        ("composite", 6.0),
        ("mip", 0.3),
        ("mip", 6.0),
    ] {
        let scene = with_threshold(mode, threshold, 160, 128);
        let expected = reference(&scene, &volume, 0.05);
        let (frame, _) = cpu.render(&scene, &volume, None, &Cancel::new()).unwrap();
        let what = format!("cpu {mode} threshold {threshold}");
        common::assert_within_40_db(&what, &frame, &expected);
    }
}

/// MIP with a colour map that ends below the data's maximum (as the viewer's presets do, at a
/// percentile): rays stop once their maximum is past the map's end, and the frame is still the
/// reference's, the same with every group test.
#[test]
fn a_saturated_maximum_ends_the_ray_with_the_same_frame() {
    let cpu = CpuRenderer::new(1 << 28, 2);
    let (_, values) = volumes().remove(2);
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
    let request: ImageRequest = serde_json::from_value(serde_json::json!({
        "width": 160, "height": 128, "mode": "mip", "step": 1.0,
        "camera": cameras()[0].1.clone(),
        "transfer_function": {"colors": [[0, 0, 0, 1], [2, 1, 1, 1]], "opacity": [[0, 0], [2, 1]]}
    }))
    .unwrap();
    let scene = request.to_scene([51, 45, 37]).unwrap();
    // At the frame's own step: a finer one finds higher noise peaks, which this steep map
    // shows as a different picture.
    let expected = reference(&scene, &volume, 1.0);
    let mut frames = Vec::new();
    for simd in ["", "off"] {
        std::env::set_var("CVOL_CPU_SIMD", simd);
        frames.push(cpu.render(&scene, &volume, None, &Cancel::new()).unwrap().0);
    }
    std::env::remove_var("CVOL_CPU_SIMD");
    common::assert_within_40_db("cpu saturated mip", &frames[0], &expected);
    // The same samples as the reference's: no pixel more than a level or two from it (a ray
    // stopped before its maximum would be off by up to the map's whole range).
    let worst = frames[0].rgba.iter().zip(&expected.rgba).map(|(a, b)| a.abs_diff(*b)).max();
    assert!(worst <= Some(2), "a byte differs from the reference's by {worst:?}");
    assert_eq!(frames[0].rgba, frames[1].rgba, "vector and scalar frames differ");
    // The map does saturate: part of the frame is its last colour.
    let white = frames[0].rgba.chunks(4).filter(|p| p[..3] == [255, 255, 255]).count();
    assert!(white > 200, "{white} saturated pixels");
}

fn with_threshold(mode: &str, threshold: f64, width: u32, height: u32) -> Scene {
    let request: ImageRequest = serde_json::from_value(serde_json::json!({
        "width": width, "height": height, "mode": mode, "step": 1.0,
        "camera": cameras()[0].1.clone(),
        "transfer_function": {"colors": [[0, 0, 0, 1], [10, 1, 1, 1]], "opacity": [[threshold, 0], [10, 0.6]]}
    }))
    .unwrap();
    request.to_scene([51, 45, 37]).unwrap()
}

/// A progressive request's two stages share rays: the preview is the frame's own pixels of even
/// column and row, and the frame finishing it traces only the others (a doctored preview's
/// pixels come through unchanged), so preview and rest make the frame drawn whole, byte for
/// byte — composite with its depth image, MIP with the hints rays pass along, odd sizes. A
/// preview of another size, or without the depth the frame needs, is refused.
#[test]
fn a_preview_and_the_rest_of_its_frame_are_the_whole_frame() {
    let cpu = CpuRenderer::new(1 << 28, 2);
    let (_, values) = volumes().remove(3);
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
    let render = |scene: &Scene| cpu.render(scene, &volume, None, &Cancel::new());
    for mode in ["composite", "mip"] {
        let scene = Scene { depth: true, ..with_threshold(mode, 0.5, 101, 77) };
        let whole = render(&scene).unwrap().0;
        let preview = render(&Scene { pixels: Pixels::Preview, ..scene.clone() }).unwrap().0;
        assert_eq!((preview.width, preview.height), (51, 39));
        assert!(preview == even_pixels(&whole), "{mode}: the preview is not the frame's pixels");
        let rest = Scene { pixels: Pixels::Rest(Arc::new(preview.clone())), ..scene.clone() };
        assert!(render(&rest).unwrap().0 == whole, "{mode}: preview and rest are not the frame");
        // The reference draws a preview from the same rays.
        let step = render::geometry::world_step(&scene, &volume);
        let expected =
            reference(&Scene { pixels: Pixels::Preview, ..scene.clone() }, &volume, step);
        assert!(psnr(&preview, &expected) >= 40.0, "{mode}: {:.1} dB", psnr(&preview, &expected));
        // What the rest takes from the preview is not traced again.
        let marked = Frame {
            rgba: [255, 0, 255, 255].repeat(51 * 39),
            depth: Some(vec![-1.0; 51 * 39]),
            ..preview.clone()
        };
        let finished =
            render(&Scene { pixels: Pixels::Rest(Arc::new(marked)), ..scene.clone() }).unwrap().0;
        for (index, (pixel, depth)) in
            finished.rgba.chunks(4).zip(finished.depth.as_ref().unwrap()).enumerate()
        {
            let (x, y) = (index % 101, index / 101);
            let copied = x % 2 == 0 && y % 2 == 0;
            assert_eq!(pixel == [255, 0, 255, 255] && *depth == -1.0, copied, "{mode} ({x}, {y})");
        }
        // A preview of another frame, or one without depth, is refused.
        for wrong in
            [Frame { width: 50, ..preview.clone() }, Frame { depth: None, ..preview.clone() }]
        {
            let error = render(&Scene { pixels: Pixels::Rest(Arc::new(wrong)), ..scene.clone() })
                .unwrap_err()
                .to_string();
            assert!(error.contains("the preview to finish is"), "{error}");
        }
    }
}

/// NaN blanks, ±Inf and values at the ramp's ends, where the fast interpolation hands over to
/// the corner-by-corner rule: the same frame as the reference at the same step (an infinite
/// voxel shows wherever a sample touches it, so a finer step shows more of it).
#[test]
fn blanks_and_infinities_follow_the_reference_rule() {
    let cpu = cpu();
    let (_, mut values) = volumes().remove(3);
    for (index, value) in values.iter_mut().enumerate() {
        match index % 97 {
            5 => *value = f32::INFINITY,
            11 => *value = f32::NEG_INFINITY,
            _ => {}
        }
    }
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
    for mode in ["composite", "mip"] {
        let scene = with_threshold(mode, 0.8, 120, 100);
        let expected = reference(&scene, &volume, render::geometry::world_step(&scene, &volume));
        let (frame, _) = cpu.render(&scene, &volume, None, &Cancel::new()).unwrap();
        common::assert_within_40_db(&format!("cpu infinities {mode}"), &frame, &expected);
    }
}

/// The vector group tests (AVX-512 where the CPU has it, AVX2) and the scalar one give the same
/// bits, so the same frame, byte for byte (`CVOL_CPU_SIMD` is read when a frame starts), at a
/// threshold in the noise and one above it; so do MIP's vector tests without span keys or
/// without octant bounds.
#[test]
fn the_vector_and_scalar_group_tests_give_the_same_frame() {
    let (_, values) = volumes().remove(3);
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
    // A renderer of its own, so that other tests' frames do not run while the variable is set.
    let cpu = CpuRenderer::new(1 << 28, 2);
    for mode in ["composite", "mip"] {
        for threshold in [0.5, 2.0] {
            let scene = with_threshold(mode, threshold, 128, 96);
            let mut frames = Vec::new();
            for simd in ["", "avx2", "off"] {
                std::env::set_var("CVOL_CPU_SIMD", simd);
                frames.push(cpu.render(&scene, &volume, None, &Cancel::new()).unwrap().0);
            }
            std::env::remove_var("CVOL_CPU_SIMD");
            if mode == "mip" {
                // MIP's span keys and octant bounds pass over only samples the cell bounds do.
                for variable in ["CVOL_CPU_SPANS", "CVOL_CPU_OCTANTS"] {
                    std::env::set_var(variable, "off");
                    frames.push(cpu.render(&scene, &volume, None, &Cancel::new()).unwrap().0);
                    std::env::remove_var(variable);
                }
            }
            let names = ["widest", "avx2", "scalar", "without spans", "without octants"];
            for (name, frame) in names.iter().zip(&frames) {
                let scalar = &frames[2];
                let differing = frame.rgba.iter().zip(&scalar.rgba).filter(|(a, b)| a != b).count();
                assert_eq!(
                    differing, 0,
                    "{mode} at {threshold}: {differing} bytes of {name} differ"
                );
            }
        }
    }
}

/// A three-quarter view of a test volume from `distance` times its diagonal, as the bench's
/// scenes are (`distance` 1.4 and `angle` 30°: the volume fills a 256² frame at 3–4 pixels a
/// voxel; 15° and 7° magnify it 2 and 4 times more).
fn magnified(mode: &str, threshold: f64, distance: f64, angle: f64) -> Scene {
    magnified_with(mode, threshold, distance, angle, false)
}

/// [`magnified`], the request asking for every pixel to be traced.
fn magnified_tracing_all(mode: &str, threshold: f64, distance: f64, angle: f64) -> Scene {
    magnified_with(mode, threshold, distance, angle, true)
}

fn magnified_with(mode: &str, threshold: f64, distance: f64, angle: f64, trace_all: bool) -> Scene {
    let (centre, diagonal) =
        ([25.0, 22.0, 18.0], (51f64 * 51.0 + 45.0 * 45.0 + 37.0 * 37.0).sqrt());
    let position: Vec<f64> =
        [0.55, -0.65, 0.52].iter().zip(centre).map(|(d, c)| c + distance * diagonal * d).collect();
    let request: ImageRequest = serde_json::from_value(serde_json::json!({
        "width": 256, "height": 256, "mode": mode, "step": 1.0, "trace_all": trace_all,
        "camera": {"position": position, "focal_point": centre, "view_up": [0, 0, 1], "view_angle": angle},
        "transfer_function": {"colors": [[threshold, 0.1, 0.2, 0.8], [10, 1, 1, 1]], "opacity": [[threshold, 0], [10, 0.6]]}
    }))
    .unwrap();
    request.to_scene([51, 45, 37]).unwrap()
}

/// Where the view magnifies the volume two pixels to a voxel or more, a pixel amid equal grid
/// points is filled from them instead of traced (`cpu/fill.rs`; from grids 2, 4 and 8 pixels
/// apart at the three views' magnifications). On a thin disk and on noise with NaN spaxels,
/// composite near the noise's top and MIP: the frame is as close to the
/// reference as the frame traced whole (`CVOL_CPU_FILL=off`) and differs from it in few
/// pixels; it does not depend on the tiling (tiles of odd edge trace every pixel); a preview
/// and its rest are still the whole frame, depth included; what a preview's equal stretch
/// encloses is taken from it without a ray; a view below two pixels a voxel traces every pixel;
/// a frame of odd sides is filled alike, whatever its tiles, and as preview and rest. All that
/// under the exact rule (equal corners) and under the default, whose finest cells take nearly
/// equal corners' mean at one sample per voxel where a voxel is four pixels across or more
/// (and only there).
#[test]
fn magnified_views_fill_equal_stretches_and_keep_the_picture() {
    // A renderer of its own, so that other tests' frames do not run while a variable is set.
    let cpu = CpuRenderer::new(1 << 28, 2);
    let render = |scene: &Scene, volume: &LevelVolume| {
        cpu.render(scene, volume, None, &Cancel::new()).unwrap().0
    };
    let with = |variable: &str, value: &str, scene: &Scene, volume: &LevelVolume| {
        std::env::set_var(variable, value);
        let frame = render(scene, volume);
        std::env::remove_var(variable);
        frame
    };
    let differing = |a: &Frame, b: &Frame| {
        a.rgba.chunks(4).zip(b.rgba.chunks(4)).filter(|(p, q)| p != q).count()
    };
    let volumes = volumes();
    // Views whose frame a tolerance changed.
    let mut interpolated = 0;
    // The noise at grids of 2 and 8 pixels, the disk at 4.
    let noise = [("composite", 0.5), ("composite", 0.8), ("mip", 0.5)]
        .into_iter()
        .flat_map(|(mode, threshold)| [30.0, 7.0].map(|angle| (mode, threshold, angle)));
    let disk = [("composite", 0.8, 15.0), ("mip", 0.5, 15.0)];
    for ((name, values), views) in
        [(&volumes[1], disk.to_vec()), (&volumes[3], noise.collect::<Vec<_>>())]
    {
        let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
        for (mode, threshold, angle) in views {
            let what = format!("{name}, {mode} from {threshold} at {angle}°");
            let scene = magnified(mode, threshold, 1.4, angle);
            // First the exact rule (no tolerance): equal corners only.
            std::env::set_var("CVOL_CPU_FILL_TOLERANCE", "0");
            let filled = render(&scene, &volume);
            let traced = with("CVOL_CPU_FILL", "off", &scene, &volume);
            let expected = reference(&scene, &volume, 0.5);
            let (ours, theirs) = (psnr(&filled, &expected), psnr(&traced, &expected));
            assert!(ours >= theirs - 0.5, "{what}: {ours:.1} dB filled, {theirs:.1} dB traced");
            let changed = differing(&filled, &traced);
            let apart = psnr(&filled, &traced);
            assert!(
                changed * 33 <= 256 * 256 && apart >= 60.0,
                "{what}: {changed} pixels differ from the traced frame ({apart:.1} dB)"
            );
            for tile in ["16", "64"] {
                let tiled = with("CVOL_CPU_TILE", tile, &scene, &volume);
                assert!(tiled == filled, "{what}: tiles of {tile} fill other pixels");
            }
            let odd = with("CVOL_CPU_TILE", "7", &scene, &volume);
            assert!(odd == traced, "{what}: tiles of 7 are not traced whole");
            // A request may ask for every ray (a figure does), whole or as preview and rest.
            let exact = magnified_tracing_all(mode, threshold, 1.4, angle);
            assert!(render(&exact, &volume) == traced, "{what}: trace_all filled pixels");
            let preview = render(&Scene { pixels: Pixels::Preview, ..exact.clone() }, &volume);
            let rest = Scene { pixels: Pixels::Rest(Arc::new(preview)), ..exact.clone() };
            assert!(render(&rest, &volume) == traced, "{what}: trace_all's rest filled pixels");
            let deep = Scene { depth: true, ..scene.clone() };
            let progressive = |tile: &str| {
                std::env::set_var("CVOL_CPU_TILE", tile);
                let whole = render(&deep, &volume);
                let preview = render(&Scene { pixels: Pixels::Preview, ..deep.clone() }, &volume);
                let rest =
                    Scene { pixels: Pixels::Rest(Arc::new(preview.clone())), ..deep.clone() };
                let finished = render(&rest, &volume);
                std::env::remove_var("CVOL_CPU_TILE");
                (whole, preview, finished)
            };
            let (whole, preview, finished) = progressive("32");
            assert!(finished == whole, "{what}: preview and rest are not the frame");
            // Tiles of 10 allow one grid above the pixels whatever the magnification.
            let (whole, _, finished) = progressive("10");
            assert!(finished == whole, "{what}: preview and rest are not the frame (tiles of 10)");
            // The preview's top-left 40² grid points marked: what they enclose is filled with
            // the mark (but the frame's first column and row, whose edge pixels lack a cell on
            // one side), what lies past them is not.
            let mut marked = preview.clone();
            let depths = marked.depth.as_mut().unwrap();
            for (index, pixel) in marked.rgba.chunks_mut(4).enumerate() {
                if index % 128 < 40 && index / 128 < 40 {
                    pixel.copy_from_slice(&[255, 0, 255, 255]);
                    depths[index] = -1.0;
                }
            }
            let rest = Scene { pixels: Pixels::Rest(Arc::new(marked)), ..deep.clone() };
            let finished = render(&rest, &volume);
            for (index, (pixel, depth)) in
                finished.rgba.chunks(4).zip(finished.depth.as_ref().unwrap()).enumerate()
            {
                let (x, y) = (index % 256, index / 256);
                let is_marked = pixel == [255, 0, 255, 255] && *depth == -1.0;
                if (1..=77).contains(&x) && (1..=77).contains(&y) {
                    assert!(is_marked, "{what}: ({x}, {y}) was traced, not filled");
                } else if x > 79 || y > 79 || (x + y) % 2 == 1 {
                    assert!(!is_marked, "{what}: ({x}, {y}) was filled past the marks");
                }
            }
            // Then the default: nearly equal corners of the finest cells interpolated where a
            // voxel is four pixels across or more (`cpu/fill.rs`), still the frame's rule
            // whatever the tiling and as preview and rest, and as close to the reference.
            std::env::remove_var("CVOL_CPU_FILL_TOLERANCE");
            let tolerant = render(&scene, &volume);
            let tiled = with("CVOL_CPU_TILE", "16", &scene, &volume);
            let preview = render(&Scene { pixels: Pixels::Preview, ..scene.clone() }, &volume);
            let rest = render(
                &Scene { pixels: Pixels::Rest(Arc::new(preview)), ..scene.clone() },
                &volume,
            );
            assert!(tiled == tolerant, "{what}: with a tolerance, tiles of 16 fill other pixels");
            assert!(
                rest == tolerant,
                "{what}: with a tolerance, preview and rest are not the frame"
            );
            // The noise's views at 30° show two to four pixels a voxel: no tolerance there, nor
            // at a finer step than one sample per voxel.
            if angle == 30.0 {
                assert!(tolerant == filled, "{what}: interpolated below four pixels a voxel");
            }
            let fine = Scene { step: 0.5, ..scene.clone() };
            let exact_fine = with("CVOL_CPU_FILL_TOLERANCE", "0", &fine, &volume);
            assert!(render(&fine, &volume) == exact_fine, "{what}: interpolated at step 0.5");
            let loose = psnr(&tolerant, &expected);
            assert!(
                loose >= theirs - 0.5,
                "{what}: {loose:.1} dB with a tolerance, {theirs:.1} dB traced"
            );
            interpolated += usize::from(tolerant != filled);
        }
        let far = magnified("composite", 0.5, 4.0, 30.0);
        let traced = with("CVOL_CPU_FILL", "off", &far, &volume);
        assert!(render(&far, &volume) == traced, "{name}: a distant view was filled");
        // A frame of odd sides: its last tiles and grid cells end inside the frame.
        let odd = magnified("composite", 0.5, 1.4, 7.0).with_size(251, 197);
        let traced = with("CVOL_CPU_FILL", "off", &odd, &volume);
        let exact = with("CVOL_CPU_FILL_TOLERANCE", "0", &odd, &volume);
        let changed = differing(&exact, &traced);
        assert!(
            changed > 0 && changed * 33 <= 251 * 197 && psnr(&exact, &traced) >= 60.0,
            "{name}, 251×197: {changed} pixels differ from the traced frame"
        );
        // Under the exact rule and the default's tolerance alike.
        for tolerance in [Some("0"), None] {
            if let Some(tolerance) = tolerance {
                std::env::set_var("CVOL_CPU_FILL_TOLERANCE", tolerance);
            }
            let filled = render(&odd, &volume);
            for tile in ["16", "64"] {
                let tiled = with("CVOL_CPU_TILE", tile, &odd, &volume);
                assert!(tiled == filled, "{name}, 251×197: tiles of {tile} fill other pixels");
            }
            let preview = render(&Scene { pixels: Pixels::Preview, ..odd.clone() }, &volume);
            let rest = Scene { pixels: Pixels::Rest(Arc::new(preview)), ..odd.clone() };
            let finished = render(&rest, &volume);
            std::env::remove_var("CVOL_CPU_FILL_TOLERANCE");
            assert!(finished == filled, "{name}, 251×197: preview and rest differ");
        }
    }
    assert!(interpolated > 0, "the tolerance changed no view");
}

/// The fill keeps every point source the traced frame shows: single voxels 17 times the
/// noise's σ, in noise that shows (composite and MIP from near its top) and in black sky (from
/// above it), at 3.3 pixels a voxel (grids of 2, the exact rule), 6.7 (grids of 4 and the finest
/// cells' tolerance) and 1.4 (traced whole). PSNR does not see a lost point source: halving the
/// magnification each grid needs kept every bench cube's PSNR at one sample per voxel, but lost
/// 2–44 % of such sources at 1024² (docs/benchmarks.md, "Tried and dropped"), and here a source
/// in black sky at 1.4 pixels a voxel.
#[test]
fn the_fill_keeps_every_point_source() {
    let cpu = CpuRenderer::new(1 << 28, 2);
    let (nz, ny, nx) = (37, 45, 51);
    let mut values =
        Array3::from_shape_fn((nz, ny, nx), |(z, y, x)| common::noise(x, y, z, 3) * 0.9);
    // Spread over the box, two voxels from its faces; a few may touch, as sources do.
    let spikes = 40;
    for i in 0..spikes {
        let at = |axis: usize, n: usize| {
            let unit = (common::noise(i, axis, 7, 2) + 1.0) / 2.0;
            2 + ((n - 5) as f32 * unit) as usize
        };
        values[(at(2, nz), at(1, ny), at(0, nx))] = 9.0;
    }
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
    let render = |scene: &Scene| cpu.render(scene, &volume, None, &Cancel::new()).unwrap().0;
    // Near the noise's top (0.9), the noise shows and breaks up the stretches; above it the
    // sources stand alone in black sky, which the fill draws without a ray.
    let views = [("composite", 0.8), ("composite", 1.5), ("mip", 0.5), ("mip", 1.5)];
    for (mode, threshold) in views {
        for (distance, angle) in [(1.4, 30.0), (1.4, 15.0), (4.0, 30.0)] {
            let what = format!("{mode} from {threshold} at {distance} diagonals, {angle}°");
            let scene = magnified(mode, threshold, distance, angle);
            let filled = render(&scene);
            std::env::set_var("CVOL_CPU_FILL", "off");
            let traced = render(&scene);
            std::env::remove_var("CVOL_CPU_FILL");
            if distance < 2.0 && threshold < 0.9 {
                assert!(filled != traced, "{what}: nothing was filled");
            }
            let sources = bright_spots(&traced, 24);
            assert!(sources.len() * 2 >= spikes, "{what}: {} sources show", sources.len());
            for spot in &sources {
                let red = |frame: &Frame| spot.iter().map(|&i| frame.rgba[4 * i]).max().unwrap();
                let (ours, theirs) = (red(&filled), red(&traced));
                let (x, y) = (spot[0] % 256, spot[0] / 256);
                assert!(
                    ours.saturating_add(24) >= theirs,
                    "{what}: the source at ({x}, {y}) is {ours} red filled, {theirs} traced"
                );
            }
        }
    }
}

/// The pixels of each 8-connected spot of `frame` whose red is above `level`.
fn bright_spots(frame: &Frame, level: u8) -> Vec<Vec<usize>> {
    let (width, height) = (frame.width as usize, frame.height as usize);
    let bright: Vec<bool> = frame.rgba.chunks(4).map(|p| p[0] > level).collect();
    let mut seen = vec![false; bright.len()];
    let mut spots = Vec::new();
    for start in 0..bright.len() {
        if !bright[start] || seen[start] {
            continue;
        }
        let (mut spot, mut stack) = (Vec::new(), vec![start]);
        seen[start] = true;
        while let Some(i) = stack.pop() {
            spot.push(i);
            let (x, y) = ((i % width) as i64, (i / width) as i64);
            for (dx, dy) in (-1..=1).flat_map(|dy| (-1..=1).map(move |dx| (dx, dy))) {
                let (u, v) = (x + dx, y + dy);
                if u < 0 || v < 0 || u >= width as i64 || v >= height as i64 {
                    continue;
                }
                let j = v as usize * width + u as usize;
                if bright[j] && !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
        spots.push(spot);
    }
    spots
}

/// A volume of 20 000 channels, ten times the 3-D texture limit of llvmpipe and of WebGL2:
/// drawn, the whole crop, as the reference draws it.
#[test]
fn a_volume_past_any_texture_limit_renders() {
    let values = Array3::from_shape_fn((20_000, 3, 4), |(z, y, x)| {
        (z as f32 * 0.01).sin() * 5.0 + 5.0 - (x + y) as f32 * 0.3
    });
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
    let request: ImageRequest = serde_json::from_value(serde_json::json!({
        "width": 64, "height": 64, "spacing": [1000, 1000, 1],
        "camera": {"position": [30000, 0, 10000], "focal_point": [0, 0, 10000], "view_up": [0, 0, 1], "parallel": true, "parallel_scale": 11000},
        "transfer_function": {"colors": [[0, 0, 0, 1], [10, 1, 1, 0]], "opacity": [[0, 0.2], [10, 0.9]]}
    }))
    .unwrap();
    let scene = request.to_scene([4, 3, 20_000]).unwrap();
    let expected = reference(&scene, &volume, 0.25);
    let (frame, _) = cpu().render(&scene, &volume, None, &Cancel::new()).unwrap();
    assert!(psnr(&frame, &expected) >= 40.0, "{:.1} dB", psnr(&frame, &expected));
    assert!(frame.rgba.chunks(4).any(|p| p[0] > 40), "the column shows");
}

/// A large test frame: noise at a low threshold, fine step.
fn big_scene(values: &Array3<f32>, size: u32, step: f64) -> (Scene, LevelVolume<'_>) {
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
    let mut scene = with_threshold("composite", -0.9, size, size);
    scene.step = step;
    (scene, volume)
}

/// Cancelled mid-frame, a frame ends within a tile's time, with `Cancelled`.
#[test]
fn a_cancelled_frame_stops_at_once() {
    let cpu = CpuRenderer::new(1 << 28, 2);
    let (_, values) = volumes().remove(2);
    let (scene, volume) = big_scene(&values, 1024, 0.05);
    let cancel = Cancel::new();
    let stopper = {
        let cancel = cancel.clone();
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(300));
            cancel.cancel();
            Instant::now()
        })
    };
    let result = cpu.render(&scene, &volume, None, &cancel);
    let returned = Instant::now();
    let cancelled_at = stopper.join().unwrap();
    assert!(matches!(result, Err(RenderError::Cancelled)), "the frame was not cancelled");
    let late = returned.saturating_duration_since(cancelled_at);
    assert!(late < Duration::from_millis(100), "the frame ended {late:?} after its cancel");
}

/// Frames cancelled at every moment of their drawing, two callers at once on one renderer: each
/// frame ends drawn or cancelled, and the renderer's threads draw the next frame exactly. (A
/// cancel landing between the scheduler's check of a frame and its taking a tile once let a
/// thread take a tile past the last and die; seen under CTest's parallel load.)
#[test]
fn frames_cancelled_at_any_moment_leave_the_renderer_drawing() {
    let cpu = std::sync::Arc::new(CpuRenderer::new(1 << 28, 2));
    let (_, values) = volumes().remove(2);
    let (scene, volume) = big_scene(&values, 256, 0.5);
    let expected = cpu.render(&scene, &volume, None, &Cancel::new()).unwrap().0;
    std::thread::scope(|scope| {
        for caller in 0..2u64 {
            let (cpu, scene, volume) = (std::sync::Arc::clone(&cpu), &scene, &volume);
            scope.spawn(move || {
                for round in 0..150u64 {
                    let cancel = Cancel::new();
                    let stopper = {
                        let cancel = cancel.clone();
                        // 0 to 3 ms, differently for each round and caller.
                        let delay = Duration::from_micros((round * 7919 + caller * 104_729) % 3000);
                        std::thread::spawn(move || {
                            std::thread::sleep(delay);
                            cancel.cancel();
                        })
                    };
                    match cpu.render(scene, volume, None, &cancel) {
                        Ok(_) | Err(RenderError::Cancelled) => {}
                        Err(other) => panic!("round {round}: {other}"),
                    }
                    stopper.join().unwrap();
                }
            });
        }
    });
    let after = cpu.render(&scene, &volume, None, &Cancel::new()).unwrap().0;
    assert!(after == expected, "the frame after the cancelled ones differs");
}

/// Frames share the threads tile by tile: a small frame drawn while a large one is under way
/// takes a few times its own time, not the large one's.
#[test]
fn a_small_frame_does_not_wait_for_a_large_one() {
    let cpu = Arc::new(CpuRenderer::new(1 << 28, 2));
    let (_, values) = volumes().remove(2);
    let values = Arc::new(values);
    let (small, volume) = big_scene(&values, 96, 0.5);
    let started = Instant::now();
    cpu.render(&small, &volume, None, &Cancel::new()).unwrap();
    let alone = started.elapsed();
    let cancel = Cancel::new();
    let large = {
        let (cpu, values, cancel) = (Arc::clone(&cpu), Arc::clone(&values), cancel.clone());
        std::thread::spawn(move || {
            let (scene, volume) = big_scene(&values, 1024, 0.05);
            cpu.render(&scene, &volume, None, &cancel).map(|_| ())
        })
    };
    std::thread::sleep(Duration::from_millis(200));
    let started = Instant::now();
    cpu.render(&small, &volume, None, &Cancel::new()).unwrap();
    let beside = started.elapsed();
    cancel.cancel();
    assert!(
        matches!(large.join().unwrap(), Err(RenderError::Cancelled)),
        "the large frame ended before the small one was drawn: the test proves nothing"
    );
    assert!(
        beside < alone * 6 + Duration::from_millis(50),
        "alone {alone:?}, beside a large frame {beside:?}"
    );
}

#[test]
fn cpu_depth_images_match_the_reference() {
    let cpu = cpu();
    common::depths_match_the_reference("cpu", |scene, volume| {
        let frame = cpu.render(scene, volume, None, &Cancel::new()).unwrap().0;
        // Asking for depth changes no pixel (MIP draws without its hint then).
        let plain = Scene { depth: false, ..scene.clone() };
        let without = cpu.render(&plain, volume, None, &Cancel::new()).unwrap().0;
        assert_eq!(frame.rgba, without.rgba, "the depth image changed the frame");
        assert!(without.depth.is_none());
        frame
    });
}

/// A crop one plane thick (one channel of a cube, or a 2-D image such as a moment map) is drawn
/// as that plane, from above and obliquely, in both modes: the CPU ray caster gives the CPU
/// reference's frame and depth, the plane shows (not the background alone), and blanks stay the
/// background.
#[test]
fn a_one_plane_crop_is_drawn_as_a_plane() {
    let cpu = cpu();
    let (_, source) = volumes().remove(2);
    let (_, blanked) = volumes().remove(3);
    let moment = Array3::from_shape_fn((1, 37, 47), |(_, y, x)| {
        let r2 = (x as f32 - 20.0).powi(2) + (y as f32 - 15.0).powi(2);
        if r2 > 300.0 {
            f32::NAN
        } else {
            12.0 * (-r2 / 80.0).exp()
        }
    });
    let transfer = serde_json::json!({"colors": [[0, 0, 0, 0.5], [4, 0.2, 0.6, 1], [10, 1, 1, 0.8]],
                                      "opacity": [[0, 0.1], [6, 0.9]]});
    let from_above = serde_json::json!({"position": [23, 18, 120], "focal_point": [23, 18, 0], "view_up": [0, 1, 0], "view_angle": 30});
    let oblique = serde_json::json!({"position": [90, -40, 60], "focal_point": [23, 18, 0], "view_up": [0, 0, 1], "view_angle": 35});
    let cases: Vec<(&str, &Array3<f32>, [u64; 6])> = vec![
        ("one channel of a cube", &source, [0, 51, 0, 45, 20, 21]),
        ("one channel, NaN spaxels", &blanked, [0, 51, 0, 45, 20, 21]),
        ("a 47×37 moment map", &moment, [0, 47, 0, 37, 0, 1]),
    ];
    for (name, values, crop) in cases {
        let dims = values.dim();
        for (camera_name, camera) in [("from above", &from_above), ("oblique", &oblique)] {
            for mode in ["composite", "mip"] {
                let request: ImageRequest = serde_json::from_value(serde_json::json!({
                    "width": 96, "height": 80, "mode": mode, "camera": camera, "transfer_function": transfer,
                    "crop": crop, "depth": true, "background": [0.05, 0.05, 0.1]
                }))
                .unwrap();
                let scene =
                    request.to_scene([dims.2 as u64, dims.1 as u64, dims.0 as u64]).unwrap();
                assert!(render::plane::is_plane(&scene));
                let z = crop[4] as usize;
                let slab = values.slice(ndarray::s![z..z + 1, .., ..]);
                let volume = LevelVolume { values: slab, factors: [1, 1, 1], origin: [0, 0, z] };
                let got = cpu.render(&scene, &volume, None, &Cancel::new()).unwrap().0;
                let want = reference(&scene, &volume, 0.1);
                let what = format!("{name}, {camera_name}, {mode}");
                assert!(psnr(&got, &want) >= 50.0, "{what}: {:.1} dB", psnr(&got, &want));
                assert_eq!(got.depth, want.depth, "{what}: depth");
                let background = [13u8, 13, 26];
                let lit = got.rgba.chunks(4).filter(|p| p[..3] != background).count();
                assert!(lit * 20 > got.rgba.len() / 4, "{what}: only {lit} pixels show the plane");
                let near = got.depth.as_ref().unwrap().iter().filter(|d| d.is_finite()).count();
                assert!(near > 0, "{what}: no pixel with a depth");
            }
        }
    }
}
