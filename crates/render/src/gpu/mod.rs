//! The wgpu ray caster: one headless device per process (a hardware GPU on Vulkan or GL where
//! there is one, else Mesa's llvmpipe through GL, else its lavapipe through Vulkan: see
//! `adapter.rs`), shared by every caller, and a cache of volume
//! textures so consecutive frames of the same volume upload nothing.
//!
//! The volume is an `R32Float` 3-D texture. Where the device can filter it (lavapipe can), it
//! holds the values with NaN zeroed beside an `R8` NaN mask, and a sample is three fetches (the
//! nearest mask texel, the filtered mask and the filtered value); elsewhere (GL) the eight
//! corners are loaded one by one. Composite, MIP and isosurface frames have a pipeline each. Per
//! 4³ block the shader gets what lets it skip: for composite frames the Chebyshev distance
//! to the nearest block the transfer function can show (for isosurfaces, a level crosses), for
//! MIP the block's maximum. The transfer function travels as a lookup table of colour and
//! (step-corrected) opacity sampled at [`crate::lut::LUT_ENTRIES`] values between its first and
//! last point, interpolated linearly in the shader (isosurfaces: their levels in its place). A
//! mask's labels are an `R32Uint` texture of their ranks, kept for the next frame of the same
//! labels, beside the view's table of what each rank shows (`labels.rs`). What it shares with the other ray casters (the lookup table, ray geometry, the
//! skip blocks, frames and keys) lives outside `gpu/`, which nothing else uses.
//!
//! Faults: every frame's calls run inside error scopes (validation, out of memory, internal),
//! so a refused call is that frame's error instead of wgpu's default handler's panic; the
//! device-lost callback marks the renderer lost, after which it touches the device no more and
//! every frame is [`RenderError::DeviceLost`] (`Renderer` then draws on the CPU).

mod adapter;
mod cache;
mod layout;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

use parking_lot::Mutex;
use std::time::{Duration, Instant};

use wgpu::util::DeviceExt;

use crate::error::{RenderError, Result};
use crate::frame::{Frame, Timings, VolumeKey};
use crate::geometry::world_step;
use crate::lut::lookup_table;
use crate::request::{RenderMode, Scene};
use crate::skip::{BlockRanges, SKIP_BLOCK};
use crate::volume::LevelVolume;

use adapter::pick_adapter;
pub use adapter::{hardware_adapter, has_gpu_device_node};
use cache::{CachedVolume, TextureCache};
use layout::Uniforms;

/// The process's GPU renderer.
pub struct GpuRenderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    composite: wgpu::ComputePipeline,
    mip: wgpu::ComputePipeline,
    iso: wgpu::ComputePipeline,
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
    /// Why the device was lost, once it was (set by wgpu's device-lost callback).
    lost: Arc<Mutex<Option<String>>>,
    /// For tests: destroy the device between the frame's dispatch and its readback.
    lose_mid_frame: AtomicBool,
    /// Whether the textures of a lost device were let go (once: see `drop_lost_textures`).
    lost_textures_dropped: AtomicBool,
}

/// Buffers of the last frame that the next one can reuse: on software renderers creating
/// them costs several milliseconds a frame.
#[derive(Default)]
struct FrameBuffers {
    /// The pixel storage and readback buffers, for frames of this many bytes.
    pixels: Option<(u64, wgpu::Buffer, wgpu::Buffer)>,
    /// The texture of a mask's ranks, by the labels' id.
    ranks: Option<(u64, wgpu::Texture)>,
    /// What frames without a mask bind in its place.
    no_mask: Option<(wgpu::Texture, wgpu::Buffer)>,
    /// The per-block skip words of a cached volume, for this mode and transfer function.
    blocks: Option<(BlocksKey, wgpu::Buffer)>,
}

/// What the skip words depend on: the volume, the mode and (by its bits) the value range the
/// transfer function shows (composite) or the largest value it draws transparent (MIP).
type BlocksKey = (VolumeKey, RenderMode, [u64; 2]);

static SHARED: OnceLock<std::result::Result<Arc<GpuRenderer>, String>> = OnceLock::new();

impl GpuRenderer {
    /// The process's renderer, created on first use with a 1 GiB texture budget.
    pub fn shared() -> Result<Arc<GpuRenderer>> {
        SHARED
            .get_or_init(|| GpuRenderer::new(1 << 30).map(Arc::new).map_err(|e| e.to_string()))
            .clone()
            .map_err(RenderError::Gpu)
    }

    /// Keeps at most `bytes` of volume textures from now on (a volume larger than that is
    /// drawn but not kept; [`GpuRenderer::can_hold`] refuses it first).
    pub fn set_texture_budget(&self, bytes: u64) {
        self.cache.lock().set_budget(bytes);
    }

    /// True when a volume of `dims` voxels (`[x, y, z]`) can be drawn: no axis past the
    /// device's 3-D texture limit, and its textures within the texture budget (a volume past the
    /// budget would be uploaded, drawn, and its memory held until the next frame: on a software
    /// renderer that memory is the host's). Callers pick a coarser level until this holds.
    pub fn can_hold(&self, dims: [usize; 3]) -> bool {
        let limit = self.device.limits().max_texture_dimension_3d as usize;
        let per_voxel = if self.filtered { 5 } else { 4 };
        let budget = self.cache.lock().budget();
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
        .map_err(|error| RenderError::GpuCall {
            what: format!("device request failed on {}", info.name),
            source: Box::new(error),
        })?;
        let lost = Arc::new(Mutex::new(None));
        device.set_device_lost_callback({
            let lost = Arc::clone(&lost);
            move |reason, message| {
                *lost.lock() = Some(format!("{reason:?}: {message}"));
            }
        });
        // Errors outside a frame's scopes (a resource dropped after a loss, say) are logged:
        // wgpu's default handler panics, which would take the host with it.
        device.on_uncaptured_error(Arc::new(|error: wgpu::Error| {
            tracing::warn!("GPU error outside a frame: {error}");
        }));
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
                entry(
                    7,
                    wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Uint,
                        view_dimension: wgpu::TextureViewDimension::D3,
                        multisampled: false,
                    },
                ),
                entry(8, storage(true)),
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("raycast"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = |mode: RenderMode| {
            let (mip, iso) = (mode == RenderMode::Mip, mode == RenderMode::Iso);
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(match mode {
                    RenderMode::Composite => "raycast composite",
                    RenderMode::Mip => "raycast MIP",
                    RenderMode::Iso => "raycast iso",
                }),
                layout: Some(&pipeline_layout),
                module: &shader,
                entry_point: Some("main"),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &[
                        ("FILTERED", f64::from(u8::from(filtered))),
                        ("MIP", f64::from(u8::from(mip))),
                        ("ISO", f64::from(u8::from(iso))),
                        ("SKIP_BLOCK", SKIP_BLOCK as f64),
                    ],
                    ..Default::default()
                },
                cache: None,
            })
        };
        let (composite, mip, iso) =
            (pipeline(RenderMode::Composite), pipeline(RenderMode::Mip), pipeline(RenderMode::Iso));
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
            iso,
            layout,
            sampler,
            filtered,
            adapter: format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type),
            cache: Mutex::new(TextureCache::new(texture_budget)),
            frame_lock: Mutex::new(FrameBuffers::default()),
            lost,
            lose_mid_frame: AtomicBool::new(false),
            lost_textures_dropped: AtomicBool::new(false),
        })
    }

    /// Why the device was lost, or `None` while it works.
    pub fn lost(&self) -> Option<String> {
        self.lost.lock().clone()
    }

    /// Once the device is lost, its volume textures can never be drawn again: let them go, and
    /// the memory wgpu keeps for them, the first time a caller sees the loss. Not from wgpu's
    /// device-lost callback, which runs inside wgpu: from the renderer's callers (the
    /// workers), with no other lock held.
    pub(crate) fn drop_lost_textures(&self) {
        if self.lost().is_some() && !self.lost_textures_dropped.swap(true, Ordering::AcqRel) {
            let (textures, bytes) = self.cache.lock().remove_where(|_| true);
            tracing::debug!(textures, bytes, "the lost GPU's volume textures dropped");
        }
    }

    /// Loses the device now, as a driver reset would (`wgpu::Device::destroy`): for tests of
    /// what survives it.
    #[doc(hidden)]
    pub fn lose_device(&self) {
        self.device.destroy();
        self.mark_lost("destroyed on purpose");
    }

    /// Loses the device in the middle of the next frame, after its dispatch: for tests.
    #[doc(hidden)]
    pub fn lose_device_mid_frame(&self) {
        self.lose_mid_frame.store(true, Ordering::SeqCst);
    }

    /// wgpu calls the device-lost callback when it notices; a loss we caused is known at once.
    fn mark_lost(&self, why: &str) {
        self.lost.lock().get_or_insert_with(|| why.to_string());
    }

    /// The texture budget (what a CPU ray caster in its place may keep too).
    pub fn texture_budget(&self) -> u64 {
        self.cache.lock().budget()
    }

    /// Drops every texture of the data `data` (its owner closed it); returns the bytes.
    pub fn forget(&self, data: u64) -> u64 {
        self.cache.lock().remove_where(|key| key.data == data).1
    }

    /// Volume texture bytes held of the data `data`.
    pub fn cached_bytes_of(&self, data: u64) -> u64 {
        self.cache.lock().held_where(|key| key.data == data)
    }

    /// Volume texture bytes held now.
    pub fn cached_bytes(&self) -> u64 {
        self.cache.lock().held()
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
            let mut cache = self.cache.lock();
            if let Some(found) = cache.get(&key) {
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
            let volume = CachedVolume {
                dims: [nx, ny, nz],
                texture: texture.clone(),
                mask: mask.clone(),
                ranges: Arc::clone(&ranges),
            };
            self.cache.lock().insert(key, volume, bytes_len);
        }
        Ok((texture, mask, ranges, upload))
    }

    /// A read-only storage buffer of `words`.
    fn storage(&self, label: &str, words: &[[f32; 4]]) -> wgpu::Buffer {
        self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: bytemuck::cast_slice(words),
            usage: wgpu::BufferUsages::STORAGE,
        })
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
        let Some(dims) = self.cache.lock().peek(&key).map(|found| found.dims) else {
            return Ok(None);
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

    /// One frame inside error scopes: any call the device refuses makes it this frame's
    /// error, and a device lost before or during it makes it [`RenderError::DeviceLost`].
    fn render_inner(
        &self,
        scene: &Scene,
        volume: &LevelVolume,
        key: Option<VolumeKey>,
        skip_empty: bool,
        must_be_cached: bool,
    ) -> Result<(Frame, Timings)> {
        let mut reusable = self.frame_lock.lock();
        if let Some(why) = self.lost() {
            return Err(RenderError::DeviceLost(why));
        }
        let scopes = [
            wgpu::ErrorFilter::Validation,
            wgpu::ErrorFilter::OutOfMemory,
            wgpu::ErrorFilter::Internal,
        ]
        .map(|filter| self.device.push_error_scope(filter));
        let drawn = self.draw(&mut reusable, scene, volume, key, skip_empty, must_be_cached);
        // Popped innermost first, as scopes must be.
        let mut refused = None;
        for scope in scopes.into_iter().rev() {
            if let Some(error) = pollster::block_on(scope.pop()) {
                refused.get_or_insert(error);
            }
        }
        if let Some(why) = self.lost() {
            // What the frame's buffers held may belong to the lost device: none is reused.
            *reusable = FrameBuffers::default();
            return Err(RenderError::DeviceLost(why));
        }
        match (drawn, refused) {
            (Err(error), _) => Err(error),
            (Ok(_), Some(error)) => Err(RenderError::GpuCall {
                what: "the device refused the frame".into(),
                source: Box::new(error),
            }),
            (Ok(frame), None) => Ok(frame),
        }
    }

    fn draw(
        &self,
        reusable: &mut FrameBuffers,
        scene: &Scene,
        volume: &LevelVolume,
        key: Option<VolumeKey>,
        skip_empty: bool,
        must_be_cached: bool,
    ) -> Result<(Frame, Timings)> {
        let mask_shading = crate::labels::MaskShading::of(scene, {
            let (nz, ny, nx) = volume.values.dim();
            [nx, ny, nz]
        })?;
        let (texture, mask, ranges, upload) = self.volume_texture(volume, key, must_be_cached)?;
        let started = Instant::now();
        let mut params = Uniforms::new(scene, volume);
        params.skip_empty(skip_empty);
        let visible = scene.transfer.visible_range();
        // For MIP: values up to the start of the opacity ramp are drawn fully transparent.
        let transparent_up_to = visible.map_or(f32::INFINITY, |(low, _)| low as f32);
        params.block_grid(ranges.grid, transparent_up_to);
        // What skipping needs per block (see `blocks` in raycast.wgsl), kept for the next frame
        // of the same cached volume and transfer function.
        let iso_reaching = crate::iso::reaching(scene);
        let threshold_bits = match (scene.mode, visible) {
            (RenderMode::Composite, Some((low, high))) => [low.to_bits(), high.to_bits()],
            (RenderMode::Composite, None) => [u64::MAX; 2],
            (RenderMode::Mip, _) => [u64::from(transparent_up_to.to_bits()), 0],
            // The levels' span; the key's mode tells it from a composite range.
            (RenderMode::Iso, _) => {
                iso_reaching.map_or([u64::MAX; 2], |(l, h)| [l.to_bits(), h.to_bits()])
            }
        };
        let blocks_key = key.map(|key| (key, scene.mode, threshold_bits));
        let blocks = match &reusable.blocks {
            Some((kept, buffer)) if Some(*kept) == blocks_key => buffer.clone(),
            _ => {
                let words: Vec<u32> = match scene.mode {
                    RenderMode::Composite => ranges.empty_distance(visible),
                    RenderMode::Iso => ranges.empty_distance(iso_reaching),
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
            contents: bytemuck::cast_slice(&match &scene.iso {
                // Per level [value, opacity, 0, 0] and [r, g, b, 0] (see `ISO` in raycast.wgsl).
                Some(levels) => levels
                    .iter()
                    .flat_map(|l| {
                        let c = l.colour.as_vec3();
                        [[l.value as f32, l.opacity as f32, 0.0, 0.0], [c.x, c.y, c.z, 0.0]]
                    })
                    .collect::<Vec<[f32; 4]>>(),
                None => lookup_table(scene, world_step(scene, volume)),
            }),
            usage: wgpu::BufferUsages::STORAGE,
        });
        // The depth image, when asked for, follows the pixels in the same buffer.
        let pixel_bytes =
            scene.width as u64 * scene.height as u64 * 4 * if scene.depth { 2 } else { 1 };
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
        // A mask's ranks, kept for the next frame of the same labels, and this view's table;
        // without a mask, a 1×1×1 stand-in of each, made once.
        let (ranks, entries) = match &mask_shading {
            Some(shading) => {
                let labels = shading.labels();
                let ranks = match &reusable.ranks {
                    Some((id, texture)) if *id == labels.id => texture.clone(),
                    _ => {
                        let [nx, ny, nz] = labels.dims;
                        let extent = wgpu::Extent3d {
                            width: nx as u32,
                            height: ny as u32,
                            depth_or_array_layers: nz as u32,
                        };
                        let texture = self.create_texture(
                            extent,
                            wgpu::TextureFormat::R32Uint,
                            bytemuck::cast_slice(&labels.ranks),
                        );
                        reusable.ranks = Some((labels.id, texture.clone()));
                        texture
                    }
                };
                (ranks, self.storage("mask entries", shading.table()))
            }
            None => reusable
                .no_mask
                .get_or_insert_with(|| {
                    let unit = wgpu::Extent3d { width: 1, height: 1, depth_or_array_layers: 1 };
                    let ranks = self.create_texture(unit, wgpu::TextureFormat::R32Uint, &[0; 4]);
                    (ranks, self.storage("no mask", &[[0.0f32; 4]]))
                })
                .clone(),
        };
        let ranks_view = ranks.create_view(&wgpu::TextureViewDescriptor::default());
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
                wgpu::BindGroupEntry {
                    binding: 7,
                    resource: wgpu::BindingResource::TextureView(&ranks_view),
                },
                wgpu::BindGroupEntry { binding: 8, resource: entries.as_entire_binding() },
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
                RenderMode::Iso => &self.iso,
            });
            pass.set_bind_group(0, &bind_group, &[]);
            pass.dispatch_workgroups(scene.width.div_ceil(8), scene.height.div_ceil(8), 1);
        }
        let submitted = self.queue.submit([encoder.finish()]);
        if self.lose_mid_frame.swap(false, Ordering::SeqCst) {
            self.lose_device();
        }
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
        // A lost device calls back with an error; the bound is for a driver that never does.
        receiver
            .recv_timeout(Duration::from_secs(120))
            .map_err(|_| RenderError::Gpu("the readback never completed".into()))?
            .map_err(|error| RenderError::GpuCall {
                what: "mapping the frame failed".into(),
                source: Box::new(error),
            })?;
        let mut rgba = slice
            .get_mapped_range()
            .map_err(|error| RenderError::GpuCall {
                what: "reading the frame failed".into(),
                source: Box::new(error),
            })?
            .to_vec();
        readback.unmap();
        let depth = scene.depth.then(|| {
            let words = rgba.split_off(scene.width as usize * scene.height as usize * 4);
            words
                .chunks_exact(4)
                .map(|word| f32::from_le_bytes([word[0], word[1], word[2], word[3]]))
                .collect()
        });
        let readback_time = started.elapsed();
        Ok((
            Frame { width: scene.width, height: scene.height, rgba, depth },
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
            .map_err(|error| RenderError::GpuCall {
                what: "the GPU did not finish the frame".into(),
                source: Box::new(error),
            })
    }
}
