//! Big FITS cubes through `cvol serve`, as processes: two hosts sharing one cache folder open
//! the same cube at once (both run the exact pass and write the entry); the folder then holds
//! one whole entry and no temporary, and a third host answers FileSelect from it, exactly.

use std::path::Path;
use std::time::{Duration, Instant};

use client::{Client, HostProcess};
use serde_json::{json, Value};

fn host(dir: &Path, cache: &Path) -> HostProcess {
    let command = [
        env!("CARGO_BIN_EXE_cvol"),
        "serve",
        "--threads",
        "2",
        "--estimate-above-mib",
        "0",
        "--cache-dir",
        cache.to_str().unwrap(),
    ]
    .map(String::from);
    HostProcess::start(&command, dir).unwrap()
}

fn select(client: &mut Client) -> Value {
    client.expect("FileList").unwrap();
    client.send(&json!({"type": "FileSelect", "file": "big.fits"})).unwrap();
    client.expect("BigFileDimensions").unwrap().json
}

fn exact(client: &mut Client) -> Value {
    let started = Instant::now();
    loop {
        client.send(&json!({"type": "FileStatus"})).unwrap();
        let status = client.expect("FileStatus").unwrap().json;
        if status["exact"] == true {
            return status;
        }
        assert!(status["error"].is_null(), "{status}");
        assert!(started.elapsed() < Duration::from_secs(120), "{status}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn two_hosts_share_a_cache_folder_and_a_third_opens_from_it() {
    let dir = tempfile::tempdir().unwrap();
    let cache = tempfile::tempdir().unwrap();
    cube::synthetic::CubeSpec::radio(cube::Shape3::new(300, 260, 210), 23)
        .write_fits(&dir.path().join("big.fits"), cube::fits_writer::FitsSpec::float32(vec![]))
        .unwrap();
    let (first, second) = (host(dir.path(), cache.path()), host(dir.path(), cache.path()));
    let mut clients = [Client::connect(&first.url).unwrap(), Client::connect(&second.url).unwrap()];
    for client in &mut clients {
        let description = select(client);
        assert!(description["statistics"]["estimated"].is_object(), "{description}");
    }
    let statuses: Vec<Value> = clients.iter_mut().map(exact).collect();
    assert_eq!(statuses[0]["statistics"], statuses[1]["statistics"], "the same exact numbers");
    drop(clients);
    first.stop().unwrap();
    second.stop().unwrap();
    let names: Vec<String> = std::fs::read_dir(cache.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 1, "one entry and no temporary: {names:?}");
    assert!(names[0].ends_with(".cvol-derived"), "{names:?}");

    let third = host(dir.path(), cache.path());
    let mut client = Client::connect(&third.url).unwrap();
    let description = select(&mut client);
    assert!(description["statistics"]["estimated"].is_null(), "from the cache: {description}");
    assert_eq!(
        description["statistics"]["finite_count"],
        statuses[0]["statistics"]["finite_count"]
    );
    let levels = description["levels"].as_array().unwrap();
    assert!(levels.iter().all(|l| l["approximate"] == false), "{levels:?}");
    client.send(&json!({"type": "Volume", "level": description["coarsest"]})).unwrap();
    let done = client.expect("VolumeDone").unwrap().json;
    assert_eq!(done["approximate"], false);
    drop(client);
    third.stop().unwrap();
}

#[test]
fn a_converted_fits_file_is_served_from_what_the_conversion_left_in_the_cache() {
    let dir = tempfile::tempdir().unwrap();
    let out = tempfile::tempdir().unwrap();
    let cache = tempfile::tempdir().unwrap();
    let fits = dir.path().join("big.fits");
    cube::synthetic::CubeSpec::radio(cube::Shape3::new(150, 130, 90), 5)
        .write_fits(&fits, cube::fits_writer::FitsSpec::float32(vec![]))
        .unwrap();
    let converted = std::process::Command::new(env!("CARGO_BIN_EXE_cvol"))
        .arg("convert")
        .arg(&fits)
        .arg(out.path().join("big.hdf5"))
        .arg("--cache-dir")
        .arg(cache.path())
        .output()
        .unwrap();
    assert!(converted.status.success(), "{}", String::from_utf8_lossy(&converted.stderr));
    let host = host(dir.path(), cache.path());
    let mut client = Client::connect(&host.url).unwrap();
    let description = select(&mut client);
    assert!(description["statistics"]["estimated"].is_null(), "{description}");
    let exact = cube::Cube::open(&fits).unwrap();
    let truth = exact.statistics().unwrap();
    assert_eq!(description["statistics"]["finite_count"], truth.finite_count);
    assert_eq!(description["statistics"]["nan_count"], truth.nan_count);
    client
        .send(&json!({"type": "Volume", "level": description["coarsest"], "binary": true,
                        "codec": {"mode": "reversible"}}))
        .unwrap();
    let brick = client.expect("Volume").unwrap();
    let values = codec::Decoder::new().decode(&brick.payload).unwrap().values;
    let level = exact.ladder().coarsest();
    let expected = exact.read_region(level, &level.shape(exact.shape()).full_region()).unwrap();
    for (got, want) in values.iter().zip(expected.iter()) {
        assert!(
            (got.is_nan() && want.is_nan()) || (got - want).abs() <= 2e-7 * want.abs().max(1.0),
            "{got} vs {want}: the converter's level is the same NaN-ignoring mean"
        );
    }
    drop(client);
    host.stop().unwrap();
}
