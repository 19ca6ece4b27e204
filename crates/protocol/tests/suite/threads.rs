//! Every thread the plugin starts is named `cvol-…`, so that an operator reading a host's
//! threads (`top -H`, `/proc/PID/task`) can tell them from the host's own: an unnamed thread
//! takes its creator's name, which inside CARTA is `carta_backend`.

use std::collections::HashMap;

use serde_json::json;

use crate::common;

use common::Harness;

/// This process's threads: id → name.
fn threads() -> HashMap<String, String> {
    std::fs::read_dir("/proc/self/task")
        .unwrap()
        .map(|entry| {
            let task = entry.unwrap().path();
            let name = std::fs::read_to_string(task.join("comm")).unwrap_or_default();
            (task.file_name().unwrap().to_string_lossy().into_owned(), name.trim().to_string())
        })
        .collect()
}

#[test]
fn every_thread_the_service_starts_is_named() {
    crate::own_process::in_own_process(
        "threads::every_thread_the_service_starts_is_named",
        every_thread_the_service_starts_is_named_alone,
    );
}

fn every_thread_the_service_starts_is_named_alone() {
    let before = threads();
    // The CPU ray caster, as on a node without a GPU (wgpu's drivers start threads of their own).
    let mut harness =
        Harness::with_renderer(cube::Shape3::new(40, 30, 20), render::RendererChoice::Cpu);
    // A select, a stream (rayon's pool encodes it) and a still (the renderer's threads draw it).
    harness.reply(json!({"type": "FileSelect", "file": "cube.fits", "request_id": 1}));
    let frames =
        harness.reply(json!({"type": "Volume", "request_id": 2, "level": {"xy": 1, "z": 1}}));
    assert_eq!(frames.last().unwrap().0["type"], "VolumeDone");
    let frames = harness.reply(json!({
        "type": "Image", "request_id": 3, "width": 64, "height": 48, "format": "png",
        "camera": {"position": [120, -80, 60], "focal_point": [20, 15, 10], "view_up": [0, 0, 1]},
        "transfer_function": {"colors": [[0, 1, 1, 1]], "opacity": [[1, 0], [5, 0.9]]}
    }));
    assert_eq!(frames.last().unwrap().0["type"], "Image");
    let started: Vec<String> = threads()
        .into_iter()
        .filter(|(id, _)| !before.contains_key(id))
        .map(|(_, name)| name)
        .collect();
    assert!(
        started.iter().any(|name| name.starts_with("cvol-rayon")),
        "rayon's pool did not start, or under another name: {started:?}"
    );
    let unnamed: Vec<&String> = started.iter().filter(|name| !name.starts_with("cvol-")).collect();
    assert!(
        unnamed.is_empty(),
        "threads the service started without a cvol- name: {unnamed:?} (all: {started:?})"
    );
}
