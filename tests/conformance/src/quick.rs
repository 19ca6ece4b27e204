//! The quick open of a big FITS cube, on a host started so that every FITS file counts as big
//! (`--estimate-above 0` on the C++ host, `--estimate-above-mib 0` on `cvol serve`; the suite's
//! `--quick-open` trait says so): FileSelect estimates, the coarsest level is exactly the
//! approximation or exactly the level (and says which), FileStatus turns exact with the
//! statistics of the whole file, and then the level is exact. An HDF5 file is described
//! exactly at once.

use std::time::{Duration, Instant};

use anyhow::{ensure, Context, Result};
use serde_json::{json, Value};

use crate::{Target, GALAXY, RADIO};

/// The coarsest level of `cube` as the host streams it now (reversible), and whether it said
/// approximate.
fn coarsest(client: &mut client::Client, reply: &Value) -> Result<(Vec<f32>, bool)> {
    client.send(&json!({"type": "Volume", "request_id": 41, "level": reply["coarsest"],
                        "binary": true, "codec": {"mode": "reversible"}}))?;
    let mut values = Vec::new();
    let mut flagged = Vec::new();
    loop {
        let frame = client.receive()?;
        match frame.json["type"].as_str() {
            Some("Volume") => {
                flagged.push(frame.json["approximate"] == true);
                values.extend(codec::Decoder::new().decode(&frame.payload)?.values);
            }
            Some("VolumeDone") => {
                let approximate =
                    frame.json["approximate"].as_bool().context("VolumeDone.approximate")?;
                ensure!(
                    flagged.iter().all(|&f| f == approximate),
                    "bricks flagged {flagged:?}, VolumeDone approximate = {approximate}"
                );
                return Ok((values, approximate));
            }
            _ => anyhow::bail!("unexpected {}", frame.json),
        }
    }
}

fn bitwise_equal(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

pub(crate) fn check_quick_open(host: &Target, data: &std::path::Path) -> Result<()> {
    let mut client = host.connect()?;
    client.expect("FileList")?;
    let reply = client.select(RADIO)?;
    let estimated = &reply["statistics"]["estimated"];
    ensure!(
        estimated.is_object(),
        "a FITS file on this host is estimated; got {}",
        reply["statistics"]
    );
    let cube = cube::Cube::open(data.join(RADIO))?;
    let planes = estimated["planes"].as_u64().context("estimated.planes")? as usize;
    ensure!(
        planes >= 1 && planes <= cube.shape().z && estimated["of_planes"] == cube.shape().z,
        "{estimated}"
    );
    let levels = reply["levels"].as_array().context("levels")?;
    ensure!(
        levels[..levels.len() - 1].iter().all(|l| l["approximate"] == false),
        "only the coarsest level may be approximate: {levels:?}"
    );
    let level = cube.ladder().coarsest();
    let whole = level.shape(cube.shape()).full_region();
    let exact = cube.read_region(level, &whole)?;
    let approximation = cube.approximate_region(level, &whole)?;
    let (values, approximate) = coarsest(&mut client, &reply)?;
    let expected = if approximate { &approximation } else { &exact };
    ensure!(
        bitwise_equal(&values, expected.as_slice().context("contiguous")?),
        "the coarsest level (approximate = {approximate}) is not what the cube gives"
    );
    let started = Instant::now();
    let status = loop {
        client.send(&json!({"type": "FileStatus", "request_id": 42}))?;
        let status = client.expect("FileStatus")?.json;
        ensure!(status["request_id"] == 42 && status["error"].is_null(), "{status}");
        if status["exact"] == true {
            break status;
        }
        ensure!(started.elapsed() < Duration::from_secs(60), "not exact within a minute: {status}");
        std::thread::sleep(Duration::from_millis(50));
    };
    let truth = cube.statistics()?;
    let statistics = &status["statistics"];
    ensure!(statistics["estimated"].is_null(), "{statistics}");
    ensure!(
        statistics["finite_count"] == truth.finite_count
            && statistics["nan_count"] == truth.nan_count,
        "FileStatus counts {statistics}, the cube's {} finite, {} NaN",
        truth.finite_count,
        truth.nan_count
    );
    let (values, approximate) = coarsest(&mut client, &reply)?;
    ensure!(!approximate, "approximate after FileStatus said exact");
    ensure!(bitwise_equal(&values, exact.as_slice().context("contiguous")?), "the exact level");
    let hdf5 = client.select(GALAXY)?;
    ensure!(hdf5["statistics"]["estimated"].is_null(), "an IDIA HDF5 file's statistics are stored");
    client.close();
    Ok(())
}
