//! Which ray caster draws a process's frames: the wgpu one on a hardware GPU, the native CPU one
//! everywhere else (where wgpu would run on Mesa's software rasterisers, several times slower
//! on the scenes astronomers make; see docs/benchmarks.md). Built without the `gpu` feature,
//! the CPU one always, and asking for the GPU is an error that says so. A GPU device lost
//! before or during a frame is survived: that frame and every later one are drawn by the CPU
//! ray caster, said once in the log.

use std::sync::Arc;
#[cfg(feature = "gpu")]
use std::sync::Once;

use crate::cpu::{Cancel, CpuRenderer};
#[cfg(feature = "gpu")]
use crate::error::RenderError;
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

/// What draws a frame: the wgpu ray caster, or the CPU one (also in place of a lost GPU).
enum Drawing {
    #[cfg(feature = "gpu")]
    Gpu(Arc<GpuRenderer>),
    Cpu(Arc<CpuRenderer>),
}

/// The log says once per process that stills moved to the CPU.
#[cfg(feature = "gpu")]
static FALLBACK_SAID: Once = Once::new();

#[cfg(feature = "gpu")]
fn fall_back_to_cpu(gpu: &GpuRenderer, why: &str) -> Arc<CpuRenderer> {
    let cpu = CpuRenderer::shared();
    FALLBACK_SAID.call_once(|| {
        tracing::error!(
            "the GPU ({}) was lost ({why}): stills are drawn by the CPU ray caster from now on",
            gpu.adapter
        );
        cpu.set_budget(gpu.texture_budget());
    });
    cpu
}

impl Renderer {
    /// What draws now: the GPU until its device is lost, then the CPU ray caster.
    fn drawing(&self) -> Drawing {
        match self {
            #[cfg(feature = "gpu")]
            Renderer::Gpu(gpu) => match gpu.lost() {
                None => Drawing::Gpu(Arc::clone(gpu)),
                Some(why) => {
                    gpu.drop_lost_textures();
                    Drawing::Cpu(fall_back_to_cpu(gpu, &why))
                }
            },
            Renderer::Cpu(cpu) => Drawing::Cpu(Arc::clone(cpu)),
        }
    }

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
        let cpu = |cpu: &CpuRenderer| format!("CPU ray caster ({} threads)", cpu.threads());
        match (self, self.drawing()) {
            #[cfg(feature = "gpu")]
            (_, Drawing::Gpu(gpu)) => format!("wgpu ({})", gpu.adapter),
            #[cfg(feature = "gpu")]
            (Renderer::Gpu(gpu), Drawing::Cpu(fallback)) => {
                format!("{} in place of the lost GPU {}", cpu(&fallback), gpu.adapter)
            }
            (_, Drawing::Cpu(drawing)) => cpu(&drawing),
        }
    }

    fn set_budget(&self, bytes: u64) {
        match self {
            #[cfg(feature = "gpu")]
            Renderer::Gpu(gpu) => gpu.set_texture_budget(bytes),
            Renderer::Cpu(cpu) => cpu.set_budget(bytes),
        }
    }

    /// Drops every volume kept of the data `data` (the caller's id, as in [`VolumeKey`]): its
    /// owner closed it and nothing can draw it again. Both ray casters are asked, since the CPU
    /// one draws in place of a lost GPU and for levels past its texture limit. Returns the
    /// bytes that went.
    pub fn forget(&self, data: u64) -> u64 {
        let shared_cpu = CpuRenderer::shared_if_made();
        let mut bytes = match self {
            #[cfg(feature = "gpu")]
            Renderer::Gpu(gpu) => gpu.forget(data),
            Renderer::Cpu(cpu) if shared_cpu.as_ref().is_some_and(|s| Arc::ptr_eq(s, cpu)) => 0,
            Renderer::Cpu(cpu) => cpu.forget(data),
        };
        if let Some(cpu) = shared_cpu {
            bytes += cpu.forget(data);
        }
        bytes
    }

    /// Bytes kept of the data `data`, in both ray casters (see [`Renderer::forget`]).
    pub fn cached_bytes_of(&self, data: u64) -> u64 {
        let shared_cpu = CpuRenderer::shared_if_made();
        let mut bytes = match self {
            #[cfg(feature = "gpu")]
            Renderer::Gpu(gpu) => gpu.cached_bytes_of(data),
            Renderer::Cpu(cpu) if shared_cpu.as_ref().is_some_and(|s| Arc::ptr_eq(s, cpu)) => 0,
            Renderer::Cpu(cpu) => cpu.cached_bytes_of(data),
        };
        if let Some(cpu) = shared_cpu {
            bytes += cpu.cached_bytes_of(data);
        }
        bytes
    }

    /// The CPU ray caster, when the wgpu one would draw `scene` but it is a plane
    /// ([`crate::plane`]: one sample a pixel, drawn by one rule wherever it is drawn).
    fn cpu_instead(&self, scene: &Scene) -> Option<Arc<CpuRenderer>> {
        let on_gpu = !matches!(self, Renderer::Cpu(_));
        (on_gpu && crate::plane::is_plane(scene)).then(CpuRenderer::shared)
    }

    /// True while the wgpu ray caster draws (false once its device was lost).
    pub fn is_gpu(&self) -> bool {
        !matches!(self.drawing(), Drawing::Cpu(_))
    }

    /// True when a volume of `dims` voxels can be drawn (texture limits, budget).
    pub fn can_hold(&self, dims: [usize; 3]) -> bool {
        match self.drawing() {
            #[cfg(feature = "gpu")]
            Drawing::Gpu(gpu) => gpu.can_hold(dims),
            Drawing::Cpu(cpu) => cpu.can_hold(dims),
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
        if let Some(cpu) = self.cpu_instead(scene) {
            return cpu.render_cached(scene, key, cancel);
        }
        match self.drawing() {
            #[cfg(feature = "gpu")]
            Drawing::Gpu(gpu) => {
                let factors = [key.xy, key.xy, key.z];
                match gpu.render_cached(&scene.unshared(), key, factors, key.start) {
                    // Lost during the frame: the CPU ray caster has no texture of it, so the
                    // caller reads the volume and draws it there.
                    Err(RenderError::DeviceLost(why)) => {
                        fall_back_to_cpu(&gpu, &why).render_cached(scene, key, cancel)
                    }
                    drawn => drawn,
                }
            }
            Drawing::Cpu(cpu) => cpu.render_cached(scene, key, cancel),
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
        if let Some(cpu) = self.cpu_instead(scene) {
            return cpu.render(scene, volume, key, cancel);
        }
        match self.drawing() {
            #[cfg(feature = "gpu")]
            Drawing::Gpu(gpu) => match gpu.render(&scene.unshared(), volume, key) {
                // Lost before or during the frame: this frame too is drawn, on the CPU.
                Err(RenderError::DeviceLost(why)) => {
                    fall_back_to_cpu(&gpu, &why).render(scene, volume, key, cancel)
                }
                drawn => drawn,
            },
            Drawing::Cpu(cpu) => cpu.render(scene, volume, key, cancel),
        }
    }
}
