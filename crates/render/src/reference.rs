//! The CPU reference renderer: the renderer's semantics written plainly, in f64, with a step the
//! caller chooses (fine, to judge faster renderers against it). No skipping, no early exit
//! before the accumulated opacity is indistinguishable from 1. The depth image, when the scene
//! asks for one, is the sample's where the opacity first reaches one half (composite) or the
//! nearest sample holding the maximum — or, past the transfer function's last point, where
//! every value is drawn alike, the first sample there — when the maximum is at least half
//! opaque (MIP). A crop one plane thick is that plane, crossed once (`plane.rs`'s rule).
//!
//! Its ray geometry (the crop's world box, where a ray enters and leaves it, the first
//! sample's offset) is written here on its own, by another method than `geometry.rs`'s that
//! the ray casters use, so that a mistake there shows against this instead of in both.

use glam::DVec3;
use rayon::prelude::*;

use crate::frame::Frame;
use crate::iso::{self, bisect, gradient, BISECTION_VOXELS};
use crate::labels::MaskShading;
use crate::request::{RenderMode, Scene};
use crate::volume::LevelVolume;

/// Renders `scene` from `volume` with samples `step` world units apart. A scene that asks for a
/// mask must carry its labels over the volume's box ([`Scene::labels`]).
pub fn render(scene: &Scene, volume: &LevelVolume, step: f64) -> Frame {
    if scene.pixels != crate::request::Pixels::All {
        // The frame's own pixels, as the CPU ray caster shares them: the even ones of the
        // whole frame for a preview, the whole frame for the rest.
        let whole =
            render(&Scene { pixels: crate::request::Pixels::All, ..scene.clone() }, volume, step);
        return match scene.pixels {
            crate::request::Pixels::Preview => crate::frame::even_pixels(&whole),
            _ => whole,
        };
    }
    let (nz, ny, nx) = volume.values.dim();
    let mask = MaskShading::of(scene, [nx, ny, nz]).expect("the caller attaches the labels");
    let mask = mask.as_ref();
    let (low, high) = crop_box(scene);
    let (width, height) = (scene.width, scene.height);
    let mut rgba = vec![0u8; width as usize * height as usize * 4];
    let mut depth = vec![f32::INFINITY; width as usize * height as usize];
    rgba.par_chunks_mut(width as usize * 4)
        .zip(depth.par_chunks_mut(width as usize))
        .enumerate()
        .for_each(|(row, (line, depth_line))| {
            for column in 0..width {
                let (color, at) = shade(scene, volume, mask, step, low, high, column, row as u32);
                let pixel = &mut line[column as usize * 4..column as usize * 4 + 4];
                for channel in 0..3 {
                    pixel[channel] = (color[channel].clamp(0.0, 1.0) * 255.0).round() as u8;
                }
                pixel[3] = 255;
                depth_line[column as usize] = at as f32;
            }
        });
    Frame { width, height, rgba, depth: scene.depth.then_some(depth) }
}

/// The transfer function at `value` for a sample at index `u`, through the mask when there is
/// one: colour and opacity (step-corrected over `step` when given).
fn mapped(
    scene: &Scene,
    mask: Option<&MaskShading>,
    value: f64,
    u: DVec3,
    step: Option<f64>,
) -> (DVec3, f64) {
    let transfer = &scene.transfer;
    let a = step.map_or_else(|| transfer.opacity(value), |step| transfer.opacity_over(value, step));
    let color = transfer.color(value);
    let Some(mask) = mask else { return (color, a) };
    let entry = mask.entry(u.as_vec3().to_array());
    match (entry[3] > 0.0, entry[0] >= 0.0) {
        (true, true) => (DVec3::new(entry[0] as f64, entry[1] as f64, entry[2] as f64), a),
        (true, false) => (color, a),
        (false, _) => (color, a * mask.dim() as f64),
    }
}

#[allow(clippy::too_many_arguments)]
fn shade(
    scene: &Scene,
    volume: &LevelVolume,
    mask: Option<&MaskShading>,
    step: f64,
    low: DVec3,
    high: DVec3,
    column: u32,
    row: u32,
) -> (DVec3, f64) {
    let (origin, direction) =
        scene.camera.ray(column as f64, row as f64, scene.width, scene.height);
    let Some((enter, leave)) = clip_to_box(origin, direction, low, high) else {
        return (scene.background, f64::INFINITY);
    };
    // A crop one plane thick is drawn as that plane (`plane.rs`): the value where the ray
    // crosses it, at the transfer function's colour and opacity, over the background.
    if scene.crop[5] - scene.crop[4] == 1
        && (scene.crop[1] - scene.crop[0] > 1 || scene.crop[3] - scene.crop[2] > 1)
    {
        let at = origin + enter * direction;
        let u = volume.local_index(at, scene.spacing);
        let value = volume.sample(u);
        if value.is_nan() {
            return (scene.background, f64::INFINITY);
        }
        let (color, a) = mapped(scene, mask, value, u, None);
        let depth = if a >= 0.5 { scene.camera.depth_of(at) } else { f64::INFINITY };
        return (a * color + (1.0 - a) * scene.background, depth);
    }
    let depth_at = |t: f64| scene.camera.depth_of(origin + t * direction);
    let transfer = &scene.transfer;
    let mut t = enter + first_sample_offset(column, row, scene.jitter_seed) * step;
    match scene.mode {
        RenderMode::Composite => {
            let mut color = DVec3::ZERO;
            let mut alpha = 0f64;
            let mut half_at = f64::INFINITY;
            while t <= leave && alpha < 1.0 - 1e-9 {
                let u = volume.local_index(origin + t * direction, scene.spacing);
                let value = volume.sample(u);
                if !value.is_nan() {
                    let (sample_color, a) = mapped(scene, mask, value, u, Some(step));
                    color += (1.0 - alpha) * a * sample_color;
                    alpha += (1.0 - alpha) * a;
                    if alpha >= 0.5 && half_at.is_infinite() {
                        half_at = depth_at(t);
                    }
                }
                t += step;
            }
            (color + (1.0 - alpha) * scene.background, half_at)
        }
        RenderMode::Iso => {
            let levels = scene.iso.as_deref().unwrap_or_default();
            let field =
                |t: f64| volume.sample(volume.local_index(origin + t * direction, scene.spacing));
            let voxel = DVec3::new(
                volume.factors[0] as f64,
                volume.factors[1] as f64,
                volume.factors[2] as f64,
            ) * scene.spacing;
            let stop = BISECTION_VOXELS * voxel.min_element();
            let half =
                [DVec3::X * 0.5 * voxel.x, DVec3::Y * 0.5 * voxel.y, DVec3::Z * 0.5 * voxel.z];
            let at_point = |p: DVec3| volume.sample(volume.local_index(p, scene.spacing));
            let mut color = DVec3::ZERO;
            let mut alpha = 0f64;
            let mut half_at = f64::INFINITY;
            let mut previous: Option<(f64, f64)> = None;
            let mut crossings: Vec<(f64, usize)> = Vec::with_capacity(levels.len());
            while t <= leave && alpha < 1.0 - 1e-9 {
                let value = field(t);
                if value.is_nan() {
                    previous = None;
                } else {
                    if let Some((before, value_before)) = previous {
                        crossings.clear();
                        for (index, level) in levels.iter().enumerate() {
                            if (value_before >= level.value) != (value >= level.value) {
                                if let Some(at) =
                                    bisect(level.value, before, value_before, t, stop, field)
                                {
                                    crossings.push((at, index));
                                }
                            }
                        }
                        crossings.sort_by(|a, b| a.0.total_cmp(&b.0));
                        for &(at, index) in &crossings {
                            let level = &levels[index];
                            let point = origin + at * direction;
                            let lit = iso::shade(
                                level.colour,
                                gradient(point, half, at_point),
                                direction,
                            );
                            color += (1.0 - alpha) * level.opacity * lit;
                            alpha += (1.0 - alpha) * level.opacity;
                            if alpha >= 0.5 && half_at.is_infinite() {
                                half_at = depth_at(at);
                            }
                        }
                    }
                    previous = Some((t, value));
                }
                t += step;
            }
            (color + (1.0 - alpha) * scene.background, half_at)
        }
        RenderMode::Mip => {
            let mut maximum = f64::NEG_INFINITY;
            let mut found_at = f64::INFINITY;
            // Past the function's last point every value is drawn alike: the depth is then the
            // first sample there.
            let (_, last_point) = transfer.value_range();
            let mut saturated_at = f64::INFINITY;
            // With a mask, the maximum over the shown sources' samples only.
            let mut source_at = DVec3::ZERO;
            while t <= leave {
                let u = volume.local_index(origin + t * direction, scene.spacing);
                if mask.is_some_and(|mask| mask.shown(u.as_vec3().to_array()).is_none()) {
                    t += step;
                    continue;
                }
                let value = volume.sample(u);
                if value > maximum {
                    maximum = value;
                    found_at = t;
                    source_at = u;
                }
                if value >= last_point && saturated_at.is_infinite() {
                    saturated_at = t;
                }
                t += step;
            }
            if maximum == f64::NEG_INFINITY {
                return (scene.background, f64::INFINITY);
            }
            let (color, a) = mapped(scene, mask, maximum, source_at, None);
            let shown_at = found_at.min(saturated_at);
            let depth = if a >= 0.5 { depth_at(shown_at) } else { f64::INFINITY };
            (a * color + (1.0 - a) * scene.background, depth)
        }
    }
}

/// The world box of the crop: the centres of its first and last full-resolution voxels along
/// each axis (the crop is half-open), scaled by the voxel spacing.
fn crop_box(scene: &Scene) -> (DVec3, DVec3) {
    let mut low = DVec3::ZERO;
    let mut high = DVec3::ZERO;
    for axis in 0..3 {
        let (first, end) = (scene.crop[2 * axis], scene.crop[2 * axis + 1]);
        low[axis] = scene.spacing[axis] * first as f64;
        high[axis] = scene.spacing[axis] * (end as f64 - 1.0);
    }
    (low, high)
}

/// Where the ray `origin + t·direction`, `t ≥ 0`, is inside the box: Cyrus–Beck clipping
/// against the six faces, each a plane with an outward normal. A face the ray runs toward
/// raises the entry, one it runs away from lowers the exit; a ray parallel to a face and
/// outside it misses.
fn clip_to_box(origin: DVec3, direction: DVec3, low: DVec3, high: DVec3) -> Option<(f64, f64)> {
    let faces = [
        (DVec3::NEG_X, low),
        (DVec3::X, high),
        (DVec3::NEG_Y, low),
        (DVec3::Y, high),
        (DVec3::NEG_Z, low),
        (DVec3::Z, high),
    ];
    let (mut entry, mut exit) = (0f64, f64::INFINITY);
    for (normal, on_face) in faces {
        // Inside the face's half-space where normal · (point − on_face) ≤ 0.
        let inside_by = normal.dot(on_face - origin);
        let approach = normal.dot(direction);
        if approach == 0.0 {
            if inside_by < 0.0 {
                return None;
            }
        } else if approach < 0.0 {
            entry = entry.max(inside_by / approach);
        } else {
            exit = exit.min(inside_by / approach);
        }
    }
    (entry <= exit).then_some((entry, exit))
}

/// The first sample's offset in [0, 1) for a pixel: the PCG hash of Jarzynski & Olano (2020),
/// which the shader computes too, applied to the row, then the column, then the seed, with
/// its top 24 bits as the fraction. Written from the paper in 64-bit arithmetic reduced
/// modulo 2³² rather than taken from `geometry.rs`.
fn first_sample_offset(column: u32, row: u32, seed: u32) -> f64 {
    fn pcg(input: u32) -> u32 {
        const MODULUS: u64 = 1 << 32;
        let state = (u64::from(input) * 747_796_405 + 2_891_336_453) % MODULUS;
        let shift = (state >> 28) + 4;
        let word = (((state >> shift) ^ state) * 277_803_737) % MODULUS;
        ((word >> 22) ^ word) as u32
    }
    let hashed = pcg(pcg(column ^ pcg(row)) ^ seed);
    f64::from(hashed >> 8) / f64::from(1u32 << 24)
}

#[cfg(test)]
mod tests {
    use glam::DVec3;

    use super::{clip_to_box, first_sample_offset};
    use crate::geometry::{intersect, jitter};

    /// The ray casters' slab test and this clipping agree on rays that hit, miss, start
    /// inside, run along faces and through edges.
    #[test]
    fn the_ray_casters_box_test_agrees_with_the_references() {
        let (low, high) = (DVec3::new(0.0, 0.0, 0.0), DVec3::new(39.0, 29.0, 19.5));
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut rays = vec![
            (DVec3::new(-10.0, 5.0, 5.0), DVec3::X),
            (DVec3::new(-10.0, 35.0, 5.0), DVec3::X),
            (DVec3::new(20.0, 15.0, 10.0), DVec3::new(0.3, -0.2, 0.9).normalize()),
            (DVec3::new(60.0, 40.0, 30.0), DVec3::new(-1.0, -1.0, -1.0).normalize()),
            (DVec3::new(60.0, 40.0, 30.0), DVec3::new(1.0, 1.0, 1.0).normalize()),
            (DVec3::new(-5.0, 0.0, 0.0), DVec3::X),
            (DVec3::new(-5.0, -5.0, 5.0), DVec3::new(1.0, 1.0, 0.0).normalize()),
        ];
        for _ in 0..20_000 {
            let origin =
                DVec3::new(next() * 120.0 - 40.0, next() * 90.0 - 30.0, next() * 60.0 - 20.0);
            let mut direction = DVec3::new(next() - 0.5, next() - 0.5, next() - 0.5);
            // A third of the rays parallel to a face.
            match (next() * 6.0) as usize {
                0 => direction.x = 0.0,
                1 => direction.y = 0.0,
                _ => {}
            }
            rays.push((origin, direction.normalize_or(DVec3::Z)));
        }
        let (mut hits, mut misses) = (0, 0);
        for (origin, direction) in rays {
            let ours = clip_to_box(origin, direction, low, high);
            let theirs = intersect(origin, direction, low, high);
            match (ours, theirs) {
                (Some((a, b)), Some((c, d))) => {
                    hits += 1;
                    assert!(
                        (a - c).abs() < 1e-9 && (b - d).abs() < 1e-9,
                        "{origin} {direction}: {a} {b} vs {c} {d}"
                    );
                }
                (None, None) => misses += 1,
                // A ray grazing an edge may be in or out by rounding: only a zero-length
                // interval may differ.
                (Some((a, b)), None) | (None, Some((a, b))) => {
                    assert!(b - a < 1e-9, "{origin} {direction}: one hit [{a}, {b}], one miss")
                }
            }
        }
        assert!(hits > 1000 && misses > 1000, "{hits} hits, {misses} misses: the rays test both");
    }

    #[test]
    fn the_first_sample_offsets_are_the_shaders() {
        for (column, row, seed) in [(0, 0, 0), (1, 0, 0), (0, 1, 7), (1023, 767, 0xdead_beef)] {
            assert_eq!(first_sample_offset(column, row, seed), jitter(column, row, seed));
        }
        for column in 0..64 {
            for row in 0..64 {
                let offset = first_sample_offset(column, row, 3);
                assert!((0.0..1.0).contains(&offset));
                assert_eq!(offset, jitter(column, row, 3));
            }
        }
    }
}
