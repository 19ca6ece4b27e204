//! Which GPU the renderer runs on.

use crate::error::{RenderError, Result};

/// The adapter to render with. `CVOL_GPU_BACKEND` (`vulkan` or `gl`) restricts the choice;
/// otherwise a hardware GPU on either backend comes first, then Mesa's software renderers with
/// llvmpipe through GL before lavapipe through Vulkan: Mesa 22.3's lavapipe (Debian 12's) loses
/// about 0.4 MiB to malloc in every dispatch of this shader and never frees it (measured with
/// heaptrack: the allocations come from its JIT code), which a long-running server cannot
/// afford; llvmpipe runs the same shader at the same speed without the loss.
pub(super) fn pick_adapter() -> Result<wgpu::Adapter> {
    let requested = std::env::var("CVOL_GPU_BACKEND").ok();
    let backends = match requested.as_deref().map(str::to_ascii_lowercase).as_deref() {
        None | Some("") => wgpu::Backends::VULKAN | wgpu::Backends::GL,
        Some("vulkan") => wgpu::Backends::VULKAN,
        Some("gl") => wgpu::Backends::GL,
        Some(other) => {
            return Err(RenderError::Gpu(format!(
                "CVOL_GPU_BACKEND={other:?}: expected \"vulkan\" or \"gl\""
            )))
        }
    };
    let mut descriptor = wgpu::InstanceDescriptor::new_without_display_handle();
    descriptor.backends = backends;
    let instance = wgpu::Instance::new(descriptor);
    let adapters = pollster::block_on(instance.enumerate_adapters(backends));
    let rank = |adapter: &wgpu::Adapter| {
        let info = adapter.get_info();
        let kind = match info.device_type {
            wgpu::DeviceType::DiscreteGpu => 0,
            wgpu::DeviceType::IntegratedGpu => 1,
            wgpu::DeviceType::VirtualGpu | wgpu::DeviceType::Other => 2,
            wgpu::DeviceType::Cpu => 3,
        };
        let backend = match (info.device_type, info.backend) {
            (wgpu::DeviceType::Cpu, wgpu::Backend::Gl) => 0,
            (wgpu::DeviceType::Cpu, _) => 1,
            (_, wgpu::Backend::Vulkan) => 0,
            _ => 1,
        };
        (kind, backend)
    };
    adapters.into_iter().min_by_key(rank).ok_or_else(|| {
        RenderError::Gpu(format!(
            "no {} adapter (install mesa-vulkan-drivers and libegl-mesa0 for Mesa's software renderers)",
            requested.as_deref().unwrap_or("Vulkan or GL")
        ))
    })
}

/// The adapter's name when it is a hardware GPU (`None` for Mesa's software renderers or no
/// adapter at all), without creating a device. Where no GPU driver's device node exists, no
/// adapter can be hardware and wgpu is not asked: asking loads Mesa's software drivers (LLVM,
/// EGL, the Vulkan loader and its drivers) into the process only to learn that, and there they
/// stay, with their exit handlers, in CARTA's backend on its usual GPU-less node.
pub fn hardware_adapter() -> Option<String> {
    if !has_gpu_device_node() {
        return None;
    }
    let adapter = pick_adapter().ok()?;
    let info = adapter.get_info();
    (info.device_type != wgpu::DeviceType::Cpu)
        .then(|| format!("{} ({:?})", info.name, info.backend))
}

/// True when this machine has a GPU driver's device node (see [`hardware_adapter`]).
pub fn has_gpu_device_node() -> bool {
    gpu_device_node_present(std::path::Path::new("/dev"))
}

/// True when `dev` holds a node a GPU driver serves: a DRM render or card node (`dri/renderD…`,
/// `dri/card…`: Mesa's hardware drivers, AMD's, Intel's, NVIDIA's with nvidia-drm), NVIDIA's own
/// (`nvidia0`…), or WSL's GPU (`dxg`). Containers given a GPU get these nodes too.
fn gpu_device_node_present(dev: &std::path::Path) -> bool {
    let names = |folder: &std::path::Path| -> Vec<String> {
        std::fs::read_dir(folder)
            .map(|entries| {
                entries.flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect()
            })
            .unwrap_or_default()
    };
    let numbered = |name: &str, prefix: &str| {
        name.strip_prefix(prefix)
            .is_some_and(|rest| !rest.is_empty() && rest.bytes().all(|b| b.is_ascii_digit()))
    };
    names(&dev.join("dri")).iter().any(|n| numbered(n, "renderD") || numbered(n, "card"))
        || names(dev).iter().any(|n| numbered(n, "nvidia") || n == "dxg")
}

#[cfg(test)]
mod tests {
    use super::gpu_device_node_present;

    #[test]
    fn device_nodes_of_gpu_drivers_are_recognised() {
        let dev = tempfile::tempdir().unwrap();
        let touch = |name: &str| {
            let path = dev.path().join(name);
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(path, b"").unwrap();
        };
        // What a GPU-less node has: nothing of a GPU driver's.
        touch("null");
        touch("nvidiactl-not-a-device");
        touch("nvidia-uvm");
        touch("dri/by-path");
        assert!(!gpu_device_node_present(dev.path()));
        for node in ["dri/renderD128", "dri/card0", "nvidia0", "dxg"] {
            let with = tempfile::tempdir().unwrap();
            let path = with.path().join(node);
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(&path, b"").unwrap();
            assert!(gpu_device_node_present(with.path()), "{node}");
        }
        assert!(!gpu_device_node_present(&dev.path().join("absent")));
    }
}
