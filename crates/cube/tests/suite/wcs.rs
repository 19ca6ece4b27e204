//! The axes a cube reports, against astropy's reading of the same file (astropy is what
//! astronomers check against; `scripts/install-deps` installs it): for synthetic headers of
//! every form the FITS standard allows — a rotated CD matrix (as MUSE writes it), PC with
//! CDELT (rotated and skewed, an alternate WCS beside it), legacy CROTA2, none — and for every
//! real cube in `../shared/data`, `cdelt · pc` equals astropy's `pixel_scale_matrix` to 1e-12
//! relative; the celestial pixel scales, rotation, spectral kind and rest frequency match, and
//! per-channel beams match astropy's reading of the BEAMS table.

use crate::common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use cube::fits_writer::FitsSpec;
use cube::synthetic::CubeSpec;
use cube::{Cube, HeaderValue, Shape3};
use serde_json::Value;

const ASTROPY: &str = r#"
import json, math, sys, warnings
import numpy as np
from astropy.io import fits
from astropy.wcs import WCS, FITSFixedWarning
from astropy.wcs.utils import proj_plane_pixel_scales
import astropy.units as u
warnings.simplefilter("ignore", FITSFixedWarning)
out = {}
for path in sys.argv[1:]:
    with fits.open(path) as hdul:
        image = next(h for h in hdul if h.is_image and h.header.get("NAXIS", 0) >= 2)
        w = WCS(image.header)  # the primary WCS: key " "
        m = w.pixel_scale_matrix
        r = {"psm": m.tolist()}
        if w.has_celestial:
            lng, lat = w.wcs.lng, w.wcs.lat
            r["celestial"] = {"axes": [lng, lat], "scales": proj_plane_pixel_scales(w.celestial).tolist(),
                              "rotation": math.degrees(math.atan2(-m[lng][lat], m[lat][lat]))}
        if w.wcs.spec >= 0:
            r["spectral"] = {"axis": w.wcs.spec, "kind": w.wcs.ctype[w.wcs.spec][:4].rstrip("-"),
                             "restfrq": w.wcs.restfrq}
        if "BEAMS" in hdul:
            table = hdul["BEAMS"]
            d = table.data
            deg = lambda c: (d[c].astype(np.float64) * u.Unit(table.columns[c].unit or "deg")).to_value(u.deg)
            pol = d["POL"] if "POL" in table.columns.names else np.zeros(len(d))
            keep = pol == pol.min()
            order = np.argsort(d["CHAN"][keep], kind="stable")
            r["beams"] = np.stack([deg(c)[keep][order] for c in ("BMAJ", "BMIN", "BPA")], 1).tolist()
    out[path] = r
print(json.dumps(out))
"#;

/// Held while a test writes an HDF5 file and while one starts Python: libhdf5 opens files
/// without `O_CLOEXEC`, so a child spawned while another test's converter holds its output
/// open keeps that descriptor — and its exclusive `flock` — for as long as Python runs, and
/// reopening the converted file fails with "unable to lock file, errno = 11" (seen once in a
/// full suite run, 2026-12-21).
static SPAWNING_OR_WRITING: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn spawning_or_writing() -> std::sync::MutexGuard<'static, ()> {
    SPAWNING_OR_WRITING.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn astropy(paths: &[PathBuf]) -> BTreeMap<String, Value> {
    let spawning = spawning_or_writing();
    let output =
        Command::new("python3").arg("-c").arg(ASTROPY).args(paths).output().expect("python3");
    drop(spawning);
    assert!(
        output.status.success(),
        "astropy (scripts/install-deps installs it): {}",
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout).unwrap()
}

fn close(a: f64, b: f64, relative: f64) -> bool {
    (a - b).abs() <= relative * a.abs().max(b.abs()) || (a == 0.0 && b == 0.0)
}

fn float(v: f64) -> HeaderValue {
    HeaderValue::Float(v)
}

fn text(v: &str) -> HeaderValue {
    HeaderValue::String(v.into())
}

fn synthetic(dir: &Path, name: &str, cards: Vec<(&str, HeaderValue)>) -> PathBuf {
    let path = dir.join(format!("{name}.fits"));
    let mut spec = FitsSpec::float32(vec![]);
    spec.cards = cards.into_iter().map(|(k, v)| (k.to_string(), v)).collect();
    CubeSpec::radio(Shape3::new(9, 7, 5), 3).write_fits(&path, spec).unwrap();
    path
}

fn forms(dir: &Path) -> Vec<(&'static str, PathBuf)> {
    let (scale, angle) = (5.6e-5f64, 41.7f64.to_radians());
    vec![
        (
            "cd",
            synthetic(
                dir,
                "muse-rotated-cd",
                vec![
                    ("CTYPE1", text("RA---TAN")),
                    ("CTYPE2", text("DEC--TAN")),
                    ("CTYPE3", text("AWAV")),
                    ("CUNIT1", text("deg")),
                    ("CUNIT2", text("deg")),
                    ("CUNIT3", text("Angstrom")),
                    ("CRPIX1", float(150.5)),
                    ("CRPIX2", float(160.0)),
                    ("CRPIX3", float(1.0)),
                    ("CRVAL1", float(150.1)),
                    ("CRVAL2", float(2.2)),
                    ("CRVAL3", float(4750.0)),
                    ("CD1_1", float(-scale * angle.cos())),
                    ("CD1_2", float(-scale * angle.sin())),
                    ("CD2_1", float(-scale * angle.sin())),
                    ("CD2_2", float(scale * angle.cos())),
                    ("CD3_3", float(1.25)),
                    ("CD1_3", float(0.0)),
                    ("CD3_1", float(0.0)),
                ],
            ),
        ),
        (
            "pc",
            synthetic(
                dir,
                "pc-skewed-with-alternate",
                vec![
                    ("CTYPE1", text("RA---SIN")),
                    ("CTYPE2", text("DEC--SIN")),
                    ("CTYPE3", text("FREQ")),
                    ("CDELT1", float(-1.0e-3)),
                    ("CDELT2", float(1.2e-3)),
                    ("CDELT3", float(2.0e4)),
                    ("CRPIX1", float(5.0)),
                    ("CRPIX2", float(4.0)),
                    ("CRPIX3", float(1.0)),
                    ("CRVAL1", float(83.8)),
                    ("CRVAL2", float(-5.4)),
                    ("CRVAL3", float(1.4204e9)),
                    ("PC1_1", float(0.9)),
                    ("PC1_2", float(0.3)),
                    ("PC2_1", float(-0.25)),
                    ("PC2_2", float(0.95)),
                    ("RESTFRQ", float(1.420405752e9)),
                    ("SPECSYS", text("LSRK")),
                    // An alternate WCS, to be ignored.
                    ("CTYPE1A", text("RA---TAN")),
                    ("CTYPE2A", text("DEC--TAN")),
                    ("CTYPE3A", text("VRAD")),
                    ("CDELT1A", float(-7.0)),
                    ("CDELT2A", float(7.0)),
                    ("CDELT3A", float(3.0)),
                ],
            ),
        ),
        (
            "crota",
            synthetic(
                dir,
                "crota2",
                vec![
                    ("CTYPE1", text("GLON-CAR")),
                    ("CTYPE2", text("GLAT-CAR")),
                    ("CTYPE3", text("VRAD")),
                    ("CUNIT3", text("m/s")),
                    ("CDELT1", float(-2.0e-3)),
                    ("CDELT2", float(2.0e-3)),
                    ("CDELT3", float(500.0)),
                    ("CRPIX1", float(1.0)),
                    ("CRPIX2", float(1.0)),
                    ("CRPIX3", float(1.0)),
                    ("CRVAL1", float(30.0)),
                    ("CRVAL2", float(0.0)),
                    ("CRVAL3", float(-2.0e4)),
                    ("CROTA2", float(-23.5)),
                    ("RESTFREQ", float(1.15271202e11)),
                ],
            ),
        ),
        ("none", synthetic(dir, "no-wcs", vec![("OBJECT", text("no coordinates at all"))])),
    ]
}

/// Compares what `cube` reports with astropy's reading of `fits` (the same file, or the FITS
/// original of an HDF5 conversion).
fn check(name: &str, cube: &Cube, reference: &Value) {
    let axes = cube.axes();
    let psm = reference["psm"].as_array().unwrap();
    let n = psm.len().min(axes.axes.len());
    // (i, j) address one matrix entry in three arrays at once: indices are the clearest here.
    #[allow(clippy::needless_range_loop)]
    for i in 0..n {
        for j in 0..n {
            let ours = axes.axes[i].cdelt * axes.pc[i][j];
            let theirs = psm[i][j].as_f64().unwrap();
            assert!(
                close(ours, theirs, 1e-12),
                "{name}: [{i}][{j}] ours {ours:e}, astropy {theirs:e}"
            );
        }
    }
    match (&axes.celestial, reference.get("celestial")) {
        (Some(ours), Some(theirs)) => {
            assert_eq!(serde_json::json!(ours.axes), theirs["axes"], "{name}");
            for k in 0..2 {
                let scale = theirs["scales"][k].as_f64().unwrap();
                assert!(
                    close(ours.pixel_scale[k], scale, 1e-12),
                    "{name}: scale {k} {} vs {scale}",
                    ours.pixel_scale[k]
                );
            }
            let rotation = theirs["rotation"].as_f64().unwrap();
            assert!(
                (ours.rotation_deg - rotation).abs() < 1e-9,
                "{name}: rotation {} vs {rotation}",
                ours.rotation_deg
            );
        }
        (None, None) => {}
        (ours, theirs) => panic!("{name}: celestial {ours:?} vs astropy {theirs:?}"),
    }
    match (&axes.spectral, reference.get("spectral")) {
        (Some(ours), Some(theirs)) => {
            assert_eq!(ours.axis as u64, theirs["axis"].as_u64().unwrap(), "{name}");
            assert_eq!(ours.kind, theirs["kind"].as_str().unwrap(), "{name}");
            let rest = theirs["restfrq"].as_f64().unwrap();
            assert_eq!(ours.rest_frequency_hz.unwrap_or(0.0), rest, "{name}: rest frequency");
        }
        (None, None) => {}
        (ours, theirs) => panic!("{name}: spectral {ours:?} vs astropy {theirs:?}"),
    }
    match (&axes.channel_beams, reference.get("beams")) {
        (Some(ours), Some(theirs)) => {
            let theirs = theirs.as_array().unwrap();
            assert_eq!(ours.channels.len(), theirs.len(), "{name}");
            for (beam, row) in ours.channels.iter().zip(theirs) {
                for (value, expected) in [beam.major_deg, beam.minor_deg, beam.position_angle_deg]
                    .iter()
                    .zip(row.as_array().unwrap())
                {
                    assert!(
                        close(*value, expected.as_f64().unwrap(), 1e-12),
                        "{name}: beam {beam:?} vs {row}"
                    );
                }
            }
            assert_eq!(axes.beam, Some(ours.representative));
        }
        (None, None) => {}
        (ours, theirs) => panic!("{name}: beams {ours:?} vs astropy {theirs:?}"),
    }
}

#[test]
fn every_wcs_form_reads_as_astropy_reads_it() {
    let dir = tempfile::tempdir().unwrap();
    let forms = forms(dir.path());
    let paths: Vec<PathBuf> = forms.iter().map(|(_, p)| p.clone()).collect();
    let reference = astropy(&paths);
    for (form, path) in &forms {
        let cube = Cube::open(path).unwrap();
        assert_eq!(cube.axes().wcs_form, *form, "{}", path.display());
        assert_eq!(cube.axes().wcs_error, None);
        check(&path.display().to_string(), &cube, &reference[&path.display().to_string()]);
    }
    // The MUSE-like cube: 0.2″ pixels, 1.25 Å channels (in SI, as wcslib and astropy give
    // spectral axes), rotated by 41.7°, not `cdelt 1`.
    let muse = Cube::open(&forms[0].1).unwrap();
    let axes = muse.axes();
    assert!(close(axes.axes[0].cdelt, -5.6e-5, 1e-12), "{:?}", axes.axes);
    assert!(
        close(axes.axes[2].cdelt, 1.25e-10, 1e-12) && axes.axes[2].cunit == "m",
        "{:?}",
        axes.axes
    );
    assert!((axes.celestial.as_ref().unwrap().rotation_deg - 41.7).abs() < 1e-9);
    // The alternate WCS of the PC cube is not read.
    assert!(close(Cube::open(&forms[1].1).unwrap().axes().axes[0].cdelt, -1.0e-3, 1e-15));
}

#[test]
fn the_real_cubes_read_as_astropy_reads_them() {
    let Some(data) = common::shared_data() else {
        eprintln!("no shared/data beside this checkout; real cubes not checked");
        return;
    };
    let mut fits: Vec<PathBuf> = std::fs::read_dir(&data)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "fits"))
        .collect();
    fits.sort();
    assert!(fits.iter().any(|p| p.ends_with("small_perplanebeam.fits")), "{fits:?}");
    let reference = astropy(&fits);
    for path in &fits {
        let cube = Cube::open(path).unwrap();
        check(&path.display().to_string(), &cube, &reference[&path.display().to_string()]);
        // An HDF5 twin (same name) must say the same as the FITS file astropy read.
        let twin = path.with_extension("hdf5");
        if twin.exists() {
            check(
                &twin.display().to_string(),
                &Cube::open(&twin).unwrap(),
                &reference[&path.display().to_string()],
            );
        }
    }
    let beams = Cube::open(data.join("small_perplanebeam.fits")).unwrap();
    let channel_beams = beams.axes().channel_beams.as_ref().expect("per-channel beams");
    assert_eq!(channel_beams.channels.len(), beams.shape().z);
}

#[test]
fn per_channel_beams_survive_conversion_to_hdf5() {
    let Some(data) = common::shared_data() else { return };
    let dir = tempfile::tempdir().unwrap();
    let source = data.join("small_perplanebeam.fits");
    let target = dir.path().join("beams.hdf5");
    let writing = spawning_or_writing();
    cube::convert::convert(&source, &target, &cube::convert::ConvertOptions::default()).unwrap();
    drop(writing);
    let reference = astropy(std::slice::from_ref(&source));
    check("converted", &Cube::open(&target).unwrap(), &reference[&source.display().to_string()]);
}

const ASTROPY_CONVERT: &str = r#"
import json, sys, warnings
import numpy as np
from astropy.io import fits
from astropy.wcs import WCS, FITSFixedWarning
warnings.simplefilter("ignore", FITSFixedWarning)
out = {}
import astropy.units as u
for path, given in json.load(sys.stdin).items():
    pixels = given["pixels"]
    with fits.open(path) as hdul:
        image = next(h for h in hdul if h.is_image and h.header.get("NAXIS", 0) >= 2)
        w = WCS(image.header)
    world = w.all_pix2world(np.array(pixels, dtype=np.float64), 0)
    good = np.all(np.isfinite(world), axis=1)
    back = np.full_like(world, np.nan)
    if good.any():
        back[good] = w.all_world2pix(world[good], 0)
    out[path] = {"world": [r.tolist() if g else None for r, g in zip(world, good)],
                 "pixels": [r.tolist() if g else None for r, g in zip(back, good)],
                 "ctype": list(w.wcs.ctype),
                 # Whether each of our unit strings means astropy's unit ("m/s" is "m s-1").
                 "same_unit": [u.Unit(ours, format="fits") == theirs
                               for ours, theirs in zip(given["units"], w.wcs.cunit)]}
print(json.dumps(out))
"#;

/// Voxel positions that exercise a cube's WCS: corners, centre, fractions, and for a
/// projection with a limit (SIN), a point off its sky.
fn probe_voxels(cube: &Cube) -> Vec<[f64; 3]> {
    let s = cube.shape();
    let (x, y, z) = ((s.x - 1) as f64, (s.y - 1) as f64, (s.z - 1) as f64);
    let mut voxels = vec![
        [0.0, 0.0, 0.0],
        [x, y, z],
        [x, 0.0, z],
        [x / 2.0, y / 2.0, z / 2.0],
        [0.25, y - 0.5, 1.0f64.min(z)],
        [-0.5, -0.5, -0.5],
        [x + 0.5, y + 0.5, z + 0.5],
    ];
    if cube.axes().axes[0].ctype.ends_with("SIN") {
        voxels.push([1.0e7, 3.0, 0.0]);
    }
    voxels
}

/// Each voxel as the FITS file's pixel vector (0-based, every axis; the planes not served
/// are the first), as astropy takes it.
fn file_pixels(cube: &Cube, voxels: &[[f64; 3]]) -> Vec<Vec<f64>> {
    voxels
        .iter()
        .map(|v| {
            let mut pixel = vec![0.0; cube.axes().axes.len()];
            pixel[0] = v[0];
            pixel[1] = v[1];
            if let Some(axis) = cube.z_axis() {
                pixel[axis] = v[2];
            }
            pixel
        })
        .collect()
}

/// World coordinates agree with astropy's to 1e-9 relative, with a floor of a millionth of the
/// axis's increment for values near zero (a velocity through 0, a longitude at 0°).
fn check_conversion(name: &str, cube: &Cube, reference: &Value) {
    let voxels = probe_voxels(cube);
    let ours = cube.voxels_to_world(&voxels).unwrap().expect("a WCS");
    let theirs = reference["world"].as_array().unwrap();
    let axes = &cube.axes().axes;
    for (axis, unit) in ours.cunit.iter().enumerate() {
        assert_eq!(reference["same_unit"][axis], true, "{name}: axis {axis}'s unit {unit}");
        assert_eq!(ours.ctype[axis], reference["ctype"][axis].as_str().unwrap(), "{name}");
    }
    let mut off_sky = 0;
    for ((voxel, ours), theirs) in voxels.iter().zip(&ours.points).zip(theirs) {
        let Some(theirs) = theirs.as_array() else {
            assert!(ours.is_err(), "{name}: {voxel:?} astropy cannot convert it, ours {ours:?}");
            off_sky += 1;
            continue;
        };
        let ours = ours.as_ref().unwrap_or_else(|e| panic!("{name}: {voxel:?}: {e}"));
        for (axis, (a, b)) in ours.iter().zip(theirs).enumerate() {
            let b = b.as_f64().unwrap();
            let mut difference = (a - b).abs();
            if ours.len() > 1 && cube.axes().celestial.as_ref().is_some_and(|c| c.axes[0] == axis) {
                difference = difference.min(360.0 - difference);
            }
            let floor = 1e-6 * axes[axis].cdelt.abs();
            assert!(
                difference <= 1e-9 * a.abs().max(b.abs()) + floor,
                "{name}: voxel {voxel:?} axis {axis}: ours {a:e}, astropy {b:e}"
            );
        }
    }
    if voxels.len() > 7 {
        assert_eq!(off_sky, 1, "{name}: the point off the SIN projection's sky");
    }
    // Back: astropy's world points to voxels, equal to astropy's pixels and to the voxels we
    // started from, within a millionth of a voxel.
    let world: Vec<Vec<f64>> = theirs
        .iter()
        .filter_map(|w| w.as_array())
        .map(|w| w.iter().map(|v| v.as_f64().unwrap()).collect())
        .collect();
    let (_, back) = cube.world_to_voxels(&world).unwrap().expect("a WCS");
    let started: Vec<&[f64; 3]> =
        voxels.iter().zip(theirs).filter(|(_, w)| !w.is_null()).map(|(v, _)| v).collect();
    for ((ours, voxel), theirs) in back
        .iter()
        .zip(started)
        .zip(reference["pixels"].as_array().unwrap().iter().filter(|p| !p.is_null()))
    {
        let ours = ours.as_ref().unwrap_or_else(|e| panic!("{name}: back from {voxel:?}: {e}"));
        let theirs: Vec<f64> =
            theirs.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        let their_voxel = [theirs[0], theirs[1], cube.z_axis().map_or(0.0, |a| theirs[a])];
        for k in 0..3 {
            assert!(
                (ours[k] - their_voxel[k]).abs() < 1e-6 && (ours[k] - voxel[k]).abs() < 1e-6,
                "{name}: back from {voxel:?}: ours {ours:?}, astropy {their_voxel:?}"
            );
        }
    }
    // The served axes alone (x, y, z's): the others take the plane served.
    let served: Vec<Vec<f64>> = world
        .iter()
        .map(|w| {
            let mut point = vec![w[0], w[1]];
            point.extend(cube.z_axis().map(|a| w[a]));
            point
        })
        .collect();
    let (_, short) = cube.world_to_voxels(&served).unwrap().unwrap();
    assert_eq!(
        short.iter().map(|p| p.as_ref().map(|v| v.map(|c| (c * 1e6).round()))).collect::<Vec<_>>(),
        back.iter().map(|p| p.as_ref().map(|v| v.map(|c| (c * 1e6).round()))).collect::<Vec<_>>(),
        "{name}: served axes alone"
    );
}

fn astropy_convert(cubes: &[(String, Cube)]) -> BTreeMap<String, Value> {
    let input: BTreeMap<&str, Value> = cubes
        .iter()
        .map(|(path, cube)| {
            let units = cube.voxels_to_world(&[[0.0; 3]]).unwrap().expect("a WCS").cunit;
            let pixels = file_pixels(cube, &probe_voxels(cube));
            (path.as_str(), serde_json::json!({"pixels": pixels, "units": units}))
        })
        .collect();
    let spawning = spawning_or_writing();
    let mut child = Command::new("python3")
        .arg("-c")
        .arg(ASTROPY_CONVERT)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("python3");
    // The descriptors it could inherit are fixed at the spawn.
    drop(spawning);
    serde_json::to_writer(child.stdin.take().unwrap(), &input).unwrap();
    let output = child.wait_with_output().unwrap();
    assert!(output.status.success(), "astropy: {}", String::from_utf8_lossy(&output.stderr));
    serde_json::from_slice(&output.stdout).unwrap()
}

#[test]
fn world_coordinates_convert_as_astropy_converts_them() {
    let dir = tempfile::tempdir().unwrap();
    let mut paths: Vec<PathBuf> =
        forms(dir.path()).into_iter().filter(|(form, _)| *form != "none").map(|(_, p)| p).collect();
    if let Some(data) = common::shared_data() {
        let mut real: Vec<PathBuf> = std::fs::read_dir(&data)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "fits"))
            .collect();
        real.sort();
        paths.extend(real);
    }
    let cubes: Vec<(String, Cube)> =
        paths.iter().map(|p| (p.display().to_string(), Cube::open(p).unwrap())).collect();
    let reference = astropy_convert(&cubes);
    for (path, cube) in &cubes {
        check_conversion(path, cube, &reference[path]);
        // An HDF5 twin converts as the FITS file does.
        let twin = Path::new(path).with_extension("hdf5");
        if twin.exists() {
            check_conversion(
                &twin.display().to_string(),
                &Cube::open(&twin).unwrap(),
                &reference[path],
            );
        }
    }
    // No WCS: nothing to convert, said so; a point of the wrong length is refused.
    let none = Cube::open(&forms(dir.path())[3].1).unwrap();
    assert!(none.voxels_to_world(&[[0.0; 3]]).unwrap().is_none());
    let error = cubes[0].1.world_to_voxels(&[vec![1.0]]).unwrap_err().to_string();
    assert!(error.contains("1 values") && error.contains("muse-rotated-cd"), "{error}");
    // A point that is not a number is that point's failure alone.
    let converted =
        cubes[0].1.voxels_to_world(&[[f64::NAN, 0.0, 0.0], [1.0, 1.0, 1.0]]).unwrap().unwrap();
    assert!(converted.points[0].as_ref().unwrap_err().contains("not a finite number"));
    assert!(converted.points[1].is_ok());
}
