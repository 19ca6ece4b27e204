//! Which ray caster draws a process's frames: the wgpu one on a hardware GPU, the native CPU one
//! everywhere else (where wgpu would run on Mesa's software rasterisers, several times slower
//! on the scenes astronomers make; see docs/benchmarks.md). Built without the `gpu` feature,
//! the CPU one always, and asking for the GPU is an error that says so.

use std::sync::Arc;

use crate::cpu::{Cancel, CpuRenderer};
use crate::error::Result;
use crate::frame::{Frame, Timings, VolumeKey};
#[cfg(feature = "gpu")]
use crate::gpu::GpuRenderer;
use crate::request::Scene;
use crate::volume::LevelVolume;

/// The ray caster a host asked for.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RendererChoice {
    /// wgpu where the adapter is a hardware GPU, else the CPU ray caster.
    #[default]
    Auto,
    /// The CPU ray caster.
    Cpu,
    /// wgpu on whatever adapter there is (a software one included).
    Gpu,
}

impl std::str::FromStr for RendererChoice {
    type Err = String;

    fn from_str(text: &str) -> std::result::Result<Self, String> {
        match text {
            "auto" | "" => Ok(Self::Auto),
            "cpu" => Ok(Self::Cpu),
            "gpu" => Ok(Self::Gpu),
            other => Err(format!("renderer {other:?}: expected \"auto\", \"cpu\" or \"gpu\"")),
        }
    }
}

/// The process's ray caster.
#[derive(Clone)]
pub enum Renderer {
    /// wgpu.
    #[cfg(feature = "gpu")]
    Gpu(Arc<GpuRenderer>),
    /// The native CPU ray caster.
    Cpu(Arc<CpuRenderer>),
}

impl Renderer {
    /// The process's renderer of `choice`, keeping at most `budget` bytes of volumes.
    pub fn shared(choice: RendererChoice, budget: u64) -> Result<Renderer> {
        let renderer = match choice {
            RendererChoice::Cpu => Renderer::Cpu(CpuRenderer::shared()),
            #[cfg(feature = "gpu")]
            RendererChoice::Gpu => Renderer::Gpu(GpuRenderer::shared()?),
            #[cfg(feature = "gpu")]
            RendererChoice::Auto if crate::gpu::hardware_adapter().is_some() => {
                Renderer::Gpu(GpuRenderer::shared()?)
            }
            #[cfg(not(feature = "gpu"))]
            RendererChoice::Gpu => {
                return Err(crate::RenderError::Gpu(
                    "this build has no GPU renderer (built without the `gpu` feature)".into(),
                ))
            }
            RendererChoice::Auto => Renderer::Cpu(CpuRenderer::shared()),
        };
        renderer.set_budget(budget);
        Ok(renderer)
    }

    /// What draws, for logs and replies.
    pub fn name(&self) -> String {
        match self {
            #[cfg(feature = "gpu")]
            Renderer::Gpu(gpu) => format!("wgpu ({})", gpu.adapter),
            Renderer::Cpu(cpu) => format!("CPU ray caster ({} threads)", cpu.threads()),
        }
    }

    fn set_budget(&self, bytes: u64) {
        match self {
            #[cfg(feature = "gpu")]
            Renderer::Gpu(gpu) => gpu.set_texture_budget(bytes),
            Renderer::Cpu(cpu) => cpu.set_budget(bytes),
        }
    }

    /// True for the wgpu ray caster.
    pub fn is_gpu(&self) -> bool {
        !matches!(self, Renderer::Cpu(_))
    }

    /// True when a volume of `dims` voxels can be drawn (texture limits, budget).
    pub fn can_hold(&self, dims: [usize; 3]) -> bool {
        match self {
            #[cfg(feature = "gpu")]
            Renderer::Gpu(gpu) => gpu.can_hold(dims),
            Renderer::Cpu(cpu) => cpu.can_hold(dims),
        }
    }

    /// Renders from the volume cached under `key`, or `None` when it is not cached. A GPU
    /// frame, milliseconds long on hardware, is not cancelled once started.
    pub fn render_cached(
        &self,
        scene: &Scene,
        key: VolumeKey,
        cancel: &Cancel,
    ) -> Result<Option<(Frame, Timings)>> {
        match self {
            #[cfg(feature = "gpu")]
            Renderer::Gpu(gpu) => {
                let factors = [key.xy, key.xy, key.z];
                gpu.render_cached(scene, key, factors, key.start)
            }
            Renderer::Cpu(cpu) => cpu.render_cached(scene, key, cancel),
        }
    }

    /// Renders `scene` from `volume`, kept under `key`.
    pub fn render(
        &self,
        scene: &Scene,
        volume: &LevelVolume,
        key: Option<VolumeKey>,
        cancel: &Cancel,
    ) -> Result<(Frame, Timings)> {
        match self {
            #[cfg(feature = "gpu")]
            Renderer::Gpu(gpu) => gpu.render(scene, volume, key),
            Renderer::Cpu(cpu) => cpu.render(scene, volume, key, cancel),
        }
    }
}
