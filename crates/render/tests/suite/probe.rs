//! The automatic renderer choice on a machine without a GPU: the CPU ray caster, decided
//! without loading any graphics driver into the process (its own process: another test of the
//! same binary could have loaded one).

use render::{Renderer, RendererChoice};

/// The graphics libraries a wgpu probe maps into the process.
fn graphics_libraries_loaded() -> Vec<String> {
    let maps = std::fs::read_to_string("/proc/self/maps").unwrap();
    let mut found: Vec<String> = maps
        .lines()
        .filter_map(|line| line.split_whitespace().nth(5))
        .filter(|path| {
            ["libEGL", "libvulkan", "libLLVM", "libGLX"].iter().any(|l| path.contains(l))
        })
        .map(String::from)
        .collect();
    found.sort();
    found.dedup();
    found
}

#[test]
fn auto_without_a_gpu_device_loads_no_graphics_driver() {
    crate::own_process::in_own_process(
        "probe::auto_without_a_gpu_device_loads_no_graphics_driver",
        auto_without_a_gpu_device_loads_no_graphics_driver_alone,
    );
}

fn auto_without_a_gpu_device_loads_no_graphics_driver_alone() {
    assert!(graphics_libraries_loaded().is_empty(), "loaded before the probe");
    let renderer = Renderer::shared(RendererChoice::Auto, 1 << 30).unwrap();
    if render::gpu::has_gpu_device_node() {
        eprintln!("this machine has a GPU device node: the probe asks wgpu, as it should");
        return;
    }
    assert!(!renderer.is_gpu(), "{}", renderer.name());
    assert_eq!(graphics_libraries_loaded(), Vec::<String>::new());
    // The GPU asked for by name still works (on Mesa's software renderers here).
    if std::env::var_os("CVOL_REQUIRE_GPU").is_some() {
        let gpu = Renderer::shared(RendererChoice::Gpu, 1 << 30).unwrap();
        assert!(gpu.is_gpu());
        assert!(!graphics_libraries_loaded().is_empty());
    }
}
