//! Source-finder masks: labels read exactly from FITS (every BITPIX) and HDF5 and a host's
//! image, the grid checked, levels reduced, and each source measured as scipy.ndimage measures
//! it over the same files.

use std::process::Command;
use std::sync::Arc;

use cube::synthetic::{CubeSpec, Source};
use cube::{measure_sources, Cube, Level, MeasuredSources, MemoryImage, Region, Shape3};
use ndarray::Array3;

/// A radio cube over several bricks, a source across the x = 64 brick boundary, an all-NaN
/// channel through the brightest source, and a fourth source of a few voxels.
fn data_spec() -> CubeSpec {
    let mut spec = CubeSpec::radio(Shape3::new(97, 70, 41), 3);
    spec.nan_channels = vec![20];
    spec.sources.push(Source { centre: [80.0, 55.0, 8.0], peak: 4.0, sigma_xy: 1.0, sigma_z: 1.0 });
    spec
}

const LABELS: [i64; 4] = [1, 7, 2_147_483_647, 300];

const SCIPY: &str = r#"
import json, sys
import numpy as np
from astropy.io import fits
from scipy import ndimage
data = fits.getdata(sys.argv[1]).astype(np.float64)
mask = fits.getdata(sys.argv[2]).astype(np.int64)
ids, compact = np.unique(mask, return_inverse=True)
compact = compact.reshape(mask.shape)
index = [i for i, label in enumerate(ids) if label != 0]
finite = np.isfinite(data)
voxels = ndimage.sum_labels(np.ones(mask.shape), compact, index)
count = ndimage.sum_labels(finite.astype(np.float64), compact, index)
sums = ndimage.sum_labels(np.where(finite, data, 0.0), compact, index)
peaks = ndimage.maximum(np.where(finite, data, -np.inf), compact, index)
weights = np.where(finite & (data > 0), data, 0.0)
centres = ndimage.center_of_mass(weights, compact, index)
boxes = ndimage.find_objects(compact)
out = []
for n, i in enumerate(index):
    box = boxes[i - 1]
    z = np.nonzero(compact == i)[0]
    out.append({
        "id": int(ids[i]), "voxels": int(voxels[n]), "finite": int(count[n]), "sum": float(sums[n]),
        "peak": float(peaks[n]), "centroid": [float(c) for c in centres[n][::-1]],
        "bbox": [box[2].start, box[2].stop, box[1].start, box[1].stop, box[0].start, box[0].stop],
        "channels": int(len(np.unique(z))),
    })
print(json.dumps(out))
"#;

fn scipy_measures(data: &std::path::Path, mask: &std::path::Path) -> Vec<serde_json::Value> {
    let output =
        Command::new("python3").arg("-c").arg(SCIPY).arg(data).arg(mask).output().expect("python3");
    assert!(
        output.status.success(),
        "scipy and astropy (scripts/install-deps installs them): {}",
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout).unwrap()
}

fn measure(data: &Cube, mask: &Cube) -> MeasuredSources {
    measure_sources(data, mask, &|| false).unwrap().expect("not stopped")
}

fn assert_matches_scipy(measured: &MeasuredSources, scipy: &[serde_json::Value]) {
    assert_eq!(measured.sources.len(), scipy.len());
    for (source, expected) in measured.sources.iter().zip(scipy) {
        let id = source.id;
        assert_eq!(i64::from(id), expected["id"].as_i64().unwrap());
        assert_eq!(source.voxels, expected["voxels"].as_u64().unwrap(), "source {id}");
        assert_eq!(source.finite, expected["finite"].as_u64().unwrap(), "source {id}");
        let sum = expected["sum"].as_f64().unwrap();
        assert!(
            (source.sum - sum).abs() <= 1e-9 * sum.abs().max(1.0),
            "source {id}: sum {} vs {sum}",
            source.sum
        );
        let peak = expected["peak"].as_f64().unwrap();
        assert!((source.peak.unwrap() - peak).abs() <= 1e-12 * peak.abs(), "source {id}: peak");
        let centroid = source.centroid.expect("positive values");
        for axis in 0..3 {
            let want = expected["centroid"][axis].as_f64().unwrap();
            assert!((centroid[axis] - want).abs() <= 1e-9, "source {id} axis {axis}: {centroid:?}");
        }
        let bbox: Vec<usize> = expected["bbox"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as usize)
            .collect();
        assert_eq!(source.bbox.to_vec(), bbox, "source {id}");
        assert_eq!(
            u64::from(source.channels),
            expected["channels"].as_u64().unwrap(),
            "source {id}"
        );
    }
}

#[test]
fn sources_match_scipy_from_fits_hdf5_and_a_host_image() {
    let dir = tempfile::tempdir().unwrap();
    let spec = data_spec();
    let data_path = dir.path().join("cube.fits");
    spec.write_fits(&data_path, cube::fits_writer::FitsSpec::float32(vec![])).unwrap();
    let labels = spec.source_labels(&LABELS, 2.0);
    let data = Cube::open(&data_path).unwrap();

    // Labels up to 2³¹−1 through BITPIX 32, read exactly.
    let mask_path = dir.path().join("cube_mask.fits");
    spec.write_mask_fits(&mask_path, &labels, 32).unwrap();
    let measured = measure(&data, &Cube::open(&mask_path).unwrap());
    assert_eq!(measured.sources.len(), 4, "every source labelled");
    assert!(measured.sources.iter().any(|s| s.id == 2_147_483_647));
    let inside_nan = measured.sources.iter().find(|s| s.id == 1).unwrap();
    assert!(inside_nan.finite < inside_nan.voxels, "the NaN channel crosses source 1");
    assert!(inside_nan.bbox[0] < 64 || inside_nan.bbox[1] > 64);
    assert_matches_scipy(&measured, &scipy_measures(&data_path, &mask_path));

    // Small labels every other way: BITPIX 8/16/64, float32, IDIA HDF5, a host's image.
    let small = spec.source_labels(&[1, 7, 250, 3], 2.0);
    let small_fits = dir.path().join("small.fits");
    spec.write_mask_fits(&small_fits, &small, 16).unwrap();
    let expected = measure(&data, &Cube::open(&small_fits).unwrap());
    assert_matches_scipy(&expected, &scipy_measures(&data_path, &small_fits));
    for bitpix in [8, 64, -32, -64] {
        let path = dir.path().join(format!("small{bitpix}.fits"));
        spec.write_mask_fits(&path, &small, bitpix).unwrap();
        assert_eq!(measure(&data, &Cube::open(&path).unwrap()), expected, "BITPIX {bitpix}");
    }
    let float_fits = dir.path().join("small-32.fits");
    let hdf5 = dir.path().join("small.hdf5");
    cube::convert(&float_fits, &hdf5, &Default::default()).unwrap();
    assert_eq!(measure(&data, &Cube::open(&hdf5).unwrap()), expected, "IDIA HDF5");
    let host = MemoryImage::new("mask", small.mapv(|v| v as f32), &spec.header_cards());
    let (host_mask, _release) = Cube::from_host(Arc::new(host)).unwrap();
    assert_eq!(measure(&data, &host_mask), expected, "a host's image");
}

#[test]
fn an_empty_mask_measures_no_source_and_stopping_stops() {
    let dir = tempfile::tempdir().unwrap();
    let spec = data_spec();
    let data_path = dir.path().join("cube.fits");
    spec.write_fits(&data_path, cube::fits_writer::FitsSpec::float32(vec![])).unwrap();
    let data = Cube::open(&data_path).unwrap();
    let empty = dir.path().join("empty.fits");
    spec.write_mask_fits(&empty, &Array3::zeros((41, 70, 97)), 8).unwrap();
    let measured = measure(&data, &Cube::open(&empty).unwrap());
    assert!(measured.sources.is_empty());
    assert_eq!(measured.labelled_voxels, 0);
    assert_eq!(measure_sources(&data, &Cube::open(&empty).unwrap(), &|| true).unwrap(), None);
}

#[test]
fn a_mask_that_is_not_one_is_refused_with_why() {
    let dir = tempfile::tempdir().unwrap();
    let spec = data_spec();
    let data_path = dir.path().join("cube.fits");
    spec.write_fits(&data_path, cube::fits_writer::FitsSpec::float32(vec![])).unwrap();
    let data = Cube::open(&data_path).unwrap();
    let labels = spec.source_labels(&LABELS, 2.0);
    let refusal = |mask: &Cube| measure_sources(&data, mask, &|| false).unwrap_err().to_string();

    // A float cube passed as a mask: the data itself.
    let why = refusal(&data);
    assert!(why.contains("not an integer label") && why.contains("cube.fits"), "{why}");
    let mut negative = labels.clone();
    negative[[3, 4, 5]] = -2;
    let path = dir.path().join("negative.fits");
    spec.write_mask_fits(&path, &negative, 32).unwrap();
    let why = refusal(&Cube::open(&path).unwrap());
    assert!(why.contains("[5, 4, 3]") && why.contains("positive"), "{why}");
    let mut huge = labels.clone();
    huge[[0, 0, 0]] = 1 << 40;
    let path = dir.path().join("huge.fits");
    spec.write_mask_fits(&path, &huge, 64).unwrap();
    assert!(refusal(&Cube::open(&path).unwrap()).contains("above the largest label"));

    // Another grid: another shape, or the same shape elsewhere on the sky.
    let other = CubeSpec::radio(Shape3::new(96, 70, 41), 3);
    let path = dir.path().join("other-shape.fits");
    other.write_mask_fits(&path, &other.source_labels(&LABELS, 2.0), 32).unwrap();
    let why = refusal(&Cube::open(&path).unwrap());
    assert!(why.contains("96") && why.contains("on the data's grid"), "{why}");
    let path = dir.path().join("elsewhere.fits");
    let mut file = cube::fits_writer::FitsSpec::float32(vec![97, 70, 41]);
    file.bitpix = 32;
    file.cards = spec.header_cards();
    for (key, value) in &mut file.cards {
        if key == "CRVAL1" {
            *value = cube::HeaderValue::Float(181.0);
        }
    }
    let mut writer = cube::fits_writer::FitsWriter::create(&path, file).unwrap();
    writer.write_integers(labels.as_standard_layout().as_slice().unwrap()).unwrap();
    writer.finish().unwrap();
    let why = refusal(&Cube::open(&path).unwrap());
    assert!(why.contains("axis x") && why.contains("another grid"), "{why}");
}

#[test]
fn coarse_levels_keep_the_most_common_source_of_each_block() {
    let dir = tempfile::tempdir().unwrap();
    let spec = data_spec();
    let labels = spec.source_labels(&LABELS, 2.0);
    let path = dir.path().join("mask.fits");
    spec.write_mask_fits(&path, &labels, 32).unwrap();
    let mask = Cube::open(&path).unwrap();
    let level = Level { xy: 2, z: 1 };
    let shape = level.shape(mask.shape());
    let got = mask.read_level_labels(level, &shape.full_region()).unwrap();
    let (_, ny, nx) = labels.dim();
    for ((z, y, x), &label) in got.indexed_iter() {
        let mut counts = std::collections::BTreeMap::new();
        for fz in z..z + 1 {
            for fy in 2 * y..(2 * y + 2).min(ny) {
                for fx in 2 * x..(2 * x + 2).min(nx) {
                    let l = labels[[fz, fy, fx]];
                    if l != 0 {
                        *counts.entry(l).or_insert(0) += 1;
                    }
                }
            }
        }
        let want =
            counts.iter().max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0))).map_or(0, |(l, _)| *l);
        assert_eq!(i64::from(label), want, "({x}, {y}, {z})");
    }
    assert!(got.iter().filter(|&&l| l == 300).count() > 0, "the smallest source survives");
    let part = Region { start: [10, 5, 3], end: [40, 30, 17] };
    let sub = mask.read_level_labels(level, &part).unwrap();
    assert_eq!(sub, got.slice(ndarray::s![3..17, 5..30, 10..40]).to_owned());
}
