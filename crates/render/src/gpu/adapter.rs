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
/// adapter at all), without creating a device.
pub fn hardware_adapter() -> Option<String> {
    let adapter = pick_adapter().ok()?;
    let info = adapter.get_info();
    (info.device_type != wgpu::DeviceType::Cpu)
        .then(|| format!("{} ({:?})", info.name, info.backend))
}
