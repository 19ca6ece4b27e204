//! Big cubes without waiting, in process: FileSelect answers with statistics estimated from a
//! sample of planes (and says how far the noise σ may be off), the coarsest level streams
//! approximate until the background pass is done, `FileStatus` then reports the exact numbers,
//! and the derived cache makes the next service's FileSelect exact at once — unless the file
//! changed.

use std::path::Path;
use std::time::{Duration, Instant};

use cube::{Cube, Level};
use protocol::{Config, Service};
use serde_json::{json, Value};

use crate::common;

use common::Harness;

const SHAPE: (usize, usize, usize) = (200, 180, 160);

fn quick(cache: &Path) -> impl FnOnce(&mut Config) + '_ {
    move |config: &mut Config| {
        config.estimate_above_bytes = 0;
        // Eight of the 160 planes.
        config.estimate_sample_bytes = SHAPE.0 * SHAPE.1 * 4 * 8;
        config.derived_cache_dir = Some(cache.to_path_buf());
    }
}

/// The coarsest level as the Volume reply carries it, decoded, `[z][y][x]` flattened; and
/// whether VolumeDone called it approximate.
fn coarsest(harness: &mut Harness, level: Level) -> (Vec<f32>, bool) {
    let frames = harness.reply(json!({"type": "Volume", "level": {"xy": level.xy, "z": level.z},
                                       "binary": true, "codec": {"mode": "reversible"}}));
    let (done, _) = frames.last().unwrap();
    assert_eq!(done["type"], "VolumeDone", "{done}");
    let bricks: Vec<_> = frames.iter().filter(|(h, _)| h["type"] == "Volume").collect();
    assert_eq!(bricks.len(), 1, "the coarsest level is one brick");
    let (header, payload) = bricks[0];
    let approximate = done["approximate"].as_bool().unwrap();
    assert_eq!(header.get("approximate").is_some(), approximate, "{header}");
    (codec::Decoder::new().decode(payload).unwrap().values, approximate)
}

fn same(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

fn wait_for_exact(harness: &mut Harness) -> Value {
    let started = Instant::now();
    loop {
        let frames = harness.reply(json!({"type": "FileStatus", "request_id": 7}));
        let status = frames.last().unwrap().0.clone();
        assert_eq!(status["type"], "FileStatus", "{status}");
        assert_eq!(status["request_id"], 7);
        assert!(status["error"].is_null(), "{status}");
        if status["exact"] == true {
            return status;
        }
        let progress = status["progress"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&progress), "{progress}");
        assert!(started.elapsed() < Duration::from_secs(60), "no exact statistics: {status}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_big_cube_opens_with_estimates_then_exact_and_the_cache_keeps_them() {
    let cache = tempfile::tempdir().unwrap();
    let mut harness =
        Harness::with_config(cube::Shape3::new(SHAPE.0, SHAPE.1, SHAPE.2), quick(cache.path()));
    let reply = harness.reply(json!({"type": "FileSelect", "file": "cube.fits"}));
    let description = &reply[0].0;
    assert_eq!(description["type"], "BigFileDimensions", "{description}");
    let estimated = &description["statistics"]["estimated"];
    assert_eq!(estimated["planes"], 8, "{estimated}");
    assert_eq!(estimated["of_planes"], SHAPE.2);
    assert_eq!(estimated["voxels"], SHAPE.0 * SHAPE.1 * 8);
    let stated = estimated["noise_sigma_relative_error"].as_f64().expect("an error bar");
    println!("estimated: {estimated}");
    let levels = description["levels"].as_array().unwrap();
    let last = levels.last().unwrap();
    assert_eq!(last["approximate"], true, "the coarsest level is approximate at first");
    assert!(levels[..levels.len() - 1].iter().all(|l| l["approximate"] == false));
    let level = Level::new(
        description["coarsest"]["xy"].as_u64().unwrap() as u32,
        description["coarsest"]["z"].as_u64().unwrap() as u32,
    )
    .unwrap();

    // Whichever the Volume meets — the approximation or, the pass already done, the exact
    // level — it is exactly that, and says which.
    let reference = Cube::open(&harness.path).unwrap();
    let whole = level.shape(reference.shape()).full_region();
    let exact_level = reference.read_region(level, &whole).unwrap();
    let approximate_level = reference.approximate_region(level, &whole).unwrap();
    let (values, approximate) = coarsest(&mut harness, level);
    println!(
        "the first coarsest level was {}",
        if approximate { "approximate" } else { "exact already" }
    );
    let expected = if approximate { &approximate_level } else { &exact_level };
    assert!(same(&values, expected.as_slice().unwrap()), "approximate: {approximate}");
    assert!(!same(exact_level.as_slice().unwrap(), approximate_level.as_slice().unwrap()));

    let status = wait_for_exact(&mut harness);
    assert!(status["statistics"]["estimated"].is_null(), "{status}");
    assert_eq!(status["progress"], 1.0);
    assert!(status["levels"].as_array().unwrap().iter().all(|l| l["approximate"] == false));
    let truth = reference.statistics().unwrap();
    let exact = &status["statistics"];
    assert_eq!(exact["finite_count"], truth.finite_count);
    assert_eq!(exact["nan_count"], truth.nan_count);
    // (serde_json's parser is within an ulp, not exact)
    assert!((exact["max"].as_f64().unwrap() - truth.max).abs() <= 1e-12 * truth.max.abs());
    // The estimate within three of its stated standard errors of the exact σ.
    let (estimate, sigma) = (
        description["statistics"]["noise_sigma"].as_f64().unwrap(),
        exact["noise_sigma"].as_f64().unwrap(),
    );
    let off = (estimate - sigma).abs() / sigma;
    println!(
        "noise σ: estimated {estimate:.5}, exact {sigma:.5}: off by {off:.5}, stated ±{stated:.5}"
    );
    assert!(off <= 3.0 * stated, "σ {estimate} vs exact {sigma}: off {off}, stated {stated}");
    assert!(stated < 0.05, "a useful error bar: {stated}");
    // The estimate's counts are scaled to the whole cube.
    let scaled = description["statistics"]["finite_count"].as_f64().unwrap();
    assert!((scaled / truth.finite_count as f64 - 1.0).abs() < 0.1, "{scaled}");

    let (values, approximate) = coarsest(&mut harness, level);
    assert!(!approximate);
    assert!(same(&values, exact_level.as_slice().unwrap()), "the exact level after the pass");

    // A new service (a host restarted) over the same cache: exact at once.
    let entries = std::fs::read_dir(cache.path()).unwrap().count();
    assert_eq!(entries, 1, "one entry for the cube, no temporary left");
    let mut config = Config::new(harness.dir.path());
    config.list_on_connect = false;
    quick(cache.path())(&mut config);
    let restarted = Service::new(config).unwrap();
    let mut again = Harness::reusing(&restarted, &harness.path);
    let reply = again.reply(json!({"type": "FileSelect", "file": "cube.fits"}));
    let description = &reply[0].0;
    assert!(description["statistics"]["estimated"].is_null(), "from the cache: {description}");
    let cached = description["statistics"]["noise_sigma"].as_f64().unwrap();
    assert!((cached - sigma).abs() <= 1e-12 * sigma, "{cached} vs {sigma}");
    assert!(description["levels"].as_array().unwrap().iter().all(|l| l["approximate"] == false));
    let (values, approximate) = coarsest(&mut again, level);
    assert!(!approximate && same(&values, exact_level.as_slice().unwrap()));
    drop(again);
    drop(restarted);

    // The file changed (same size, another modification time): the entry is not its.
    let changed = cube::synthetic::CubeSpec::radio(reference.shape(), 99);
    std::thread::sleep(Duration::from_millis(20));
    changed.write_fits(&harness.path, cube::fits_writer::FitsSpec::float32(vec![])).unwrap();
    let mut config = Config::new(harness.dir.path());
    config.list_on_connect = false;
    quick(cache.path())(&mut config);
    let service = Service::new(config).unwrap();
    let mut fresh = Harness::reusing(&service, &harness.path);
    let reply = fresh.reply(json!({"type": "FileSelect", "file": "cube.fits"}));
    assert!(reply[0].0["statistics"]["estimated"].is_object(), "{}", reply[0].0);
    wait_for_exact(&mut fresh);
}

#[test]
fn small_files_and_hdf5_are_described_exactly_at_once() {
    let cache = tempfile::tempdir().unwrap();
    let mut harness = Harness::with_config(cube::Shape3::new(40, 30, 20), |config| {
        config.derived_cache_dir = Some(cache.path().to_path_buf());
    });
    let reply = harness.reply(json!({"type": "FileSelect", "file": "cube.fits"}));
    assert!(reply[0].0["statistics"]["estimated"].is_null(), "{}", reply[0].0);
    let status = harness.reply(json!({"type": "FileStatus"}));
    assert_eq!(status[0].0["exact"], true, "{}", status[0].0);
    assert_eq!(status[0].0["progress"], 1.0);
    // Before any FileSelect: the usual error.
    let mut other = Harness::with_config(cube::Shape3::new(8, 8, 8), |_| {});
    assert_eq!(other.error_code(json!({"type": "FileStatus"})), "no_file_selected");
}

#[test]
fn a_cache_folder_inside_the_served_folder_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = Config::new(dir.path());
    config.derived_cache_dir = Some(dir.path().join("cache"));
    let error = Service::new(config).err().expect("refused");
    assert!(error.to_string().contains("derived_cache_dir"), "{error}");
}

/// Every real FITS cube in `../shared/data` (4-D with a Stokes axis, NaN-heavy, per-plane
/// beams), opened as big ones: estimates, then exactly the statistics a full read gives.
#[test]
fn the_real_fits_cubes_open_quickly_and_turn_exact() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    if !data.is_dir() {
        assert!(std::env::var_os("CVOL_REQUIRE_DATA").is_none(), "no {}", data.display());
        eprintln!("no shared/data beside this checkout; real cubes not opened quickly");
        return;
    }
    let cache = tempfile::tempdir().unwrap();
    let mut config = Config::new(&data);
    config.list_on_connect = false;
    config.estimate_above_bytes = 0;
    config.estimate_sample_bytes = 64 << 10; // a few planes of each
    config.derived_cache_dir = Some(cache.path().to_path_buf());
    let service = Service::new(config).unwrap();
    let mut opened = 0;
    for entry in std::fs::read_dir(&data).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("fits") {
            continue;
        }
        let name = path.file_name().unwrap().to_str().unwrap().to_string();
        let mut harness = Harness::reusing(&service, &path);
        let reply = harness.reply(json!({"type": "FileSelect", "file": name}));
        let description = &reply[0].0;
        assert_eq!(description["type"], "BigFileDimensions", "{name}: {description}");
        assert!(description["statistics"]["estimated"].is_object(), "{name}");
        let status = wait_for_exact(&mut harness);
        let truth = Cube::open(&path).unwrap();
        let truth = truth.statistics().unwrap();
        let exact = &status["statistics"];
        assert_eq!(exact["finite_count"], truth.finite_count, "{name}");
        assert_eq!(exact["nan_count"], truth.nan_count, "{name}");
        assert_eq!(
            exact["histogram"]["counts"],
            json!(truth.histogram.as_ref().unwrap().counts),
            "{name}"
        );
        opened += 1;
    }
    assert!(opened >= 6, "the six real FITS cubes: {opened}");
}
