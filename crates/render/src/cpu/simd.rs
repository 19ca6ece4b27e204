//! Which vector instructions the CPU ray caster marches with, and every intrinsic it uses: the
//! AVX2 group tests and gathers (`avx2`), written to give the same bits as the scalar code in
//! `setup.rs` and `march.rs` (the same products and sums in the same order, no fused
//! multiply-add). The march (`march.rs`) compiles itself once per instruction set through
//! [`compiled_with`] and picks one per frame with [`simd_available`].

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

pub(super) use compiled_with;

#[cfg(target_arch = "x86_64")]
pub(super) mod avx2 {
    use std::arch::x86_64::*;

    use crate::cpu::cells::{CellBits, CellKeys, SPAN};
    use crate::cpu::march::{Test, GROUP, MIN_JUMP};
    use crate::cpu::setup::Ray;
    use crate::cpu::Prepared;

    /// [`crate::cpu::march::RayCaster::group_mask`] of `Group::Above` in AVX2: the same products and sums
    /// in the same order (no fused multiply-add), the same clamp and truncation, and the bound
    /// of each sample's octant (`cells::octant_bound`).
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(in crate::cpu) unsafe fn above_mask(
        volume: &Prepared,
        ray: &Ray,
        t: f32,
        cells: &CellKeys<u32>,
        key: u16,
        unrefined: u32,
    ) -> u32 {
        let (on_ray, [hx, hy, hz]) = half_cells(volume, ray, t);
        let (x, y, z) =
            (_mm256_srli_epi32::<1>(hx), _mm256_srli_epi32::<1>(hy), _mm256_srli_epi32::<1>(hz));
        let one = _mm256_set1_epi32(1);
        let octant = _mm256_or_si256(
            _mm256_or_si256(
                _mm256_and_si256(hx, one),
                _mm256_slli_epi32::<1>(_mm256_and_si256(hy, one)),
            ),
            _mm256_slli_epi32::<2>(_mm256_and_si256(hz, one)),
        );
        let (entries, [gx, gy, _]) = cells.raw();
        // SAFETY: clamped voxels give entry indices inside `entries`.
        let entry =
            _mm256_i32gather_epi32::<4>(entries.as_ptr() as *const i32, key_index(x, y, z, gx, gy));
        let entry = _mm256_or_si256(entry, _mm256_set1_epi32(unrefined as i32));
        let bound = _mm256_and_si256(entry, _mm256_set1_epi32(0xffff));
        let peak = _mm256_and_si256(_mm256_srli_epi32::<16>(entry), _mm256_set1_epi32(7));
        let elsewhere = _mm256_slli_epi32::<3>(_mm256_srli_epi32::<19>(entry));
        let in_peak = _mm256_cmpeq_epi32(octant, peak);
        let bound = _mm256_blendv_epi8(_mm256_min_epu32(bound, elsewhere), bound, in_peak);
        let above = _mm256_cmpgt_epi32(bound, _mm256_set1_epi32(i32::from(key)));
        _mm256_movemask_ps(_mm256_castsi256_ps(above)) as u32 & on_ray & ((1 << GROUP) - 1)
    }

    /// Which halves of the groups from `group` on hold a sample whose cell may be above `key`,
    /// by eight span keys (bits `2q` and `2q + 1`: the first and second half of group
    /// `group + q`): with `whole_groups`, lane `j` stands for group `group + j` (eight groups,
    /// for a ray that moves at most 3/7 of a cell per sample along every axis), else for half a
    /// group, samples `4 · (j % 2)` on of group `group + j / 2` (four groups, at most one cell
    /// per sample). A lane's first sample is computed as the group test computes it, so its
    /// cell is the one that test finds; the span's key is read from the cell `SPAN - 1` back
    /// along each axis the ray runs down.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(in crate::cpu) unsafe fn span_mask(
        volume: &Prepared,
        ray: &Ray,
        group: u32,
        whole_groups: bool,
        spans: &CellKeys,
        key: u16,
    ) -> u32 {
        let (groups, offsets) = if whole_groups {
            (_mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7), _mm256_setzero_ps())
        } else {
            (
                _mm256_setr_epi32(0, 0, 1, 1, 2, 2, 3, 3),
                _mm256_setr_ps(0.0, 4.0, 0.0, 4.0, 0.0, 4.0, 0.0, 4.0),
            )
        };
        let groups = _mm256_add_epi32(_mm256_set1_epi32(group as i32), groups);
        // `ray.start + (group · GROUP) as f32 · ray.step`, then `+ lane · ray.step`.
        let group_start = _mm256_add_ps(
            _mm256_set1_ps(ray.start),
            _mm256_mul_ps(
                _mm256_cvtepi32_ps(_mm256_slli_epi32::<3>(groups)),
                _mm256_set1_ps(ray.step),
            ),
        );
        let t_i = _mm256_add_ps(group_start, _mm256_mul_ps(offsets, _mm256_set1_ps(ray.step)));
        let on_ray =
            _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(t_i, _mm256_set1_ps(ray.leave))) as u32;
        // No closure here: it would not inherit the target feature (see `group_values`).
        let (x, y, z) = (
            span_cell(ray, volume.last[0], 0, t_i),
            span_cell(ray, volume.last[1], 1, t_i),
            span_cell(ray, volume.last[2], 2, t_i),
        );
        let lanes = keys_above(spans, x, y, z, key) & on_ray;
        if whole_groups {
            // Each lane's bit for both halves of its group.
            let spread = spread_to_even_bits(lanes);
            spread | spread << 1
        } else {
            lanes
        }
    }

    /// Bit `j` of `lanes` moved to bit `2j`.
    #[inline]
    fn spread_to_even_bits(lanes: u32) -> u32 {
        let mut x = lanes & 0xff;
        x = (x | x << 4) & 0x0f0f;
        x = (x | x << 2) & 0x3333;
        (x | x << 1) & 0x5555
    }

    /// The cell along `axis` whose span key covers the span from the samples at `t_i` on.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn span_cell(ray: &Ray, last: f32, axis: usize, t_i: __m256) -> __m256i {
        let voxel =
            _mm256_cvttps_epi32(clamped_axis(ray.origin[axis], ray.direction[axis], last, t_i));
        let back = if ray.direction[axis] < 0.0 { SPAN as i32 - 1 } else { 0 };
        _mm256_max_epi32(_mm256_sub_epi32(voxel, _mm256_set1_epi32(back)), _mm256_setzero_si256())
    }

    /// The index in a [`CellKeys`] of the cell `x`, `y`, `z` per lane.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn key_index(x: __m256i, y: __m256i, z: __m256i, gx: usize, gy: usize) -> __m256i {
        let brick = brick_index(x, y, z, 2, gx, gy);
        let within = _mm256_or_si256(
            _mm256_or_si256(
                _mm256_slli_epi32::<4>(_mm256_and_si256(z, _mm256_set1_epi32(3))),
                _mm256_slli_epi32::<2>(_mm256_and_si256(y, _mm256_set1_epi32(3))),
            ),
            _mm256_and_si256(x, _mm256_set1_epi32(3)),
        );
        _mm256_add_epi32(_mm256_slli_epi32::<6>(brick), within)
    }

    /// The lanes whose cell `x`, `y`, `z` has a key in `cells` above `key`.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn keys_above(cells: &CellKeys, x: __m256i, y: __m256i, z: __m256i, key: u16) -> u32 {
        let (keys, [gx, gy, _]) = cells.raw();
        // SAFETY: clamped voxels give key indices inside `keys`, which has one element
        // of padding, so the 32 bits read at the last key stay inside it.
        let gathered =
            _mm256_i32gather_epi32::<2>(keys.as_ptr() as *const i32, key_index(x, y, z, gx, gy));
        let bound = _mm256_and_si256(gathered, _mm256_set1_epi32(0xffff));
        let above = _mm256_cmpgt_epi32(bound, _mm256_set1_epi32(i32::from(key)));
        _mm256_movemask_ps(_mm256_castsi256_ps(above)) as u32
    }

    /// [`crate::cpu::march::RayCaster::test_group`] in AVX2: the jump test from lane 0 of the vector
    /// test's coordinates (the half-cell's integer part halved is the voxel `locate` finds:
    /// the same clamped position, doubled exactly), then the visible bits.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(in crate::cpu) unsafe fn test_group(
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

    /// [`crate::cpu::march::RayCaster::group_values`]: the fast interpolation of `Prepared::sample` in
    /// eight lanes, gathering only the lanes of `mask`; a lane with a NaN or infinite corner
    /// comes out NaN or infinite, as there, for the caller's corner-by-corner rule.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(in crate::cpu) unsafe fn group_values(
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
