//! `cvol-bench fits-lock`: what the process-wide cfitsio lock costs. Two sessions read two
//! different FITS files at once, every 64³ brick of each from the full resolution (as two
//! users streaming two cubes do), once with every cfitsio call under one lock (what a
//! non-reentrant cfitsio needs, and what every build did before) and once with each file's own
//! lock only (a reentrant cfitsio, Debian's); one file read alone is the floor. Medians of
//! `--repeat` rounds in one run, the modes interleaved; CSV in `docs/bench/`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;
use serde::Serialize;

/// One mode's figures.
#[derive(Serialize)]
struct Row {
    mode: &'static str,
    files: usize,
    #[serde(serialize_with = "crate::table::fixed::<1, _>")]
    median_ms: f64,
    #[serde(serialize_with = "crate::table::fixed::<2, _>")]
    ratio_to_one_file: f64,
}

/// Reads every full-resolution brick of the cube at `path` through a fresh open.
fn read_every_brick(path: &Path) -> Result<usize> {
    let cube = cube::Cube::open(path)?;
    let level = cube::Level::FULL;
    let grid = cube.grid(level)?;
    let mut voxels = 0;
    for index in 0..grid.brick_count() {
        let region = grid.region_of(cube::BrickId(index as u32)).expect("an id of the grid");
        voxels += cube.read_region(level, &region)?.len();
    }
    Ok(voxels)
}

fn read_at_once(paths: &[PathBuf]) -> Result<f64> {
    let started = Instant::now();
    std::thread::scope(|scope| {
        let readers: Vec<_> =
            paths.iter().map(|path| scope.spawn(move || read_every_brick(path))).collect();
        readers.into_iter().try_for_each(|reader| reader.join().expect("a reader").map(drop))
    })?;
    Ok(started.elapsed().as_secs_f64() * 1e3)
}

/// `cvol-bench fits-lock`.
pub(crate) fn run(shape: &str, repeat: usize, out_dir: &Path) -> Result<()> {
    let shape = crate::parse_shape(shape)?;
    let work = tempfile::tempdir()?;
    let paths: Vec<PathBuf> = (0..2)
        .map(|seed| {
            let path = work.path().join(format!("cube-{seed}.fits"));
            cube::synthetic::CubeSpec::radio(shape, seed as u64 + 1)
                .write_fits(&path, cube::fits_writer::FitsSpec::float32(vec![]))
                .map(|()| path)
        })
        .collect::<std::io::Result<_>>()?;
    // The files' pages are in the page cache after a first read: the lock, not the disk, is
    // what is measured.
    read_at_once(&paths)?;
    let modes: [(&str, bool, usize); 3] = [
        ("one file", false, 1),
        ("two files, one lock", true, 2),
        ("two files, a lock each", false, 2),
    ];
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); modes.len()];
    for _ in 0..repeat.max(1) {
        for (times, (_, serialised, files)) in times.iter_mut().zip(modes) {
            cube::serialise_all_fits_calls(serialised);
            times.push(read_at_once(&paths[..files])?);
        }
    }
    cube::serialise_all_fits_calls(false);
    let floor = crate::median(&mut times[0].clone());
    let rows: Vec<Row> = modes
        .iter()
        .zip(times.iter_mut())
        .map(|((mode, _, files), times)| {
            let median_ms = crate::median(times);
            Row { mode, files: *files, median_ms, ratio_to_one_file: median_ms / floor }
        })
        .collect();
    println!(
        "{}³-brick reads of {} cubes ({}×{}×{} float32 each), medians of {} rounds:",
        cube::BRICK_SIZE,
        paths.len(),
        shape.x,
        shape.y,
        shape.z,
        repeat.max(1)
    );
    for row in &rows {
        println!(
            "  {:<24} {:>8.1} ms  ({:.2}× one file)",
            row.mode, row.median_ms, row.ratio_to_one_file
        );
    }
    let csv = out_dir.join("fits-lock.csv");
    crate::table::write(&csv, rows)?;
    println!("wrote {}", csv.display());
    Ok(())
}
