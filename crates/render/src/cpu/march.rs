//! One ray per traced pixel (`fill.rs` decides which), marched in f32 through a prepared
//! volume: the semantics of the CPU reference (`reference.rs`) and of the shader
//! (`gpu/raycast.wgsl`) — the same rays, jitter, NaN rule, step-corrected lookup table and
//! early termination at 99.5 % opacity as the shader — with two exact ways to pass over
//! samples: 4³ blocks (a jump over whole empty regions, as the shader does) and single cells
//! (`cells.rs`). The rays and samples are set up in `setup.rs`; the vector instructions and
//! their dispatch are in `simd.rs`.

use std::ops::Range;

use glam::DVec3;

use crate::geometry::{hash_of_row, jitter_with, world_bounds};
#[cfg(test)]
use crate::geometry::{intersect, jitter};
use crate::iso::{shade, IsoLevel, BISECTION_VOXELS};
use crate::labels::MaskShading;
use crate::request::{Pixels, RenderMode, Scene};

use super::cells::{floor_key, octant_bound, CellBits, CellKeys, MipKeys, SPAN, STRADDLES};
use super::schedule::Piece;
use super::setup::{half_cell, Ray};
#[cfg(target_arch = "x86_64")]
use super::simd::avx2;
use super::simd::{compiled_with, Simd};
use super::Prepared;
/// What a ray reads to pass over samples, by mode.
pub(super) enum Skipping<'a> {
    /// Per block the Chebyshev distance to the nearest block that can show; per half-cell 1
    /// when it can show.
    Composite { distance: &'a [u32], cells: &'a CellBits },
    /// Per cell the 16-bit bound of its largest corner and of its other octants, and per span
    /// of cells (read as `tests` says); the largest value the transfer function draws fully
    /// transparent.
    Mip { cells: &'a MipKeys, tests: MipTests, transparent_up_to: f32 },
    /// Per block the Chebyshev distance to the nearest block whose values reach from the
    /// lowest level to the highest (where a crossing can be).
    /// And per cell its band among the levels (`cells::iso_bands`).
    Iso { distance: &'a [u32], levels: &'a [IsoLevel], bands: &'a [u8] },
}

/// Which of its keys a MIP ray is tested by besides each cell's bound: the span keys and the
/// octants' bounds (see `cells::MipKeys`). Both by default; `CVOL_CPU_SPANS=off` and
/// `CVOL_CPU_OCTANTS=off` leave one out, to measure it and to test that the frame is the same.
/// Asked once per frame.
#[derive(Clone, Copy)]
pub(super) struct MipTests {
    pub(super) spans: bool,
    pub(super) octants: bool,
}

impl MipTests {
    #[cfg(test)]
    pub(super) const ALL: MipTests = MipTests { spans: true, octants: true };

    pub(super) fn asked() -> MipTests {
        let on = |variable: &str| std::env::var(variable).map_or(true, |value| value != "off");
        MipTests { spans: on("CVOL_CPU_SPANS"), octants: on("CVOL_CPU_OCTANTS") }
    }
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
    /// A mask's sources shown (`labels.rs`): every visible sample looks its label up.
    mask: Option<&'a MaskShading>,
}

impl<'a> RayCaster<'a> {
    pub(super) fn new(
        scene: &'a Scene,
        volume: &'a Prepared,
        skipping: Skipping<'a>,
        lut: &'a [[f32; 4]],
        step: f64,
        simd: Simd,
        mask: Option<&'a MaskShading>,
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
            mask,
        }
    }

    /// The clamped index-space position of the sample at ray parameter `t` (what a mask's
    /// label is looked up at).
    #[inline(always)]
    fn position_at(&self, ray: &Ray, t: f32) -> [f32; 3] {
        self.volume.locate(ray.at(t)).0
    }

    /// The pixels `columns × rows` of the frame drawn (a preview's: half the scene's), every one
    /// traced but those a frame finishing a preview takes from it: a tile of a frame that is not
    /// filled (`fill.rs` draws the others, through the same [`Rows`]).
    pub(super) fn tile(&self, columns: Range<u32>, rows: Range<u32>) -> Piece {
        // A preview's pixel (i, j) is the scene's (2i, 2j); a frame finishing a preview takes
        // those from it.
        let (stride, preview) = match &self.scene.pixels {
            Pixels::All => (1, None),
            Pixels::Preview => (2, None),
            Pixels::Rest(preview) => (1, Some(preview.as_ref())),
        };
        let mut drawn = Rows::new(self, columns.len(), rows.len());
        for row in rows {
            let preview = preview.filter(|_| row % 2 == 0);
            drawn.row(self, row, stride, columns.clone(), |_, column| {
                preview.filter(|_| column % 2 == 0).map(|p| p.pixel(column / 2, row / 2))
            });
        }
        drawn.piece
    }

    /// Traces the pixels `(index, column)` of scene row `row` and hands each to `put` by its
    /// index, with its depth (+∞ when the scene asks for none). The rays of a batch are set up
    /// first, then marched: set-up (a square root and seven divisions in f64, each waiting on
    /// the one before) overlaps across independent pixels instead of stalling between two
    /// marches — a fifth of a frame of a small cube. `hint` is where the last MIP ray found
    /// its maximum (see `mip_with`), passed from ray to ray.
    pub(super) fn trace(
        &self,
        row: u32,
        pixels: &[(usize, u32)],
        hint: &mut Option<f32>,
        mut put: impl FnMut(usize, Pixel),
    ) {
        let mut rays = [None; RAY_BATCH];
        for batch in pixels.chunks(RAY_BATCH) {
            let mut columns = [0u32; RAY_BATCH];
            for (lane, (_, column)) in batch.iter().enumerate() {
                columns[lane] = *column;
            }
            self.rays(&columns, row, &mut rays);
            for (&(index, column), ray) in batch.iter().zip(&rays) {
                let (pixel, at) = self.shade(ray.as_ref(), hint);
                let depth =
                    if self.scene.depth { self.depth_of(column, row, at) } else { f32::INFINITY };
                put(index, (pixel, depth));
            }
        }
    }

    /// The world ray of pixel `(column, row)`: origin and unit direction.
    #[inline(always)]
    fn world_ray(&self, column: u32, row: u32) -> (DVec3, DVec3) {
        let scene = self.scene;
        scene.camera.ray_with(column as f64, row as f64, scene.width, scene.height, self.half_tan)
    }

    /// The rays of the [`RAY_BATCH`] pixels `columns` of `row` (the lanes past a batch's last
    /// pixel unused), lane by lane in arrays so that the compiler makes vectors of the
    /// arithmetic (a square root and eight divisions per ray, each waiting on the one before,
    /// were a fifth of a small cube's frame). The same operations in the same
    /// order as `Camera::ray_with`, `geometry::intersect` and `jitter`: the same rays, bit for
    /// bit (tested against the one-at-a-time set-up, `ray`).
    fn rays(&self, columns: &[u32; RAY_BATCH], row: u32, out: &mut [Option<Ray>; RAY_BATCH]) {
        #[cfg(target_arch = "x86_64")]
        if self.simd != Simd::Scalar {
            // SAFETY: `simd` names only what the CPU reports, and it has AVX2.
            return unsafe { self.rays_avx2(columns, row, out) };
        }
        self.rays_with::<false>(columns, row, out)
    }

    compiled_with!("avx2", rays_avx2,
        rays_with(columns: &[u32; RAY_BATCH], row: u32, out: &mut [Option<Ray>; RAY_BATCH]) -> ());

    #[inline(always)]
    fn rays_with<const SIMD: bool>(
        &self,
        columns: &[u32; RAY_BATCH],
        row: u32,
        out: &mut [Option<Ray>; RAY_BATCH],
    ) {
        let scene = self.scene;
        let camera = &scene.camera;
        let (width, height) = (scene.width as f64, scene.height as f64);
        let aspect = width / height;
        let ndc_y = 1.0 - 2.0 * (row as f64 + 0.5) / height;
        let up = ndc_y * camera.up;
        let (low, high) = (self.low.to_array(), self.high.to_array());
        let row_hash = hash_of_row(row);
        // Per lane, axis-major: each loop below is one vector instruction per operation.
        let mut o = [[0f64; RAY_BATCH]; 3];
        let mut d = [[0f64; RAY_BATCH]; 3];
        let mut ndc_x = [0f64; RAY_BATCH];
        for (ndc, &column) in ndc_x.iter_mut().zip(columns) {
            // Columns are below 2³¹: as i32 they convert to f64 in one instruction.
            *ndc = 2.0 * (column as i32 as f64 + 0.5) / width - 1.0;
        }
        let (position, forward, right) =
            (camera.position.to_array(), camera.forward.to_array(), camera.right.to_array());
        let up = up.to_array();
        for axis in 0..3 {
            for lane in 0..RAY_BATCH {
                let across = up[axis] + ndc_x[lane] * aspect * right[axis];
                if camera.parallel {
                    o[axis][lane] = position[axis] + camera.parallel_scale * across;
                    d[axis][lane] = forward[axis];
                } else {
                    o[axis][lane] = position[axis];
                    d[axis][lane] = forward[axis] + self.half_tan * across;
                }
            }
        }
        if !camera.parallel {
            // `DVec3::normalize`: times the reciprocal of the length.
            let [dx, dy, dz] = &mut d;
            for ((x, y), z) in dx.iter_mut().zip(dy.iter_mut()).zip(dz.iter_mut()) {
                let scale = 1.0 / (*x * *x + *y * *y + *z * *z).sqrt();
                (*x, *y, *z) = (*x * scale, *y * scale, *z * scale);
            }
        }
        // `geometry::intersect` without branches.
        let mut enter = [0f64; RAY_BATCH];
        let mut leave = [f64::INFINITY; RAY_BATCH];
        let mut hit = [true; RAY_BATCH];
        for axis in 0..3 {
            for lane in 0..RAY_BATCH {
                let (origin, direction) = (o[axis][lane], d[axis][lane]);
                let a = (low[axis] - origin) / direction;
                let b = (high[axis] - origin) / direction;
                let flat = direction.abs() < 1e-300;
                let outside = origin < low[axis] || origin > high[axis];
                hit[lane] &= !(flat && outside);
                let (a, b) = if a > b { (b, a) } else { (a, b) };
                enter[lane] = if flat { enter[lane] } else { enter[lane].max(a) };
                leave[lane] = if flat { leave[lane] } else { leave[lane].min(b) };
            }
        }
        for (lane, ray) in out.iter_mut().enumerate() {
            *ray = None;
            if !(hit[lane] && enter[lane] <= leave[lane]) {
                continue;
            }
            let column = columns[lane];
            let start = enter[lane] + jitter_with(column, row_hash, scene.jitter_seed) * self.step;
            let o = DVec3::new(o[0][lane], o[1][lane], o[2][lane]);
            let d = DVec3::new(d[0][lane], d[1][lane], d[2][lane]);
            *ray = Some(self.indexed(o, d, start, leave[lane]));
        }
    }

    /// The ray of pixel `(column, row)` in index space, `None` where it misses the volume, one
    /// at a time as the reference sets it up: what [`RayCaster::rays`] is tested against.
    #[cfg(test)]
    fn ray(&self, column: u32, row: u32) -> Option<Ray> {
        let scene = self.scene;
        let (origin, direction) = self.world_ray(column, row);
        let (enter, leave) = intersect(origin, direction, self.low, self.high)?;
        let start = enter + jitter(column, row, scene.jitter_seed) * self.step;
        Some(self.indexed(origin, direction, start, leave))
    }

    /// The world ray from `origin` along the unit `direction`, sampled from `start` to `leave`,
    /// in index space.
    #[inline(always)]
    fn indexed(&self, origin: DVec3, direction: DVec3, start: f64, leave: f64) -> Ray {
        let direction = (direction * self.scale).as_vec3().to_array();
        let step = self.step as f32;
        Ray {
            origin: (origin * self.scale + self.offset).as_vec3().to_array(),
            direction,
            inverse: direction.map(|d| 1.0 / d),
            inverse_step: 1.0 / step,
            start: start as f32,
            leave: leave as f32,
            step,
        }
    }

    /// The depth of pixel `(column, row)` whose ray shows emission at ray parameter `at` (none
    /// when infinite): the world ray is set up again, a cost paid only for depth images.
    fn depth_of(&self, column: u32, row: u32, at: f32) -> f32 {
        if at.is_infinite() {
            return f32::INFINITY;
        }
        let (origin, direction) = self.world_ray(column, row);
        self.scene.camera.depth_of(origin + at as f64 * direction) as f32
    }

    /// The colour of a pixel from its ray, packed as RGBA bytes, and the ray parameter of what
    /// the depth image holds for it (+∞: nothing).
    #[inline(always)]
    fn shade(&self, ray: Option<&Ray>, hint: &mut Option<f32>) -> ([u8; 4], f32) {
        let (color, at) = match ray {
            None => (self.background, f32::INFINITY),
            Some(ray) => match (&self.skipping, self.scene.mode) {
                (Skipping::Composite { distance, cells }, RenderMode::Composite) => {
                    self.composite(ray, distance, cells)
                }
                (Skipping::Mip { cells, tests, transparent_up_to }, RenderMode::Mip) => {
                    // A hint finds some sample of a maximum first, not the nearest: a depth
                    // image is drawn without.
                    let start_from = if self.scene.depth { None } else { *hint };
                    let (color, found_at, opacity) =
                        self.mip(ray, cells, *tests, *transparent_up_to, start_from);
                    *hint = found_at;
                    let at = match found_at {
                        Some(t) if opacity >= 0.5 => t,
                        _ => f32::INFINITY,
                    };
                    (color, at)
                }
                (Skipping::Iso { distance, levels, bands }, RenderMode::Iso) => {
                    self.iso(ray, distance, levels, bands)
                }
                _ => unreachable!("the skipping data is built for the scene's mode"),
            },
        };
        // floor(x + 0.5), as the shader's pack4x8unorm: `round` is a libm call here (no SSE4.1
        // at the default target), 2 % of a small cube's frame.
        let byte = |c: f32| (c.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
        ([byte(color[0]), byte(color[1]), byte(color[2]), 255], at)
    }

    /// The pixel's colour and the ray parameter where its opacity first reached one half.
    fn composite(&self, ray: &Ray, distance: &[u32], cells: &CellBits) -> ([f32; 3], f32) {
        #[cfg(target_arch = "x86_64")]
        match self.simd {
            // SAFETY: `simd` names only what the CPU reports.
            Simd::Avx512 => return unsafe { self.composite_avx512(ray, distance, cells) },
            // SAFETY: as above.
            Simd::Avx2 => return unsafe { self.composite_avx2(ray, distance, cells) },
            Simd::Scalar => {}
        }
        self.composite_with::<false>(ray, distance, cells)
    }

    // The whole march compiled for AVX2, so that the vector group tests inline into it, and
    // again with AVX-512VL.
    compiled_with!("avx2", composite_avx2,
        composite_with(ray: &Ray, distance: &[u32], cells: &CellBits) -> ([f32; 3], f32));
    compiled_with!("avx2,avx512f,avx512vl", composite_avx512,
        composite_with(ray: &Ray, distance: &[u32], cells: &CellBits) -> ([f32; 3], f32));

    #[inline(always)]
    fn composite_with<const SIMD: bool>(
        &self,
        ray: &Ray,
        distance: &[u32],
        cells: &CellBits,
    ) -> ([f32; 3], f32) {
        let v = self.volume;
        let mut color = [0f32; 3];
        let mut alpha = 0f32;
        let mut half_at = f32::INFINITY;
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
            let mut sample_of = [0u8; GROUP];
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
                    if let Some(mask) = self.mask {
                        let position = self.position_at(ray, t + index as f32 * ray.step);
                        mapped[count] = mask.shade(mapped[count], position);
                    }
                    sample_of[count] = index as u8;
                    count += 1;
                }
            }
            for (&[r, g, b, a], &index) in mapped[..count].iter().zip(&sample_of) {
                let weight = (1.0 - alpha) * a;
                color[0] += weight * r;
                color[1] += weight * g;
                color[2] += weight * b;
                alpha += weight;
                if alpha >= 0.5 && half_at.is_infinite() {
                    half_at = t + index as f32 * ray.step;
                }
                // What is left behind 99.5 % opacity cannot change a byte by more than about
                // one level (as in the shader).
                if alpha >= 0.995 {
                    break 'march;
                }
            }
            t = next;
        }
        let bg = self.background;
        (
            [
                color[0] + (1.0 - alpha) * bg[0],
                color[1] + (1.0 - alpha) * bg[1],
                color[2] + (1.0 - alpha) * bg[2],
            ],
            half_at,
        )
    }

    /// The pixel's colour from the isosurfaces its ray crosses (`iso.rs`'s rule, as the
    /// reference), and the ray parameter where the opacity first reached one half. Samples are
    /// taken one by one (a crossing is between two of them), passing over whole empty regions:
    /// there every value lies on one side of every level, so the last sample jumped over is the
    /// one the first after the jump is compared with. A sample in a cell of one band (`bands`:
    /// all its corners between the same two levels) lies in that band, so while the band stays
    /// the same no level is crossed and nothing is interpolated; the value of the sample before
    /// a change of band is taken then.
    fn iso(
        &self,
        ray: &Ray,
        distance: &[u32],
        levels: &[IsoLevel],
        bands: &[u8],
    ) -> ([f32; 3], f32) {
        let v = self.volume;
        let sample_at = |t: f32| {
            let (position, cell) = v.locate(ray.at(t));
            v.sample(position, &cell)
        };
        let band_of =
            |value: f32| levels.iter().filter(|l| f64::from(value) >= l.value).count() as u8;
        let at_k = |k: u32| ray.start + k as f32 * ray.step;
        // Bisection and shading in f64 over the f32 samples; t is world distance here too.
        let stop = BISECTION_VOXELS * self.voxel_side();
        let field = |t: f64| f64::from(sample_at(t as f32));
        let world_direction =
            (DVec3::from_array(ray.direction.map(f64::from)) / self.scale).normalize();
        let mut color = DVec3::ZERO;
        let mut alpha = 0f64;
        let mut half_at = f32::INFINITY;
        // The sample before: its ray parameter, band and (once taken) value.
        let mut previous: Option<(f32, u8, Option<f32>)> = None;
        let mut crossings: Vec<(f64, usize)> = Vec::with_capacity(levels.len());
        let mut k = 0u32;
        loop {
            let t = at_k(k);
            if t > ray.leave || alpha >= 0.995 {
                break;
            }
            let (position, cell) = v.locate(ray.at(t));
            let reach = distance[v.block_index(cell.voxel)];
            if reach >= MIN_JUMP {
                let landed = v.skip_past(cell.voxel, reach, t, ray);
                let jumped = (((landed - t) / ray.step).round() as u32).max(1);
                let before = at_k(k + jumped - 1);
                let value = sample_at(before);
                previous = (!value.is_nan()).then(|| (before, band_of(value), Some(value)));
                k += jumped;
                continue;
            }
            let band = bands[cell.index];
            if band != STRADDLES && previous.is_some_and(|(_, b, _)| b == band) {
                previous = Some((t, band, None));
                k += 1;
                continue;
            }
            let value = v.sample(position, &cell);
            if value.is_nan() {
                previous = None;
                k += 1;
                continue;
            }
            let band = band_of(value);
            if let Some((before, band_before, value_before)) = previous.filter(|p| p.1 != band) {
                debug_assert_ne!(band_before, band);
                let value_before = f64::from(value_before.unwrap_or_else(|| sample_at(before)));
                crossings.clear();
                for (index, level) in levels.iter().enumerate() {
                    let level_value = level.value;
                    if (value_before >= level_value) != (f64::from(value) >= level_value) {
                        let found = crate::iso::bisect(
                            level_value,
                            f64::from(before),
                            value_before,
                            f64::from(t),
                            stop,
                            field,
                        );
                        if let Some(at) = found {
                            crossings.push((at, index));
                        }
                    }
                }
                crossings.sort_by(|a, b| a.0.total_cmp(&b.0));
                for &(at, index) in &crossings {
                    let level = &levels[index];
                    let lit =
                        shade(level.colour, self.gradient(ray.at(at as f32)), world_direction);
                    color += (1.0 - alpha) * level.opacity * lit;
                    alpha += (1.0 - alpha) * level.opacity;
                    if alpha >= 0.5 && half_at.is_infinite() {
                        half_at = at as f32;
                    }
                }
            }
            previous = Some((t, band, Some(value)));
            k += 1;
        }
        let bg = self.background.map(f64::from);
        let out = color + (1.0 - alpha) * DVec3::from_array(bg);
        ([out.x as f32, out.y as f32, out.z as f32], half_at)
    }

    /// The smallest side of the volume's voxels in world units.
    fn voxel_side(&self) -> f64 {
        (1.0 / self.scale).min_element()
    }

    /// The field's gradient per world unit at index-space `point`: central differences half a
    /// voxel either way (`iso::gradient`'s rule).
    fn gradient(&self, point: [f32; 3]) -> DVec3 {
        let v = self.volume;
        let field = |p: DVec3| {
            let (position, cell) = v.locate(p.as_vec3().to_array());
            f64::from(v.sample(position, &cell))
        };
        let index = crate::iso::gradient(
            DVec3::from_array(point.map(f64::from)),
            [DVec3::X * 0.5, DVec3::Y * 0.5, DVec3::Z * 0.5],
            field,
        );
        index * self.scale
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
        cells: &MipKeys,
        tests: MipTests,
        transparent_up_to: f32,
        hint: Option<f32>,
    ) -> ([f32; 3], Option<f32>, f32) {
        #[cfg(target_arch = "x86_64")]
        match self.simd {
            Simd::Avx512 => {
                // SAFETY: `simd` names only what the CPU reports.
                return unsafe { self.mip_avx512(ray, cells, tests, transparent_up_to, hint) };
            }
            Simd::Avx2 => {
                // SAFETY: as above.
                return unsafe { self.mip_avx2(ray, cells, tests, transparent_up_to, hint) };
            }
            Simd::Scalar => {}
        }
        self.mip_with::<false>(ray, cells, tests, transparent_up_to, hint)
    }

    compiled_with!("avx2", mip_avx2, mip_with(ray: &Ray, cells: &MipKeys, tests: MipTests,
        transparent_up_to: f32, hint: Option<f32>) -> ([f32; 3], Option<f32>, f32));
    compiled_with!("avx2,avx512f,avx512vl", mip_avx512, mip_with(ray: &Ray, cells: &MipKeys,
        tests: MipTests, transparent_up_to: f32, hint: Option<f32>) -> ([f32; 3], Option<f32>, f32));

    /// The pixel's colour, the ray parameter of its maximum and that maximum's opacity. `hint`, where the ray of the
    /// pixel before found its maximum, is where this one starts looking: the sample of this ray
    /// nearest to it is almost as large, and every sample at most the maximum so far is passed
    /// over by its cell's key, so a good first maximum spares most interpolations. The
    /// maximum of a set of samples does not depend on the order they are visited in, so the
    /// pixel is the same with any hint or none.
    ///
    /// Where the ray moves at most a cell per sample, the vector march first tests four
    /// groups (eight, at most 3/7 of a cell per sample) by eight span keys ([`MipKeys`]) and
    /// puts only the halves of groups whose span key passes to the cell test: a span key is
    /// the largest cell bound of its span, so a sample it passes over is one the cell test
    /// would pass over, and the pixel is the same. The cell test takes the bound of each
    /// sample's octant (`cells::octant_bound`), for the same reason exact.
    #[inline(always)]
    fn mip_with<const SIMD: bool>(
        &self,
        ray: &Ray,
        keys: &MipKeys,
        tests: MipTests,
        transparent_up_to: f32,
        hint: Option<f32>,
    ) -> ([f32; 3], Option<f32>, f32) {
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
                    if !value.is_nan() && self.in_shown_source(position) {
                        maximum = value;
                        found_at = Some(t);
                        needed_key = floor_key(maximum.max(transparent_up_to));
                    }
                }
            }
        }
        let cells = &keys.cells;
        let unrefined = if tests.octants { 0 } else { UNREFINED };
        let span = if tests.spans && SIMD && cfg!(target_arch = "x86_64") {
            self.span_samples(ray)
        } else {
            0
        };
        // Groups per span test: eight spans of a group or of half a group, or no span test.
        let span_groups = match span {
            8 => 8,
            4 => 4,
            _ => 1,
        };
        let mut group = 0;
        let mut t = ray.start;
        // Past the table's last entry every value is drawn alike: nothing further along the
        // ray can change the pixel once the maximum is there.
        'march: while t <= ray.leave && !self.saturates(maximum) {
            // Bits 2q and 2q + 1: the first and second half of group `group + q` can pass.
            let mut halves = if span != 0 {
                self.span_mask::<SIMD>(ray, group, span == 8, &keys.spans, needed_key)
            } else {
                3
            };
            for _ in 0..span_groups {
                let wanted = [0, 0x0f, 0xf0, 0xff][(halves & 3) as usize];
                halves >>= 2;
                if wanted == 0 {
                    group += 1;
                    t = group_start(group);
                    continue;
                }
                if t > ray.leave || self.saturates(maximum) {
                    break 'march;
                }
                let candidates =
                    self.group_mask::<SIMD>(ray, t, Group::Above(cells, needed_key, unrefined))
                        & wanted;
                if candidates != 0 {
                    // The candidates' samples (in one vector where two or more are), then in order.
                    let values = self.group_values::<SIMD>(ray, t, candidates);
                    let mut remaining = candidates;
                    while remaining != 0 {
                        let index = remaining.trailing_zeros() as usize;
                        remaining &= remaining - 1;
                        let value = values[index];
                        let at = t + index as f32 * ray.step;
                        if !value.is_nan()
                            && (found_at.is_none() || value > maximum)
                            && (self.mask.is_none()
                                || self.in_shown_source(self.position_at(ray, at)))
                        {
                            maximum = value;
                            found_at = Some(at);
                            needed_key = floor_key(maximum.max(transparent_up_to));
                        }
                    }
                }
                group += 1;
                t = group_start(group);
            }
        }
        let Some(at) = found_at else {
            return (self.background, None, 0.0);
        };
        let mut rgba = self.transfer(maximum);
        if let Some(mask) = self.mask {
            // Opacity as the transfer function has it: a MIP sample is not step-corrected.
            let [r, g, b, _] = mask.shade(rgba, self.position_at(ray, at));
            rgba = [r, g, b, rgba[3]];
        }
        let [r, g, b, a] = rgba;
        let bg = self.background;
        (
            [a * r + (1.0 - a) * bg[0], a * g + (1.0 - a) * bg[1], a * b + (1.0 - a) * bg[2]],
            found_at,
            a,
        )
    }

    /// How many consecutive samples of `ray` a span key stands for: 8 or 4 where that many
    /// lie in the [`SPAN`]³ cells from the first's towards its direction — where the ray moves
    /// at most `(SPAN - 1) / (n - 1)` cells per sample along each axis, by a margin for the
    /// rounding of its positions (a few units in the last place of the largest term they
    /// sum, counted once per sample) —, else 0. Four at a step of a voxel, eight at half a
    /// voxel unless near an axis. In f32 (once per ray): the margin is some hundred times the
    /// rounding of this sum.
    #[inline(always)]
    fn span_samples(&self, ray: &Ray) -> u32 {
        let mut moves = 0f32;
        for axis in 0..3 {
            let along = ray.direction[axis].abs();
            let largest = ray.origin[axis].abs()
                + (ray.leave.abs() + 8.0 * ray.step) * along
                + self.volume.last[axis];
            moves = moves.max(along * ray.step + largest * (1.0 / (1u32 << 20) as f32) + 1e-5);
        }
        let cells = (SPAN - 1) as f32;
        if 7.0 * moves <= cells {
            8
        } else if 3.0 * moves <= cells {
            4
        } else {
            0
        }
    }

    /// The span test of the eight or four groups from `group` on (see [`MipKeys`]), in AVX2.
    #[inline(always)]
    fn span_mask<const SIMD: bool>(
        &self,
        ray: &Ray,
        group: u32,
        whole_groups: bool,
        spans: &CellKeys,
        key: u16,
    ) -> u32 {
        #[cfg(target_arch = "x86_64")]
        if SIMD {
            // SAFETY: SIMD is true only under the AVX2 and AVX-512 marches.
            return unsafe { avx2::span_mask(self.volume, ray, group, whole_groups, spans, key) };
        }
        let _ = (ray, group, whole_groups, spans, key);
        u32::MAX
    }

    /// True without a mask, else when `position` lies in a shown source (what MIP keeps).
    #[inline(always)]
    fn in_shown_source(&self, position: [f32; 3]) -> bool {
        self.mask.is_none_or(|mask| mask.shown(position).is_some())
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
        if let (true, Group::Above(cells, key, unrefined)) = (SIMD, &group) {
            // SAFETY: SIMD is true only under the AVX2 and AVX-512 marches.
            return unsafe { avx2::above_mask(self.volume, ray, t, cells, *key, *unrefined) };
        }
        let mut mask = 0;
        for index in 0..GROUP {
            let t_i = t + index as f32 * ray.step;
            let (position, cell) = self.volume.locate(ray.at(t_i));
            let passes = match group {
                Group::Visible(cells) => cells.get(half_cell(position)),
                Group::Above(cells, key, unrefined) => {
                    let [hx, hy, hz] = half_cell(position);
                    let octant = (hx & 1) | (hy & 1) << 1 | (hz & 1) << 2;
                    octant_bound(cells.get(cell.voxel) | unrefined, octant) > key
                }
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

/// The least block distance worth a jump (see `composite`).
pub(super) const MIN_JUMP: u32 = 3;

/// Samples tested at once: a ray passes over its samples in groups of eight, one vector.
pub(super) const GROUP: usize = 8;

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
    /// The bound of the sample's octant of its cell is above this key (it can raise the
    /// maximum); the entries are or-ed with the last word ([`UNREFINED`] leaves every octant
    /// the cell's bound, 0 changes nothing).
    Above(&'a CellKeys<u32>, u16, u32),
}

/// What or-ed into a cell's entry makes every octant's bound the cell's (`cells::octant_bound`).
pub(super) const UNREFINED: u32 = 0x1fff << 19;

/// Rays set up together before they are marched (see `RayCaster::trace`).
const RAY_BATCH: usize = 16;

/// A pixel drawn: its RGBA bytes and its depth (+∞ where the frame has no depth image).
pub(super) type Pixel = ([u8; 4], f32);

/// A tile's pixels drawn a row at a time, some known and the others traced: the buffers a tile
/// reuses from row to row, the hint passed from ray to ray, and the tile's bytes so far.
pub(super) struct Rows {
    pixels: Vec<Pixel>,
    traced: Vec<(usize, u32)>,
    hint: Option<f32>,
    pub(super) piece: Piece,
}

impl Rows {
    pub(super) fn new(caster: &RayCaster, width: usize, height: usize) -> Rows {
        let depth = if caster.scene.depth { width * height } else { 0 };
        Rows {
            pixels: vec![([0u8; 4], f32::INFINITY); width],
            traced: Vec::with_capacity(width),
            hint: None,
            piece: Piece {
                rgba: Vec::with_capacity(width * height * 4),
                depth: Vec::with_capacity(depth),
            },
        }
    }

    /// Frame row `row`'s pixels `columns`: each that `known(index, column)` gives is taken, the
    /// others traced at the scene's column and row `stride` times theirs; appended to the piece.
    #[inline(always)]
    pub(super) fn row(
        &mut self,
        caster: &RayCaster,
        row: u32,
        stride: u32,
        columns: Range<u32>,
        mut known: impl FnMut(usize, u32) -> Option<Pixel>,
    ) {
        let Rows { pixels, traced, hint, piece } = self;
        traced.clear();
        for (index, column) in columns.enumerate() {
            match known(index, column) {
                Some(pixel) => pixels[index] = pixel,
                None => traced.push((index, column * stride)),
            }
        }
        caster.trace(row * stride, traced, hint, |index, pixel| pixels[index] = pixel);
        piece.rgba.extend(pixels.iter().flat_map(|(rgba, _)| *rgba));
        if caster.scene.depth {
            piece.depth.extend(pixels.iter().map(|(_, d)| *d));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::request::ImageRequest;
    use crate::volume::LevelVolume;

    /// The batched set-up gives every pixel's ray bit for bit as the one-at-a-time set-up of
    /// the reference's rules (`Camera::ray_with`, `geometry::intersect`, `jitter`): perspective
    /// and parallel, oblique and along an axis (where a direction's component is zero and
    /// a ray outside the box's slab misses it), with and without vectors.
    #[test]
    fn batched_rays_are_the_rays_one_at_a_time() {
        let values = ndarray::Array3::from_shape_fn((9, 7, 5), |(z, y, x)| (x + y * z) as f32);
        let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
        let prepared = Prepared::new(&volume);
        let cameras = [
            serde_json::json!({"position": [14, -11, 12], "focal_point": [2, 3, 4], "view_up": [0, 0, 1]}),
            serde_json::json!({"position": [2, 3, 40], "focal_point": [2, 3, 4], "view_up": [0, 1, 0]}),
            serde_json::json!({"position": [2, 3, 40], "focal_point": [2, 3, 4], "view_up": [0, 1, 0],
                "parallel": true, "parallel_scale": 4}),
            serde_json::json!({"position": [-9, 2.5, 3], "focal_point": [4, 2.5, 3], "view_up": [0, 0, 1],
                "parallel": true, "parallel_scale": 3, "view_angle": 50}),
        ];
        for camera in cameras {
            let request: ImageRequest = serde_json::from_value(serde_json::json!({
                "width": 37, "height": 23, "mode": "mip", "camera": camera, "jitter_seed": 5,
                "transfer_function": {"colors": [[0, 0, 0, 1], [9, 1, 1, 1]], "opacity": [[0, 0], [9, 1]]}
            }))
            .unwrap();
            let scene = request.to_scene([5, 7, 9]).unwrap();
            let lut = vec![[0f32; 4]; 4];
            let step = crate::geometry::world_step(&scene, &volume);
            let mut simds = vec![Simd::Scalar];
            if super::super::simd::simd_available() != Simd::Scalar {
                simds.push(Simd::Avx2);
            }
            for simd in simds {
                let skipping = Skipping::Mip {
                    cells: prepared.mip_cells(),
                    tests: MipTests::ALL,
                    transparent_up_to: 0.0,
                };
                let caster = RayCaster::new(&scene, &prepared, skipping, &lut, step, simd, None);
                let mut hits = 0;
                for row in 0..scene.height {
                    for first in (0..scene.width).step_by(RAY_BATCH) {
                        let mut rays = [None; RAY_BATCH];
                        caster.rays(
                            &std::array::from_fn(|lane| first + lane as u32),
                            row,
                            &mut rays,
                        );
                        for (lane, ray) in rays.iter().enumerate() {
                            let column = first + lane as u32;
                            if column >= scene.width {
                                break;
                            }
                            let expected = caster.ray(column, row);
                            hits += usize::from(expected.is_some());
                            assert_eq!(
                                ray.map(|r| r.bits()),
                                expected.map(|r| r.bits()),
                                "pixel ({column}, {row}) with {simd:?}"
                            );
                        }
                    }
                }
                assert!(hits > 20, "{hits} rays hit the box");
            }
        }
    }

    /// A span key passes over only samples that the cell test passes over: for every ray of
    /// oblique, axis-aligned and parallel views through white noise with blanks and an
    /// infinity, at keys across the noise, every span the vector test rejects holds no sample
    /// whose cell passes. Rays that move a cell or more per sample (step 2) are not span-tested.
    #[test]
    fn a_span_passes_over_only_what_its_cells_pass_over() {
        if super::super::simd::simd_available() == Simd::Scalar {
            return;
        }
        let (nx, ny, nz) = (23, 19, 17);
        let values = ndarray::Array3::from_shape_fn((nz, ny, nx), |(z, y, x)| {
            let i = ((z * ny + y) * nx + x) as u64;
            let hash = i.wrapping_mul(0x9e37_79b9_7f4a_7c15).rotate_left(29) % 10_007;
            match i % 97 {
                5 => f32::NAN,
                50 => f32::INFINITY,
                _ => hash as f32 / 10_007.0 * 6.0 - 3.0,
            }
        });
        let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0, 0, 0] };
        let prepared = Prepared::new(&volume);
        let keys = prepared.mip_cells();
        // Each view with the steps it is drawn at and whether its rays are span-tested there: a
        // ray along an axis at a step of one voxel moves a whole cell per sample. Views near an
        // axis, down it and up it, at a step just under a voxel move almost a cell per sample:
        // their spans reach furthest.
        let oblique = [(1.0, true), (0.5, true), (0.42, true), (2.0, false)];
        let near_axis = [(0.98, true), (0.49, true), (0.42, true), (2.0, false)];
        let view = |position: [f64; 3]| serde_json::json!({"position": position, "focal_point": [11, 9, 8], "view_up": [0.3, 0.2, 1]});
        let views = [
            (view([60.0, -41.0, 52.0]), oblique),
            (view([-30.0, 50.0, -20.0]), oblique),
            (view([90.0, 12.0, 10.0]), near_axis),
            (view([-70.0, 7.0, 6.5]), near_axis),
            (view([9.0, 80.0, 10.0]), near_axis),
            (view([13.0, -60.0, 6.0]), near_axis),
            (view([10.0, 11.0, 75.0]), near_axis),
            (view([12.0, 7.5, -66.0]), near_axis),
            (
                serde_json::json!({"position": [11, 9, 90], "focal_point": [11, 9, 8], "view_up": [0, 1, 0],
                "parallel": true, "parallel_scale": 12}),
                [(1.0, false), (0.5, true), (0.42, true), (2.0, false)],
            ),
        ];
        let mut lengths = [0; 2];
        for (camera, steps) in views {
            for (step, spanned) in steps {
                let request: ImageRequest = serde_json::from_value(serde_json::json!({
                    "width": 41, "height": 37, "mode": "mip", "camera": camera, "step": step,
                    "transfer_function": {"colors": [[0, 0, 0, 1], [3, 1, 1, 1]], "opacity": [[0, 0], [3, 1]]}
                }))
                .unwrap();
                let scene = request.to_scene([nx as u64, ny as u64, nz as u64]).unwrap();
                let lut = vec![[0f32; 4]; 4];
                let world = crate::geometry::world_step(&scene, &volume);
                let skipping =
                    Skipping::Mip { cells: keys, tests: MipTests::ALL, transparent_up_to: 0.0 };
                let caster =
                    RayCaster::new(&scene, &prepared, skipping, &lut, world, Simd::Avx2, None);
                let (mut spans, mut passed_over) = (0, 0);
                for row in 0..scene.height {
                    for column in 0..scene.width {
                        let Some(ray) = caster.ray(column, row) else { continue };
                        let span = caster.span_samples(&ray);
                        if span == 0 {
                            assert!(!spanned, "the ray of ({column}, {row}) at step {step}");
                            continue;
                        }
                        assert!(spanned, "the ray of ({column}, {row}) at step {step} is spanned");
                        lengths[(span / 4 - 1) as usize] += 1;
                        let span_groups = if span == 8 { 8 } else { 4 };
                        let samples = ((ray.leave - ray.start) / ray.step) as u32 + 2;
                        for level in [-2.0f32, 0.0, 1.5, 2.9] {
                            let key = floor_key(level);
                            for first in (0..samples.div_ceil(8)).step_by(span_groups) {
                                // SAFETY: the CPU has AVX2 (checked above).
                                let lanes = unsafe {
                                    avx2::span_mask(
                                        &prepared,
                                        &ray,
                                        first,
                                        span == 8,
                                        &keys.spans,
                                        key,
                                    )
                                };
                                for group in first..first + span_groups as u32 {
                                    let t = ray.start + (group * 8) as f32 * ray.step;
                                    let bits = caster.group_mask::<false>(
                                        &ray,
                                        t,
                                        Group::Above(&keys.cells, key, 0),
                                    );
                                    let halves = lanes >> (2 * (group - first)) & 3;
                                    let wanted = [0, 0x0f, 0xf0, 0xff][halves as usize];
                                    assert_eq!(
                                        bits & !wanted,
                                        0,
                                        "({column}, {row}) step {step} group {group} at {level}"
                                    );
                                    spans += 2;
                                    passed_over += 2 - halves.count_ones();
                                }
                            }
                        }
                    }
                }
                if spanned {
                    // The test has something to check: most spans are passed over at 2.9.
                    assert!(passed_over * 4 > spans, "{passed_over} of {spans} spans passed over");
                }
            }
        }
        // Rays of both span lengths were tested.
        assert!(lengths.iter().all(|&rays| rays > 100), "rays by span length 4, 8: {lengths:?}");
    }
}
