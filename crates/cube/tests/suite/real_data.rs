//! The real cubes in `../shared/data`, when this checkout has that folder beside it. Without
//! it each test says so and checks nothing else: the synthetic tests carry the suite.

use crate::common;

use common::{assert_same, shared_data};
use cube::{ConvertOptions, Cube, Level};

#[test]
fn every_real_fits_cube_converts_to_what_a_direct_read_gives() {
    let Some(dir) = shared_data() else {
        eprintln!("no shared/data beside this checkout; real-data conversion not checked");
        return;
    };
    let out = tempfile::tempdir().unwrap();
    let mut converted = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("fits") {
            continue;
        }
        let output = out.path().join(path.file_name().unwrap()).with_extension("hdf5");
        cube::convert(&path, &output, &ConvertOptions::default()).unwrap();
        let fits = Cube::open(&path).unwrap();
        let hdf5 = Cube::open(&output).unwrap();
        assert_eq!(fits.shape(), hdf5.shape(), "{}", path.display());
        let full = fits.shape().full_region();
        let direct = fits.read_region(Level::FULL, &full).unwrap();
        assert_same(
            &path.display().to_string(),
            &hdf5.read_region(Level::FULL, &full).unwrap(),
            &direct,
            0.0,
        );
        for level in fits.ladder().levels() {
            let whole = level.shape(fits.shape()).full_region();
            let computed = fits.read_region(level, &whole).unwrap();
            assert_same(
                &format!("{} level {level}", path.display()),
                &hdf5.read_region(level, &whole).unwrap(),
                &computed,
                2e-7,
            );
        }
        assert_eq!(fits.axes(), hdf5.axes(), "{}", path.display());
        let (a, b) = (fits.statistics().unwrap(), hdf5.statistics().unwrap());
        assert_eq!(
            (a.min, a.max, a.finite_count),
            (b.min, b.max, b.finite_count),
            "{}",
            path.display()
        );
        assert_eq!(a.histogram, b.histogram, "{}", path.display());
        converted += 1;
    }
    assert!(converted >= 6, "expected the six real FITS cubes, converted {converted}");
}

/// fits2idia's own output for the same cube is the layout reference: every dataset it has, our
/// converter writes with the same type, shape and values.
#[test]
fn conversion_matches_fits2idia_output_for_the_reference_cube() {
    let Some(dir) = shared_data() else {
        eprintln!("no shared/data beside this checkout; fits2idia comparison not checked");
        return;
    };
    let out = tempfile::tempdir().unwrap();
    let ours = out.path().join("M17_SWex_unit.hdf5");
    cube::convert(&dir.join("M17_SWex_unit.fits"), &ours, &ConvertOptions::default()).unwrap();
    let reference = hdf5::File::open(dir.join("M17_SWex_unit.hdf5")).unwrap();
    let ours = hdf5::File::open(&ours).unwrap();
    let names = [
        "0/DATA",
        "0/SwizzledData/ZYXW",
        "0/PermutedData/ZYXW",
        "0/Statistics/XY/MIN",
        "0/Statistics/XY/MAX",
        "0/Statistics/XY/SUM",
        "0/Statistics/XY/SUM_SQ",
        "0/Statistics/XY/NAN_COUNT",
        "0/Statistics/XY/HISTOGRAM",
        "0/Statistics/XYZ/MIN",
        "0/Statistics/XYZ/MAX",
        "0/Statistics/XYZ/SUM",
        "0/Statistics/XYZ/SUM_SQ",
        "0/Statistics/XYZ/NAN_COUNT",
        "0/Statistics/XYZ/HISTOGRAM",
        "0/Statistics/Z/MIN",
        "0/Statistics/Z/MAX",
        "0/Statistics/Z/SUM",
        "0/Statistics/Z/SUM_SQ",
        "0/Statistics/Z/NAN_COUNT",
    ];
    for name in names {
        let expected = reference.dataset(name).unwrap();
        let got = ours.dataset(name).unwrap_or_else(|_| panic!("{name} missing"));
        assert_eq!(got.shape(), expected.shape(), "{name}");
        assert_eq!(
            got.dtype().unwrap().to_descriptor().unwrap(),
            expected.dtype().unwrap().to_descriptor().unwrap(),
            "{name}"
        );
        let (g, e) = (got.read_raw::<f64>().unwrap(), expected.read_raw::<f64>().unwrap());
        for (index, (g, e)) in g.iter().zip(&e).enumerate() {
            let same = (g.is_nan() && e.is_nan()) || (g - e).abs() <= 1e-6 * e.abs().max(1e-30);
            assert!(same, "{name}[{index}]: fits2idia {e}, ours {g}");
        }
    }
    // Attributes: the same names with the same stored types, except the three the reference
    // header has and this FITS file lacks.
    let reference_root = reference.group("0").unwrap();
    let our_root = ours.group("0").unwrap();
    for name in reference_root.attr_names().unwrap() {
        if ["BSCALE", "BZERO", "EXTEND", "HDF5_CONVERTER", "HDF5_CONVERTER_VERSION"]
            .contains(&name.as_str())
        {
            continue;
        }
        let expected =
            reference_root.attr(&name).unwrap().dtype().unwrap().to_descriptor().unwrap();
        let got = our_root.attr(&name).unwrap_or_else(|_| panic!("attribute {name} missing"));
        assert_eq!(got.dtype().unwrap().to_descriptor().unwrap(), expected, "attribute {name}");
    }
}

#[test]
fn the_four_d_cube_with_nans_and_the_fits2idia_file_open() {
    let Some(dir) = shared_data() else {
        eprintln!("no shared/data beside this checkout; real-data opening not checked");
        return;
    };
    let ngc = Cube::open(dir.join("NGC4047.co.smo7msk.fits")).unwrap();
    assert_eq!(ngc.shape().to_array(), [128, 128, 44]);
    let stats = ngc.statistics().unwrap();
    let nan_fraction = stats.nan_count as f64 / ngc.shape().voxel_count() as f64;
    assert!((nan_fraction - 0.371).abs() < 0.001, "{nan_fraction}");
    let idia = Cube::open(dir.join("M17_SWex_unit.hdf5")).unwrap();
    let fits = Cube::open(dir.join("M17_SWex_unit.fits")).unwrap();
    let full = fits.shape().full_region();
    assert_same(
        "fits2idia DATA",
        &idia.read_region(Level::FULL, &full).unwrap(),
        &fits.read_region(Level::FULL, &full).unwrap(),
        0.0,
    );
    assert_eq!(idia.axes(), fits.axes());
    assert_eq!(idia.statistics().unwrap().histogram, fits.statistics().unwrap().histogram);
}
