//! One ray per pixel, marched in f32 through a prepared volume: the semantics of the CPU
//! reference (`reference.rs`) and of the shader (`gpu/raycast.wgsl`) — the same rays, jitter,
//! NaN rule, step-corrected lookup table and early termination at 99.5 % opacity as the shader —
//! with two exact ways to pass over samples: 4³ blocks (a jump over whole empty regions, as
//! the shader does) and single cells (`cells.rs`).

use glam::DVec3;

use crate::reference::{intersect, jitter, world_bounds};
use crate::request::{RenderMode, Scene};

use super::cells::{floor_key, CellBits, CellKeys};
use super::Prepared;
use crate::gpu::SKIP_BLOCK;

/// The vector instructions the march uses: the widest the CPU has, unless `CVOL_CPU_SIMD` says
/// `off` or `avx2` (to measure them, and to test that all give the same frame). Asked once per
/// frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Simd {
    Scalar,
    Avx2,
    /// The same AVX2 code compiled with AVX-512VL too: 32 vector registers instead of 16, so
    /// the ray's constants stay in registers (3–13 % faster, measured in one process against
    /// AVX2; sixteen-lane gathers were tried and were no faster than two of eight).
    Avx512,
}

pub(super) fn simd_available() -> Simd {
    #[cfg(target_arch = "x86_64")]
    {
        let asked = std::env::var("CVOL_CPU_SIMD").unwrap_or_default();
        if asked == "off" || !std::arch::is_x86_feature_detected!("avx2") {
            return Simd::Scalar;
        }
        let avx512 = std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl");
        if asked == "avx2" || !avx512 {
            Simd::Avx2
        } else {
            Simd::Avx512
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    Simd::Scalar
}

/// `$name`: the vector march `$march::<true>` compiled with the target features `$features`
/// (a function's target features cannot be a generic parameter).
macro_rules! compiled_with {
    ($features:literal, $name:ident, $march:ident($($arg:ident: $type:ty),*) -> $out:ty) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $features)]
        unsafe fn $name(&self, $($arg: $type),*) -> $out {
            self.$march::<true>($($arg),*)
        }
    };
}

/// What a ray reads to pass over samples, by mode.
pub(super) enum Skipping<'a> {
    /// Per block the Chebyshev distance to the nearest block that can show; per half-cell 1
    /// when it can show.
    Composite { distance: &'a [u32], cells: &'a CellBits },
    /// Per cell the 16-bit bound of its largest corner; the largest value the transfer
    /// function draws fully transparent.
    Mip { cells: &'a CellKeys, transparent_up_to: f32 },
}

/// A frame's rays over one prepared volume.
pub(super) struct RayCaster<'a> {
    scene: &'a Scene,
    volume: &'a Prepared,
    skipping: Skipping<'a>,
    lut: &'a [[f32; 4]],
    lut_low: f32,
    /// LUT entries per unit of value (0 when the function's points share one value).
    lut_scale: f32,
    low: DVec3,
    high: DVec3,
    /// Index space (texel centres at integers) is `world · scale + offset`.
    scale: DVec3,
    offset: DVec3,
    step: f64,
    background: [f32; 3],
    /// What groups are tested with.
    simd: Simd,
    /// Where the opacity ramp starts (−∞ when the first point is visible): a sample at or below
    /// it is transparent.
    ramp_low: f32,
    half_tan: f64,
}

impl<'a> RayCaster<'a> {
    pub(super) fn new(
        scene: &'a Scene,
        volume: &'a Prepared,
        skipping: Skipping<'a>,
        lut: &'a [[f32; 4]],
        step: f64,
        simd: Simd,
    ) -> Self {
        let (lut_low, lut_high) = scene.transfer.value_range();
        let span = lut_high - lut_low;
        let lut_scale = if span > 0.0 { (lut.len() - 1) as f64 / span } else { 0.0 };
        let (low, high) = world_bounds(scene);
        let factors = DVec3::from_array(volume.factors.map(f64::from));
        let origin = DVec3::from_array(volume.origin.map(|o| o as f64));
        let scale = 1.0 / (scene.spacing * factors);
        let offset = -(factors - 1.0) * 0.5 / factors - origin;
        let bg = scene.background;
        RayCaster {
            scene,
            volume,
            skipping,
            lut,
            lut_low: lut_low as f32,
            lut_scale: lut_scale as f32,
            low,
            high,
            scale,
            offset,
            step,
            background: [bg.x as f32, bg.y as f32, bg.z as f32],
            simd,
            ramp_low: scene.transfer.visible_range().map_or(f32::INFINITY, |(low, _)| low as f32),
            half_tan: scene.camera.half_tan(),
        }
    }

    /// The pixels `columns` of `row`, appended to `out` as the frame's RGBA bytes.
    pub(super) fn row(&self, row: u32, columns: std::ops::Range<u32>, out: &mut Vec<u8>) {
        // The rays of a batch are set up first, then marched: set-up (a square root and seven
        // divisions in f64, each waiting on the one before) overlaps across independent pixels
        // instead of stalling between two marches — a fifth of a frame of a small cube.
        let mut rays = [None; RAY_BATCH];
        // Where the last MIP ray found its maximum (see `mip_with`).
        let mut hint = None;
        let mut first = columns.start;
        while first < columns.end {
            let count = ((columns.end - first) as usize).min(RAY_BATCH);
            for (offset, ray) in rays[..count].iter_mut().enumerate() {
                *ray = self.ray(first + offset as u32, row);
            }
            for ray in &rays[..count] {
                out.extend_from_slice(&self.shade(ray.as_ref(), &mut hint));
            }
            first += count as u32;
        }
    }

    /// The ray of pixel `(column, row)` in index space, `None` where it misses the volume.
    #[inline(always)]
    fn ray(&self, column: u32, row: u32) -> Option<Ray> {
        let scene = self.scene;
        let (origin, direction) = scene.camera.ray_with(
            column as f64,
            row as f64,
            scene.width,
            scene.height,
            self.half_tan,
        );
        let (enter, leave) = intersect(origin, direction, self.low, self.high)?;
        let start = enter + jitter(column, row, scene.jitter_seed) * self.step;
        Some(Ray {
            origin: (origin * self.scale + self.offset).as_vec3().to_array(),
            direction: (direction * self.scale).as_vec3().to_array(),
            start: start as f32,
            leave: leave as f32,
            step: self.step as f32,
        })
    }

    /// The colour of a pixel from its ray, packed as RGBA bytes.
    #[inline(always)]
    fn shade(&self, ray: Option<&Ray>, hint: &mut Option<f32>) -> [u8; 4] {
        let color = match ray {
            None => self.background,
            Some(ray) => match (&self.skipping, self.scene.mode) {
                (Skipping::Composite { distance, cells }, RenderMode::Composite) => {
                    self.composite(ray, distance, cells)
                }
                (Skipping::Mip { cells, transparent_up_to }, RenderMode::Mip) => {
                    let (color, found_at) = self.mip(ray, cells, *transparent_up_to, *hint);
                    *hint = found_at;
                    color
                }
                _ => unreachable!("the skipping data is built for the scene's mode"),
            },
        };
        // floor(x + 0.5), as the shader's pack4x8unorm: `round` is a libm call here (no SSE4.1
        // at the default target), 2 % of a small cube's frame.
        let byte = |c: f32| (c.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
        [byte(color[0]), byte(color[1]), byte(color[2]), 255]
    }

    fn composite(&self, ray: &Ray, distance: &[u32], cells: &CellBits) -> [f32; 3] {
        #[cfg(target_arch = "x86_64")]
        match self.simd {
            // SAFETY: `simd` names only what the CPU reports.
            Simd::Avx512 => return unsafe { self.composite_avx512(ray, distance, cells) },
            Simd::Avx2 => return unsafe { self.composite_avx2(ray, distance, cells) },
            Simd::Scalar => {}
        }
        self.composite_with::<false>(ray, distance, cells)
    }

    // The whole march compiled for AVX2, so that the vector group tests inline into it, and
    // again with AVX-512VL.
    compiled_with!("avx2", composite_avx2,
        composite_with(ray: &Ray, distance: &[u32], cells: &CellBits) -> [f32; 3]);
    compiled_with!("avx2,avx512f,avx512vl", composite_avx512,
        composite_with(ray: &Ray, distance: &[u32], cells: &CellBits) -> [f32; 3]);

    #[inline(always)]
    fn composite_with<const SIMD: bool>(
        &self,
        ray: &Ray,
        distance: &[u32],
        cells: &CellBits,
    ) -> [f32; 3] {
        let v = self.volume;
        let mut color = [0f32; 3];
        let mut alpha = 0f32;
        let mut t = ray.start;
        let mut test = self.test_group::<SIMD>(ray, t, distance, cells);
        'march: while t <= ray.leave {
            let visible = match test {
                Test::Visible(visible) => visible,
                Test::Jump { voxel, reach } => {
                    t = v.skip_past(voxel, reach, t, ray);
                    test = self.test_group::<SIMD>(ray, t, distance, cells);
                    continue;
                }
            };
            // The next group's test, made before this group's samples are composited: its
            // loads then wait beside that work, not after it.
            let next = t + GROUP as f32 * ray.step;
            test = self.test_group::<SIMD>(ray, next, distance, cells);
            if visible == 0 {
                t = next;
                continue;
            }
            // First the group's visible samples (eight in one vector where two or more are
            // visible) and their colours, then the compositing, in order.
            let values = self.group_values::<SIMD>(ray, t, visible);
            let mut mapped = [[0f32; 4]; GROUP];
            let mut count = 0;
            let mut remaining = visible;
            while remaining != 0 {
                let index = remaining.trailing_zeros() as usize;
                remaining &= remaining - 1;
                let value = values[index];
                // At or below the ramp's start the opacity is zero (NaN: a blank).
                if value > self.ramp_low {
                    // The table's opacity is already corrected for the step.
                    mapped[count] = self.transfer(value);
                    count += 1;
                }
            }
            for &[r, g, b, a] in &mapped[..count] {
                let weight = (1.0 - alpha) * a;
                color[0] += weight * r;
                color[1] += weight * g;
                color[2] += weight * b;
                alpha += weight;
                // What is left behind 99.5 % opacity cannot change a byte by more than about
                // one level (as in the shader).
                if alpha >= 0.995 {
                    break 'march;
                }
            }
            t = next;
        }
        let bg = self.background;
        [
            color[0] + (1.0 - alpha) * bg[0],
            color[1] + (1.0 - alpha) * bg[1],
            color[2] + (1.0 - alpha) * bg[2],
        ]
    }

    /// The group of samples from `t` on: a jump where its first sample's block is in an empty
    /// region at least [`MIN_JUMP`] blocks deep (a group's test passes over eight samples, about
    /// two blocks, for less than a jump costs), else which samples can show. The first sample's
    /// block is found from the vector test's own coordinates.
    #[inline(always)]
    fn test_group<const SIMD: bool>(
        &self,
        ray: &Ray,
        t: f32,
        distance: &[u32],
        cells: &CellBits,
    ) -> Test {
        #[cfg(target_arch = "x86_64")]
        if SIMD {
            // SAFETY: SIMD is true only under `composite_avx2` and `composite_avx512`.
            return unsafe { avx2::test_group(self.volume, ray, t, distance, cells) };
        }
        let v = self.volume;
        let (_, first) = v.locate(ray.at(t));
        let reach = distance[v.block_index(first.voxel)];
        if reach >= MIN_JUMP {
            return Test::Jump { voxel: first.voxel, reach };
        }
        Test::Visible(self.group_mask::<false>(ray, t, Group::Visible(cells)))
    }

    // MIP frames need no block jumps: a jump past one block (all a block's maximum allows)
    // costs more than the group test that passes over two.
    fn mip(
        &self,
        ray: &Ray,
        cells: &CellKeys,
        transparent_up_to: f32,
        hint: Option<f32>,
    ) -> ([f32; 3], Option<f32>) {
        #[cfg(target_arch = "x86_64")]
        match self.simd {
            // SAFETY: `simd` names only what the CPU reports.
            Simd::Avx512 => return unsafe { self.mip_avx512(ray, cells, transparent_up_to, hint) },
            Simd::Avx2 => return unsafe { self.mip_avx2(ray, cells, transparent_up_to, hint) },
            Simd::Scalar => {}
        }
        self.mip_with::<false>(ray, cells, transparent_up_to, hint)
    }

    compiled_with!("avx2", mip_avx2, mip_with(ray: &Ray, cells: &CellKeys,
        transparent_up_to: f32, hint: Option<f32>) -> ([f32; 3], Option<f32>));
    compiled_with!("avx2,avx512f,avx512vl", mip_avx512, mip_with(ray: &Ray, cells: &CellKeys,
        transparent_up_to: f32, hint: Option<f32>) -> ([f32; 3], Option<f32>));

    /// The pixel's colour and the ray parameter of its maximum. `hint`, where the ray of the
    /// pixel before found its maximum, is where this one starts looking: the sample of this ray
    /// nearest to it is almost as large, and every sample at most the maximum so far is passed
    /// over by its cell's key, so a good first maximum spares most interpolations. The
    /// maximum of a set of samples does not depend on the order they are visited in, so the
    /// pixel is the same with any hint or none.
    #[inline(always)]
    fn mip_with<const SIMD: bool>(
        &self,
        ray: &Ray,
        cells: &CellKeys,
        transparent_up_to: f32,
        hint: Option<f32>,
    ) -> ([f32; 3], Option<f32>) {
        let mut maximum = f32::NEG_INFINITY;
        let mut found_at = None;
        // A sample at most `needed` cannot change the pixel: it does not raise the maximum, or
        // the maximum stays drawn fully transparent. Its key changes only with the maximum.
        let mut needed_key = floor_key(transparent_up_to);
        // Group `g` starts at `start + 8g · step` (a product, not a running sum, so that the
        // hint's sample is computed exactly as the march computes it).
        let group_start = |group: u32| ray.start + (group * GROUP as u32) as f32 * ray.step;
        if let Some(at) = hint {
            let sample = (at - ray.start) / ray.step + 0.5;
            if sample >= 0.0 && sample < (u32::MAX / 2) as f32 {
                let sample = sample as u32;
                let t =
                    group_start(sample / GROUP as u32) + (sample % GROUP as u32) as f32 * ray.step;
                if t <= ray.leave {
                    let (position, cell) = self.volume.locate(ray.at(t));
                    let value = self.volume.sample(position, &cell);
                    if !value.is_nan() {
                        maximum = value;
                        found_at = Some(t);
                        needed_key = floor_key(maximum.max(transparent_up_to));
                    }
                }
            }
        }
        let mut group = 0;
        let mut t = ray.start;
        // Past the table's last entry every value is drawn alike: nothing further along the
        // ray can change the pixel once the maximum is there.
        while t <= ray.leave && !self.saturates(maximum) {
            let candidates = self.group_mask::<SIMD>(ray, t, Group::Above(cells, needed_key));
            if candidates != 0 {
                // The candidates' samples (in one vector where two or more are), then in order.
                let values = self.group_values::<SIMD>(ray, t, candidates);
                let mut remaining = candidates;
                while remaining != 0 {
                    let index = remaining.trailing_zeros() as usize;
                    remaining &= remaining - 1;
                    let value = values[index];
                    if !value.is_nan() && (found_at.is_none() || value > maximum) {
                        maximum = value;
                        found_at = Some(t + index as f32 * ray.step);
                        needed_key = floor_key(maximum.max(transparent_up_to));
                    }
                }
            }
            group += 1;
            t = group_start(group);
        }
        if found_at.is_none() {
            return (self.background, None);
        }
        let [r, g, b, a] = self.transfer(maximum);
        let bg = self.background;
        (
            [a * r + (1.0 - a) * bg[0], a * g + (1.0 - a) * bg[1], a * b + (1.0 - a) * bg[2]],
            found_at,
        )
    }

    /// The samples of a group at the bits of `mask` (others unspecified), with the NaN rule:
    /// in AVX2 gathers where two or more are wanted, else one by one; the same arithmetic in
    /// the same order either way, so the same values.
    #[inline(always)]
    fn group_values<const SIMD: bool>(&self, ray: &Ray, t: f32, mask: u32) -> [f32; GROUP] {
        let v = self.volume;
        let mut values = [f32::NAN; GROUP];
        #[cfg(target_arch = "x86_64")]
        if SIMD && v.values.len() < i32::MAX as usize && mask.count_ones() >= 2 {
            // SAFETY: SIMD is true only under `composite_avx2`; indices fit in i32.
            values = unsafe { avx2::group_values(v, ray, t, mask) };
            let mut blanks = mask;
            while blanks != 0 {
                let index = blanks.trailing_zeros() as usize;
                blanks &= blanks - 1;
                if values[index].is_nan() {
                    // A NaN or infinite corner: the rule corner by corner.
                    let (position, cell) = v.locate(ray.at(t + index as f32 * ray.step));
                    values[index] = v.sample(position, &cell);
                }
            }
            return values;
        }
        let mut remaining = mask;
        while remaining != 0 {
            let index = remaining.trailing_zeros() as usize;
            remaining &= remaining - 1;
            let (position, cell) = v.locate(ray.at(t + index as f32 * ray.step));
            values[index] = v.sample(position, &cell);
        }
        values
    }

    /// Which of the [`GROUP`] samples from `t` on (bit `i`: the sample at `t + i · step`) are
    /// on the ray and pass `group`'s test: eight cell lookups in one AVX2 gather where the CPU
    /// has it, else one by one, with the same arithmetic (so the same bits) either way. (A
    /// vector march tests its composite groups in `avx2::test_group`, with the jump test.)
    #[inline(always)]
    fn group_mask<const SIMD: bool>(&self, ray: &Ray, t: f32, group: Group) -> u32 {
        #[cfg(target_arch = "x86_64")]
        if let (true, Group::Above(cells, key)) = (SIMD, &group) {
            // SAFETY: SIMD is true only under the AVX2 and AVX-512 marches.
            return unsafe { avx2::above_mask(self.volume, ray, t, cells, *key) };
        }
        let mut mask = 0;
        for index in 0..GROUP {
            let t_i = t + index as f32 * ray.step;
            let (position, cell) = self.volume.locate(ray.at(t_i));
            let passes = match group {
                Group::Visible(cells) => cells.get(half_cell(position)),
                Group::Above(cells, key) => cells.get(cell.voxel) > key,
            };
            mask |= u32::from(t_i <= ray.leave && passes) << index;
        }
        mask
    }

    /// True where `value` and every larger value take the lookup table's last entry: the
    /// position `transfer` computes is clamped there (it does not decrease as the value grows).
    #[inline(always)]
    fn saturates(&self, value: f32) -> bool {
        let last = (self.lut.len() - 1) as f32;
        if self.lut_scale > 0.0 {
            (value - self.lut_low) * self.lut_scale >= last
        } else {
            value >= self.lut_low
        }
    }

    /// The lookup table at `value`, piecewise linear between entries, clamped (as the shader).
    #[inline(always)]
    fn transfer(&self, value: f32) -> [f32; 4] {
        let last = (self.lut.len() - 1) as f32;
        let position = if self.lut_scale > 0.0 {
            ((value - self.lut_low) * self.lut_scale).clamp(0.0, last)
        } else if value >= self.lut_low {
            last
        } else {
            0.0
        };
        let i0 = position as usize;
        let i1 = (i0 + 1).min(self.lut.len() - 1);
        let w = position - i0 as f32;
        let (a, b) = (self.lut[i0], self.lut[i1]);
        [
            a[0] + w * (b[0] - a[0]),
            a[1] + w * (b[1] - a[1]),
            a[2] + w * (b[2] - a[2]),
            a[3] + w * (b[3] - a[3]),
        ]
    }
}

/// The half-cell of a clamped position: the doubled position's integer part per axis.
#[inline(always)]
fn half_cell(position: [f32; 3]) -> [usize; 3] {
    // SAFETY: as in `locate`, the doubled clamped coordinate is finite, non-negative and small.
    position.map(|p| unsafe { (p + p).to_int_unchecked::<u32>() } as usize)
}

/// The least block distance worth a jump (see `composite`).
const MIN_JUMP: u32 = 3;

/// Samples tested at once: a ray passes over its samples in groups of eight, one vector.
const GROUP: usize = 8;

/// What a composite ray does with a group of samples (see `RayCaster::test_group`).
pub(super) enum Test {
    /// Bit `i`: sample `i` is on the ray and in a half-cell that can show.
    Visible(u32),
    /// Jump past the empty region `reach` blocks around the block of `voxel`.
    Jump { voxel: [usize; 3], reach: u32 },
}

/// The test a group's samples are put to.
pub(super) enum Group<'a> {
    /// The half-cell can show.
    Visible(&'a CellBits),
    /// The cell's bound is above this key (it can raise the maximum).
    Above(&'a CellKeys, u16),
}

/// Rays set up together before they are marched (see `RayCaster::row`).
const RAY_BATCH: usize = 16;

/// A ray in index space: samples at `start + k · step` up to `leave`.
#[derive(Clone, Copy)]
pub(super) struct Ray {
    origin: [f32; 3],
    direction: [f32; 3],
    start: f32,
    leave: f32,
    step: f32,
}

impl Ray {
    fn at(&self, t: f32) -> [f32; 3] {
        [
            self.origin[0] + t * self.direction[0],
            self.origin[1] + t * self.direction[1],
            self.origin[2] + t * self.direction[2],
        ]
    }
}

/// The cell a sample falls in.
pub(super) struct Cell {
    /// Its first corner, `[x, y, z]`.
    voxel: [usize; 3],
    /// Index of that corner (and of the cell) in the volume's arrays.
    index: usize,
}

impl Prepared {
    /// The clamped position of an index-space point and its cell.
    #[inline(always)]
    fn locate(&self, point: [f32; 3]) -> ([f32; 3], Cell) {
        let [nx, ny, _] = self.dims;
        // `max` before `min`: a NaN coordinate becomes 0, so every position is in range.
        let position = [
            point[0].max(0.0).min(self.last[0]),
            point[1].max(0.0).min(self.last[1]),
            point[2].max(0.0).min(self.last[2]),
        ];
        // SAFETY: each coordinate is finite and in [0, last], last < 2³²: the truncation
        // (which is the floor here) is representable. The checked `as` conversion costs a
        // sixth of the invisible sample's time.
        let voxel = position.map(|p| unsafe { p.to_int_unchecked::<u32>() } as usize);
        let index = (voxel[2] * ny + voxel[1]) * nx + voxel[0];
        (position, Cell { voxel, index })
    }

    fn block_index(&self, voxel: [usize; 3]) -> usize {
        let [gx, gy, _] = self.ranges.grid;
        ((voxel[2] / SKIP_BLOCK) * gy + voxel[1] / SKIP_BLOCK) * gx + voxel[0] / SKIP_BLOCK
    }

    /// The ray parameter of the first sample (on the ray's grid) past the cube of blocks
    /// `reach` blocks around the block of `voxel` (as `skip_past` in the shader).
    fn skip_past(&self, voxel: [usize; 3], reach: u32, t: f32, ray: &Ray) -> f32 {
        let block = SKIP_BLOCK as f32;
        let extent = reach as f32 * block;
        let mut exit = f32::MAX;
        for ((&d, &origin), &voxel) in ray.direction.iter().zip(&ray.origin).zip(&voxel) {
            let start = (voxel / SKIP_BLOCK) as f32 * block;
            if d > 1e-30 {
                exit = exit.min((start + extent - origin) / d);
            } else if d < -1e-30 {
                exit = exit.min((start + block - extent - origin) / d);
            }
        }
        // `ceil` without SSE4.1 is a libm call, which the jump would spend most of its time in.
        let steps = (exit - t) / ray.step;
        let whole = steps as i32 as f32;
        let ceiling = if whole < steps { whole + 1.0 } else { whole };
        t + ceiling.max(1.0) * ray.step
    }

    /// The trilinear sample at a clamped `position` of `cell`, with the NaN rule of
    /// `LevelVolume::sample`. Where all eight corners are finite that is one interpolation;
    /// any other corner makes it NaN (0 · ∞ included) and the rule is applied corner by corner.
    #[inline(always)]
    fn sample(&self, position: [f32; 3], cell: &Cell) -> f32 {
        let [nx, ny, _] = self.dims;
        let [x, y, z] = cell.voxel;
        let dx = usize::from(x + 1 < self.dims[0]);
        let dy = usize::from(y + 1 < self.dims[1]) * nx;
        let dz = usize::from(z + 1 < self.dims[2]) * nx * ny;
        let w = [position[0] - x as f32, position[1] - y as f32, position[2] - z as f32];
        let at = |offset: usize| self.values[cell.index + offset];
        let lerp = |a: f32, b: f32, t: f32| a + t * (b - a);
        let c00 = lerp(at(0), at(dx), w[0]);
        let c10 = lerp(at(dy), at(dy + dx), w[0]);
        let c01 = lerp(at(dz), at(dz + dx), w[0]);
        let c11 = lerp(at(dz + dy), at(dz + dy + dx), w[0]);
        let value = lerp(lerp(c00, c10, w[1]), lerp(c01, c11, w[1]), w[2]);
        if !value.is_nan() {
            return value;
        }
        let offsets = [0, dx, dy, dy + dx, dz, dz + dx, dz + dy, dz + dy + dx];
        // The corner picked at weight 0.5 is the upper one, as in the reference.
        let nearest = usize::from(w[0] >= 0.5)
            | usize::from(w[1] >= 0.5) << 1
            | usize::from(w[2] >= 0.5) << 2;
        if at(offsets[nearest]).is_nan() {
            return f32::NAN;
        }
        let (mut sum, mut total) = (0f32, 0f32);
        for (corner, &offset) in offsets.iter().enumerate() {
            let pick = |axis: usize| if corner >> axis & 1 == 1 { w[axis] } else { 1.0 - w[axis] };
            let weight = pick(0) * pick(1) * pick(2);
            let value = at(offset);
            if weight > 0.0 && !value.is_nan() {
                sum += weight * value;
                total += weight;
            }
        }
        if total > 0.0 {
            sum / total
        } else {
            f32::NAN
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{CellBits, CellKeys, Prepared, Ray, Test, GROUP, MIN_JUMP};

    /// [`super::RayCaster::group_mask`] of `Group::Above` in AVX2: the same products and sums
    /// in the same order (no fused multiply-add), the same clamp and truncation.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn above_mask(
        volume: &Prepared,
        ray: &Ray,
        t: f32,
        cells: &CellKeys,
        key: u16,
    ) -> u32 {
        let lanes = _mm256_setr_ps(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0);
        let t_i = _mm256_add_ps(_mm256_set1_ps(t), _mm256_mul_ps(lanes, _mm256_set1_ps(ray.step)));
        let on_ray =
            _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(t_i, _mm256_set1_ps(ray.leave))) as u32;
        // No closure here: it would not inherit the target feature (see `group_values`).
        let (x, y, z) = (
            _mm256_cvttps_epi32(clamped_axis(ray.origin[0], ray.direction[0], volume.last[0], t_i)),
            _mm256_cvttps_epi32(clamped_axis(ray.origin[1], ray.direction[1], volume.last[1], t_i)),
            _mm256_cvttps_epi32(clamped_axis(ray.origin[2], ray.direction[2], volume.last[2], t_i)),
        );
        let (keys, [gx, gy, _]) = cells.raw();
        let brick = brick_index(x, y, z, 2, gx, gy);
        let within = _mm256_or_si256(
            _mm256_or_si256(
                _mm256_slli_epi32::<4>(_mm256_and_si256(z, _mm256_set1_epi32(3))),
                _mm256_slli_epi32::<2>(_mm256_and_si256(y, _mm256_set1_epi32(3))),
            ),
            _mm256_and_si256(x, _mm256_set1_epi32(3)),
        );
        let index = _mm256_add_epi32(_mm256_slli_epi32::<6>(brick), within);
        // SAFETY: clamped voxels give key indices inside `keys`, which has one element
        // of padding, so the 32 bits read at the last key stay inside it.
        let gathered = _mm256_i32gather_epi32::<2>(keys.as_ptr() as *const i32, index);
        let bound = _mm256_and_si256(gathered, _mm256_set1_epi32(0xffff));
        let above = _mm256_cmpgt_epi32(bound, _mm256_set1_epi32(i32::from(key)));
        _mm256_movemask_ps(_mm256_castsi256_ps(above)) as u32 & on_ray & ((1 << GROUP) - 1)
    }

    /// [`super::RayCaster::test_group`] in AVX2: the jump test from lane 0 of the vector
    /// test's coordinates (the half-cell's integer part halved is the voxel `locate` finds:
    /// the same clamped position, doubled exactly), then the visible bits.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn test_group(
        volume: &Prepared,
        ray: &Ray,
        t: f32,
        distance: &[u32],
        cells: &CellBits,
    ) -> Test {
        let (on_ray, [x, y, z]) = half_cells(volume, ray, t);
        let voxel = [
            (_mm256_cvtsi256_si32(x) >> 1) as usize,
            (_mm256_cvtsi256_si32(y) >> 1) as usize,
            (_mm256_cvtsi256_si32(z) >> 1) as usize,
        ];
        let reach = distance[volume.block_index(voxel)];
        if reach >= MIN_JUMP {
            return Test::Jump { voxel, reach };
        }
        Test::Visible(visible_bits(cells, x, y, z) & on_ray & ((1 << GROUP) - 1))
    }

    /// Whether each sample from `t` on is on the ray, and its half-cell (twice the clamped
    /// position's integer part) per axis.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn half_cells(volume: &Prepared, ray: &Ray, t: f32) -> (u32, [__m256i; 3]) {
        let lanes = _mm256_setr_ps(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0);
        let t_i = _mm256_add_ps(_mm256_set1_ps(t), _mm256_mul_ps(lanes, _mm256_set1_ps(ray.step)));
        let on_ray =
            _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(t_i, _mm256_set1_ps(ray.leave))) as u32;
        let px = clamped_axis(ray.origin[0], ray.direction[0], volume.last[0], t_i);
        let py = clamped_axis(ray.origin[1], ray.direction[1], volume.last[1], t_i);
        let pz = clamped_axis(ray.origin[2], ray.direction[2], volume.last[2], t_i);
        let half = [
            _mm256_cvttps_epi32(_mm256_add_ps(px, px)),
            _mm256_cvttps_epi32(_mm256_add_ps(py, py)),
            _mm256_cvttps_epi32(_mm256_add_ps(pz, pz)),
        ];
        (on_ray, half)
    }

    /// The bits of the half-cells `x`, `y`, `z` (see `CellBits`).
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn visible_bits(cells: &CellBits, x: __m256i, y: __m256i, z: __m256i) -> u32 {
        let (words, [gx, gy, _]) = cells.raw();
        let brick = brick_index(x, y, z, 3, gx, gy);
        let word64 = _mm256_add_epi32(
            _mm256_slli_epi32::<3>(brick),
            _mm256_and_si256(z, _mm256_set1_epi32(7)),
        );
        let bit64 = _mm256_or_si256(
            _mm256_slli_epi32::<3>(_mm256_and_si256(y, _mm256_set1_epi32(7))),
            _mm256_and_si256(x, _mm256_set1_epi32(7)),
        );
        let word32 =
            _mm256_add_epi32(_mm256_slli_epi32::<1>(word64), _mm256_srli_epi32::<5>(bit64));
        // SAFETY: clamped voxels give word indices inside `words` (see `CellBits::raw`).
        let gathered = _mm256_i32gather_epi32::<4>(words.as_ptr() as *const i32, word32);
        let bit = _mm256_srlv_epi32(gathered, _mm256_and_si256(bit64, _mm256_set1_epi32(31)));
        _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_slli_epi32::<31>(bit))) as u32
    }

    /// [`super::RayCaster::group_values`]: the fast interpolation of `Prepared::sample` in
    /// eight lanes, gathering only the lanes of `mask`; a lane with a NaN or infinite corner
    /// comes out NaN or infinite, as there, for the caller's corner-by-corner rule.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn group_values(
        volume: &Prepared,
        ray: &Ray,
        t: f32,
        mask: u32,
    ) -> [f32; GROUP] {
        let lanes = _mm256_setr_ps(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0);
        let t_i = _mm256_add_ps(_mm256_set1_ps(t), _mm256_mul_ps(lanes, _mm256_set1_ps(ray.step)));
        let [nx, ny, nz] = volume.dims.map(|n| n as i32);
        let mut position = [_mm256_setzero_ps(); 3];
        let mut voxel = [_mm256_setzero_si256(); 3];
        let mut weight = [_mm256_setzero_ps(); 3];
        for axis in 0..3 {
            let p = _mm256_add_ps(
                _mm256_set1_ps(ray.origin[axis]),
                _mm256_mul_ps(t_i, _mm256_set1_ps(ray.direction[axis])),
            );
            position[axis] = _mm256_min_ps(
                _mm256_max_ps(p, _mm256_setzero_ps()),
                _mm256_set1_ps(volume.last[axis]),
            );
            voxel[axis] = _mm256_cvttps_epi32(position[axis]);
            weight[axis] = _mm256_sub_ps(position[axis], _mm256_cvtepi32_ps(voxel[axis]));
        }
        let [x, y, z] = voxel;
        let base = _mm256_add_epi32(
            _mm256_mullo_epi32(
                _mm256_add_epi32(_mm256_mullo_epi32(z, _mm256_set1_epi32(ny)), y),
                _mm256_set1_epi32(nx),
            ),
            x,
        );
        // Macros, not closures: a closure would not inherit this function's target feature,
        // and its intrinsics would become calls.
        // The next corner along an axis, or the same one at the far face.
        macro_rules! step_to {
            ($coordinate:expr, $extent:expr, $stride:expr) => {
                _mm256_and_si256(
                    _mm256_cmpgt_epi32(_mm256_set1_epi32($extent - 1), $coordinate),
                    _mm256_set1_epi32($stride),
                )
            };
        }
        let dx = step_to!(x, nx, 1);
        let dy = step_to!(y, ny, nx);
        let dz = step_to!(z, nz, nx * ny);
        let bits = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
        let wanted = _mm256_cmpgt_epi32(
            _mm256_and_si256(_mm256_set1_epi32(mask as i32), bits),
            _mm256_setzero_si256(),
        );
        let source = volume.values.as_ptr();
        // SAFETY (each gather): every lane's index is a corner of a clamped cell, inside
        // `values`; lanes outside `mask` are not read.
        macro_rules! at {
            ($offset:expr) => {
                _mm256_mask_i32gather_ps::<4>(
                    _mm256_setzero_ps(),
                    source,
                    _mm256_add_epi32(base, $offset),
                    _mm256_castsi256_ps(wanted),
                )
            };
        }
        macro_rules! lerp {
            ($a:expr, $b:expr, $w:expr) => {{
                let (a, b) = ($a, $b);
                _mm256_add_ps(a, _mm256_mul_ps($w, _mm256_sub_ps(b, a)))
            }};
        }
        let dxy = _mm256_add_epi32(dx, dy);
        let c00 = lerp!(at!(_mm256_setzero_si256()), at!(dx), weight[0]);
        let c10 = lerp!(at!(dy), at!(dxy), weight[0]);
        let c01 = lerp!(at!(dz), at!(_mm256_add_epi32(dz, dx)), weight[0]);
        let c11 = lerp!(at!(_mm256_add_epi32(dz, dy)), at!(_mm256_add_epi32(dz, dxy)), weight[0]);
        let value = lerp!(lerp!(c00, c10, weight[1]), lerp!(c01, c11, weight[1]), weight[2]);
        let mut out = [0f32; GROUP];
        _mm256_storeu_ps(out.as_mut_ptr(), value);
        out
    }

    /// The clamped coordinate along one axis of the samples at `t_i`.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn clamped_axis(origin: f32, direction: f32, last: f32, t_i: __m256) -> __m256 {
        let p =
            _mm256_add_ps(_mm256_set1_ps(origin), _mm256_mul_ps(t_i, _mm256_set1_ps(direction)));
        // `max_ps` returns its second operand for NaN, as `f32::max` returns the number.
        _mm256_min_ps(_mm256_max_ps(p, _mm256_setzero_ps()), _mm256_set1_ps(last))
    }

    /// `((z >> shift) · gy + (y >> shift)) · gx + (x >> shift)` per lane.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn brick_index(
        x: __m256i,
        y: __m256i,
        z: __m256i,
        shift: i32,
        gx: usize,
        gy: usize,
    ) -> __m256i {
        let count = _mm_cvtsi32_si128(shift);
        let (bx, by, bz) =
            (_mm256_srl_epi32(x, count), _mm256_srl_epi32(y, count), _mm256_srl_epi32(z, count));
        let row = _mm256_add_epi32(_mm256_mullo_epi32(bz, _mm256_set1_epi32(gy as i32)), by);
        _mm256_add_epi32(_mm256_mullo_epi32(row, _mm256_set1_epi32(gx as i32)), bx)
    }
}
