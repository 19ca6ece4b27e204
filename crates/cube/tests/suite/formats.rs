//! Reading FITS in every supported flavour and IDIA HDF5, and refusing damaged files.

use crate::common;

use std::io::Write;

use common::{assert_same, awkward_cube, write_fits};
use cube::fits_writer::FitsSpec;
use cube::synthetic::CubeSpec;
use cube::{Cube, CubeError, HeaderValue, Level, Shape3};
use ndarray::Array3;

fn read_all(cube: &Cube) -> Array3<f32> {
    cube.read_region(Level::FULL, &cube.shape().full_region()).expect("read the full cube")
}

#[test]
fn float32_fits_reads_back_bit_exact_with_blanks_and_infinities() {
    let dir = tempfile::tempdir().unwrap();
    let spec = awkward_cube();
    let path = write_fits(dir.path(), "awkward.fits", &spec);
    let cube = Cube::open(&path).unwrap();
    assert_eq!(cube.shape(), Shape3::new(67, 45, 11));
    let values = read_all(&cube);
    assert_same("float32 FITS", &values, &spec.to_array(), 0.0);
    assert!(
        values.iter().any(|v| *v == f32::INFINITY)
            && values.iter().any(|v| *v == f32::NEG_INFINITY)
    );
    assert!(values.slice(ndarray::s![4, .., ..]).iter().all(|v| v.is_nan()), "all-NaN channel");
}

#[test]
fn float64_fits_is_narrowed_to_float32() {
    let dir = tempfile::tempdir().unwrap();
    let spec = awkward_cube();
    let path = dir.path().join("double.fits");
    spec.write_fits(&path, FitsSpec { bitpix: -64, ..FitsSpec::float32(vec![]) }).unwrap();
    assert_same("float64 FITS", &read_all(&Cube::open(&path).unwrap()), &spec.to_array(), 0.0);
}

/// Integer data: BSCALE and BZERO applied, BLANK read as NaN.
#[test]
fn scaled_integer_fits_applies_bscale_bzero_and_blank() {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = awkward_cube();
    spec.infinite_voxels.clear(); // integers cannot hold infinities
    for (bitpix, bscale, bzero, blank) in [(16, 1e-3, 3.0, -32768), (32, 1e-5, -1.0, -2147483648)] {
        let path = dir.path().join(format!("int{bitpix}.fits"));
        spec.write_fits(
            &path,
            FitsSpec { bitpix, bscale, bzero, blank: Some(blank), ..FitsSpec::float32(vec![]) },
        )
        .unwrap();
        let cube = Cube::open(&path).unwrap();
        assert_eq!(cube.fits().unwrap().bitpix, bitpix);
        let got = read_all(&cube);
        let expected = spec.to_array().mapv(|v| {
            if v.is_nan() {
                f32::NAN
            } else {
                (((v as f64 - bzero) / bscale).round() * bscale + bzero) as f32
            }
        });
        assert_same(&format!("BITPIX {bitpix}"), &got, &expected, 1e-6);
        let blanks = got.iter().filter(|v| v.is_nan()).count();
        assert_eq!(
            blanks,
            spec.to_array().iter().filter(|v| v.is_nan()).count(),
            "BITPIX {bitpix}: NaN from BLANK"
        );
    }
}

/// A BLANK card on float data is a common quirk (NGC 4047 has BLANK = -1): it must be ignored.
#[test]
fn blank_on_float_data_is_ignored() {
    let dir = tempfile::tempdir().unwrap();
    let mut spec = CubeSpec::radio(Shape3::new(9, 8, 5), 3);
    spec.noise_sigma = 0.0;
    spec.sources.clear();
    spec.blank_outside_ellipse = None;
    spec.offset = -1.0; // every voxel equals the BLANK value
    let path = dir.path().join("quirk.fits");
    spec.write_fits(&path, FitsSpec { blank: Some(-1), ..FitsSpec::float32(vec![]) }).unwrap();
    let values = read_all(&Cube::open(&path).unwrap());
    assert!(values.iter().all(|&v| v == -1.0));
}

#[test]
fn image_extension_gzip_and_size_one_stokes_axis_are_read() {
    let dir = tempfile::tempdir().unwrap();
    let spec = awkward_cube();
    let expected = spec.to_array();
    let variants = [
        ("extension.fits", FitsSpec { in_extension: true, ..FitsSpec::float32(vec![]) }),
        ("compressed.fits.gz", FitsSpec { gzip: true, ..FitsSpec::float32(vec![]) }),
        ("stokes.fits", FitsSpec::float32(vec![0, 0, 0, 1])),
        (
            "all.fits.gz",
            FitsSpec { in_extension: true, gzip: true, ..FitsSpec::float32(vec![0, 0, 0, 1]) },
        ),
    ];
    for (name, fits) in variants {
        let path = dir.path().join(name);
        spec.write_fits(&path, fits).unwrap();
        let cube = Cube::open(&path).unwrap();
        assert_eq!(cube.shape(), spec.shape, "{name}");
        assert!(cube.notes().is_empty(), "{name}: {:?}", cube.notes());
        assert_same(name, &read_all(&cube), &expected, 0.0);
        assert_eq!(cube.axes().axes[2].ctype, "FREQ", "{name}");
        assert_eq!(cube.axes().bunit, "Jy/beam", "{name}");
        assert!(cube.axes().beam.is_some(), "{name}");
    }
}

#[test]
fn several_stokes_planes_serve_the_first_and_say_so() {
    let dir = tempfile::tempdir().unwrap();
    let spec = awkward_cube();
    let Shape3 { x, y, z } = spec.shape;
    let path = dir.path().join("iquv.fits");
    let mut writer = cube::fits_writer::FitsWriter::create(
        &path,
        FitsSpec { cards: spec.header_cards(), ..FitsSpec::float32(vec![x, y, z, 2]) },
    )
    .unwrap();
    for channel in 0..z {
        writer.write_values(&spec.channel(channel)).unwrap();
    }
    for _ in 0..z {
        writer.write_values(&vec![99.0; x * y]).unwrap();
    }
    writer.finish().unwrap();
    let cube = Cube::open(&path).unwrap();
    assert_eq!(cube.shape(), spec.shape);
    assert!(cube.notes().iter().any(|note| note.contains("only the first")), "{:?}", cube.notes());
    assert_same("first Stokes", &read_all(&cube), &spec.to_array(), 0.0);
}

#[test]
fn header_cards_keep_their_types() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_fits(dir.path(), "h.fits", &awkward_cube());
    let cube = Cube::open(&path).unwrap();
    let header = cube.header();
    assert_eq!(header.get("NAXIS"), Some(&HeaderValue::Integer(3)));
    assert_eq!(header.get("SIMPLE"), Some(&HeaderValue::Logical(true)));
    assert_eq!(header.get("CTYPE1"), Some(&HeaderValue::String("RA---SIN".into())));
    assert_eq!(header.get("CDELT3"), Some(&HeaderValue::Float(-2.0e4)));
    let axes = cube.axes();
    assert_eq!(axes.axes.len(), 3);
    assert_eq!(axes.axes[0].crpix, 67.0 / 2.0 + 1.0);
}

fn assert_refused(path: &std::path::Path, expected_reason: &str) {
    let error = Cube::open(path).expect_err("a damaged file must be refused");
    let message = error.to_string();
    let name = path.file_name().unwrap().to_string_lossy();
    assert!(message.contains(name.as_ref()), "the error names the file: {message}");
    assert!(
        message.to_lowercase().contains(&expected_reason.to_lowercase()),
        "the error says why ({expected_reason}): {message}"
    );
}

#[test]
fn damaged_files_are_refused_with_their_name_and_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let good = write_fits(dir.path(), "good.fits", &awkward_cube());
    let bytes = std::fs::read(&good).unwrap();

    let truncated = dir.path().join("truncated.fits");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    assert_refused(&truncated, "truncated");

    let header_only = dir.path().join("header-only.fits");
    std::fs::write(&header_only, &bytes[..2880]).unwrap();
    assert_refused(&header_only, "truncated");

    let wrong_bitpix = dir.path().join("bitpix.fits");
    let mut patched = bytes.clone();
    let card = patched.chunks(80).position(|c| c.starts_with(b"BITPIX")).unwrap() * 80;
    patched[card..card + 80]
        .copy_from_slice(format!("{:<80}", "BITPIX  =                   12").as_bytes());
    std::fs::write(&wrong_bitpix, &patched).unwrap();
    assert_refused(&wrong_bitpix, "BITPIX");

    let text = dir.path().join("notes.hdf5");
    std::fs::File::create(&text).unwrap().write_all(b"this is not a cube\n").unwrap();
    assert_refused(&text, "not a FITS or HDF5 file");

    let empty = dir.path().join("empty.fits");
    std::fs::write(&empty, b"").unwrap();
    assert_refused(&empty, "empty");

    let missing = dir.path().join("missing.fits");
    assert!(matches!(Cube::open(&missing), Err(CubeError::Io { .. })));

    let no_data = dir.path().join("no-data.hdf5");
    hdf5::File::create(&no_data).unwrap().create_group("0").unwrap();
    assert_refused(&no_data, "/0/DATA");

    let primary_only = dir.path().join("primary-only.fits");
    let mut card_block = String::new();
    for card in [
        "SIMPLE  =                    T",
        "BITPIX  =                    8",
        "NAXIS   =                    0",
        "END",
    ] {
        card_block.push_str(&format!("{card:<80}"));
    }
    std::fs::write(&primary_only, format!("{card_block:<2880}")).unwrap();
    assert_refused(&primary_only, "no HDU holds an image");
}

#[test]
fn reads_outside_the_cube_and_unknown_levels_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let cube = Cube::open(write_fits(dir.path(), "c.fits", &awkward_cube())).unwrap();
    let outside = cube::Region { start: [0, 0, 0], end: [68, 45, 11] };
    assert!(matches!(
        cube.read_region(Level::FULL, &outside),
        Err(CubeError::RegionOutside { .. })
    ));
    assert!(matches!(
        cube.read_region(Level { xy: 8, z: 1 }, &cube::Region { start: [0; 3], end: [1; 3] }),
        Err(CubeError::UnknownLevel { .. })
    ));
    assert!(matches!(
        cube.read_brick(Level::FULL, cube::BrickId(2)),
        Err(CubeError::UnknownBrick { .. })
    ));
}

/// A FITS header (and one block of data) with the given cards after SIMPLE.
fn header_only_fits(path: &std::path::Path, cards: &[&str]) {
    let mut block = format!("{:<80}", "SIMPLE  =                    T");
    for card in cards.iter().chain(&["END"]) {
        block.push_str(&format!("{card:<80}"));
    }
    let mut bytes = format!("{block:<2880}").into_bytes();
    bytes.resize(5760, 0);
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn headers_claiming_impossible_sizes_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let cases: &[(&str, &[&str], &str)] = &[
        // The file of the issue: 2^120 voxels of 8 bytes, whose size product used to wrap.
        (
            "huge.fits",
            &[
                "BITPIX  =                  -64",
                "NAXIS   =                    3",
                "NAXIS1  =        1099511627776",
                "NAXIS2  =        1099511627776",
                "NAXIS3  =        1099511627776",
            ],
            "2^64",
        ),
        // Fits in 64 bits of bytes but not in an axis the pyramid can plan.
        (
            "long-axis.fits",
            &[
                "BITPIX  =                    8",
                "NAXIS   =                    3",
                "NAXIS1  =          68719476736",
                "NAXIS2  =                    1",
                "NAXIS3  =                    1",
            ],
            "truncated",
        ),
        // A Stokes axis that is never served still counts towards the bytes.
        (
            "stokes.fits",
            &[
                "BITPIX  =                  -32",
                "NAXIS   =                    4",
                "NAXIS1  =                    8",
                "NAXIS2  =                    8",
                "NAXIS3  =                    8",
                "NAXIS4  =  9223372036854775807",
            ],
            "2^64",
        ),
    ];
    for (name, cards, reason) in cases {
        let path = dir.path().join(name);
        header_only_fits(&path, cards);
        assert_refused(&path, reason);
    }
}

#[test]
fn shapes_past_the_limits_are_refused_before_any_plan_is_made() {
    use cube::{Shape3, MAX_AXIS_LENGTH, MAX_VOXELS};
    assert!(Shape3::checked(MAX_AXIS_LENGTH + 1, 1, 1).unwrap_err().contains("longer"));
    assert!(Shape3::checked(1 << 20, 1 << 20, 1 << 20).unwrap_err().contains("more than"));
    assert!(Shape3::checked(usize::MAX, usize::MAX, 2).is_err());
    assert!(Shape3::checked(0, 5, 5).unwrap_err().contains("empty"));
    assert!(Shape3::checked(MAX_AXIS_LENGTH, 1 << 15, 1).unwrap_err().contains("bricks"));
    let largest = Shape3::checked(MAX_AXIS_LENGTH, 1 << 12, 1).unwrap();
    assert!(largest.voxel_count() <= MAX_VOXELS);
    // The largest shape still gets a ladder, levels and brick counts without overflow.
    let ladder = cube::LevelLadder::for_shape(largest);
    for level in ladder.levels() {
        let grid = cube::BrickGrid::new(level.shape(largest));
        assert!(grid.brick_count() <= u32::MAX as usize);
    }
    assert!(cube::BrickGrid::new(ladder.coarsest().shape(largest)).brick_count() == 1);
}

#[test]
fn hdf5_datasets_declaring_impossible_sizes_are_refused_or_ignored() {
    let dir = tempfile::tempdir().unwrap();
    // Chunked and never written: a few kilobytes on disk that declare many voxels.
    let unwritten_cube = |name: &str, shape: [usize; 3]| {
        let path = dir.path().join(name);
        let file = hdf5::File::create(&path).unwrap();
        let root = file.create_group("0").unwrap();
        root.new_dataset::<f32>().chunk([1, 64, 64]).shape(shape).create("DATA").unwrap();
        path
    };
    assert_refused(&unwritten_cube("huge.hdf5", [1 << 20, 1 << 20, 1 << 20]), "more than");
    assert_refused(&unwritten_cube("unwritten.hdf5", [1 << 12, 1 << 12, 1 << 12]), "stores none");

    // Statistics datasets that declare more elements than any real one are not read.
    let lying = dir.path().join("lying-statistics.hdf5");
    let file = hdf5::File::create(&lying).unwrap();
    let root = file.create_group("0").unwrap();
    let values = ndarray::Array3::<f32>::from_shape_fn((4, 5, 6), |(z, y, x)| (x + y + z) as f32);
    root.new_dataset_builder().with_data(&values).create("DATA").unwrap();
    let statistics = root.create_group("Statistics").unwrap().create_group("XYZ").unwrap();
    for name in ["MIN", "MAX", "SUM", "SUM_SQ"] {
        statistics.new_dataset::<f64>().chunk([1024]).shape([1usize << 40]).create(name).unwrap();
    }
    statistics
        .new_dataset::<i64>()
        .chunk([1024])
        .shape([1usize << 40])
        .create("NAN_COUNT")
        .unwrap();
    drop(file);
    let cube = Cube::open(&lying).expect("the cube itself is fine");
    let stats = cube.statistics().expect("computed from the data instead");
    assert_eq!(stats.finite_count + stats.nan_count + stats.infinite_count, 120);
}

#[test]
fn an_hdf5_file_the_library_loops_on_is_refused_in_bounded_time() {
    // Found by the idia fuzz harness: a damaged local heap keeps libhdf5's H5Gopen2 busy for
    // good. The probe child is killed after its wait and the file refused with its name.
    let damaged = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fuzz/regressions/idia/local-heap-loop.hdf5");
    cube::set_probe_wait(std::time::Duration::from_secs(2));
    assert_refused(&damaged, "did not finish reading its structure within 2 s");
}

#[test]
fn statistics_of_a_plane_larger_than_the_slab_budget_count_every_voxel() {
    // 4100 × 4100 float32 = 67 MB, more than STREAMING_SLAB_BYTES: read in rows, not whole.
    let dir = tempfile::tempdir().unwrap();
    let shape = cube::Shape3::new(4100, 4100, 1);
    assert!(shape.voxel_count() * 4 > cube::STREAMING_SLAB_BYTES);
    let mut spec = cube::synthetic::CubeSpec::radio(shape, 3);
    spec.blank_outside_ellipse = None;
    let path = dir.path().join("wide.fits");
    spec.write_fits(&path, cube::fits_writer::FitsSpec::float32(vec![])).unwrap();
    let cube = Cube::open(&path).unwrap();
    let stats = cube.statistics().unwrap();
    assert_eq!(
        stats.finite_count + stats.nan_count + stats.infinite_count,
        shape.voxel_count() as u64
    );
    let whole = cube.read_region(cube::Level::FULL, &shape.full_region()).unwrap();
    let sum: f64 = whole.iter().filter(|v| v.is_finite()).map(|&v| v as f64).sum();
    assert!((stats.sum - sum).abs() <= 1e-9 * sum.abs().max(1.0), "{} vs {sum}", stats.sum);
    let histogram = stats.histogram.as_ref().unwrap();
    assert_eq!(histogram.counts.iter().sum::<u64>(), stats.finite_count);
}

/// Every brick of every level: how many read, and the first error's message.
fn read_every_brick(cube: &Cube) -> (usize, Option<String>) {
    let (mut read, mut first_error) = (0, None);
    for info in cube.levels() {
        for id in 0..cube.grid(info.level).unwrap().brick_count() {
            match cube.read_brick(info.level, cube::BrickId(id as u32)) {
                Ok(_) => read += 1,
                Err(error) => first_error = first_error.or(Some(error.to_string())),
            }
        }
    }
    (read, first_error)
}

#[test]
fn an_hdf5_file_changed_in_place_under_an_open_cube_gives_errors_naming_it() {
    // The service reopens a file whose identity changed, but a stream already under way keeps
    // its open handle: libhdf5 then reads new bytes through metadata it cached from the old
    // ones. Truncated, rewritten with another cube, or overwritten with noise, each read is
    // answered (its data or an error naming the file), never a crash.
    let dir = tempfile::tempdir().unwrap();
    let idia = |name: &str, shape: Shape3, seed: u64| {
        let fits = write_fits(dir.path(), &format!("{name}.fits"), &CubeSpec::radio(shape, seed));
        let path = dir.path().join(format!("{name}.hdf5"));
        cube::convert(&fits, &path, &cube::ConvertOptions::default()).unwrap();
        path
    };
    let other = std::fs::read(idia("other", Shape3::new(170, 133, 70), 2)).unwrap();
    type Change<'a> = (&'static str, Box<dyn Fn(&std::path::Path) + 'a>);
    let changes: [Change; 3] = [
        (
            "truncated",
            Box::new(|path| {
                let length = std::fs::metadata(path).unwrap().len();
                std::fs::OpenOptions::new()
                    .write(true)
                    .open(path)
                    .unwrap()
                    .set_len(length / 3)
                    .unwrap();
            }),
        ),
        ("rewritten", Box::new(|path| std::fs::write(path, &other).unwrap())),
        (
            "overwritten with noise",
            Box::new(|path| {
                let mut bytes = std::fs::read(path).unwrap();
                let mut state = 0x2545_f491_4f6c_dd1d_u64;
                for byte in bytes.iter_mut().skip(2048) {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    *byte = state as u8;
                }
                std::fs::write(path, bytes).unwrap();
            }),
        ),
    ];
    for (index, (change, apply)) in changes.iter().enumerate() {
        let path = idia(&format!("changing-{index}"), Shape3::new(200, 150, 70), 1);
        let cube = Cube::open(&path).unwrap();
        // One brick before (the rest would come from the cube's cache after the change).
        cube.read_brick(cube.ladder().coarsest(), cube::BrickId(0)).unwrap();
        apply(&path);
        let (bricks, first_error) = read_every_brick(&cube);
        assert!(bricks > 0, "{change}: the cached brick and those still readable are served");
        let error = first_error.unwrap_or_else(|| panic!("{change}: no read failed"));
        assert!(error.contains(&format!("changing-{index}.hdf5")), "{change}: {error}");
        let _ = cube.statistics();
    }
}

#[test]
fn an_hdf5_file_written_beside_concurrent_opens_can_be_reopened_at_once() {
    // The probe child inherits the process's descriptors: before it closed them, a file just
    // written (HDF5 holds an exclusive flock while writing) stayed locked for the child's life,
    // and reopening it failed with "unable to lock file" about one time in four.
    let dir = tempfile::tempdir().unwrap();
    let served = dir.path().join("served.hdf5");
    let source = common::write_fits(dir.path(), "served.fits", &common::awkward_cube());
    cube::convert(&source, &served, &cube::ConvertOptions::default()).unwrap();
    let stop = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|scope| {
        scope.spawn(|| {
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                Cube::open(&served).unwrap();
            }
        });
        for round in 0..200 {
            let written = dir.path().join(format!("written-{round}.hdf5"));
            let file = hdf5::File::create(&written).unwrap();
            file.new_dataset::<f32>().shape([64]).create("values").unwrap();
            drop(file);
            let reopened = hdf5::File::open(&written);
            if reopened.is_err() {
                stop.store(true, std::sync::atomic::Ordering::Relaxed);
            }
            reopened.unwrap_or_else(|error| panic!("round {round}: {error}"));
        }
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
    });
}
