//! Helpers shared by the cube tests: synthetic cubes and an independent NaN-aware mean.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

use cube::fits_writer::FitsSpec;
use cube::synthetic::CubeSpec;
use cube::{Level, Shape3};
use ndarray::Array3;

/// The awkward cube of the issue: 67×45×11 with noise, sources, NaN spaxels, an all-NaN
/// channel and ±Inf voxels.
pub fn awkward_cube() -> CubeSpec {
    let mut spec = CubeSpec::radio(Shape3::new(67, 45, 11), 11);
    spec.nan_channels = vec![4];
    spec.infinite_voxels = vec![([33, 20, 2], true), ([10, 30, 7], false), ([60, 5, 9], true)];
    spec
}

/// A cube larger than one brick on every axis: 130×129×65.
pub fn multi_brick_cube() -> CubeSpec {
    let mut spec = CubeSpec::radio(Shape3::new(130, 129, 65), 5);
    spec.nan_channels = vec![64];
    spec.infinite_voxels = vec![([129, 128, 64], false)];
    spec
}

/// A constant cube (no noise, no sources, no blanks).
pub fn constant_cube() -> CubeSpec {
    let mut spec = CubeSpec::radio(Shape3::new(20, 7, 9), 1);
    spec.noise_sigma = 0.0;
    spec.sources.clear();
    spec.blank_outside_ellipse = None;
    spec.offset = 2.5;
    spec
}

/// Writes `spec` as float32 FITS into `dir/name`.
pub fn write_fits(dir: &Path, name: &str, spec: &CubeSpec) -> PathBuf {
    let path = dir.join(name);
    spec.write_fits(&path, FitsSpec::float32(vec![])).expect("write FITS");
    path
}

/// The NaN-ignoring mean of `full` over cells of the level's factors, computed voxel by voxel
/// without any of the crate's code.
pub fn reference_level(full: &Array3<f32>, level: Level) -> Array3<f32> {
    let (nz, ny, nx) = full.dim();
    let (fx, fz) = (level.xy as usize, level.z as usize);
    let out_dim = (nz.div_ceil(fz), ny.div_ceil(fx), nx.div_ceil(fx));
    Array3::from_shape_fn(out_dim, |(cz, cy, cx)| {
        let mut sum = 0f64;
        let mut count = 0u32;
        for z in cz * fz..((cz + 1) * fz).min(nz) {
            for y in cy * fx..((cy + 1) * fx).min(ny) {
                for x in cx * fx..((cx + 1) * fx).min(nx) {
                    let v = full[(z, y, x)];
                    if !v.is_nan() {
                        sum += v as f64;
                        count += 1;
                    }
                }
            }
        }
        if count == 0 {
            f32::NAN
        } else {
            (sum / count as f64) as f32
        }
    })
}

/// Asserts two arrays agree: same shape, NaN exactly where NaN, infinities equal, finite values
/// within `relative` of each other (0 for bit-exact).
pub fn assert_same(what: &str, got: &Array3<f32>, expected: &Array3<f32>, relative: f32) {
    assert_eq!(got.dim(), expected.dim(), "{what}: shape");
    for ((index, &g), &e) in got.indexed_iter().zip(expected.iter()) {
        let ok = if e.is_nan() {
            g.is_nan()
        } else if e.is_infinite() || relative == 0.0 {
            g.to_bits() == e.to_bits()
        } else {
            (g - e).abs() <= relative * e.abs().max(1.0)
        };
        assert!(ok, "{what}: at [z, y, x] = {index:?} expected {e:e}, got {g:e}");
    }
}

/// The shared real-data folder, when this checkout has one beside it. With
/// `CVOL_REQUIRE_DATA` set (`scripts/test` sets it where the checkout sits beside the team's
/// `shared/` folder) a missing one fails the test instead of skipping it.
pub fn shared_data() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    let found = dir.is_dir().then(|| dir.canonicalize().expect("canonical path"));
    assert!(
        found.is_some() || std::env::var_os("CVOL_REQUIRE_DATA").is_none(),
        "CVOL_REQUIRE_DATA is set but {} is not a folder",
        dir.display()
    );
    found
}
