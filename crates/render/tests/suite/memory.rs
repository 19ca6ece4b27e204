//! Frames must not cost memory that stays: a server renders for weeks. In a process of its own
//! (`own_process`), so that no other test allocates in it while it measures.
//!
//! This caught Mesa 22.3's lavapipe losing about 0.4 MiB in every dispatch of the ray caster,
//! which is why software rendering goes through llvmpipe's GL driver (see `pick_adapter`).

use ndarray::Array3;
use render::{GpuRenderer, ImageRequest, LevelVolume};

fn resident_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let kib: f64 = status
        .lines()
        .find_map(|line| line.strip_prefix("VmRSS:"))
        .and_then(|rest| rest.split_whitespace().next()?.parse().ok())
        .unwrap();
    kib / 1024.0
}

#[test]
fn repeated_frames_keep_memory_flat() {
    crate::own_process::in_own_process(
        "memory::repeated_frames_keep_memory_flat",
        repeated_frames_keep_memory_flat_alone,
    );
}

fn repeated_frames_keep_memory_flat_alone() {
    let renderer = match GpuRenderer::shared() {
        Ok(renderer) => renderer,
        Err(error) => {
            assert!(std::env::var_os("CVOL_REQUIRE_GPU").is_none(), "CVOL_REQUIRE_GPU: {error}");
            eprintln!("no GPU adapter ({error}): not run");
            return;
        }
    };
    let values = Array3::from_shape_fn((40, 50, 60), |(z, y, x)| {
        let r2 = (x as f32 - 30.0).powi(2) + (y as f32 - 25.0).powi(2) + (z as f32 - 20.0).powi(2);
        if x == 7 && y == 9 {
            f32::NAN
        } else {
            (-r2 / 150.0).exp()
        }
    });
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0; 3] };
    let request: ImageRequest = serde_json::from_value(serde_json::json!({
        "type": "Image", "width": 96, "height": 80,
        "camera": {"position": [160, -90, 120], "focal_point": [30, 25, 20], "view_up": [0, 0, 1], "view_angle": 30},
        "transfer_function": {"colors": [[0, 0, 0, 1], [1, 1, 1, 1]], "opacity": [[0.1, 0], [1, 0.6]]}
    }))
    .unwrap();
    let scene = request.to_scene([60, 50, 40]).unwrap();
    let key =
        Some(render::VolumeKey { data: 77, xy: 1, z: 1, start: [0; 3], extent: [60, 50, 40] });
    let render = |frames: usize| {
        for _ in 0..frames {
            renderer.render(&scene, &volume, key).unwrap();
        }
    };
    // Warm-up: the pipeline, the texture, the allocator's pools.
    render(100);
    let before = resident_mib();
    render(400);
    let grown = resident_mib() - before;
    // The lavapipe loss was ~160 MiB over these frames; allocator noise is a few MiB.
    assert!(grown < 24.0, "{grown:.1} MiB more after 400 frames on {}", renderer.adapter);
}
