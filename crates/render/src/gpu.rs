//! The wgpu ray caster: one headless device per process (a hardware GPU on Vulkan or GL where
//! there is one, else Mesa's llvmpipe through GL, else its lavapipe through Vulkan: see
//! [`pick_adapter`]), shared by every caller, and a cache of volume
//! textures so consecutive frames of the same volume upload nothing.
//!
//! The volume is an `R32Float` 3-D texture. Where the device can filter it (lavapipe can), it
//! holds the values with NaN zeroed beside an `R8` NaN mask, and a sample is three fetches (the
//! nearest mask texel, the filtered mask and the filtered value); elsewhere (GL) the eight
//! corners are loaded one by one. Composite and MIP frames have a pipeline each. Per 4³ block
//! the shader gets what lets it skip: for composite frames the Chebyshev distance
//! to the nearest block the transfer function can show, for MIP the block's maximum. The
//! transfer function travels as a lookup table of colour and (step-corrected) opacity sampled at
//! [`LUT_ENTRIES`] values between its first and last point, interpolated linearly in the shader.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use wgpu::util::DeviceExt;

use crate::error::{RenderError, Result};
use crate::reference::{world_bounds, world_step, Frame};
use crate::request::{RenderMode, Scene};
use crate::volume::LevelVolume;

/// Entries of the transfer-function lookup table.
pub const LUT_ENTRIES: usize = 1024;
/// Edge of an empty-space-skipping block, in texels (the shader's `SKIP_BLOCK`). 4 makes the
/// benchmark's threshold frame 15–20 % faster than 8 and 16 a third slower; smaller blocks
/// cost memory (two floats per block) and time when the transfer function changes (the
/// distance field is recomputed).
pub const SKIP_BLOCK: usize = 4;

/// Keep in sync with `Params` in raycast.wgsl: 15 rows of 16 bytes.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    eye: [f32; 4],
    forward: [f32; 4],
    right: [f32; 4],
    up: [f32; 4],
    low: [f32; 4],
    high: [f32; 4],
    spacing: [f32; 4],
    factors: [f32; 4],
    origin: [f32; 4],
    background: [f32; 4],
    projection: [f32; 4],
    lut_range: [f32; 4],
    size: [u32; 4],
    dims: [u32; 4],
    grid: [u32; 4],
}

const _: () = assert!(std::mem::size_of::<Params>() == 15 * 16);

/// The value range of each [`SKIP_BLOCK`]³ block of a volume, over the block and a one-texel
/// apron (every texel a sample inside the block can interpolate from), NaN left out.
pub struct BlockRanges {
    /// Blocks along x, y, z.
    pub grid: [usize; 3],
    /// Smallest finite value per block (+Inf when none), x fastest.
    pub min: Vec<f32>,
    /// Largest finite value per block (-Inf when none).
    pub max: Vec<f32>,
}

impl BlockRanges {
    /// The ranges of `values` (`[z][y][x]`).
    pub fn of(values: ndarray::ArrayView3<f32>) -> Self {
        use rayon::prelude::*;
        let (nz, ny, nx) = values.dim();
        let grid = [nx.div_ceil(SKIP_BLOCK), ny.div_ceil(SKIP_BLOCK), nz.div_ceil(SKIP_BLOCK)];
        let standard = values.as_standard_layout();
        let data = standard.as_slice().expect("standard layout");
        // The texels a block's samples can read: the block and one texel either side.
        let span = |block: usize, extent: usize| {
            block * SKIP_BLOCK - (block > 0) as usize..((block + 1) * SKIP_BLOCK + 1).min(extent)
        };
        // `f32::min` and `max` return the other operand for NaN, so NaN is left out.
        let widen = |(low, high): (f32, f32), (a, b): (f32, f32)| (low.min(a), high.max(b));
        const EMPTY: (f32, f32) = (f32::INFINITY, f32::NEG_INFINITY);
        // One layer of blocks per task. Each plane it spans is reduced along x (contiguous
        // rows) into per-row block windows, those along y into the layer: with 4³ blocks every
        // voxel is read about (6/4)² times, row by row, instead of (6/4)³ times in short runs.
        let layers: Vec<Vec<(f32, f32)>> = (0..grid[2])
            .into_par_iter()
            .map(|bz| {
                let mut layer = vec![EMPTY; grid[0] * grid[1]];
                let mut rows = vec![EMPTY; ny * grid[0]];
                for z in span(bz, nz) {
                    for y in 0..ny {
                        let row = &data[(z * ny + y) * nx..][..nx];
                        for bx in 0..grid[0] {
                            rows[y * grid[0] + bx] =
                                row[span(bx, nx)].iter().fold(EMPTY, |r, &v| widen(r, (v, v)));
                        }
                    }
                    for by in 0..grid[1] {
                        let cells = &mut layer[by * grid[0]..][..grid[0]];
                        for y in span(by, ny) {
                            for (cell, &row) in cells.iter_mut().zip(&rows[y * grid[0]..]) {
                                *cell = widen(*cell, row);
                            }
                        }
                    }
                }
                layer
            })
            .collect();
        let ranges = layers.concat();
        Self {
            grid,
            min: ranges.iter().map(|r| r.0).collect(),
            max: ranges.iter().map(|r| r.1).collect(),
        }
    }

    /// 1 for each block where some sample can be visible under a transfer function whose
    /// opacity is zero outside the open interval `visible` (`None`: zero everywhere).
    pub fn occupancy(&self, visible: Option<(f64, f64)>) -> Vec<u32> {
        match visible {
            None => vec![0; self.min.len()],
            Some((low, high)) => self
                .min
                .iter()
                .zip(&self.max)
                .map(|(&min, &max)| u32::from((max as f64) > low && (min as f64) < high))
                .collect(),
        }
    }

    /// For each block, its Chebyshev distance in blocks to the nearest block [`occupancy`]
    /// flags (0 for a flagged block; [`FAR`] when none is flagged): every block closer than
    /// that is empty, so a ray can leave the whole cube of them in one jump instead of one
    /// block at a time. Two raster passes of a chamfer with unit weights over the 26
    /// neighbours give the exact L∞ distance.
    ///
    /// [`occupancy`]: BlockRanges::occupancy
    pub fn empty_distance(&self, visible: Option<(f64, f64)>) -> Vec<u32> {
        let [nx, ny, nz] = self.grid;
        // The grid with a border of FAR on every side, so that no neighbour needs a bounds
        // check: with the 128³ blocks of a 512³ volume this runs on every new transfer function.
        let (px, py) = (nx + 2, ny + 2);
        let padded = |x: usize, y: usize, z: usize| ((z + 1) * py + y + 1) * px + x + 1;
        let mut distance = vec![FAR; px * py * (nz + 2)];
        for (index, &occupied) in self.occupancy(visible).iter().enumerate() {
            if occupied == 1 {
                let (x, y, z) = (index % nx, (index / nx) % ny, index / (nx * ny));
                distance[padded(x, y, z)] = 0;
            }
        }
        // Every causal neighbour precedes a cell in raster order: a negative offset.
        let offsets: Vec<usize> = CAUSAL
            .iter()
            .map(|&(dx, dy, dz)| (-((dz * py as i64 + dy) * px as i64 + dx)) as usize)
            .collect();
        let relax = |distance: &mut Vec<u32>, cell: usize, forward: bool| {
            let mut best = distance[cell];
            for &offset in &offsets {
                let neighbour = if forward { cell - offset } else { cell + offset };
                best = best.min(distance[neighbour] + 1);
            }
            distance[cell] = best.min(FAR);
        };
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    relax(&mut distance, padded(x, y, z), true);
                }
            }
        }
        for z in (0..nz).rev() {
            for y in (0..ny).rev() {
                for x in (0..nx).rev() {
                    relax(&mut distance, padded(x, y, z), false);
                }
            }
        }
        let mut unpadded = Vec::with_capacity(nx * ny * nz);
        for z in 0..nz {
            for y in 0..ny {
                unpadded.extend_from_slice(&distance[padded(0, y, z)..][..nx]);
            }
        }
        unpadded
    }
}

/// [`BlockRanges::empty_distance`] where no block is flagged; any ray leaves the grid first.
pub const FAR: u32 = 1 << 16;

/// Neighbour offsets that precede a block in x-fastest raster order (negate for the reverse).
const CAUSAL: [(i64, i64, i64); 13] = [
    (-1, 0, 0),
    (-1, -1, 0),
    (0, -1, 0),
    (1, -1, 0),
    (-1, -1, -1),
    (0, -1, -1),
    (1, -1, -1),
    (-1, 0, -1),
    (0, 0, -1),
    (1, 0, -1),
    (-1, 1, -1),
    (0, 1, -1),
    (1, 1, -1),
];

/// Where a frame's time went.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Timings {
    /// Creating and filling the volume texture (zero when it was cached).
    pub upload: Duration,
    /// The ray-casting dispatch, until the GPU finished it.
    pub render: Duration,
    /// Copying the pixels back to the CPU.
    pub readback: Duration,
}

/// Identifies a volume texture for the cache: the caller's id of the data (cube, level and
/// box); the same key must always mean the same voxels.
pub type VolumeKey = (u64, u32, u32, [usize; 3], [usize; 3]);

struct CachedVolume {
    /// Texels along x, y, z.
    dims: [usize; 3],
    texture: wgpu::Texture,
    mask: wgpu::Texture,
    ranges: Arc<BlockRanges>,
    bytes: u64,
    last_used: u64,
}

/// The process's GPU renderer.
pub struct GpuRenderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    composite: wgpu::ComputePipeline,
    mip: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
    sampler: wgpu::Sampler,
    /// True when volumes are sampled with hardware filtering (see raycast.wgsl).
    filtered: bool,
    /// Adapter name and backend, for logs and benchmarks.
    pub adapter: String,
    cache: Mutex<TextureCache>,
    /// One frame at a time: the device is shared, frames are short, and queueing them keeps
    /// peak GPU memory at one frame's buffers. The lock holds what the next frame may reuse.
    frame_lock: Mutex<FrameBuffers>,
}

/// Buffers of the last frame that the next one can reuse: on software renderers creating
/// them costs several milliseconds a frame.
#[derive(Default)]
struct FrameBuffers {
    /// The pixel storage and readback buffers, for frames of this many bytes.
    pixels: Option<(u64, wgpu::Buffer, wgpu::Buffer)>,
    /// The per-block skip words of a cached volume, for this mode and transfer function.
    blocks: Option<(BlocksKey, wgpu::Buffer)>,
}

/// What the skip words depend on: the volume, the mode and (by its bits) the value range the
/// transfer function shows (composite) or the largest value it draws transparent (MIP).
type BlocksKey = (VolumeKey, RenderMode, [u64; 2]);

struct TextureCache {
    volumes: HashMap<VolumeKey, CachedVolume>,
    bytes: u64,
    budget: u64,
    clock: u64,
}

static SHARED: OnceLock<std::result::Result<Arc<GpuRenderer>, String>> = OnceLock::new();

/// The adapter to render with. `CVOL_GPU_BACKEND` (`vulkan` or `gl`) restricts the choice;
/// otherwise a hardware GPU on either backend comes first, then Mesa's software renderers with
/// llvmpipe through GL before lavapipe through Vulkan: Mesa 22.3's lavapipe (Debian 12's) loses
/// about 0.4 MiB to malloc in every dispatch of this shader and never frees it (measured with
/// heaptrack: the allocations come from its JIT code), which a long-running server cannot
/// afford; llvmpipe runs the same shader at the same speed without the loss.
fn pick_adapter() -> Result<wgpu::Adapter> {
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

impl GpuRenderer {
    /// The process's renderer, created on first use with a 1 GiB texture budget.
    pub fn shared() -> Result<Arc<GpuRenderer>> {
        SHARED
            .get_or_init(|| GpuRenderer::new(1 << 30).map(Arc::new).map_err(|e| e.to_string()))
            .clone()
            .map_err(RenderError::Gpu)
    }

    /// Keeps at most `bytes` of volume textures from now on (the one being drawn always stays).
    pub fn set_texture_budget(&self, bytes: u64) {
        self.cache.lock().unwrap_or_else(|p| p.into_inner()).budget = bytes;
    }

    /// True when a volume of `dims` voxels (`[x, y, z]`) can be drawn: no axis past the
    /// device's 3-D texture limit, and its textures within the texture budget (a volume past the
    /// budget would be uploaded, drawn, and its memory held until the next frame: on a software
    /// renderer that memory is the host's). Callers pick a coarser level until this holds.
    pub fn can_hold(&self, dims: [usize; 3]) -> bool {
        let limit = self.device.limits().max_texture_dimension_3d as usize;
        let per_voxel = if self.filtered { 5 } else { 4 };
        let budget = self.cache.lock().unwrap_or_else(|p| p.into_inner()).budget;
        let bytes = dims.iter().try_fold(per_voxel as u64, |bytes, &n| bytes.checked_mul(n as u64));
        dims.iter().all(|&n| n <= limit) && bytes.is_some_and(|bytes| bytes <= budget)
    }

    /// A renderer on its own device, keeping at most `texture_budget` bytes of volume textures.
    pub fn new(texture_budget: u64) -> Result<GpuRenderer> {
        let adapter = pick_adapter()?;
        let info = adapter.get_info();
        // Hardware trilinear filtering of R32Float: one fetch per sample instead of eight.
        let filtered = adapter.features().contains(wgpu::Features::FLOAT32_FILTERABLE);
        let mut limits = wgpu::Limits::downlevel_defaults().using_resolution(adapter.limits());
        limits.max_texture_dimension_3d = adapter.limits().max_texture_dimension_3d;
        limits.max_storage_buffer_binding_size = adapter.limits().max_storage_buffer_binding_size;
        limits.max_buffer_size = adapter.limits().max_buffer_size;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("carta-volume"),
            required_features: if filtered {
                wgpu::Features::FLOAT32_FILTERABLE
            } else {
                wgpu::Features::empty()
            },
            required_limits: limits,
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|error| {
            RenderError::Gpu(format!("device request failed on {}: {error}", info.name))
        })?;
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("raycast.wgsl"),
            source: wgpu::ShaderSource::Wgsl(include_str!("raycast.wgsl").into()),
        });
        let entry = |binding: u32, ty: wgpu::BindingType| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty,
            count: None,
        };
        let storage = |read_only| wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Storage { read_only },
            has_dynamic_offset: false,
            min_binding_size: None,
        };
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("raycast"),
            entries: &[
                entry(
                    0,
                    wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                ),
                entry(
                    1,
                    wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: filtered },
                        view_dimension: wgpu::TextureViewDimension::D3,
                        multisampled: false,
                    },
                ),
                entry(2, storage(true)),
                entry(3, storage(false)),
                entry(4, storage(true)),
                entry(
                    5,
                    wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: filtered },
                        view_dimension: wgpu::TextureViewDimension::D3,
                        multisampled: false,
                    },
                ),
                entry(
                    6,
                    wgpu::BindingType::Sampler(if filtered {
                        wgpu::SamplerBindingType::Filtering
                    } else {
                        wgpu::SamplerBindingType::NonFiltering
                    }),
                ),
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("raycast"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = |mip: bool| {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(if mip { "raycast MIP" } else { "raycast composite" }),
                layout: Some(&pipeline_layout),
                module: &shader,
                entry_point: Some("main"),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &[
                        ("FILTERED", f64::from(u8::from(filtered))),
                        ("MIP", f64::from(u8::from(mip))),
                        ("SKIP_BLOCK", SKIP_BLOCK as f64),
                    ],
                    ..Default::default()
                },
                cache: None,
            })
        };
        let (composite, mip) = (pipeline(false), pipeline(true));
        let filter = if filtered { wgpu::FilterMode::Linear } else { wgpu::FilterMode::Nearest };
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("trilinear"),
            address_mode_u: wgpu::AddressMode::ClampToEdge,
            address_mode_v: wgpu::AddressMode::ClampToEdge,
            address_mode_w: wgpu::AddressMode::ClampToEdge,
            mag_filter: filter,
            min_filter: filter,
            ..Default::default()
        });
        Ok(GpuRenderer {
            device,
            queue,
            composite,
            mip,
            layout,
            sampler,
            filtered,
            adapter: format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type),
            cache: Mutex::new(TextureCache {
                volumes: HashMap::new(),
                bytes: 0,
                budget: texture_budget,
                clock: 0,
            }),
            frame_lock: Mutex::new(FrameBuffers::default()),
        })
    }

    /// Volume texture bytes held now.
    pub fn cached_bytes(&self) -> u64 {
        self.cache.lock().unwrap_or_else(|p| p.into_inner()).bytes
    }

    fn volume_texture(
        &self,
        volume: &LevelVolume,
        key: Option<VolumeKey>,
        must_be_cached: bool,
    ) -> Result<(wgpu::Texture, wgpu::Texture, Arc<BlockRanges>, Duration)> {
        let (nz, ny, nx) = volume.values.dim();
        let limit = self.device.limits().max_texture_dimension_3d as usize;
        if nx.max(ny).max(nz) > limit {
            return Err(RenderError::Gpu(format!(
                "a {nx}×{ny}×{nz} volume exceeds this device's 3-D texture limit of {limit}; use a coarser level"
            )));
        }
        if let Some(key) = key {
            let mut cache = self.cache.lock().unwrap_or_else(|p| p.into_inner());
            cache.clock += 1;
            let now = cache.clock;
            if let Some(found) = cache.volumes.get_mut(&key) {
                found.last_used = now;
                return Ok((
                    found.texture.clone(),
                    found.mask.clone(),
                    Arc::clone(&found.ranges),
                    Duration::ZERO,
                ));
            }
        }
        if must_be_cached {
            return Err(RenderError::Evicted);
        }
        let started = Instant::now();
        let values = volume.values.as_standard_layout();
        let values = values.as_slice().expect("standard layout");
        let extent = wgpu::Extent3d {
            width: nx as u32,
            height: ny as u32,
            depth_or_array_layers: nz as u32,
        };
        let (texture, mask) = if self.filtered {
            // Filtering multiplies every corner by its weight: NaN (and 0·Inf) would spread, so
            // NaN becomes 0 with a mask, ±Inf the largest finite values (the transfer function
            // clamps either the same way).
            let filled: Vec<f32> = values
                .iter()
                .map(|&v| if v.is_nan() { 0.0 } else { v.clamp(f32::MIN, f32::MAX) })
                .collect();
            let flags: Vec<u8> = values.iter().map(|v| if v.is_nan() { 0 } else { 255 }).collect();
            (
                self.create_texture(
                    extent,
                    wgpu::TextureFormat::R32Float,
                    bytemuck::cast_slice(&filled),
                ),
                self.create_texture(extent, wgpu::TextureFormat::R8Unorm, &flags),
            )
        } else {
            let unit = wgpu::Extent3d { width: 1, height: 1, depth_or_array_layers: 1 };
            (
                self.create_texture(
                    extent,
                    wgpu::TextureFormat::R32Float,
                    bytemuck::cast_slice(values),
                ),
                self.create_texture(unit, wgpu::TextureFormat::R8Unorm, &[255]),
            )
        };
        let bytes_len = (values.len() * if self.filtered { 5 } else { 4 }) as u64;
        let ranges = Arc::new(BlockRanges::of(volume.values));
        let upload = started.elapsed();
        if let Some(key) = key {
            let mut cache = self.cache.lock().unwrap_or_else(|p| p.into_inner());
            let size = bytes_len;
            cache.clock += 1;
            let now = cache.clock;
            cache.volumes.insert(
                key,
                CachedVolume {
                    dims: [nx, ny, nz],
                    texture: texture.clone(),
                    mask: mask.clone(),
                    ranges: Arc::clone(&ranges),
                    bytes: size,
                    last_used: now,
                },
            );
            cache.bytes += size;
            // Least recently used first, never the one just added.
            while cache.bytes > cache.budget && cache.volumes.len() > 1 {
                let oldest = *cache
                    .volumes
                    .iter()
                    .min_by_key(|(_, v)| v.last_used)
                    .map(|(k, _)| k)
                    .expect("not empty");
                if let Some(evicted) = cache.volumes.remove(&oldest) {
                    cache.bytes -= evicted.bytes;
                }
            }
        }
        Ok((texture, mask, ranges, upload))
    }

    fn create_texture(
        &self,
        size: wgpu::Extent3d,
        format: wgpu::TextureFormat,
        data: &[u8],
    ) -> wgpu::Texture {
        self.device.create_texture_with_data(
            &self.queue,
            &wgpu::TextureDescriptor {
                label: Some("volume"),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D3,
                format,
                usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
                view_formats: &[],
            },
            wgpu::util::TextureDataOrder::LayerMajor,
            data,
        )
    }

    /// Renders `scene` from the volume cached under `key` (level `factors`, level voxel
    /// `origin` at texel 0), or `None` when it is not cached: a caller can then skip reading
    /// the voxels altogether.
    pub fn render_cached(
        &self,
        scene: &Scene,
        key: VolumeKey,
        factors: [u32; 3],
        origin: [usize; 3],
    ) -> Result<Option<(Frame, Timings)>> {
        let dims = {
            let cache = self.cache.lock().unwrap_or_else(|p| p.into_inner());
            match cache.volumes.get(&key) {
                Some(found) => found.dims,
                None => return Ok(None),
            }
        };
        // The cached path reads only the extent of `values`, never a voxel: a broadcast
        // zero of that extent stands in for them. Should another frame evict the entry in
        // between, the volume is not cached after all (never drawn as zeros): the caller reads
        // it and renders again.
        let zero = [0f32];
        let single = ndarray::ArrayView3::from_shape((1, 1, 1), &zero).expect("one element");
        let placeholder =
            single.broadcast((dims[2], dims[1], dims[0])).expect("broadcast of a single element");
        let volume = LevelVolume { values: placeholder, factors, origin };
        match self.render_inner(scene, &volume, Some(key), true, true) {
            Err(RenderError::Evicted) => Ok(None),
            rendered => rendered.map(Some),
        }
    }

    /// Renders `scene` from `volume` (cached under `key` when given) with the scene's step.
    pub fn render(
        &self,
        scene: &Scene,
        volume: &LevelVolume,
        key: Option<VolumeKey>,
    ) -> Result<(Frame, Timings)> {
        self.render_with(scene, volume, key, true)
    }

    /// [`GpuRenderer::render`], choosing whether composite frames skip empty space (the result
    /// is the same; this exists to measure and test that).
    pub fn render_with(
        &self,
        scene: &Scene,
        volume: &LevelVolume,
        key: Option<VolumeKey>,
        skip_empty: bool,
    ) -> Result<(Frame, Timings)> {
        self.render_inner(scene, volume, key, skip_empty, false)
    }

    fn render_inner(
        &self,
        scene: &Scene,
        volume: &LevelVolume,
        key: Option<VolumeKey>,
        skip_empty: bool,
        must_be_cached: bool,
    ) -> Result<(Frame, Timings)> {
        let mut reusable = self.frame_lock.lock().unwrap_or_else(|p| p.into_inner());
        let (texture, mask, ranges, upload) = self.volume_texture(volume, key, must_be_cached)?;
        let started = Instant::now();
        let mut params = self.params(scene, volume);
        params.dims[3] = u32::from(skip_empty);
        let visible = scene.transfer.visible_range();
        // For MIP: values up to the start of the opacity ramp are drawn fully transparent.
        let transparent_up_to = visible.map_or(f32::INFINITY, |(low, _)| low as f32);
        params.grid = [
            ranges.grid[0] as u32,
            ranges.grid[1] as u32,
            ranges.grid[2] as u32,
            transparent_up_to.to_bits(),
        ];
        // What skipping needs per block (see `blocks` in raycast.wgsl), kept for the next frame
        // of the same cached volume and transfer function.
        let threshold_bits = match (scene.mode, visible) {
            (RenderMode::Composite, Some((low, high))) => [low.to_bits(), high.to_bits()],
            (RenderMode::Composite, None) => [u64::MAX; 2],
            (RenderMode::Mip, _) => [u64::from(transparent_up_to.to_bits()), 0],
        };
        let blocks_key = key.map(|key| (key, scene.mode, threshold_bits));
        let blocks = match &reusable.blocks {
            Some((kept, buffer)) if Some(*kept) == blocks_key => buffer.clone(),
            _ => {
                let words: Vec<u32> = match scene.mode {
                    RenderMode::Composite => ranges.empty_distance(visible),
                    RenderMode::Mip => ranges.max.iter().map(|m| m.to_bits()).collect(),
                };
                let buffer = self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("blocks"),
                    contents: bytemuck::cast_slice(&words),
                    usage: wgpu::BufferUsages::STORAGE,
                });
                reusable.blocks = blocks_key.map(|key| (key, buffer.clone()));
                buffer
            }
        };
        let uniform = self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("params"),
            contents: bytemuck::bytes_of(&params),
            usage: wgpu::BufferUsages::UNIFORM,
        });
        let lut = self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("transfer function"),
            contents: bytemuck::cast_slice(&lookup_table(scene, world_step(scene, volume))),
            usage: wgpu::BufferUsages::STORAGE,
        });
        let pixel_bytes = scene.width as u64 * scene.height as u64 * 4;
        let (pixels, readback) = match &reusable.pixels {
            // Every pixel is written by the dispatch, so nothing of the last frame shows.
            Some((bytes, pixels, readback)) if *bytes == pixel_bytes => {
                (pixels.clone(), readback.clone())
            }
            _ => {
                let pixels = self.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("pixels"),
                    size: pixel_bytes,
                    usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
                    mapped_at_creation: false,
                });
                let readback = self.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("readback"),
                    size: pixel_bytes,
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                });
                reusable.pixels = Some((pixel_bytes, pixels.clone(), readback.clone()));
                (pixels, readback)
            }
        };
        let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
        let mask_view = mask.create_view(&wgpu::TextureViewDescriptor::default());
        let bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("raycast"),
            layout: &self.layout,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: uniform.as_entire_binding() },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::TextureView(&view),
                },
                wgpu::BindGroupEntry { binding: 2, resource: lut.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 3, resource: pixels.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 4, resource: blocks.as_entire_binding() },
                wgpu::BindGroupEntry {
                    binding: 5,
                    resource: wgpu::BindingResource::TextureView(&mask_view),
                },
                wgpu::BindGroupEntry {
                    binding: 6,
                    resource: wgpu::BindingResource::Sampler(&self.sampler),
                },
            ],
        });
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("frame") });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("raycast"),
                timestamp_writes: None,
            });
            pass.set_pipeline(match scene.mode {
                RenderMode::Composite => &self.composite,
                RenderMode::Mip => &self.mip,
            });
            pass.set_bind_group(0, &bind_group, &[]);
            pass.dispatch_workgroups(scene.width.div_ceil(8), scene.height.div_ceil(8), 1);
        }
        let submitted = self.queue.submit([encoder.finish()]);
        self.wait(submitted)?;
        let render = started.elapsed();

        let started = Instant::now();
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("readback") });
        encoder.copy_buffer_to_buffer(&pixels, 0, &readback, 0, pixel_bytes);
        let submitted = self.queue.submit([encoder.finish()]);
        let slice = readback.slice(..);
        let (sender, receiver) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |result| {
            let _ = sender.send(result);
        });
        self.wait(submitted)?;
        receiver
            .recv()
            .map_err(|_| RenderError::Gpu("the readback was dropped".into()))?
            .map_err(|error| RenderError::Gpu(format!("mapping the frame failed: {error}")))?;
        let rgba = slice
            .get_mapped_range()
            .map_err(|error| RenderError::Gpu(format!("reading the frame failed: {error}")))?
            .to_vec();
        readback.unmap();
        let readback_time = started.elapsed();
        Ok((
            Frame { width: scene.width, height: scene.height, rgba },
            Timings { upload, render, readback: readback_time },
        ))
    }

    fn wait(&self, submitted: wgpu::SubmissionIndex) -> Result<()> {
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(submitted),
                timeout: Some(Duration::from_secs(120)),
            })
            .map(|_| ())
            .map_err(|error| RenderError::Gpu(format!("the GPU did not finish the frame: {error}")))
    }

    fn params(&self, scene: &Scene, volume: &LevelVolume) -> Params {
        let (low, high) = world_bounds(scene);
        let v4 = |v: glam::DVec3, w: f64| [v.x as f32, v.y as f32, v.z as f32, w as f32];
        let camera = &scene.camera;
        let (nz, ny, nx) = volume.values.dim();
        let (lut_low, lut_high) = scene.transfer.value_range();
        Params {
            eye: v4(camera.position, 0.0),
            forward: v4(camera.forward, 0.0),
            right: v4(camera.right, 0.0),
            up: v4(camera.up, 0.0),
            low: v4(low, 0.0),
            high: v4(high, 0.0),
            spacing: v4(scene.spacing, 0.0),
            factors: [
                volume.factors[0] as f32,
                volume.factors[1] as f32,
                volume.factors[2] as f32,
                0.0,
            ],
            origin: [
                volume.origin[0] as f32,
                volume.origin[1] as f32,
                volume.origin[2] as f32,
                0.0,
            ],
            background: v4(scene.background, 1.0),
            projection: [
                if camera.parallel {
                    camera.parallel_scale as f32
                } else {
                    (0.5 * camera.view_angle).tan() as f32
                },
                (scene.width as f64 / scene.height as f64) as f32,
                world_step(scene, volume) as f32,
                scene.transfer.unit_distance as f32,
            ],
            lut_range: [
                lut_low as f32,
                lut_high as f32,
                if scene.mode == RenderMode::Mip { 1.0 } else { 0.0 },
                if camera.parallel { 1.0 } else { 0.0 },
            ],
            size: [scene.width, scene.height, scene.jitter_seed, LUT_ENTRIES as u32],
            dims: [nx as u32, ny as u32, nz as u32, 0],
            grid: [0; 4],
        }
    }
}

/// The transfer function at [`LUT_ENTRIES`] values. For composite frames the opacity is already
/// corrected for the step (`1 − (1 − a)^(step / unit distance)`, as the reference does per
/// sample), which saves a `pow` per sample; MIP uses the opacity as given.
fn lookup_table(scene: &Scene, step: f64) -> Vec<[f32; 4]> {
    let (low, high) = scene.transfer.value_range();
    (0..LUT_ENTRIES)
        .map(|i| {
            let value = low + (high - low) * i as f64 / (LUT_ENTRIES - 1) as f64;
            let c = scene.transfer.color(value);
            let opacity = match scene.mode {
                RenderMode::Composite => scene.transfer.opacity_over(value, step),
                RenderMode::Mip => scene.transfer.opacity(value),
            };
            [c.x as f32, c.y as f32, c.z as f32, opacity as f32]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_ranges_cover_each_block_and_its_apron_without_nan() {
        // Edges that are not multiples of the block, a NaN run, an all-NaN corner and ±Inf.
        let (nz, ny, nx) = (10, 13, 19);
        let mut values = ndarray::Array3::from_shape_fn((nz, ny, nx), |(z, y, x)| {
            ((x * 7 + y * 13 + z * 29) % 17) as f32 - 8.0
        });
        for x in 3..9 {
            values[(4, 5, x)] = f32::NAN;
        }
        for z in 8..10 {
            for y in 0..ny {
                for x in 16..19 {
                    values[(z, y, x)] = f32::NAN;
                }
            }
        }
        values[(0, 0, 0)] = f32::INFINITY;
        values[(9, 12, 0)] = f32::NEG_INFINITY;
        let ranges = BlockRanges::of(values.view());
        let grid = [nx.div_ceil(SKIP_BLOCK), ny.div_ceil(SKIP_BLOCK), nz.div_ceil(SKIP_BLOCK)];
        assert_eq!(ranges.grid, grid);
        let span = |block: usize, extent: usize| {
            (block * SKIP_BLOCK).saturating_sub(1)..((block + 1) * SKIP_BLOCK + 1).min(extent)
        };
        for bz in 0..grid[2] {
            for by in 0..grid[1] {
                for bx in 0..grid[0] {
                    let (mut low, mut high) = (f32::INFINITY, f32::NEG_INFINITY);
                    for z in span(bz, nz) {
                        for y in span(by, ny) {
                            for x in span(bx, nx) {
                                let v = values[(z, y, x)];
                                if !v.is_nan() {
                                    low = low.min(v);
                                    high = high.max(v);
                                }
                            }
                        }
                    }
                    let index = (bz * grid[1] + by) * grid[0] + bx;
                    assert_eq!(
                        (ranges.min[index], ranges.max[index]),
                        (low, high),
                        "block ({bx}, {by}, {bz})"
                    );
                }
            }
        }
        assert_eq!(ranges.max[0], f32::INFINITY);
    }

    #[test]
    fn empty_distance_is_the_chebyshev_distance_to_the_nearest_visible_block() {
        // A 9 × 7 × 6 grid of blocks with visible values inside two blocks.
        let b = SKIP_BLOCK;
        let mut values = ndarray::Array3::<f32>::zeros((6 * b, 7 * b, 9 * b));
        values[(b / 2, 2 * b + b / 2, 8 * b + b / 2)] = 10.0; // block (8, 2, 0)
        values[(5 * b + b / 2, b / 2, b / 2)] = 10.0; // block (0, 0, 5)
        let ranges = BlockRanges::of(values.view());
        assert_eq!(ranges.grid, [9, 7, 6]);
        let occupancy = ranges.occupancy(Some((5.0, 20.0)));
        let distance = ranges.empty_distance(Some((5.0, 20.0)));
        let [nx, ny, nz] = ranges.grid;
        let flagged: Vec<(i64, i64, i64)> = (0..occupancy.len())
            .filter(|&i| occupancy[i] == 1)
            .map(|i| ((i % nx) as i64, ((i / nx) % ny) as i64, (i / (nx * ny)) as i64))
            .collect();
        // The apron makes neighbours of the two blocks flagged too.
        assert!(flagged.len() >= 2);
        for z in 0..nz as i64 {
            for y in 0..ny as i64 {
                for x in 0..nx as i64 {
                    let expected = flagged
                        .iter()
                        .map(|&(a, b, c)| (x - a).abs().max((y - b).abs()).max((z - c).abs()))
                        .min()
                        .unwrap() as u32;
                    let index = (z as usize * ny + y as usize) * nx + x as usize;
                    assert_eq!(distance[index], expected, "block ({x}, {y}, {z})");
                }
            }
        }
        assert!(ranges.empty_distance(Some((50.0, 60.0))).iter().all(|&d| d == FAR));
    }
}
