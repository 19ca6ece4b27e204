//! Planes and spectra through the full-resolution cube, against an independent trilinear
//! interpolation and independent region statistics written here, on synthetic cubes with NaN
//! blanks, ±Inf voxels and odd sizes (several bricks on each axis), and on the same cube as
//! FITS, IDIA HDF5 (with its SwizzledData) and a host's image.

use crate::common::{self, write_fits};

use std::sync::Arc;

use cube::{BrickCache, Cube, Level, MemoryImage, Plane, SkyRegion, Statistic};
use ndarray::Array3;

/// The three forms of one cube: FITS, IDIA HDF5 converted from it, a host's image of it.
fn three_forms(dir: &std::path::Path) -> (Array3<f32>, Vec<(&'static str, Cube)>) {
    let spec = common::multi_brick_cube();
    let fits = write_fits(dir, "cube.fits", &spec);
    let hdf5 = dir.join("cube.hdf5");
    cube::convert(&fits, &hdf5, &cube::ConvertOptions::default()).unwrap();
    let host = MemoryImage::new("cube (host)", spec.to_array(), &spec.header_cards());
    let (host, _release) = Cube::from_host(Arc::new(host)).unwrap();
    let forms = vec![
        ("FITS", Cube::open(&fits).unwrap()),
        ("IDIA HDF5", Cube::open(&hdf5).unwrap()),
        ("host image", host),
    ];
    (spec.to_array(), forms)
}

/// Trilinear at `p` with the renderer's rule for blanks, written from the rule's statement:
/// NaN outside the voxels' extent; clamped at the edges; NaN when the nearest voxel is; else
/// the non-NaN corners' weights renormalised.
fn expected_sample(data: &Array3<f32>, p: [f64; 3]) -> f32 {
    let (nz, ny, nx) = data.dim();
    let n = [nx, ny, nz];
    let mut low = [0usize; 3];
    let mut frac = [0f64; 3];
    for axis in 0..3 {
        if p[axis] < -0.5 || p[axis] > n[axis] as f64 - 0.5 {
            return f32::NAN;
        }
        let c = p[axis].max(0.0).min((n[axis] - 1) as f64);
        low[axis] = c.floor() as usize;
        frac[axis] = c - low[axis] as f64;
    }
    let at = |x: usize, y: usize, z: usize| data[(z.min(nz - 1), y.min(ny - 1), x.min(nx - 1))];
    let nearest = |axis: usize| low[axis] + usize::from(frac[axis] >= 0.5);
    if at(nearest(0), nearest(1), nearest(2)).is_nan() {
        return f32::NAN;
    }
    let (mut sum, mut weights) = (0f64, 0f64);
    for dz in 0..2 {
        for dy in 0..2 {
            for dx in 0..2 {
                let w = [dx, dy, dz]
                    .iter()
                    .enumerate()
                    .map(|(axis, &d)| if d == 1 { frac[axis] } else { 1.0 - frac[axis] })
                    .product::<f64>();
                let v = at(low[0] + dx, low[1] + dy, low[2] + dz);
                if w > 0.0 && !v.is_nan() {
                    sum += w * v as f64;
                    weights += w;
                }
            }
        }
    }
    if weights > 0.0 {
        (sum / weights) as f32
    } else {
        f32::NAN
    }
}

fn same_or_both_nan(a: f32, b: f32) -> bool {
    (a.is_nan() && b.is_nan()) || a == b || (a - b).abs() <= 1e-5 * a.abs().max(b.abs()).max(1.0)
}

#[test]
fn axis_aligned_planes_through_voxel_centres_are_the_data_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let (data, forms) = three_forms(dir.path());
    let (nz, ny, nx) = data.dim();
    let cache = BrickCache::new(1 << 28);
    for (form, cube) in &forms {
        // XY: channel 17; XZ: RA–velocity at y = 70; YZ: velocity–Dec at x = 129 (the edge).
        let planes = [
            (Plane::through_voxels(2, 17, [nx, ny, nz]), "XY"),
            (Plane::through_voxels(1, 70, [nx, ny, nz]), "XZ"),
            (Plane::through_voxels(0, 129, [nx, ny, nz]), "YZ"),
        ];
        for (plane, name) in planes {
            let sampled = cube.sample_plane(&plane, &cache).unwrap();
            // IDIA's z-fastest copy serves the planes that contain the spectral axis.
            let swizzled = *form == "IDIA HDF5" && name != "XY";
            assert_eq!(
                sampled.read_from,
                if swizzled { "swizzled" } else { "bricks" },
                "{form} {name}"
            );
            for j in 0..plane.height {
                for i in 0..plane.width {
                    let [x, y, z] = plane.position(i, j).map(|c| c as usize);
                    let (got, want) = (sampled.values[j * plane.width + i], data[(z, y, x)]);
                    assert!(
                        got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                        "{form} {name} ({i}, {j}): {got} vs the data's {want}"
                    );
                }
            }
        }
    }
}

#[test]
fn oblique_planes_match_an_independent_trilinear_and_every_form_agrees() {
    let dir = tempfile::tempdir().unwrap();
    let (data, forms) = three_forms(dir.path());
    let cache = BrickCache::new(1 << 28);
    // A position–velocity cut at 30° across the sky, a tilted plane through all three axes with
    // fractional steps, one that leaves the cube halfway, and one that misses it.
    let planes = [
        Plane {
            origin: [5.3, 10.7, 0.0],
            u: [0.866, 0.5, 0.0],
            v: [0.0, 0.0, 0.5],
            width: 140,
            height: 130,
        },
        Plane {
            origin: [2.25, 120.5, 3.75],
            u: [0.9, -0.3, 0.2],
            v: [0.1, 0.35, 0.8],
            width: 150,
            height: 90,
        },
        Plane {
            origin: [100.0, 64.0, 30.0],
            u: [1.0, 0.0, 0.0],
            v: [0.0, 1.0, 0.3],
            width: 64,
            height: 64,
        },
        Plane {
            origin: [500.0, 500.0, 500.0],
            u: [1.0, 0.0, 0.0],
            v: [0.0, 1.0, 0.0],
            width: 8,
            height: 8,
        },
    ];
    for (index, plane) in planes.iter().enumerate() {
        let mut first: Option<Vec<f32>> = None;
        for (form, cube) in &forms {
            let sampled = cube.sample_plane(plane, &cache).unwrap();
            for j in 0..plane.height {
                for i in 0..plane.width {
                    let want = expected_sample(&data, plane.position(i, j));
                    let got = sampled.values[j * plane.width + i];
                    assert!(
                        same_or_both_nan(got, want),
                        "{form} plane {index} ({i}, {j}): {got} vs {want}"
                    );
                }
            }
            assert_eq!(sampled.finite, sampled.values.iter().filter(|v| v.is_finite()).count());
            match &first {
                None => first = Some(sampled.values.clone()),
                Some(first) => {
                    let same = first
                        .iter()
                        .zip(&sampled.values)
                        .all(|(a, b)| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()));
                    assert!(same, "plane {index}: {form} differs from FITS");
                }
            }
        }
    }
    let missed = forms[0].1.sample_plane(&planes[3], &cache).unwrap();
    assert_eq!((missed.finite, missed.bricks), (0, 0), "a plane outside reads nothing");
    // The third plane leaves the cube past x = 129.5 (its column 30 on): NaN there, data before.
    let half = forms[0].1.sample_plane(&planes[2], &cache).unwrap();
    let values = &half.values;
    let column = |i: usize| (0..64).map(move |j| values[j * 64 + i]);
    assert!((30..64).all(|i| column(i).all(f32::is_nan)));
    assert!((0..30).all(|i| column(i).any(f32::is_finite)));
}

/// A plane sampled band by band, holding at most two bricks at once (the bands shrink to a row
/// where they must), gives the same values as holding them all.
#[test]
fn a_plane_sampled_in_narrow_bands_is_the_same_plane() {
    let dir = tempfile::tempdir().unwrap();
    let (_, forms) = three_forms(dir.path());
    let cache = BrickCache::new(1 << 28);
    let plane = Plane {
        origin: [2.25, 120.5, 3.75],
        u: [0.9, -0.3, 0.2],
        v: [0.1, 0.35, 0.8],
        width: 150,
        height: 90,
    };
    let cube = &forms[0].1;
    let whole = cube.sample_plane_holding(&plane, &cache, usize::MAX).unwrap();
    let banded = cube.sample_plane_holding(&plane, &cache, 2).unwrap();
    assert!(whole.bricks > 2, "a plane of {} bricks cannot test the bands", whole.bricks);
    assert_eq!(banded.bricks, whole.bricks);
    let same = whole
        .values
        .iter()
        .zip(&banded.values)
        .all(|(a, b)| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()));
    assert!(same, "banded sampling changed values");
}

#[test]
fn a_plane_reads_only_the_bricks_it_crosses() {
    let dir = tempfile::tempdir().unwrap();
    let (data, forms) = three_forms(dir.path());
    let (nz, ny, nx) = data.dim();
    let cache = BrickCache::new(1 << 28);
    let cube = &forms[0].1;
    // An XY plane at channel 10: the bricks of the first brick layer, no others (3 × 3 here).
    let plane = Plane::through_voxels(2, 10, [nx, ny, nz]);
    let sampled = cube.sample_plane(&plane, &cache).unwrap();
    let grid = cube.grid(Level::FULL).unwrap();
    assert_eq!(sampled.bricks, grid.counts[0] * grid.counts[1]);
    assert_eq!(cache.len(), sampled.bricks);
    // Warm: the same plane again reads nothing new.
    let misses = cache.counters().misses;
    cube.sample_plane(&plane, &cache).unwrap();
    assert_eq!(cache.counters().misses, misses);
    let _ = nz;
}

/// Whether the spaxel centre `(x, y)` is inside the polygon, by the winding of its edges around
/// the point counted with signs (the even–odd rule is the parity of the crossings; for a simple
/// polygon both agree, and the test's polygons are simple except where said).
fn inside_polygon(vertices: &[[f64; 2]], x: f64, y: f64) -> bool {
    let mut crossings = 0;
    for k in 0..vertices.len() {
        let a = vertices[k];
        let b = vertices[(k + 1) % vertices.len()];
        let (lo, hi) = if a[1] <= b[1] { (a, b) } else { (b, a) };
        if y >= lo[1] && y < hi[1] {
            let t = (y - lo[1]) / (hi[1] - lo[1]);
            if lo[0] + t * (hi[0] - lo[0]) > x {
                crossings += 1;
            }
        }
    }
    crossings % 2 == 1
}

/// Whether a spaxel centre is inside a region, written here independently.
type Inside = Box<dyn Fn(f64, f64) -> bool>;

fn expected_spectrum(
    data: &Array3<f32>,
    inside: &dyn Fn(f64, f64) -> bool,
    statistic: Statistic,
) -> Vec<Option<f64>> {
    let (nz, ny, nx) = data.dim();
    (0..nz)
        .map(|z| {
            let values: Vec<f64> = (0..ny)
                .flat_map(|y| (0..nx).map(move |x| (x, y)))
                .filter(|&(x, y)| inside(x as f64, y as f64))
                .map(|(x, y)| data[(z, y, x)] as f64)
                .filter(|v| v.is_finite())
                .collect();
            (!values.is_empty()).then(|| match statistic {
                Statistic::Mean => values.iter().sum::<f64>() / values.len() as f64,
                Statistic::Sum => values.iter().sum(),
                Statistic::Max => values.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
            })
        })
        .collect()
}

#[test]
fn spectra_of_a_column_and_of_regions_match_an_independent_count() {
    let dir = tempfile::tempdir().unwrap();
    let (data, forms) = three_forms(dir.path());
    let (nz, _, _) = data.dim();
    let cache = BrickCache::new(1 << 28);
    let polygon = vec![[10.0, 10.0], [90.5, 20.0], [70.0, 100.25], [30.0, 80.0]];
    // A bow tie: its edges cross; by the even–odd rule both lobes are inside.
    let bow_tie = vec![[20.0, 20.0], [60.0, 60.0], [60.0, 20.0], [20.0, 60.0]];
    for (form, cube) in &forms {
        // A column: the data's values exactly.
        let column = cube
            .spectrum(&SkyRegion::Column { x: 64, y: 70 }, Statistic::Mean, 0..nz, &cache)
            .unwrap();
        for z in 0..nz {
            let want = data[(z, 70, 64)];
            assert_eq!(
                column.values[z],
                want.is_finite().then_some(want as f64),
                "{form} column, channel {z}"
            );
        }
        assert_eq!(
            column.read_from,
            if *form == "IDIA HDF5" { "swizzled" } else { "cube" },
            "{form}"
        );
        let ellipse = [64.0, 60.0, 40.0, 15.0, 30.0];
        let (sin, cos) = 30f64.to_radians().sin_cos();
        let regions: Vec<(SkyRegion, Inside)> = vec![
            (
                SkyRegion::Box { bounds: [20, 71, 5, 128] },
                Box::new(|x, y| (20.0..71.0).contains(&x) && (5.0..128.0).contains(&y)),
            ),
            (
                SkyRegion::Ellipse { parameters: ellipse },
                Box::new(move |x, y| {
                    let (dx, dy) = (x - 64.0, y - 60.0);
                    ((dx * cos + dy * sin) / 40.0).powi(2) + ((dy * cos - dx * sin) / 15.0).powi(2)
                        <= 1.0
                }),
            ),
            (
                SkyRegion::Polygon { vertices: polygon.clone() },
                Box::new({
                    let polygon = polygon.clone();
                    move |x, y| inside_polygon(&polygon, x, y)
                }),
            ),
            (
                SkyRegion::Polygon { vertices: bow_tie.clone() },
                Box::new({
                    let bow_tie = bow_tie.clone();
                    move |x, y| inside_polygon(&bow_tie, x, y)
                }),
            ),
        ];
        for (region, inside) in &regions {
            for statistic in [Statistic::Mean, Statistic::Sum, Statistic::Max] {
                let got = cube.spectrum(region, statistic, 0..nz, &cache).unwrap();
                let want = expected_spectrum(&data, inside.as_ref(), statistic);
                for (z, (got, want)) in got.values.iter().zip(&want).enumerate() {
                    let close = match (got, want) {
                        (Some(a), Some(b)) => (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0),
                        (a, b) => a == b,
                    };
                    assert!(
                        close,
                        "{form} {region:?} {statistic:?} channel {z}: {got:?} vs {want:?}"
                    );
                }
            }
        }
        // Channels: a sub-range is the same values.
        let part = cube.spectrum(&regions[0].0, Statistic::Sum, 10..20, &cache).unwrap();
        let whole = cube.spectrum(&regions[0].0, Statistic::Sum, 0..nz, &cache).unwrap();
        assert_eq!(part.values, whole.values[10..20].to_vec());
    }
    assert!(cube::self_intersecting(&bow_tie) && !cube::self_intersecting(&polygon));
}

/// numpy's statistics of a region's finite voxels whose spaxel centres are inside (the box,
/// the ellipse and the even–odd polygon written with numpy), per channel, for a FITS file.
const NUMPY_SPECTRA: &str = r#"
import json, sys
import numpy as np
from astropy.io import fits
data = fits.getdata(sys.argv[1]).astype(np.float64)
while data.ndim > 3:
    data = data[0]
nz, ny, nx = data.shape
Y, X = np.mgrid[0:ny, 0:nx].astype(np.float64)
out = []
for region in json.loads(sys.argv[2]):
    if "box" in region:
        x0, x1, y0, y1 = region["box"]
        inside = (X >= x0) & (X < x1) & (Y >= y0) & (Y < y1)
    elif "ellipse" in region:
        cx, cy, a, b, angle = region["ellipse"]
        c, s = np.cos(np.radians(angle)), np.sin(np.radians(angle))
        dx, dy = X - cx, Y - cy
        inside = ((dx * c + dy * s) / a) ** 2 + ((dy * c - dx * s) / b) ** 2 <= 1
    else:
        p = np.asarray(region["polygon"], dtype=np.float64)
        inside = np.zeros_like(X, dtype=bool)
        for (xa, ya), (xb, yb) in zip(p, np.roll(p, 1, axis=0)):
            crosses = (ya > Y) != (yb > Y)
            with np.errstate(divide="ignore", invalid="ignore"):
                at = (xb - xa) * (Y - ya) / (yb - ya) + xa
            inside ^= crosses & (X < at)
    rows = {"mean": [], "sum": [], "max": []}
    for z in range(nz):
        values = data[z][inside]
        values = values[np.isfinite(values)]
        for name, f in (("mean", np.mean), ("sum", np.sum), ("max", np.max)):
            rows[name].append(float(f(values)) if values.size else None)
    out.append(rows)
print(json.dumps(out))
"#;

/// On a real cube with blanks (NGC 4047's CO, a 4-D Stokes file): an oblique plane against the
/// independent trilinear, and the regions' spectra against numpy's.
#[test]
fn a_real_cube_slices_and_its_regions_spectra_match_numpy() {
    let Some(data) = common::shared_data() else {
        eprintln!("no shared/data beside this checkout: the real cube is not sliced");
        return;
    };
    let path = data.join("NGC4047.co.smo7msk.fits");
    let cube = Cube::open(&path).unwrap();
    let shape = cube.shape();
    let full = cube
        .read_region(Level::FULL, &cube::Region { start: [0; 3], end: shape.to_array() })
        .unwrap();
    assert!(full.iter().any(|v| v.is_nan()), "the real cube has blanks");
    let cache = BrickCache::new(1 << 28);
    let plane = Plane {
        origin: [3.5, 7.25, 0.5],
        u: [0.7, 0.6, 0.05],
        v: [-0.1, 0.15, 0.9],
        width: shape.x,
        height: shape.z,
    };
    let sampled = cube.sample_plane(&plane, &cache).unwrap();
    for j in 0..plane.height {
        for i in 0..plane.width {
            let (got, want) =
                (sampled.values[j * plane.width + i], expected_sample(&full, plane.position(i, j)));
            assert!(same_or_both_nan(got, want), "({i}, {j}): {got} vs {want}");
        }
    }
    assert!(sampled.finite > 0);

    let (cx, cy) = (shape.x as f64 / 2.0, shape.y as f64 / 2.0);
    let regions = serde_json::json!([
        {"box": [10, shape.x - 12, 5, shape.y - 9]},
        {"ellipse": [cx, cy, cx * 0.6, cy * 0.35, 25.0]},
        {"polygon": [[2.0, 3.5], [cx * 1.7, 6.0], [cx * 1.2, cy * 1.8], [4.0, cy]]},
    ]);
    let output = std::process::Command::new("python3")
        .arg("-c")
        .arg(NUMPY_SPECTRA)
        .arg(&path)
        .arg(regions.to_string())
        .output()
        .expect("python3");
    assert!(
        output.status.success(),
        "numpy and astropy (scripts/install-deps installs them): {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let numpy: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let as_region = |value: &serde_json::Value| -> SkyRegion {
        if let Some(b) = value["box"].as_array() {
            let b: Vec<usize> = b.iter().map(|v| v.as_u64().unwrap() as usize).collect();
            SkyRegion::Box { bounds: [b[0], b[1], b[2], b[3]] }
        } else if let Some(e) = value["ellipse"].as_array() {
            let e: Vec<f64> = e.iter().map(|v| v.as_f64().unwrap()).collect();
            SkyRegion::Ellipse { parameters: [e[0], e[1], e[2], e[3], e[4]] }
        } else {
            let vertices = value["polygon"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
                .collect();
            SkyRegion::Polygon { vertices }
        }
    };
    for (index, region) in regions.as_array().unwrap().iter().enumerate() {
        for (name, statistic) in
            [("mean", Statistic::Mean), ("sum", Statistic::Sum), ("max", Statistic::Max)]
        {
            let got = cube.spectrum(&as_region(region), statistic, 0..shape.z, &cache).unwrap();
            let want = numpy[index][name].as_array().unwrap();
            assert_eq!(got.values.len(), want.len());
            for (z, (got, want)) in got.values.iter().zip(want).enumerate() {
                let close = match (got, want.as_f64()) {
                    (Some(a), Some(b)) => (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1e-6),
                    (None, None) => true,
                    _ => false,
                };
                assert!(close, "{region} {name} channel {z}: ours {got:?}, numpy {want}");
            }
        }
    }
}
