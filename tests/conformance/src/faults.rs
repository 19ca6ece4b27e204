//! Faults over real sockets: a client that vanishes mid-stream (TCP reset with bricks and a
//! frame in flight), a client that reads at about 100 KB/s, a cube truncated and then replaced
//! while sessions stream from it, and a short soak with malformed and out-of-range requests
//! mixed in. With the host's process id, its memory is measured too (`/proc/PID/status`).
//!
//! The checks use their own cubes under `faults/` (written by [`prepare`]) so that nothing
//! they do to a file touches the other checks.

use std::io::Read;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{bail, ensure, Context, Result};
use serde_json::{json, Value};

use crate::{Client, Target};

/// 200³ voxels: 4 × 4 × 4 = 64 bricks at full resolution, 32 MB of float32.
pub const STREAMED: &str = "faults/stream.fits";
/// Copied from [`STREAMED`] by the truncation check, then truncated and replaced.
const CHANGING: &str = "faults/changing.fits";

/// Writes the fault checks' cube.
pub fn prepare(dir: &Path) -> Result<()> {
    use cube::fits_writer::FitsSpec;
    std::fs::create_dir_all(dir.join("faults"))?;
    cube::synthetic::CubeSpec::radio(cube::Shape3::new(200, 200, 200), 17)
        .write_fits(&dir.join(STREAMED), FitsSpec::float32(vec![]))?;
    Ok(())
}

pub use client::resident_bytes;

fn full_stream_request(id: u64) -> Value {
    client::requests::full_resolution_reversible(id)
}

fn frame_request(id: u64) -> Value {
    json!({
        "type": "Image", "request_id": id, "width": 1024, "height": 1024, "binary": true,
        "camera": {"position": [600, -400, 450], "focal_point": [100, 100, 100], "view_up": [0, 0, 1], "view_angle": 30},
        "transfer_function": {"colors": [[0, 0, 0, 1], [20, 1, 1, 1]], "opacity": [[1, 0], [20, 0.8]]}
    })
}

/// Reads one whole stream of [`STREAMED`] at full speed, on a new connection.
fn whole_stream(host: &Target) -> Result<()> {
    let mut client = host.connect()?;
    client.expect("FileList")?;
    client.select(STREAMED)?;
    client.send(&full_stream_request(2))?;
    client.expect("VolumeDone")?;
    client.close();
    Ok(())
}

/// A connection that ends with a TCP reset (SO_LINGER 0), as when a browser tab is killed.
fn reset(client: Client) -> Result<()> {
    let socket = client.tcp()?;
    let linger = libc::linger { l_onoff: 1, l_linger: 0 };
    use std::os::fd::AsRawFd;
    // SAFETY: setsockopt on our own open socket with a correctly sized option.
    unsafe {
        libc::setsockopt(
            socket.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_LINGER,
            (&linger as *const libc::linger).cast(),
            std::mem::size_of::<libc::linger>() as libc::socklen_t,
        );
    }
    drop(client);
    drop(socket);
    Ok(())
}

fn vanishing_clients(host: &Target, pid: Option<u32>) -> Result<()> {
    // Warm: the brick cache and the renderer hold what the rounds will ask for.
    whole_stream(host)?;
    let mut after_warm_up = None;
    let rounds = 6;
    for round in 0..rounds {
        let mut client = host.connect()?;
        client.expect("FileList")?;
        client.select(STREAMED)?;
        client.send(&full_stream_request(2))?;
        client.send(&frame_request(3))?;
        client.expect("Volume")?;
        reset(client)?;
        if round == 0 {
            std::thread::sleep(Duration::from_millis(500));
            after_warm_up = pid.map(resident_bytes).transpose()?;
        }
    }
    // The host is healthy: a new session is answered in full.
    whole_stream(host)?;
    if let (Some(pid), Some(before)) = (pid, after_warm_up) {
        std::thread::sleep(Duration::from_millis(500));
        let after = resident_bytes(pid)?;
        let grown = after.saturating_sub(before) as f64 / (1 << 20) as f64;
        println!(
            "      vanishing clients: host RSS {} → {} MiB after {} more resets",
            before >> 20,
            after >> 20,
            rounds - 1
        );
        // Each abandoned session had up to 8 MiB in transit and a 4 MiB frame: kept, that would
        // be 60 MiB over the rounds; the allocator's own slack stays well under half of it.
        ensure!(grown < 24.0, "the host grew by {grown:.1} MiB over {} reset sessions", rounds - 1);
    }
    Ok(())
}

/// The median time of ten small Volume requests on a new session.
fn another_session_volume_median(host: &Target) -> Result<Duration> {
    let mut times = Vec::new();
    let mut client = host.connect()?;
    client.expect("FileList")?;
    client.select(crate::SMALL)?;
    for id in 0..10u64 {
        let started = Instant::now();
        client.send(
            &json!({"type": "Volume", "request_id": id, "budget_voxels": 40000, "binary": true}),
        )?;
        client.expect("VolumeDone")?;
        times.push(started.elapsed());
    }
    times.sort();
    Ok(times[times.len() / 2])
}

fn slow_reader(host: &Target, pid: Option<u32>) -> Result<()> {
    whole_stream(host)?;
    // Beside nothing, then beside the slow reader: printed, not asserted (timing is a
    // benchmark's business on a noisy machine).
    let alone = another_session_volume_median(host)?;
    let before = pid.map(resident_bytes).transpose()?;
    let mut client = host.connect()?;
    client.expect("FileList")?;
    client.select(STREAMED)?;
    client.send(&full_stream_request(2))?;
    // Reads raw bytes at about 100 KB/s for 6 s, without parsing (the frames do not matter);
    // meanwhile another session must be answered as usual.
    let mut socket = client.tcp()?;
    let other = std::thread::spawn({
        let host = host.clone();
        move || another_session_volume_median(&host)
    });
    let started = Instant::now();
    let mut peak = 0u64;
    let mut received = 0usize;
    let mut buffer = vec![0u8; 10_000];
    while started.elapsed() < Duration::from_secs(6) {
        received += socket.read(&mut buffer)?;
        if let Some(pid) = pid {
            peak = peak.max(resident_bytes(pid)?);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let median = other.join().map_err(|_| anyhow::anyhow!("the other session panicked"))??;
    println!(
        "      slow reader: {} KB in 6 s; another session's Volume median {:.1} ms meanwhile, \
         {:.1} ms before it",
        received / 1000,
        median.as_secs_f64() * 1e3,
        alone.as_secs_f64() * 1e3
    );
    drop(socket);
    drop(client);
    if let (Some(before), true) = (before, peak > 0) {
        let grown = peak.saturating_sub(before) as f64 / (1 << 20) as f64;
        println!(
            "      slow reader: host RSS {} MiB, peak {} MiB while it read",
            before >> 20,
            peak >> 20
        );
        // The send window is 8 MiB; the stream's 32 MB must not pile up in the host.
        ensure!(grown < 24.0, "the host grew by {grown:.1} MiB for one slow reader");
    }
    whole_stream(host)
}

fn changing_file(host: &Target, data: &Path) -> Result<()> {
    let changing = data.join(CHANGING);
    std::fs::copy(data.join(STREAMED), &changing)?;
    let mut reader = host.connect()?;
    reader.expect("FileList")?;
    reader.select(CHANGING)?;
    // An unrelated session on another file, before and after.
    let mut bystander = host.connect()?;
    bystander.expect("FileList")?;
    bystander.select(crate::RADIO)?;

    reader.send(&full_stream_request(2))?;
    reader.expect("Volume")?;
    // Truncated to the header and a few planes while the stream reads from it.
    let length = std::fs::metadata(&changing)?.len();
    std::fs::OpenOptions::new().write(true).open(&changing)?.set_len(length / 10)?;
    let mut error = None;
    for _ in 0..100 {
        let frame = reader.receive()?;
        match frame.json["type"].as_str() {
            Some("Volume") => continue,
            Some("Error") => {
                error = Some(frame.json);
                break;
            }
            Some("VolumeDone") => bail!("the stream finished although its file was truncated"),
            _ => bail!("unexpected {}", frame.json),
        }
    }
    let error = error.context("no Error after the file was truncated")?;
    let message = error["message"].as_str().unwrap_or("");
    ensure!(error["request_id"] == 2, "the Error answers the stream: {error}");
    ensure!(message.contains("changing.fits"), "the Error names the file: {error}");
    ensure!(
        !message.contains(&*data.to_string_lossy()),
        "the Error reveals the served path: {error}"
    );
    // The session goes on: a new FileSelect of the truncated file says what is wrong.
    reader.send(&json!({"type": "FileSelect", "file": CHANGING, "request_id": 3}))?;
    let refused = reader.expect_error("bad_file")?;
    ensure!(refused["message"].as_str().unwrap_or("").contains("truncated"), "{refused}");
    // Replaced by another cube under the same name: the next FileSelect sees the new file.
    let replacement = data.join("faults/replacement.tmp");
    cube::synthetic::CubeSpec::radio(cube::Shape3::new(40, 30, 20), 5)
        .write_fits(&replacement, cube::fits_writer::FitsSpec::float32(vec![]))?;
    std::fs::rename(&replacement, &changing)?;
    reader.send(&json!({"type": "FileSelect", "file": CHANGING, "request_id": 4}))?;
    let reply = reader.expect("BigFileDimensions")?.json;
    ensure!(reply["dimensions"] == json!([40, 30, 20]), "the replaced file is served: {reply}");
    reader.send(
        &json!({"type": "Volume", "request_id": 5, "level": reply["coarsest"], "binary": true}),
    )?;
    reader.expect("VolumeDone")?;
    // The bystander never noticed.
    bystander.send(
        &json!({"type": "Volume", "request_id": 6, "level": {"xy": 1, "z": 1}, "binary": true}),
    )?;
    bystander.expect("VolumeDone")?;
    reader.close();
    bystander.close();
    std::fs::remove_file(&changing)?;
    Ok(())
}

/// The requests of the soak: valid ones and, one in ten, malformed or out of range.
fn soak_request(index: u64) -> (Value, Option<&'static str>) {
    if index % 10 == 9 {
        let (request, code) = client::malformed_request(index / 10, index);
        return (request, Some(code));
    }
    let request = match index % 3 {
        0 => {
            json!({"type": "Volume", "request_id": index, "budget_voxels": 100000, "binary": true})
        }
        1 => json!({
            "type": "Image", "request_id": index, "width": 128, "height": 96, "binary": true,
            "camera": {"position": [420, -260, 300], "focal_point": [65, 48, 35], "view_up": [0, 0, 1], "view_angle": 30},
            "transfer_function": {"colors": [[0, 0, 0, 1], [20, 1, 1, 1]], "opacity": [[1, 0], [20, 0.8]]}
        }),
        _ => json!({"type": "FileList", "request_id": index}),
    };
    (request, None)
}

/// One soak session: `requests` requests one after another, each answered by exactly one
/// final reply (its result or the Error its fault calls for). Returns how many were bad.
pub fn soak_session(host: &Target, requests: u64, seed: u64) -> Result<u64> {
    let mut client = host.connect()?;
    client.expect("FileList")?;
    client.select(crate::RADIO)?;
    let mut bad = 0;
    for step in 0..requests {
        let index = seed * 1_000_000 + step;
        let (request, fault) = soak_request(index);
        client.send(&request)?;
        if fault.is_some() {
            bad += 1;
        }
        let final_type = match request["type"].as_str() {
            Some("Volume") => "VolumeDone",
            Some("Image") => "Image",
            _ => "FileList",
        };
        loop {
            let frame = client.receive()?;
            let kind = frame.json["type"].as_str().unwrap_or("");
            if kind == "Volume" {
                continue;
            }
            ensure!(frame.json["request_id"] == index, "reply to another request: {}", frame.json);
            match fault {
                Some(code) => ensure!(
                    kind == "Error" && frame.json["code"] == code,
                    "request {request} got {}",
                    frame.json
                ),
                None => ensure!(kind == final_type, "request {request} got {}", frame.json),
            }
            break;
        }
    }
    client.close();
    Ok(bad)
}

fn short_soak(host: &Target) -> Result<()> {
    let handles: Vec<_> = (0..8u64)
        .map(|seed| {
            let host = host.clone();
            std::thread::spawn(move || soak_session(&host, 40, seed + 1))
        })
        .collect();
    let mut bad = 0;
    for handle in handles {
        bad += handle.join().map_err(|_| anyhow::anyhow!("a soak session panicked"))??;
    }
    ensure!(bad > 0, "the soak sent no bad request");
    Ok(())
}

/// The fault checks, for [`crate::checks`].
pub(crate) fn checks() -> Vec<crate::Check> {
    vec![
        crate::Check {
            slug: "vanishing-clients",
            name: "clients reset mid-stream: host healthy, memory released",
            run: |c| vanishing_clients(c.host, c.pid),
        },
        crate::Check {
            slug: "slow-reader",
            name: "a 100 KB/s reader: host memory within the window",
            run: |c| slow_reader(c.host, c.pid),
        },
        crate::Check {
            slug: "changing-file",
            name: "a file truncated, then replaced, while streamed",
            run: |c| changing_file(c.host, c.data),
        },
        crate::Check {
            slug: "short-soak",
            name: "8 sessions × 40 requests, a tenth of them bad",
            run: |c| short_soak(c.host),
        },
    ]
}
