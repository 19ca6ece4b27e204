//! Isosurfaces: on analytic fields — a sphere's radius field and a tilted plane — the depth
//! image is the exact crossing of the trilinear field (found here by a march of 0.05 voxel and
//! bisection, on a trilinear sampler of the test's own) to 0.05 voxel where the ray meets the
//! surface within 60° of its normal (a grazing ray may pass between samples), and within 0.15
//! of the analytic sphere (trilinear interpolation bends a radius field by up to ~0.04 voxel);
//! the plane, linear and so trilinear exactly, to 0.005 everywhere; in perspective and parallel
//! views, for the CPU reference and the CPU ray caster;
//! the two agree on translucent nested levels; a level above the maximum draws nothing; bad
//! levels are refused naming the field.

use crate::common;

use glam::DVec3;
use ndarray::Array3;
use render::reference::render as reference;
use render::{Cancel, CpuRenderer, ImageRequest, LevelVolume, RenderError, Scene};

const DIMS: (usize, usize, usize) = (37, 45, 51);
const CENTRE: [f64; 3] = [25.3, 22.1, 18.7];

pub(crate) fn sphere_field() -> Array3<f32> {
    Array3::from_shape_fn(DIMS, |(z, y, x)| {
        let d = [x as f64 - CENTRE[0], y as f64 - CENTRE[1], z as f64 - CENTRE[2]];
        (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt() as f32
    })
}

fn plane_field() -> Array3<f32> {
    Array3::from_shape_fn(DIMS, |(z, y, x)| (x as f64 + 0.3 * y as f64 - 0.2 * z as f64) as f32)
}

pub(crate) fn cameras() -> Vec<(&'static str, serde_json::Value)> {
    vec![
        (
            "perspective",
            serde_json::json!({"position": [80, 65, 90], "focal_point": CENTRE, "view_up": [0, 1, 0], "view_angle": 30}),
        ),
        (
            "parallel",
            serde_json::json!({"position": [25, -60, 18], "focal_point": CENTRE, "view_up": [0, 0, 1], "parallel": true, "parallel_scale": 16}),
        ),
    ]
}

pub(crate) fn scene(camera: &serde_json::Value, levels: serde_json::Value) -> Scene {
    let request: ImageRequest = serde_json::from_value(serde_json::json!({
        "width": 96, "height": 80, "mode": "iso", "camera": camera, "depth": true,
        "iso": {"levels": levels}, "background": [0.05, 0.05, 0.1],
        "transfer_function": {"colors": [[0, 1, 1, 1]], "opacity": [[0, 0], [1, 1]]}
    }))
    .unwrap();
    request.to_scene([51, 45, 37]).unwrap()
}

/// Where the ray of each pixel first meets `surface` (`Some((t, cosine))` along the unit ray,
/// with the cosine between the ray and the surface's normal there), as depth; NaN where it
/// meets it more obliquely than 60° from the normal (not compared).
fn exact_depths(scene: &Scene, surface: impl Fn(DVec3, DVec3) -> Option<(f64, f64)>) -> Vec<f64> {
    let mut depths = Vec::new();
    for row in 0..scene.height {
        for column in 0..scene.width {
            let (origin, direction) =
                scene.camera.ray(column as f64, row as f64, scene.width, scene.height);
            let depth = surface(origin, direction)
                .map(|(t, cosine)| (origin + t * direction, cosine))
                .filter(|(p, _)| (0..3).all(|k| p[k] >= 0.0 && p[k] <= [50.0, 44.0, 36.0][k]))
                .map_or(f64::INFINITY, |(p, cosine)| {
                    if cosine.abs() >= 0.5 {
                        scene.camera.depth_of(p)
                    } else {
                        f64::NAN
                    }
                });
            depths.push(depth);
        }
    }
    depths
}

/// The test's own trilinear sampler (no blanks), clamped at the edges.
fn trilinear(values: &Array3<f32>, p: DVec3) -> f64 {
    let (nz, ny, nx) = values.dim();
    let last = [nx - 1, ny - 1, nz - 1];
    let q: [f64; 3] = std::array::from_fn(|k| p[k].clamp(0.0, last[k] as f64));
    let low: [usize; 3] = std::array::from_fn(|k| (q[k].floor() as usize).min(last[k]));
    let w: [f64; 3] = std::array::from_fn(|k| q[k] - low[k] as f64);
    let mut sum = 0.0;
    for corner in 0..8 {
        let at: [usize; 3] = std::array::from_fn(|k| (low[k] + (corner >> k & 1)).min(last[k]));
        let weight: f64 =
            (0..3).map(|k| if corner >> k & 1 == 1 { w[k] } else { 1.0 - w[k] }).product();
        sum += weight * values[(at[2], at[1], at[0])] as f64;
    }
    sum
}

/// The first crossing of `level` by the trilinear field of `values` along each pixel's ray
/// inside the volume, as depth: a march of 0.05 voxel, then bisection to 10⁻⁶.
fn trilinear_depths(scene: &Scene, values: &Array3<f32>, level: f64) -> Vec<f64> {
    let mut depths = Vec::new();
    for row in 0..scene.height {
        for column in 0..scene.width {
            let (origin, direction) =
                scene.camera.ray(column as f64, row as f64, scene.width, scene.height);
            let high = DVec3::new(50.0, 44.0, 36.0);
            let (mut enter, mut leave) = (0f64, f64::INFINITY);
            for k in 0..3 {
                let (a, b) =
                    ((0.0 - origin[k]) / direction[k], (high[k] - origin[k]) / direction[k]);
                enter = enter.max(a.min(b));
                leave = leave.min(a.max(b));
            }
            let mut depth = f64::INFINITY;
            if enter <= leave {
                let field = |t: f64| trilinear(values, origin + t * direction) - level;
                let (mut t, mut before) = (enter, field(enter));
                while t < leave {
                    let next = (t + 0.05).min(leave);
                    let value = field(next);
                    if (before >= 0.0) != (value >= 0.0) {
                        let (mut a, mut b) = (t, next);
                        while b - a > 1e-6 {
                            let m = 0.5 * (a + b);
                            if (field(m) >= 0.0) == (before >= 0.0) {
                                a = m
                            } else {
                                b = m
                            }
                        }
                        depth = scene.camera.depth_of(origin + 0.5 * (a + b) * direction);
                        break;
                    }
                    (t, before) = (next, value);
                }
            }
            depths.push(depth);
        }
    }
    depths
}

fn sphere(radius: f64) -> impl Fn(DVec3, DVec3) -> Option<(f64, f64)> {
    move |origin: DVec3, direction: DVec3| {
        let oc = origin - DVec3::from_array(CENTRE);
        let b = oc.dot(direction);
        let discriminant = b * b - (oc.length_squared() - radius * radius);
        let t = (discriminant >= 0.0).then(|| -b - discriminant.sqrt()).filter(|&t| t > 0.0)?;
        let normal = (oc + t * direction) / radius;
        Some((t, normal.dot(direction)))
    }
}

fn check_depths(what: &str, got: &[f32], exact: &[f64], tolerance: f64) {
    let mut compared = 0;
    let mut disagree = 0;
    for (&g, &e) in got.iter().zip(exact) {
        if e.is_nan() {
            continue;
        }
        match (g.is_finite(), e.is_finite()) {
            (true, true) => {
                compared += 1;
                assert!(
                    (g as f64 - e).abs() <= tolerance,
                    "{what}: depth {g} vs the exact crossing {e}"
                );
            }
            (false, false) => {}
            // A ray grazing the surface within a step may cross between samples unseen.
            _ => disagree += 1,
        }
    }
    assert!(compared > 300, "{what}: only {compared} pixels show the surface");
    assert!(disagree * 100 <= got.len(), "{what}: {disagree} pixels disagree on whether it shows");
}

/// The depths `draw` gives (labelled `renderer`) on the sphere and the plane, in every camera,
/// against the trilinear field's exact crossing and the analytic surface (see the module's
/// opening).
pub(crate) fn depths_are_the_exact_crossing(
    renderer: &str,
    draw: impl Fn(&Scene, &LevelVolume) -> render::Frame,
) {
    let sphere_values = sphere_field();
    let plane_values = plane_field();
    for (name, camera) in cameras() {
        for (field, values, levels, surface, tolerance) in [
            (
                "sphere r = 9",
                &sphere_values,
                serde_json::json!([[9.0, 0.9, 0.6, 0.2, 1.0]]),
                Box::new(sphere(9.0)) as Box<dyn Fn(DVec3, DVec3) -> Option<(f64, f64)>>,
                0.05,
            ),
            (
                "plane",
                &plane_values,
                serde_json::json!([[30.5, 0.3, 0.8, 0.4, 1.0]]),
                Box::new(|o: DVec3, d: DVec3| {
                    let n = DVec3::new(1.0, 0.3, -0.2);
                    let t = (30.5 - n.dot(o)) / n.dot(d);
                    // Linear: exact at any angle.
                    (t > 0.0).then_some((t, 1.0))
                }) as Box<dyn Fn(DVec3, DVec3) -> Option<(f64, f64)>>,
                0.005,
            ),
        ] {
            let volume =
                LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
            let scene = scene(&camera, levels);
            let analytic = exact_depths(&scene, surface);
            let level = scene.iso.as_ref().unwrap()[0].value;
            // Where the analytic surface is met obliquely (NaN) the crossing is not compared.
            let exact: Vec<f64> = trilinear_depths(&scene, values, level)
                .into_iter()
                .zip(&analytic)
                .map(|(d, a)| if a.is_nan() { f64::NAN } else { d })
                .collect();
            let frame = draw(&scene, &volume);
            let depths = frame.depth.as_ref().unwrap();
            check_depths(&format!("{renderer} {field}, {name}"), depths, &exact, tolerance);
            let what = format!("{renderer} {field} against the analytic surface, {name}");
            check_depths(&what, depths, &analytic, 0.15);
        }
    }
}

#[test]
fn the_depth_image_is_the_exact_crossing_on_analytic_fields() {
    let cpu = CpuRenderer::shared();
    depths_are_the_exact_crossing("reference", |scene, volume| reference(scene, volume, 0.25));
    depths_are_the_exact_crossing("cpu", |scene, volume| {
        cpu.render(scene, volume, None, &Cancel::new()).unwrap().0
    });
}

#[test]
fn the_cpu_ray_caster_draws_the_references_nested_translucent_surfaces() {
    let cpu = CpuRenderer::shared();
    let values = sphere_field();
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
    for (name, camera) in cameras() {
        let scene = scene(
            &camera,
            serde_json::json!([
                [5.0, 1.0, 0.3, 0.2, 0.9],
                [9.0, 0.2, 0.6, 1.0, 0.35],
                [14.0, 0.9, 0.9, 0.9, 0.2]
            ]),
        );
        // At the scene's own step: crossings are found between the same samples.
        let expected = reference(&scene, &volume, 0.5);
        let (frame, _) = cpu.render(&scene, &volume, None, &Cancel::new()).unwrap();
        common::assert_within_40_db(&format!("iso nested {name}"), &frame, &expected);
        let background = [13u8, 13, 26];
        let lit = frame.rgba.chunks(4).filter(|p| p[..3] != background).count();
        assert!(lit * 10 > frame.rgba.len() / 4, "{name}: the surfaces show on {lit} pixels");
    }
    // A foam of noise surfaces round a source: nearly every interval crossed somewhere, the
    // cells of one band passed over, NaN spaxels breaking the ray; the reference's picture.
    for (name, values) in crate::common::volumes().into_iter().skip(2) {
        let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
        let scene = scene(
            &cameras()[0].1,
            serde_json::json!([[0.6, 0.3, 0.6, 1.0, 0.25], [4.0, 1.0, 0.8, 0.3, 1.0]]),
        );
        let expected = reference(&scene, &volume, 0.5);
        let (frame, _) = cpu.render(&scene, &volume, None, &Cancel::new()).unwrap();
        common::assert_within_40_db(&format!("iso {name}"), &frame, &expected);
    }
    // Above the field's maximum nothing is drawn.
    let scene = scene(&cameras()[0].1, serde_json::json!([[1000.0, 1.0, 1.0, 1.0, 1.0]]));
    let (frame, _) = cpu.render(&scene, &volume, None, &Cancel::new()).unwrap();
    assert!(
        frame.rgba.chunks(4).all(|p| p == [13, 13, 26, 255]),
        "a level above the maximum draws nothing"
    );
    assert!(frame.depth.unwrap().iter().all(|d| d.is_infinite()));
}

#[test]
fn bad_levels_are_refused_naming_the_field() {
    let base = serde_json::json!({"width": 8, "height": 8, "camera": cameras()[0].1,
        "transfer_function": {"colors": [[0, 1, 1, 1]], "opacity": [[0, 0], [1, 1]]}});
    let refusal = |extra: serde_json::Value| {
        let mut request = base.clone();
        for (key, value) in extra.as_object().unwrap() {
            request[key] = value.clone();
        }
        let request: ImageRequest = serde_json::from_value(request).unwrap();
        match request.to_scene([51, 45, 37]) {
            Err(RenderError::Request(why)) => why,
            other => panic!("{extra} was accepted: {other:?}"),
        }
    };
    let nine: Vec<[f64; 5]> = (0..9).map(|i| [i as f64, 1.0, 1.0, 1.0, 1.0]).collect();
    assert!(refusal(serde_json::json!({"mode": "iso", "iso": {"levels": nine}})).contains("1 to 8"));
    assert!(refusal(serde_json::json!({"mode": "iso", "iso": {"levels": []}})).contains("1 to 8"));
    assert!(refusal(serde_json::json!({"mode": "iso", "iso": {"levels": [[1, 2, 0, 0, 1]]}}))
        .contains("iso.levels[0]"));
    assert!(refusal(serde_json::json!({"mode": "iso"})).contains("needs iso.levels"));
    assert!(refusal(serde_json::json!({"iso": {"levels": [[1, 1, 1, 1, 1]]}})).contains("mode"));
    // NaN cannot be written in JSON; a level of 1e400 parses as infinity.
    let infinite: Result<ImageRequest, _> = serde_json::from_str(&format!(
        "{{\"width\": 8, \"height\": 8, \"mode\": \"iso\", \"iso\": {{\"levels\": [[1e400, 1, 1, 1, 1]]}}, \"camera\": {}, \"transfer_function\": {{\"colors\": [[0, 1, 1, 1]], \"opacity\": [[0, 0]]}}}}",
        cameras()[0].1
    ));
    if let Ok(request) = infinite {
        assert!(request.to_scene([51, 45, 37]).is_err());
    }
}
