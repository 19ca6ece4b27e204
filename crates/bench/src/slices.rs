//! `cvol-bench slices`: what a Slice and a Spectrum cost. Slices — XY (a channel), XZ
//! (RA–velocity), YZ (velocity–Dec) and an oblique position–velocity cut — at 512² and 1024²
//! through one radio cube as FITS, IDIA HDF5 and a host's image (in memory), cold (the cube just
//! opened, an empty brick cache and, for the files, their pages dropped from the page cache with
//! `posix_fadvise`) and warm (the same again), against a plain read of the bricks the plane
//! needs, in the same run. Spectra — a spaxel's column and a 50 × 50 box's mean — through a big
//! cube (2 GiB by default) as FITS and IDIA HDF5 with and without its `SwizzledData`, cold and
//! warm. What is timed is what the request's handler does: `Cube::sample_plane` /
//! `Cube::spectrum` and the world coordinates of the reply (`Cube::voxels_to_world`); the
//! socket adds the payload's copy. Medians of `--repeat`; CSV in `docs/bench/`.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use cube::{BrickCache, Cube, Level, Plane, SkyRegion, Statistic};
use serde::Serialize;

#[derive(Serialize)]
struct Row {
    request: &'static str,
    case: String,
    format: &'static str,
    pixels_or_channels: usize,
    bricks: usize,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    cold_ms: f64,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    warm_ms: f64,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    plain_read_ms: f64,
}

/// Drops `path`'s pages from the page cache (clean pages: what a file just written and synced
/// has), so that a cold read reads the disk.
fn drop_from_page_cache(path: &Path) -> Result<()> {
    use std::os::unix::io::AsRawFd;
    let paths: Vec<PathBuf> = if path.is_dir() {
        std::fs::read_dir(path)?.filter_map(|e| e.ok()).map(|e| e.path()).collect()
    } else {
        vec![path.to_path_buf()]
    };
    for path in paths {
        let file = std::fs::File::open(&path)?;
        file.sync_all()?;
        // SAFETY: a valid descriptor of an open file; the call only advises the kernel.
        unsafe { libc::posix_fadvise(file.as_raw_fd(), 0, 0, libc::POSIX_FADV_DONTNEED) };
    }
    Ok(())
}

type Opener<'a> = Box<dyn Fn() -> Result<Cube> + 'a>;

fn milliseconds(started: Instant) -> f64 {
    started.elapsed().as_secs_f64() * 1e3
}

/// The world coordinates a Slice reply carries: its corners and 17 points along two edges.
fn slice_world(cube: &Cube, plane: &Plane) -> Result<()> {
    let (w, h) = ((plane.width - 1) as f64, (plane.height - 1) as f64);
    let mut points = Vec::new();
    for k in 0..17 {
        let t = k as f64 / 16.0;
        points.push(plane.position((t * w) as usize, 0));
        points.push(plane.position(0, (t * h) as usize));
    }
    points.extend([plane.position(0, 0), plane.position(plane.width - 1, plane.height - 1)]);
    cube.voxels_to_world(&points)?;
    Ok(())
}

fn planes(shape: cube::Shape3, side: usize) -> Vec<(&'static str, Plane)> {
    let [nx, ny, nz] = shape.to_array().map(|n| n as f64);
    let step = |n: f64| (n - 1.0) / (side - 1) as f64;
    let (cx, cy, cz) = ((nx - 1.0) / 2.0, (ny - 1.0) / 2.0, (nz - 1.0) / 2.0);
    let (sin, cos) = 30f64.to_radians().sin_cos();
    vec![
        (
            "XY",
            Plane {
                origin: [0.0, 0.0, cz.round()],
                u: [step(nx), 0.0, 0.0],
                v: [0.0, step(ny), 0.0],
                width: side,
                height: side,
            },
        ),
        (
            "XZ",
            Plane {
                origin: [0.0, cy.round(), 0.0],
                u: [step(nx), 0.0, 0.0],
                v: [0.0, 0.0, step(nz)],
                width: side,
                height: side,
            },
        ),
        (
            "YZ",
            Plane {
                origin: [cx.round(), 0.0, 0.0],
                u: [0.0, step(ny), 0.0],
                v: [0.0, 0.0, step(nz)],
                width: side,
                height: side,
            },
        ),
        (
            "oblique PV (30°)",
            Plane {
                origin: [cx - cos * nx / 2.0, cy - sin * nx / 2.0, 0.0],
                u: [cos * step(nx), sin * step(nx), 0.0],
                v: [0.0, 0.0, step(nz)],
                width: side,
                height: side,
            },
        ),
    ]
}

/// `cvol-bench slices`.
pub(crate) fn run(
    shape: &str,
    big_shape: &str,
    repeat: usize,
    work_dir: Option<PathBuf>,
    out_dir: &Path,
) -> Result<()> {
    let shape = crate::parse_shape(shape)?;
    let big_shape = crate::parse_shape(big_shape)?;
    let scratch = tempfile::tempdir()?;
    let work = work_dir.unwrap_or_else(|| scratch.path().to_path_buf());
    std::fs::create_dir_all(&work)?;
    let mut rows = Vec::new();

    // Slices.
    let spec = cube::synthetic::CubeSpec::radio(shape, 21);
    let fits = work.join("slices.fits");
    let hdf5 = work.join("slices.hdf5");
    if !fits.exists() {
        spec.write_fits(&fits, cube::fits_writer::FitsSpec::float32(vec![]))?;
    }
    if !hdf5.exists() {
        cube::convert(&fits, &hdf5, &cube::ConvertOptions::default())?;
    }
    let image =
        Arc::new(cube::MemoryImage::new("in memory", spec.to_array(), &spec.header_cards()));
    let forms: Vec<(&'static str, Option<PathBuf>, Opener)> = vec![
        ("FITS", Some(fits.clone()), Box::new(|| Ok(Cube::open(&fits)?))),
        ("IDIA HDF5", Some(hdf5.clone()), Box::new(|| Ok(Cube::open(&hdf5)?))),
        ("host image", None, Box::new(|| Ok(Cube::from_host(image.clone())?.0))),
    ];
    println!("slices through {}×{}×{} float32, medians of {repeat}:", shape.x, shape.y, shape.z);
    // The planes the viewer's slice panel asks for: a pixel a voxel, through voxel centres (XZ
    // and YZ then come from an IDIA file's SwizzledData), then planes spanning the cube at 512²
    // and 1024².
    let dimensions = shape.to_array();
    let native = vec![
        ("XZ, a pixel a voxel", Plane::through_voxels(1, dimensions[1] / 2, dimensions)),
        ("YZ, a pixel a voxel", Plane::through_voxels(0, dimensions[0] / 2, dimensions)),
    ];
    let cases: Vec<(String, usize, Plane)> = native
        .into_iter()
        .map(|(case, plane)| (case.to_string(), plane.width * plane.height, plane))
        .chain([512, 1024].into_iter().flat_map(|side| {
            planes(shape, side)
                .into_iter()
                .map(move |(case, plane)| (format!("{case} {side}²"), side * side, plane))
        }))
        .collect();
    {
        for (case, pixels, plane) in cases {
            for (format, path, open) in &forms {
                let (mut cold, mut warm, mut plain) = (Vec::new(), Vec::new(), Vec::new());
                let mut bricks = 0;
                for _ in 0..repeat.max(1) {
                    if let Some(path) = path {
                        drop_from_page_cache(path)?;
                    }
                    let cube = open()?;
                    let cache = BrickCache::new(1 << 30);
                    let started = Instant::now();
                    let sampled = cube.sample_plane(&plane, &cache)?;
                    slice_world(&cube, &plane)?;
                    cold.push(milliseconds(started));
                    bricks = sampled.bricks;
                    let started = Instant::now();
                    cube.sample_plane(&plane, &cache)?;
                    slice_world(&cube, &plane)?;
                    warm.push(milliseconds(started));
                    // The floor: the same bricks read plainly, in parallel, from a fresh open.
                    if let Some(path) = path {
                        drop_from_page_cache(path)?;
                    }
                    let cube = open()?;
                    let ids = cube.plane_bricks(&plane);
                    let grid = cube.grid(Level::FULL)?;
                    let started = Instant::now();
                    use rayon::prelude::*;
                    ids.par_iter().try_for_each(|&id| {
                        let region = grid.region_of(id).context("an id of the grid")?;
                        cube.read_region(Level::FULL, &region)
                            .map(drop)
                            .map_err(anyhow::Error::from)
                    })?;
                    plain.push(milliseconds(started));
                }
                let row = Row {
                    request: "Slice",
                    case: case.clone(),
                    format,
                    pixels_or_channels: pixels,
                    bricks,
                    cold_ms: crate::median(&mut cold),
                    warm_ms: crate::median(&mut warm),
                    plain_read_ms: crate::median(&mut plain),
                };
                println!(
                    "  {:<24} {:<10} {:>4} bricks  cold {:>8.1} ms  warm {:>7.1} ms  plain read {:>8.1} ms",
                    row.case, row.format, row.bricks, row.cold_ms, row.warm_ms, row.plain_read_ms
                );
                rows.push(row);
            }
        }
    }

    // Spectra through the big cube.
    let big = cube::synthetic::CubeSpec::radio(big_shape, 22);
    let big_fits = work.join("spectra.fits");
    let big_hdf5 = work.join("spectra.hdf5");
    let unswizzled = work.join("spectra-unswizzled.hdf5");
    if !big_fits.exists() {
        big.write_fits(&big_fits, cube::fits_writer::FitsSpec::float32(vec![]))?;
    }
    if !big_hdf5.exists() {
        cube::convert(&big_fits, &big_hdf5, &cube::ConvertOptions::default())?;
    }
    if !unswizzled.exists() {
        std::fs::copy(&big_hdf5, &unswizzled)?;
        let file = hdf5::File::open_rw(&unswizzled)?;
        let root = file.group("0")?;
        root.unlink("SwizzledData")?;
        root.unlink("PermutedData")?;
    }
    let bytes = big_shape.x * big_shape.y * big_shape.z * 4;
    println!(
        "spectra through {}×{}×{} float32 ({:.1} GiB), medians of {repeat}:",
        big_shape.x,
        big_shape.y,
        big_shape.z,
        bytes as f64 / (1u64 << 30) as f64
    );
    let (cx, cy) = (big_shape.x / 2, big_shape.y / 2);
    let regions = [
        ("column", SkyRegion::Column { x: cx, y: cy }),
        ("50×50 box mean", SkyRegion::Box { bounds: [cx - 25, cx + 25, cy - 25, cy + 25] }),
    ];
    for (case, region) in &regions {
        for (format, path) in [
            ("FITS", &big_fits),
            ("IDIA HDF5", &big_hdf5),
            ("IDIA HDF5 without SwizzledData", &unswizzled),
        ] {
            let (mut cold, mut warm) = (Vec::new(), Vec::new());
            for _ in 0..repeat.max(1) {
                drop_from_page_cache(path)?;
                let cube = Cube::open(path)?;
                let cache = BrickCache::new(1 << 30);
                let started = Instant::now();
                let spectrum = cube.spectrum(region, Statistic::Mean, 0..big_shape.z, &cache)?;
                let points: Vec<[f64; 3]> =
                    (0..big_shape.z).map(|z| [cx as f64, cy as f64, z as f64]).collect();
                cube.voxels_to_world(&points)?;
                cold.push(milliseconds(started));
                let started = Instant::now();
                cube.spectrum(region, Statistic::Mean, 0..big_shape.z, &cache)?;
                cube.voxels_to_world(&points)?;
                warm.push(milliseconds(started));
                anyhow::ensure!(spectrum.values.len() == big_shape.z, "a channel short");
            }
            let row = Row {
                request: "Spectrum",
                case: case.to_string(),
                format: if format.ends_with("SwizzledData") {
                    "IDIA HDF5, no SwizzledData"
                } else {
                    format
                },
                pixels_or_channels: big_shape.z,
                bricks: 0,
                cold_ms: crate::median(&mut cold),
                warm_ms: crate::median(&mut warm),
                plain_read_ms: f64::NAN,
            };
            println!(
                "  {:<22} {:<28} cold {:>8.1} ms  warm {:>7.1} ms",
                row.case, row.format, row.cold_ms, row.warm_ms
            );
            rows.push(row);
        }
    }
    let csv = out_dir.join("slices.csv");
    crate::table::write(&csv, rows)?;
    println!("wrote {}", csv.display());
    Ok(())
}
