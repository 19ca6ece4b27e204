//! The `cvol` binary end to end: convert, info, client-package, movie and their refusals.

use std::path::Path;
use std::process::{Command, Output};

use cube::fits_writer::FitsSpec;
use cube::synthetic::CubeSpec;
use cube::Shape3;

fn cvol(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cvol")).args(args).output().expect("run cvol")
}

fn write_cube(dir: &Path) -> std::path::PathBuf {
    let path = dir.join("galaxy.fits");
    let mut spec = CubeSpec::disk_galaxy(Shape3::new(70, 45, 13), 9);
    spec.nan_channels = vec![3];
    spec.write_fits(&path, FitsSpec::float32(vec![])).unwrap();
    path
}

#[test]
fn convert_then_info_json_describes_the_cube() {
    let dir = tempfile::tempdir().unwrap();
    let fits = write_cube(dir.path());
    let hdf5 = dir.path().join("galaxy.hdf5");
    let converted = cvol(&["convert".as_ref(), fits.as_os_str(), hdf5.as_os_str()]);
    assert!(converted.status.success(), "{}", String::from_utf8_lossy(&converted.stderr));
    assert!(String::from_utf8_lossy(&converted.stdout).contains("70×45×13"));

    let info = cvol(&["info".as_ref(), hdf5.as_os_str(), "--json".as_ref()]);
    assert!(info.status.success(), "{}", String::from_utf8_lossy(&info.stderr));
    let json: serde_json::Value =
        serde_json::from_slice(&info.stdout).expect("info --json is JSON");
    assert_eq!(json["dimensions"], serde_json::json!([70, 45, 13]));
    assert_eq!(json["format"], "hdf5");
    assert_eq!(json["brick_size"], 64);
    let levels = json["levels"].as_array().unwrap();
    assert_eq!(levels.len(), 2, "{levels:?}");
    assert_eq!(levels[1]["xy"], 2);
    assert_eq!(levels[1]["dimensions"], serde_json::json!([35, 23, 13]));
    assert!(levels.iter().all(|level| level["stored"] == true));
    assert_eq!(json["coarsest"], serde_json::json!({"xy": 2, "z": 1}));
    assert_eq!(json["axes"]["axes"][2]["ctype"], "FREQ");
    let stats = &json["statistics"];
    let counted = stats["nan_count"].as_u64().unwrap() + stats["finite_count"].as_u64().unwrap();
    assert_eq!(counted, 70 * 45 * 13);
    assert!(stats["nan_count"].as_u64().unwrap() >= 70 * 45, "the all-NaN channel");
    assert_eq!(stats["histogram"]["counts"].as_array().unwrap().len(), 56);

    let text = cvol(&["info".as_ref(), fits.as_os_str()]);
    assert!(text.status.success());
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(text.contains("70×45×13") && text.contains("on demand"), "{text}");
}

#[test]
fn bad_input_is_refused_with_the_file_name() {
    let dir = tempfile::tempdir().unwrap();
    let text = dir.path().join("readme.hdf5");
    std::fs::write(&text, "hello").unwrap();
    let info = cvol(&["info".as_ref(), text.as_os_str()]);
    assert!(!info.status.success());
    let stderr = String::from_utf8_lossy(&info.stderr);
    assert!(stderr.contains("readme.hdf5") && stderr.contains("not a FITS or HDF5"), "{stderr}");

    let fits = write_cube(dir.path());
    let existing = dir.path().join("exists.hdf5");
    std::fs::write(&existing, "keep me").unwrap();
    let refused = cvol(&["convert".as_ref(), fits.as_os_str(), existing.as_os_str()]);
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("already exists"));
    assert_eq!(std::fs::read_to_string(&existing).unwrap(), "keep me");

    let missing = dir.path().join("nowhere.fits");
    let output = dir.path().join("out.hdf5");
    let failed = cvol(&["convert".as_ref(), missing.as_os_str(), output.as_os_str()]);
    assert!(!failed.status.success());
    assert!(String::from_utf8_lossy(&failed.stderr).contains("nowhere.fits"));
    assert!(!output.exists());
}

/// `cvol render` through its real path: a converted cube, a request file, a PNG a real decoder
/// reads. Needs a GPU adapter (lavapipe in CI, where `CVOL_REQUIRE_GPU` is set).
#[test]
fn render_writes_the_requested_frame() {
    if render::GpuRenderer::shared().is_err() {
        assert!(
            std::env::var_os("CVOL_REQUIRE_GPU").is_none(),
            "CVOL_REQUIRE_GPU is set but there is no GPU adapter"
        );
        eprintln!("no GPU adapter: cvol render not checked");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let fits = write_cube(dir.path());
    let hdf5 = dir.path().join("galaxy.hdf5");
    assert!(cvol(&["convert".as_ref(), fits.as_os_str(), hdf5.as_os_str()]).status.success());
    let request = dir.path().join("image.json");
    std::fs::write(
        &request,
        r#"{"type": "Image", "request_id": 7, "width": 120, "height": 90, "format": "png", "mode": "mip",
            "camera": {"position": [35, -60, 40], "focal_point": [35, 22, 6], "view_up": [0, 0, 1], "view_angle": 30},
            "spacing": [1, 1, 2], "background": [0, 0, 0],
            "transfer_function": {"colors": [[0, 0, 0, 1], [12, 1, 1, 1]], "opacity": [[2, 0], [12, 1]], "unit_distance": 1}}"#,
    )
    .unwrap();
    let out = dir.path().join("frame.png");
    let rendered = cvol(&[
        "render".as_ref(),
        hdf5.as_os_str(),
        "--request".as_ref(),
        request.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    assert!(rendered.status.success(), "{}", String::from_utf8_lossy(&rendered.stderr));
    let stdout = String::from_utf8_lossy(&rendered.stdout);
    assert!(stdout.contains("120×90") && stdout.contains("level (1, 1)"), "{stdout}");
    let frame = render::encode::decode(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!((frame.width, frame.height), (120, 90));
    let lit = frame.rgba.chunks(4).filter(|p| p[0] > 40).count();
    assert!(lit > 100, "the galaxy shows: {lit} bright pixels");
    assert!(frame.rgba.chunks(4).take(5).all(|p| p[..3] == [0, 0, 0]), "the corner is background");

    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, r#"{"width": 0, "height": 9, "camera": {"position": [0, 0, 1], "focal_point": [0, 0, 0], "view_up": [0, 1, 0]}, "transfer_function": {"colors": [[0, 1, 1, 1]], "opacity": [[0, 1]]}}"#).unwrap();
    let refused = cvol(&[
        "render".as_ref(),
        hdf5.as_os_str(),
        "--request".as_ref(),
        bad.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("at least 1 pixel"));
}

#[test]
fn client_package_writes_the_npm_package_folder() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("client");
    let written = cvol(&["client-package".as_ref(), out.as_os_str()]);
    assert!(written.status.success(), "{}", String::from_utf8_lossy(&written.stderr));
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("package.json")).unwrap()).unwrap();
    assert_eq!(manifest["name"], "@carta-volume/client");
    assert_eq!(manifest["exports"]["."]["default"], "./cvol/index.js");
    for file in ["cvol/index.js", "cvol/view.js", "cvol/decode-worker.js", "README.md"] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    assert_eq!(&std::fs::read(out.join("cvol/cvol-decode.wasm")).unwrap()[..4], b"\0asm");
    assert!(!out.join("viewer.html").exists(), "the pages are not the package's");
    // A folder that cannot be written: refused with its name.
    let blocked = dir.path().join("file");
    std::fs::write(&blocked, b"").unwrap();
    let refused = cvol(&["client-package".as_ref(), blocked.join("x").as_os_str()]);
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("file/x"), "{refused:?}");
}

#[test]
fn movie_writes_an_orbit_or_a_path_and_leaves_nothing_when_refused() {
    let dir = tempfile::tempdir().unwrap();
    let fits = write_cube(dir.path());
    let view = serde_json::json!({"width": 96, "height": 64,
        "camera": {"position": [160, -40, 60], "focal_point": [34.5, 22, 6], "view_up": [0, 0, 1]},
        "transfer_function": {"colors": [[1, 0.3, 0.5, 1], [8, 1, 1, 1]], "opacity": [[1, 0], [8, 0.9]]}});
    let request = dir.path().join("view.json");
    std::fs::write(&request, view.to_string()).unwrap();
    let out = dir.path().join("orbit.mp4");
    let args = |extra: &[&str], out: &Path| -> Vec<std::ffi::OsString> {
        let mut args: Vec<std::ffi::OsString> =
            vec!["movie".into(), fits.clone().into(), "--request".into(), request.clone().into()];
        args.extend(extra.iter().map(|a| a.into()));
        args.extend(["--out".into(), out.into()]);
        args
    };
    let made = Command::new(env!("CARGO_BIN_EXE_cvol"))
        .args(args(&["--orbit", "180", "--frames", "8", "--fps", "16"], &out))
        .output()
        .unwrap();
    assert!(made.status.success(), "{}", String::from_utf8_lossy(&made.stderr));
    assert!(
        String::from_utf8_lossy(&made.stdout).contains("8 frames of 96×64"),
        "{}",
        String::from_utf8_lossy(&made.stdout)
    );
    let probed = Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-count_frames",
            "-show_entries",
            "stream=codec_name,nb_read_frames",
            "-of",
            "csv=p=0",
        ])
        .arg(&out)
        .output()
        .expect("ffprobe");
    assert_eq!(String::from_utf8_lossy(&probed.stdout).trim(), "h264,8");
    use std::os::unix::fs::PermissionsExt;
    assert_eq!(std::fs::metadata(&out).unwrap().permissions().mode() & 0o777, 0o644);

    let cameras = dir.path().join("path.json");
    let camera = |x: f64| serde_json::json!({"position": [x, -40, 60], "focal_point": [34.5, 22, 6], "view_up": [0, 0, 1]});
    std::fs::write(&cameras, serde_json::json!([camera(160.0), camera(-90.0)]).to_string())
        .unwrap();
    let path_movie = dir.path().join("path.mp4");
    let cameras_arg = cameras.to_str().unwrap().to_string();
    let made = Command::new(env!("CARGO_BIN_EXE_cvol"))
        .args(args(&["--path", &cameras_arg, "--frames", "4"], &path_movie))
        .output()
        .unwrap();
    assert!(made.status.success(), "{}", String::from_utf8_lossy(&made.stderr));

    // With a mask beside the cube, for a request that shows its sources; refused without.
    let spec = CubeSpec::disk_galaxy(Shape3::new(70, 45, 13), 9);
    let labels =
        ndarray::Array3::from_shape_fn((13, 45, 70), |(_, _, x)| if x < 35 { 1 } else { 2 });
    let mask = dir.path().join("galaxy_mask.fits");
    spec.write_mask_fits(&mask, &labels, 16).unwrap();
    let mut masked = view.clone();
    masked["mask"] = serde_json::json!({"dim": 0, "hidden": [2]});
    let masked_request = dir.path().join("masked.json");
    std::fs::write(&masked_request, masked.to_string()).unwrap();
    let masked_args = |extra: &[&str], out: &Path| -> Vec<std::ffi::OsString> {
        let mut args = args(extra, out);
        args[3] = masked_request.clone().into();
        args
    };
    let mask_arg = mask.to_str().unwrap().to_string();
    let made = Command::new(env!("CARGO_BIN_EXE_cvol"))
        .args(masked_args(
            &["--orbit", "90", "--frames", "3", "--mask", &mask_arg],
            &dir.path().join("masked.mp4"),
        ))
        .output()
        .unwrap();
    assert!(made.status.success(), "{}", String::from_utf8_lossy(&made.stderr));
    let refused = Command::new(env!("CARGO_BIN_EXE_cvol"))
        .args(masked_args(&["--orbit", "90", "--frames", "3"], &dir.path().join("unmasked.mp4")))
        .output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("without a mask"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );

    // Refused: one camera, odd sides; nothing is left in the folder but what was there.
    std::fs::write(&cameras, serde_json::json!([camera(160.0)]).to_string()).unwrap();
    let before: Vec<_> =
        std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    let refused = Command::new(env!("CARGO_BIN_EXE_cvol"))
        .args(args(&["--path", &cameras_arg, "--frames", "4"], &dir.path().join("bad.mp4")))
        .output()
        .unwrap();
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("at least two"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
    let mut odd = view.clone();
    odd["width"] = 95.into();
    std::fs::write(&request, odd.to_string()).unwrap();
    let refused = Command::new(env!("CARGO_BIN_EXE_cvol"))
        .args(args(&["--orbit", "90", "--frames", "4"], &dir.path().join("odd.mp4")))
        .output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("even sides"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
    let after: Vec<_> =
        std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(before, after, "a refused movie leaves no file");
}

/// What ffprobe (Debian's ffmpeg) says a video file holds: `codec,frames`.
pub(crate) fn codec_and_frames(path: &Path) -> String {
    let probed = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-show_entries", "stream=codec_name,nb_read_frames"])
        .args(["-of", "csv=p=0"])
        .arg(path)
        .output()
        .expect("ffprobe (scripts/install-deps installs Debian's ffmpeg)");
    String::from_utf8_lossy(&probed.stdout).trim().to_string()
}
