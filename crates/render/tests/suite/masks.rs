//! A source finder's mask in the still: the CPU ray caster against the CPU reference with the
//! sources in their colours, inside the transfer function's colours, hidden, and in MIP; the
//! colour at a source's projected centre is its own, a hidden source leaves the background, and
//! a mask without labels is refused.

use crate::common;

use std::sync::Arc;

use common::{cameras, noise};
use ndarray::Array3;
use render::labels::label_colour;
use render::reference::render as reference;
use render::{Cancel, CpuRenderer, LabelVolume, LevelVolume, RenderError, Scene};

const DIMS: (usize, usize, usize) = (37, 45, 51);
const SOURCES: [([f32; 3], f32, u32); 2] =
    [([30.0, 15.0, 20.0], 5.5, 5), ([14.0, 30.0, 12.0], 4.5, 1000)];

/// Noise with two sources, and a mask labelling a sphere around each.
pub(crate) fn cube() -> (Array3<f32>, Array3<u32>) {
    let distance2 = |(z, y, x): (usize, usize, usize), centre: [f32; 3]| {
        (x as f32 - centre[0]).powi(2)
            + (y as f32 - centre[1]).powi(2)
            + (z as f32 - centre[2]).powi(2)
    };
    let values = Array3::from_shape_fn(DIMS, |(z, y, x)| {
        let sources: f32 =
            SOURCES.iter().map(|&(c, _, _)| 9.0 * (-distance2((z, y, x), c) / 12.0).exp()).sum();
        noise(x, y, z, 3) + sources
    });
    let labels = Array3::from_shape_fn(DIMS, |at| {
        SOURCES
            .iter()
            .find(|&&(c, r, _)| distance2(at, c) <= r * r)
            .map_or(0, |&(_, _, label)| label)
    });
    (values, labels)
}

pub(crate) fn masked_scene(
    camera: serde_json::Value,
    extra: serde_json::Value,
    labels: &Arc<LabelVolume>,
) -> Scene {
    let mut scene = common::scene(camera, extra);
    scene.labels = Some(Arc::clone(labels));
    scene
}

/// The ways a mask is shown that the ray casters are judged on.
pub(crate) fn styles() -> Vec<(&'static str, serde_json::Value)> {
    vec![
        ("labels", serde_json::json!({"mask": {"style": "labels"}})),
        ("inside, nothing else", serde_json::json!({"mask": {"style": "inside", "dim": 0}})),
        ("one hidden", serde_json::json!({"mask": {"hidden": [1000], "dim": 0.3}})),
        ("mip", serde_json::json!({"mode": "mip", "mask": {"style": "labels"}})),
        ("mip, one hidden", serde_json::json!({"mode": "mip", "mask": {"hidden": [5]}})),
        ("cropped", serde_json::json!({"mask": {}, "crop": [10, 40, 5, 45, 0, 30]})),
    ]
}

#[test]
fn masked_frames_match_the_reference_within_40_db() {
    let cpu = CpuRenderer::shared();
    let (values, labels) = cube();
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
    let labels = Arc::new(LabelVolume::new(labels.view()));
    for (camera_name, camera) in cameras() {
        for (style, extra) in styles() {
            let scene = masked_scene(camera.clone(), extra, &labels);
            let expected = reference(&scene, &volume, 0.05);
            let (frame, _) = cpu.render(&scene, &volume, None, &Cancel::new()).unwrap();
            let what = format!("cpu mask {style}, {camera_name}");
            common::assert_within_40_db(&what, &frame, &expected);
        }
    }
}

#[test]
fn a_source_shows_in_its_colour_and_a_hidden_one_not_at_all() {
    let cpu = CpuRenderer::shared();
    let (values, labels) = cube();
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
    let labels = Arc::new(LabelVolume::new(labels.view()));
    // Looking down z at source 5: its centre projects to the middle of the frame.
    let camera = serde_json::json!({"position": [30, 15, 120], "focal_point": [30, 15, 20], "view_up": [0, 1, 0], "view_angle": 20});
    let centre = |scene: &Scene| {
        let (frame, _) = cpu.render(scene, &volume, None, &Cancel::new()).unwrap();
        let index = ((frame.height / 2 * frame.width + frame.width / 2) * 4) as usize;
        [0, 1, 2].map(|c| f32::from(frame.rgba[index + c]) / 255.0)
    };
    let opaque = serde_json::json!({"colors": [[0, 1, 1, 1]], "opacity": [[1.5, 0], [6, 1]]});
    let shown = centre(&masked_scene(
        camera.clone(),
        serde_json::json!({"transfer_function": opaque, "mask": {"dim": 0}}),
        &labels,
    ));
    let want = label_colour(5);
    for c in 0..3 {
        assert!(
            (shown[c] - want[c]).abs() < 0.03,
            "source 5 at the centre: {shown:?}, its colour {want:?}"
        );
    }
    let hidden = centre(&masked_scene(
        camera.clone(),
        serde_json::json!({"transfer_function": opaque, "mask": {"dim": 0, "hidden": [5]}}),
        &labels,
    ));
    let background = [0.05, 0.05, 0.1];
    for c in 0..3 {
        assert!((hidden[c] - background[c]).abs() < 0.01, "hidden source 5: {hidden:?}");
    }
    let plain =
        centre(&common::scene(camera.clone(), serde_json::json!({"transfer_function": opaque})));
    assert!(
        plain.iter().all(|&c| c > 0.9),
        "without a mask the transfer function's white: {plain:?}"
    );

    // A mask asked for without its labels, or with labels of another box, is refused.
    let bare = common::scene(camera.clone(), serde_json::json!({"mask": {}}));
    let refused = cpu.render(&bare, &volume, None, &Cancel::new()).unwrap_err();
    assert!(
        matches!(&refused, RenderError::Request(why) if why.contains("without a mask")),
        "{refused}"
    );
    let small = Arc::new(LabelVolume::new(Array3::<u32>::zeros((2, 2, 2)).view()));
    let wrong = masked_scene(camera, serde_json::json!({"mask": {}}), &small);
    let refused = cpu.render(&wrong, &volume, None, &Cancel::new()).unwrap_err();
    assert!(refused.to_string().contains("labels of [2, 2, 2] voxels"), "{refused}");
}
