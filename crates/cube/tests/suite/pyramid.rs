//! Conversion, the level pyramid, bricks and the cache, checked against independent
//! computations.

use crate::common;

use std::collections::BTreeSet;
use std::sync::Arc;

use common::{
    assert_same, awkward_cube, constant_cube, multi_brick_cube, reference_level, write_fits,
};
use cube::synthetic::CubeSpec;
use cube::{BrickCache, BrickGrid, ConvertOptions, Cube, Format, Level, Region, StatsAccumulator};
use ndarray::{s, Array3};

fn convert(input: &std::path::Path) -> std::path::PathBuf {
    let output = input.with_extension("hdf5");
    // A small budget makes the converter take several slabs and strips even for test cubes.
    let options = ConvertOptions { budget_bytes: 64 << 10, progress: None };
    cube::convert(input, &output, &options).expect("convert");
    output
}

fn assemble_level(cube: &Cube, level: Level, cache: &BrickCache) -> Array3<f32> {
    let grid = cube.grid(level).unwrap();
    let shape = grid.level_shape;
    let mut out = Array3::<f32>::from_elem(shape.array_dim(), -12345.0);
    for raw in 0..grid.brick_count() as u32 {
        let brick = cube.brick(level, cube::BrickId(raw), cache).unwrap();
        let [x0, y0, z0] = brick.region.start;
        let [x1, y1, z1] = brick.region.end;
        out.slice_mut(s![z0..z1, y0..y1, x0..x1]).assign(&brick.values);
    }
    out
}

/// The test's own statistics of a whole cube, voxel by voxel.
fn reference_statistics(values: &Array3<f32>) -> StatsAccumulator {
    let mut acc = StatsAccumulator::default();
    for &v in values {
        acc.add(v);
    }
    acc
}

fn check_every_level(name: &str, spec: &CubeSpec) {
    let dir = tempfile::tempdir().unwrap();
    let fits_path = write_fits(dir.path(), &format!("{name}.fits"), spec);
    let hdf5_path = convert(&fits_path);
    let expected_full = spec.to_array();
    let fits = Cube::open(&fits_path).unwrap();
    let hdf5 = Cube::open(&hdf5_path).unwrap();
    assert_eq!(hdf5.format(), Format::Hdf5);
    assert_eq!(hdf5.shape(), spec.shape);
    assert_eq!(hdf5.ladder(), fits.ladder());
    assert!(hdf5.levels().iter().all(|level| level.stored), "{name}: every level is stored");
    assert!(fits.levels().iter().skip(1).all(|level| !level.stored));
    let cache = BrickCache::new(256 << 20);
    for level in hdf5.ladder().levels() {
        let expected = reference_level(&expected_full, level);
        // Full resolution must be bit-exact; a level may differ from the test's own mean by
        // the rounding of a differently ordered f64 sum.
        let tolerance = if level == Level::FULL { 0.0 } else { 2e-7 };
        assert_same(
            &format!("{name} HDF5 level {level} by bricks"),
            &assemble_level(&hdf5, level, &cache),
            &expected,
            tolerance,
        );
        assert_same(
            &format!("{name} FITS level {level} computed on demand"),
            &assemble_level(&fits, level, &cache),
            &expected,
            tolerance,
        );
    }

    let reference = reference_statistics(&expected_full);
    for (source, cube) in [("FITS", &fits), ("HDF5", &hdf5)] {
        let stats = cube.statistics().unwrap();
        assert_eq!(stats.finite_count, reference.finite_count, "{name} {source}");
        assert_eq!(
            stats.non_finite_count(),
            reference.nan_count + reference.infinite_count,
            "{name} {source}"
        );
        assert_eq!(stats.min, reference.min as f64, "{name} {source}");
        assert_eq!(stats.max, reference.max as f64, "{name} {source}");
        // The file stores sums as float32, as fits2idia does.
        let relative = |a: f64, b: f64| (a - b).abs() / b.abs().max(1.0);
        assert!(
            relative(stats.sum, reference.sum) < 1e-6,
            "{name} {source}: sum {} vs {}",
            stats.sum,
            reference.sum
        );
        assert!(relative(stats.sum_sq, reference.sum_sq) < 1e-6, "{name} {source}");
        let histogram = stats.histogram.as_ref().expect("a histogram");
        assert_eq!(
            histogram.counts.iter().sum::<u64>(),
            reference.finite_count,
            "{name} {source}: histogram total"
        );
        assert_eq!(histogram.counts.len(), ((spec.shape.x * spec.shape.y) as f64).sqrt() as usize);
    }
    assert_eq!(
        fits.statistics().unwrap().histogram,
        hdf5.statistics().unwrap().histogram,
        "{name}"
    );
    check_idia_datasets(name, &hdf5_path, &expected_full);
}

/// The datasets CARTA reads, against the test's own computation.
fn check_idia_datasets(name: &str, path: &std::path::Path, full: &Array3<f32>) {
    let file = hdf5::File::open(path).unwrap();
    let root = file.group("0").unwrap();
    let (nz, ny, nx) = full.dim();
    let swizzled = root.dataset("SwizzledData/ZYX").unwrap().read::<f32, ndarray::Ix3>().unwrap();
    assert_eq!(swizzled.dim(), (nx, ny, nz), "{name}: swizzled dims");
    let permuted = full.view().permuted_axes([2, 1, 0]).to_owned();
    assert_same(&format!("{name} SwizzledData"), &swizzled, &permuted, 0.0);
    assert!(root.dataset("PermutedData/ZYX").is_ok());

    let channel_max = root.dataset("Statistics/XY/MAX").unwrap().read_raw::<f32>().unwrap();
    let channel_nan = root.dataset("Statistics/XY/NAN_COUNT").unwrap().read_raw::<i64>().unwrap();
    for z in 0..nz {
        let channel = full.slice(s![z, .., ..]);
        let finite: Vec<f32> = channel.iter().copied().filter(|v| v.is_finite()).collect();
        let expected_max = finite.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        if finite.is_empty() {
            assert!(channel_max[z].is_nan(), "{name}: channel {z} has no finite value");
        } else {
            assert_eq!(channel_max[z], expected_max, "{name}: channel {z} max");
        }
        assert_eq!(
            channel_nan[z] as usize,
            channel.len() - finite.len(),
            "{name}: channel {z} non-finite"
        );
    }
    let spaxel_min = root.dataset("Statistics/Z/MIN").unwrap().read::<f32, ndarray::Ix2>().unwrap();
    for (y, x) in [(0, 0), (ny / 2, nx / 2), (ny - 1, nx - 1)] {
        let finite: Vec<f32> =
            full.slice(s![.., y, x]).iter().copied().filter(|v| v.is_finite()).collect();
        if finite.is_empty() {
            assert!(spaxel_min[(y, x)].is_nan());
        } else {
            assert_eq!(spaxel_min[(y, x)], finite.iter().copied().fold(f32::INFINITY, f32::min));
        }
    }
    if nx > 128 || ny > 128 {
        let mip =
            root.dataset("MipMaps/DATA/DATA_XY_2").unwrap().read::<f32, ndarray::Ix3>().unwrap();
        assert_same(
            &format!("{name} DATA_XY_2"),
            &mip,
            &reference_level(full, Level { xy: 2, z: 1 }),
            2e-7,
        );
    }
    let schema = root.attr("SCHEMA_VERSION").unwrap();
    let schema_type = schema.dtype().unwrap().to_descriptor().unwrap();
    assert_eq!(schema_type, hdf5::types::TypeDescriptor::FixedAscii(256));
    let naxis3 = root.attr("NAXIS3").unwrap().read_scalar::<i64>().unwrap();
    assert_eq!(naxis3 as usize, nz);
    assert_eq!(root.attr("SIMPLE").unwrap().read_scalar::<u8>().unwrap(), 1);
}

#[test]
fn awkward_cube_converts_exactly_and_every_level_is_the_nan_aware_mean() {
    check_every_level("awkward", &awkward_cube());
}

#[test]
fn multi_brick_cube_converts_exactly_and_every_level_is_the_nan_aware_mean() {
    check_every_level("multi", &multi_brick_cube());
}

#[test]
fn constant_cube_keeps_its_value_on_every_level() {
    let spec = constant_cube();
    check_every_level("constant", &spec);
    let dir = tempfile::tempdir().unwrap();
    let cube = Cube::open(convert(&write_fits(dir.path(), "k.fits", &spec))).unwrap();
    let stats = cube.statistics().unwrap();
    assert_eq!((stats.min, stats.max, stats.std_dev()), (2.5, 2.5, 0.0));
    let coarsest = cube.read_brick(cube.ladder().coarsest(), cube::BrickId(0)).unwrap();
    assert!(coarsest.values.iter().all(|&v| v == 2.5));
}

#[test]
fn a_crop_maps_to_exactly_the_bricks_it_intersects() {
    let dir = tempfile::tempdir().unwrap();
    let spec = CubeSpec::radio(cube::Shape3::new(300, 200, 150), 2);
    let path = dir.path().join("big-header-only.fits");
    spec.write_fits(&path, cube::fits_writer::FitsSpec::float32(vec![])).unwrap();
    let cube = Cube::open(&path).unwrap();
    let crops = [
        Region { start: [0, 0, 0], end: [300, 200, 150] },
        Region { start: [63, 64, 0], end: [65, 129, 1] },
        Region { start: [299, 199, 149], end: [300, 200, 150] },
        Region { start: [100, 10, 70], end: [101, 11, 71] },
        Region { start: [127, 0, 63], end: [129, 200, 130] },
    ];
    for level in cube.ladder().levels() {
        let grid = cube.grid(level).unwrap();
        for crop in &crops {
            let got = cube.bricks_for_crop(level, crop).unwrap();
            // Brute force: a brick is needed when some full-resolution voxel of the crop lies in
            // a level cell of that brick.
            let mut expected = BTreeSet::new();
            let f = level.factors();
            for raw in 0..grid.brick_count() as u32 {
                let brick = grid.region_of(cube::BrickId(raw)).unwrap();
                let covered = (0..3).all(|axis| {
                    let full_start = brick.start[axis] * f[axis];
                    let full_end = brick.end[axis] * f[axis];
                    full_start < crop.end[axis] && crop.start[axis] < full_end
                });
                if covered {
                    expected.insert(raw);
                }
            }
            let got: BTreeSet<u32> = got.iter().map(|id| id.0).collect();
            assert_eq!(got, expected, "level {level}, crop {crop}");
        }
    }
    assert!(cube
        .bricks_for_crop(Level::FULL, &Region { start: [0, 0, 0], end: [301, 1, 1] })
        .is_err());
    assert!(cube
        .bricks_for_crop(Level::FULL, &Region { start: [5, 0, 0], end: [5, 1, 1] })
        .is_err());
}

#[test]
fn brick_ids_round_trip_at_every_level() {
    let shape = multi_brick_cube().shape;
    for level in cube::LevelLadder::for_shape(shape).levels() {
        let grid = BrickGrid::new(level.shape(shape));
        let mut covered = 0;
        for raw in 0..grid.brick_count() as u32 {
            let id = cube::BrickId(raw);
            let coords = grid.coords_of(id).unwrap();
            assert_eq!(grid.id_of(coords), Some(id));
            let region = grid.region_of(id).unwrap();
            assert!(region.shape().to_array().iter().all(|&n| (1..=64).contains(&n)));
            covered += region.shape().voxel_count();
        }
        assert_eq!(covered, grid.level_shape.voxel_count(), "bricks tile level {level}");
        assert_eq!(grid.region_of(cube::BrickId(grid.brick_count() as u32)), None);
    }
}

#[test]
fn the_cache_stays_within_budget_and_serves_a_cube_larger_than_it() {
    let dir = tempfile::tempdir().unwrap();
    let spec = multi_brick_cube();
    let cube = Arc::new(Cube::open(write_fits(dir.path(), "m.fits", &spec)).unwrap());
    // Two full-resolution bricks fit; the cube has 18.
    let budget = 2 * 64 * 64 * 64 * 4 + 1000;
    let cache = Arc::new(BrickCache::new(budget));
    let full = spec.to_array();
    let threads: Vec<_> = (0..4)
        .map(|thread| {
            let (cube, cache, full) = (Arc::clone(&cube), Arc::clone(&cache), full.clone());
            std::thread::spawn(move || {
                let grid = cube.grid(Level::FULL).unwrap();
                for round in 0..3 {
                    for raw in 0..grid.brick_count() as u32 {
                        let id =
                            cube::BrickId((raw + thread * 5 + round) % grid.brick_count() as u32);
                        let brick = cube.brick(Level::FULL, id, &cache).unwrap();
                        let [x0, y0, z0] = brick.region.start;
                        let [x1, y1, z1] = brick.region.end;
                        assert_same(
                            "cached brick",
                            &brick.values,
                            &full.slice(s![z0..z1, y0..y1, x0..x1]).to_owned(),
                            0.0,
                        );
                        assert!(cache.held_bytes() <= budget);
                    }
                }
            })
        })
        .collect();
    for thread in threads {
        thread.join().unwrap();
    }
    let counters = cache.counters();
    assert!(counters.evictions > 0, "{counters:?}");
    assert!(cache.held_bytes() <= budget);
    // A brick just read is a hit. (Whether the first read hits depends on which bricks the
    // threads left in the cache, so only the second is counted.)
    let id = cube::BrickId(0);
    cube.brick(Level::FULL, id, &cache).unwrap();
    let before = cache.counters().hits;
    cube.brick(Level::FULL, id, &cache).unwrap();
    assert_eq!(cache.counters().hits, before + 1);
}

#[test]
fn conversion_refuses_bad_input_and_leaves_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let good = write_fits(dir.path(), "good.fits", &awkward_cube());
    let bytes = std::fs::read(&good).unwrap();
    let truncated = dir.path().join("cut.fits");
    std::fs::write(&truncated, &bytes[..bytes.len() - 3000]).unwrap();
    let output = dir.path().join("cut.hdf5");
    let error = cube::convert(&truncated, &output, &ConvertOptions::default()).unwrap_err();
    assert!(error.to_string().contains("cut.fits"), "{error}");
    let hdf5 = convert(&good);
    let again = cube::convert(&hdf5, &dir.path().join("again.hdf5"), &ConvertOptions::default());
    assert!(again.unwrap_err().to_string().contains("already HDF5"));
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|entry| entry.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|name| name.contains("partial") || name == "cut.hdf5" || name == "again.hdf5")
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn a_region_whose_bricks_are_cached_is_assembled_from_them_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_fits(dir.path(), "multi.fits", &multi_brick_cube());
    let cube = Cube::open(&path).unwrap();
    let cache = BrickCache::new(256 << 20);
    let regions = [
        Region::from_crop([0, 130, 0, 129, 0, 65]),
        Region::from_crop([63, 65, 0, 129, 64, 65]),
        Region::from_crop([5, 129, 70, 128, 1, 60]),
    ];
    for level in [Level::FULL, Level::new(2, 1).unwrap()] {
        // Nothing cached yet: read from the file, as read_region does, and nothing cached by it.
        let region = Region::from_crop([0, 40, 0, 30, 0, 20]);
        let held = cache.len();
        assert_same(
            "uncached",
            &cube.read_region_cached(level, &region, &cache).unwrap(),
            &cube.read_region(level, &region).unwrap(),
            0.0,
        );
        assert_eq!(cache.len(), held, "a fallback read caches nothing");
        assemble_level(&cube, level, &cache);
        for region in regions.iter().map(|r| level.region_from_full(r)) {
            let before = cache.counters();
            let got = cube.read_region_cached(level, &region, &cache).unwrap();
            let touched = cube.grid(level).unwrap().bricks_touching(&region).len() as u64;
            assert_eq!(
                cache.counters().hits - before.hits,
                touched,
                "{level:?} {region}: from the cache"
            );
            assert_eq!(cache.counters().misses, before.misses);
            // NaN channel 64 and the infinite corner included, bit for bit.
            assert_same(
                &format!("{level:?} {region}"),
                &got,
                &cube.read_region(level, &region).unwrap(),
                0.0,
            );
        }
    }
    // One brick missing (a small cache evicted it): read as read_region does.
    let small = BrickCache::new(1 << 20);
    cube.brick(Level::FULL, cube::BrickId(0), &small).unwrap();
    let region = Region::from_crop([0, 100, 0, 100, 0, 60]);
    assert_same(
        "partly cached",
        &cube.read_region_cached(Level::FULL, &region, &small).unwrap(),
        &cube.read_region(Level::FULL, &region).unwrap(),
        0.0,
    );
}
