//! The conformance suite: what any carta-volume host (the Rust `cvol serve`, the C++ host) must
//! do, checked over a real WebSocket against the cube, codec and renderer crates as oracles.
//!
//! [`prepare`] writes the fixture folder (synthetic cubes with noise, sources, NaN spaxels,
//! sizes that are not multiples of 4 or 64, a subfolder, a damaged file, a source finder's
//! mask); the host under test
//! serves that folder; [`run`] drives it by URL and reports each check. It talks to hosts
//! through the reference client (`crates/client`), which `cvol-bench` shares; nothing outside
//! the tests links this crate.

pub mod carta;
mod deflate;
pub mod faults;
mod host;
mod quick;
pub mod sources;
mod stills;
pub mod widget;

pub use client::{resident_bytes, Client, Frame, HostProcess};
pub use host::check_host;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, ensure, Context, Result};
use serde_json::{json, Value};

/// The cubes of the fixture folder, relative to it.
pub const RADIO: &str = "radio.fits";
/// A converted cube (pyramid stored) in a subfolder.
pub const GALAXY: &str = "sub/galaxy.hdf5";
/// A small cube.
pub const SMALL: &str = "small.fits";
/// A truncated FITS file.
pub const DAMAGED: &str = "damaged.fits";
/// A 4-D cube whose spectral axis is radio velocity (VRAD, m/s) with two Stokes planes, I then
/// Q: a host serves plane I by file id and keeps the axis as the file has it.
pub const STOKES_VRAD: &str = "stokes-vrad.fits";

/// Writes the fixture folder.
pub fn prepare(dir: &Path) -> Result<()> {
    use cube::fits_writer::FitsSpec;
    use cube::synthetic::CubeSpec;
    use cube::Shape3;
    std::fs::create_dir_all(dir.join("sub"))?;
    CubeSpec::radio(Shape3::new(130, 97, 70), 3)
        .write_fits(&dir.join(RADIO), FitsSpec::float32(vec![]))?;
    CubeSpec::radio(Shape3::new(67, 45, 11), 5)
        .write_fits(&dir.join(SMALL), FitsSpec::float32(vec![]))?;
    let galaxy_fits = dir.join("galaxy-source.fits.tmp");
    CubeSpec::disk_galaxy(Shape3::new(150, 141, 75), 9)
        .write_fits(&galaxy_fits, FitsSpec::float32(vec![]))?;
    cube::convert(&galaxy_fits, &dir.join(GALAXY), &cube::ConvertOptions::default())?;
    std::fs::remove_file(&galaxy_fits)?;
    write_stokes_vrad(&dir.join(STOKES_VRAD))?;
    let whole = std::fs::read(dir.join(SMALL))?;
    std::fs::write(dir.join(DAMAGED), &whole[..whole.len() / 2])?;
    std::fs::write(dir.join("notes.txt"), "not a cube\n")?;
    faults::prepare(dir)?;
    sources::prepare(dir)?;
    Ok(())
}

/// [`STOKES_VRAD`]: Stokes Q is −½ of I, so a host that served Q would show.
fn write_stokes_vrad(path: &Path) -> Result<()> {
    use cube::fits_writer::{FitsSpec, FitsWriter};
    use cube::HeaderValue;
    let spec = cube::synthetic::CubeSpec::radio(cube::Shape3::new(48, 40, 12), 13);
    let mut cards: Vec<(String, HeaderValue)> =
        spec.header_cards().into_iter().filter(|(key, _)| !key.ends_with('3')).collect();
    for (key, value) in [
        ("CTYPE3", HeaderValue::String("VRAD".into())),
        ("CRVAL3", HeaderValue::Float(1.5e5)),
        ("CDELT3", HeaderValue::Float(5.0e3)),
        ("CRPIX3", HeaderValue::Float(1.0)),
        ("CUNIT3", HeaderValue::String("m/s".into())),
        ("CTYPE4", HeaderValue::String("STOKES".into())),
        ("CRVAL4", HeaderValue::Float(1.0)),
        ("CDELT4", HeaderValue::Float(1.0)),
        ("CRPIX4", HeaderValue::Float(1.0)),
    ] {
        cards.push((key.into(), value));
    }
    let mut fits = FitsSpec::float32(vec![48, 40, 12, 2]);
    fits.cards = cards;
    let mut writer = FitsWriter::create(path, fits)?;
    for stokes_q in [false, true] {
        for channel in 0..12 {
            let mut plane = spec.channel(channel);
            if stokes_q {
                plane.iter_mut().for_each(|value| *value *= -0.5);
            }
            writer.write_values(&plane)?;
        }
    }
    writer.finish()?;
    Ok(())
}

/// What a host does beyond the protocol, which the suite must know to check it.
#[derive(Clone, Debug, Default)]
pub struct HostTraits {
    /// Sends nothing until asked: no FileList when a session opens (`list_on_connect` off, as
    /// inside CARTA). The suite then asks for the listing first on each connection.
    pub silent_on_connect: bool,
    /// Binary frames from clients are the host's own (CARTA's protobuf messages) and never
    /// reach the plugin: the bad-binary-frame check becomes "a binary frame gets no plugin
    /// reply".
    pub owns_binary_frames: bool,
    /// A token the host requires as `token=` in the URL, as CARTA does; the suite also checks
    /// that connections without it, or with another, are refused.
    pub token: Option<String>,
    /// More URL query for every connection, as is (`key=value&…`).
    pub query: Option<String>,
    /// The host counts every FITS file as big (estimated statistics, an approximate coarsest
    /// level until its exact pass is done): adds the quick-open check.
    pub quick_open: bool,
    /// The host exits by itself, with status 0, once no session has been open for this many
    /// seconds (CARTA's `--exit_timeout`, from a SIGALRM handler): the suite ends it that way,
    /// after a session with work under way closes, instead of with SIGTERM.
    pub exits_when_idle: Option<u64>,
    /// The host opens images with CARTA's OPEN_FILE and CLOSE_FILE (binary, protobuf) and
    /// registers them with the plugin under the client's `file_id`: adds the open-file check.
    pub opens_files: bool,
    /// The host closes a connection when a PING arrives this many seconds after its client's
    /// last other message (CARTA's `--idle_timeout`, checked on PING only): adds the
    /// idle-timeout check, that the plugin's requests count as messages.
    pub idle_timeout: Option<u64>,
}

/// A host under test: its URL (as it printed it) and its traits.
#[derive(Clone, Debug)]
pub struct Target {
    /// The `ws://` URL, without the query the traits add.
    pub url: String,
    /// What the host does beyond the protocol.
    pub traits: HostTraits,
}

impl Target {
    /// A host with the default traits (a plugin host that lists on connect, like `cvol serve`).
    pub fn plain(url: &str) -> Target {
        Target { url: url.to_string(), traits: HostTraits::default() }
    }

    /// The URL a client connects to: with the traits' query and token.
    pub fn session_url(&self) -> String {
        let mut query: Vec<String> = self.traits.query.iter().cloned().collect();
        query.extend(self.traits.token.iter().map(|token| format!("token={token}")));
        with_query(&self.url, &query.join("&"))
    }

    /// A session whose next frame is the root's FileList: the host's own on connect, or the
    /// reply to the suite's request when the host is silent until asked.
    pub fn connect(&self) -> Result<Client> {
        self.connect_waiting(Duration::from_secs(60))
    }

    /// As [`Target::connect`], with replies that may take up to `wait`.
    pub fn connect_waiting(&self, wait: Duration) -> Result<Client> {
        let mut client = Client::connect_waiting(&self.session_url(), wait)?;
        if self.traits.owns_binary_frames {
            client.pass_over_host_frames();
        }
        if self.traits.silent_on_connect {
            client.send(&json!({"type": "FileList"}))?;
        }
        Ok(client)
    }
}

/// `url` with `query` appended (nothing when it is empty).
fn with_query(url: &str, query: &str) -> String {
    match (query.is_empty(), url.contains('?')) {
        (true, _) => url.to_string(),
        (false, true) => format!("{url}&{query}"),
        (false, false) => format!("{}/?{query}", url.trim_end_matches('/')),
    }
}

/// One check's outcome.
pub struct Outcome {
    /// The check.
    pub name: &'static str,
    /// `None` when it passed.
    pub failure: Option<String>,
    /// How long it took.
    pub seconds: f64,
}

/// The level's voxels of a brick, read through the cube crate.
fn brick_values(cube: &cube::Cube, level: cube::Level, header: &Value) -> Result<Vec<f32>> {
    let origin: Vec<usize> = serde_json::from_value(header["origin"].clone())?;
    let dims: Vec<usize> = serde_json::from_value(header["dimensions"].clone())?;
    let region = cube::Region {
        start: [origin[0], origin[1], origin[2]],
        end: [origin[0] + dims[0], origin[1] + dims[1], origin[2] + dims[2]],
    };
    Ok(cube.read_region(level, &region)?.iter().copied().collect())
}

/// Receives a Volume stream and checks every brick against the file: the ids, shape and
/// origin of each, NaN positions exact, finite values within `tolerance`.
fn check_stream(
    client: &mut Client,
    cube: &cube::Cube,
    level: cube::Level,
    expected: &[u32],
    tolerance: f32,
    binary: bool,
) -> Result<()> {
    let grid = cube.grid(level)?;
    let mut seen = Vec::new();
    let mut decoder = codec::Decoder::new();
    loop {
        let frame = client.receive()?;
        match frame.json["type"].as_str() {
            Some("Volume") => {
                ensure!(
                    frame.binary == binary,
                    "brick frame binary = {}, asked {binary}",
                    frame.binary
                );
                let id = frame.json["brick"].as_u64().context("brick id")? as u32;
                let region = grid.region_of(cube::BrickId(id)).context("a brick past the end")?;
                let origin: Vec<usize> = serde_json::from_value(frame.json["origin"].clone())?;
                ensure!(
                    origin == region.start.to_vec(),
                    "brick {id}: origin {origin:?}, expected {:?}",
                    region.start
                );
                let decoded = if binary {
                    decoder.decode(&frame.payload)?
                } else {
                    let payload: codec::JsonPayload =
                        serde_json::from_value(frame.json["payload"].clone())?;
                    decoder.decode_payload(&codec::Payload::from_json(&payload)?)?
                };
                let expected_values = brick_values(cube, level, &frame.json)?;
                ensure!(
                    decoded.values.len() == expected_values.len(),
                    "brick {id}: {} voxels, expected {}",
                    decoded.values.len(),
                    expected_values.len()
                );
                for (index, (&got, &want)) in
                    decoded.values.iter().zip(&expected_values).enumerate()
                {
                    if want.is_nan() || got.is_nan() {
                        ensure!(
                            want.is_nan() && got.is_nan(),
                            "brick {id} voxel {index}: {got} vs {want} (NaN must be exact)"
                        );
                    } else {
                        ensure!(
                            (got - want).abs() <= tolerance,
                            "brick {id} voxel {index}: {got} vs {want}, beyond {tolerance}"
                        );
                    }
                }
                seen.push(id);
            }
            Some("VolumeDone") => {
                ensure!(
                    frame.json["bricks"].as_u64() == Some(expected.len() as u64),
                    "VolumeDone says {}, expected {}",
                    frame.json["bricks"],
                    expected.len()
                );
                break;
            }
            _ => bail!("unexpected frame in a Volume stream: {}", frame.json),
        }
    }
    let mut sorted = seen.clone();
    sorted.sort_unstable();
    let mut wanted = expected.to_vec();
    wanted.sort_unstable();
    ensure!(sorted == wanted, "bricks {seen:?}, expected {wanted:?}");
    Ok(())
}

pub(crate) fn image_request(width: u32, height: u32, format: &str, id: u64) -> Value {
    json!({
        "type": "Image", "request_id": id, "width": width, "height": height, "format": format,
        "quality": 92,
        "camera": {"position": [420.0, -260.0, 300.0], "focal_point": [64.5, 48.0, 34.5], "view_up": [0, 0, 1], "view_angle": 30},
        "transfer_function": {"colors": [[2, 0.1, 0.2, 0.8], [15, 0.4, 0.8, 1], [30, 1, 1, 1]], "opacity": [[2.5, 0], [30, 0.8]]},
        "background": [0.02, 0.02, 0.05]
    })
}

/// What the renderer crate draws for `request` on `cube` (the oracle of the Image checks).
pub(crate) fn local_render(cube: &cube::Cube, request: &Value) -> Result<render::Frame> {
    let request: render::ImageRequest = serde_json::from_value(request.clone())?;
    let shape = cube.shape();
    let scene = request.to_scene([shape.x as u64, shape.y as u64, shape.z as u64])?;
    let (xy, z) = render::choose_level(&scene, &cube.ladder().xy, &cube.ladder().z);
    let level = cube::Level::new(xy, z).context("level")?;
    let region = level.region_from_full(&cube::Region::from_crop(scene.crop.map(|v| v as usize)));
    let values = cube.read_region(level, &region)?;
    let volume = render::LevelVolume {
        values: values.view(),
        factors: level.factors().map(|f| f as u32),
        origin: region.start,
    };
    // The renderer the hosts choose on this machine (the CPU ray caster without a hardware GPU).
    let renderer = render::Renderer::shared(render::RendererChoice::Auto, 1 << 30)?;
    Ok(renderer.render(&scene, &volume, None, &render::Cancel::new())?.0)
}

/// What a check is given: the host, the folder it serves, and its process id when the suite
/// started it (the memory checks read its resident size).
pub struct CheckContext<'a> {
    /// The host under test.
    pub host: &'a Target,
    /// The folder [`prepare`] wrote, which the host serves.
    pub data: &'a Path,
    /// The host's process, when known.
    pub pid: Option<u32>,
}

/// One check of the suite.
pub struct Check {
    /// Its name on the command line and in CTest (`cvol-conformance --only SLUG`).
    pub slug: &'static str,
    /// What it checks, as the report says it.
    pub name: &'static str,
    run: fn(&CheckContext) -> Result<()>,
}

/// Every check that applies to a host with `traits`, in the order the suite runs them (the
/// last, `stop-while-busy`, stops the host and runs only where the suite started it).
pub fn checks(traits: &HostTraits) -> Vec<Check> {
    let mut checks = Vec::new();
    if traits.token.is_some() {
        checks.push(Check {
            slug: "token",
            name: "connections without the token are refused",
            run: |c| check_token(c.host, c.data),
        });
    }
    if traits.quick_open {
        checks.push(Check {
            slug: "quick-open",
            name: "a big FITS cube: estimates, approximate then exact coarsest level, FileStatus",
            run: |c| quick::check_quick_open(c.host, c.data),
        });
    }
    if traits.opens_files {
        checks.push(Check {
            slug: "open-file",
            name: "OPEN_FILE of a CASA image and a FITS file, served by file_id (bricks, still, world coordinates); CLOSE_FILE",
            run: |c| carta::check_open_file(c.host, c.data),
        });
        checks.push(Check {
            slug: "carta-page",
            name:
                "a CARTA-shaped page in Chromium: one socket, OPEN_FILE, proxy, a drag, the still",
            run: |c| carta::check_carta_page(c.host, c.data),
        });
        checks.push(Check {
            slug: "carta-widget",
            name: "VolumeView packed by npm in a React 17 / MobX 6 / webpack 5 app: OPEN_FILE, proxy, a drag, the still, the store following",
            run: |c| widget::check_carta_widget(c.host, c.data),
        });
    }
    if traits.idle_timeout.is_some() {
        checks.push(Check {
            slug: "idle-timeout",
            name: "CARTA's idle timeout: a 3-D-only client stays, a silent one is dropped",
            run: |c| carta::check_idle_timeout(c.host, c.host.traits.idle_timeout.unwrap_or(0)),
        });
    }
    checks.extend([
        Check {
            slug: "file-list",
            name: "connect lists the served folder",
            run: |c| check_file_list(c.host, c.data),
        },
        Check {
            slug: "file-select",
            name: "FileSelect describes the cube",
            run: |c| check_file_select(c.host, c.data),
        },
        Check {
            slug: "coarsest-volume",
            name: "full-cube Volume at the coarsest level",
            run: |c| check_coarsest_volume(c.host, c.data),
        },
        Check {
            slug: "cropped-volume",
            name: "cropped Volume at a finer level, binary frames",
            run: |c| check_cropped_volume(c.host, c.data),
        },
        Check {
            slug: "budget-and-ids",
            name: "Volume by voxel budget and explicit brick ids",
            run: |c| check_budget_and_ids(c.host, c.data),
        },
        Check {
            slug: "image",
            name: "Image matches the renderer (PNG and JPEG)",
            run: |c| check_image(c.host, c.data),
        },
        Check {
            slug: "burst",
            name: "a burst of Image requests: the last is answered",
            run: |c| check_burst(c.host, c.data),
        },
        Check {
            slug: "fair-frames",
            name: "a small frame beside another session's large one; the large one cancelled",
            run: |c| stills::check_fair_and_cancelled(c.host),
        },
        Check {
            slug: "closed-frame",
            name: "a closed session's frame in progress stops",
            run: |c| stills::check_closed_session_stops(c.host),
        },
        Check {
            slug: "progressive",
            name: "a progressive Image: preview, then the frame, unless superseded",
            run: |c| stills::check_progressive(c.host, c.data),
        },
        Check {
            slug: "frame-budget",
            name: "an Image past the cost budget is refused with limit_exceeded",
            run: |c| stills::check_cost_budget(c.host),
        },
        Check {
            slug: "bad-input",
            name: "bad input gets an Error and the session keeps working",
            run: |c| check_bad_input(c.host, c.data),
        },
        Check {
            slug: "sources-and-movie",
            name: "a mask beside the cube: Sources, a brick's labels, a Movie's progress and MP4 file",
            run: |c| sources::check_sources_and_movie(c.host, c.data),
        },
        Check {
            slug: "concurrent",
            name: "20 concurrent sessions stay independent",
            run: |c| check_concurrent(c.host, c.data),
        },
        Check {
            slug: "disconnect",
            name: "a client leaving mid-stream leaves the host healthy",
            run: |c| check_disconnect(c.host, c.data),
        },
        Check {
            slug: "deflate",
            name: "permessage-deflate: JSON compressed, payloads not",
            run: |c| deflate::check(c.host, c.data),
        },
    ]);
    checks.extend(faults::checks());
    checks.push(Check {
        slug: host::STOP_WHILE_BUSY,
        name: "stops cleanly on SIGTERM with a stream and a frame under way",
        run: |_| unreachable!("run by check_host, which owns the host process"),
    });
    checks
}

/// Runs the checks named in `only` (all when empty) except the stop, against `host` serving
/// `data`; fails on a name no check has.
pub fn run(host: &Target, data: &Path, pid: Option<u32>, only: &[String]) -> Result<Vec<Outcome>> {
    let all = checks(&host.traits);
    for slug in only {
        ensure!(all.iter().any(|c| c.slug == slug), "no check is called {slug:?}");
    }
    let context = CheckContext { host, data, pid };
    Ok(all
        .into_iter()
        .filter(|check| check.slug != host::STOP_WHILE_BUSY)
        .filter(|check| only.is_empty() || only.iter().any(|slug| slug == check.slug))
        .map(|check| {
            let started = Instant::now();
            let failure = (check.run)(&context).err().map(|e| format!("{e:#}"));
            Outcome { name: check.name, failure, seconds: started.elapsed().as_secs_f64() }
        })
        .collect())
}

fn check_token(host: &Target, _data: &Path) -> Result<()> {
    let token = host.traits.token.as_deref().context("no token")?;
    let query: Vec<String> = host.traits.query.iter().cloned().collect();
    let without = with_query(&host.url, &query.join("&"));
    let mut wrong = query.clone();
    wrong.push(format!("token={token}x"));
    for url in [without, with_query(&host.url, &wrong.join("&"))] {
        ensure!(tungstenite::connect(&url).is_err(), "{url} was let in");
    }
    host.connect()?.expect("FileList")?;
    Ok(())
}

fn check_file_list(host: &Target, data: &Path) -> Result<()> {
    if host.traits.silent_on_connect {
        // Nothing unasked: the first frame is the reply to the first request.
        let mut client = Client::connect(&host.session_url())?;
        client.send(&json!({"type": "FileList", "request_id": 1}))?;
        let first = client.receive()?.json;
        ensure!(first["request_id"] == 1, "a frame before the first reply: {first:.300}");
    }
    let mut client = host.connect()?;
    let first = client.receive()?.json;
    ensure!(first["type"] == "FileList", "the first message is not FileList: {first}");
    let names: Vec<&str> = first["entries"]
        .as_array()
        .context("entries")?
        .iter()
        .filter_map(|e| e["name"].as_str())
        .collect();
    ensure!(
        names == ["faults", "sub", DAMAGED, RADIO, sources::RADIO_MASK, SMALL, STOKES_VRAD],
        "root entries {names:?}"
    );
    let radio = first["entries"].as_array().unwrap().iter().find(|e| e["name"] == RADIO).unwrap();
    ensure!(radio["format"] == "fits" && radio["kind"] == "file", "{radio}");
    ensure!(
        radio["size"].as_u64() == Some(std::fs::metadata(data.join(RADIO))?.len()),
        "size {radio}"
    );
    client.send(&json!({"type": "FileList", "directory": "sub", "request_id": 5}))?;
    let sub = client.expect("FileList")?.json;
    ensure!(sub["request_id"] == 5 && sub["directory"] == "sub", "{sub}");
    ensure!(
        sub["entries"][0]["name"] == "galaxy.hdf5" && sub["entries"][0]["format"] == "hdf5",
        "{sub}"
    );
    client.close();
    Ok(())
}

fn check_file_select(host: &Target, data: &Path) -> Result<()> {
    let mut client = host.connect()?;
    client.expect("FileList")?;
    for file in [RADIO, GALAXY] {
        let reply = client.select(file)?;
        let cube = cube::Cube::open(data.join(file))?;
        ensure!(reply["request_id"] == 1 && reply["file"] == file, "{reply:.300}");
        ensure!(
            reply["dimensions"] == json!(cube.shape().to_array()),
            "dimensions {}",
            reply["dimensions"]
        );
        ensure!(reply["brick_size"] == 64, "brick_size");
        let levels = reply["levels"].as_array().context("levels")?;
        let expected = cube.levels();
        ensure!(
            levels.len() == expected.len(),
            "{} levels, expected {}",
            levels.len(),
            expected.len()
        );
        for (got, want) in levels.iter().zip(&expected) {
            ensure!(got["xy"] == want.level.xy && got["z"] == want.level.z, "level {got}");
            ensure!(
                got["dimensions"] == json!(want.dimensions) && got["bricks"] == json!(want.bricks),
                "level {got}"
            );
        }
        let coarsest = cube.ladder().coarsest();
        ensure!(
            reply["coarsest"] == json!({"xy": coarsest.xy, "z": coarsest.z}),
            "coarsest {}",
            reply["coarsest"]
        );
        let stats = cube.statistics()?;
        ensure!(
            reply["statistics"]["nan_count"] == stats.nan_count
                && reply["statistics"]["finite_count"] == stats.finite_count,
            "statistics {}",
            reply["statistics"]
        );
        ensure!(
            reply["statistics"]["histogram"]["counts"].as_array().is_some_and(|c| !c.is_empty()),
            "no histogram"
        );
        ensure!(reply["axes"].is_object(), "no axes");
    }
    client.close();
    Ok(())
}

fn check_coarsest_volume(host: &Target, data: &Path) -> Result<()> {
    let mut client = host.connect()?;
    client.expect("FileList")?;
    for file in [RADIO, GALAXY] {
        let reply = client.select(file)?;
        let cube = cube::Cube::open(data.join(file))?;
        let coarsest = cube.ladder().coarsest();
        client.send(&json!({"type": "Volume", "request_id": 3, "level": reply["coarsest"], "codec": {"mode": "accuracy", "value": 0.01}}))?;
        let all: Vec<u32> = (0..cube.grid(coarsest)?.brick_count() as u32).collect();
        check_stream(&mut client, &cube, coarsest, &all, 0.01, false)
            .with_context(|| file.to_string())?;
    }
    client.close();
    Ok(())
}

fn check_cropped_volume(host: &Target, data: &Path) -> Result<()> {
    let mut client = host.connect()?;
    client.expect("FileList")?;
    client.select(RADIO)?;
    let cube = cube::Cube::open(data.join(RADIO))?;
    let crop = [70usize, 129, 0, 60, 3, 50];
    for (xy, z) in [(1, 1), (2, 1)] {
        let level = cube::Level::new(xy, z).unwrap();
        client.send(&json!({"type": "Volume", "request_id": 4, "crop": crop, "level": {"xy": xy, "z": z}, "binary": true, "codec": {"mode": "reversible"}}))?;
        let expected: Vec<u32> = cube
            .bricks_for_crop(level, &cube::Region::from_crop(crop))?
            .iter()
            .map(|b| b.0)
            .collect();
        ensure!(
            expected.len() > 1 && expected.len() < cube.grid(level)?.brick_count(),
            "the crop should select some bricks only"
        );
        check_stream(&mut client, &cube, level, &expected, 0.0, true)?;
    }
    client.close();
    Ok(())
}

fn check_budget_and_ids(host: &Target, data: &Path) -> Result<()> {
    let mut client = host.connect()?;
    client.expect("FileList")?;
    client.select(GALAXY)?;
    let cube = cube::Cube::open(data.join(GALAXY))?;
    let budget = 200_000u64;
    client.send(&json!({"type": "Volume", "request_id": 6, "budget_voxels": budget, "codec": {"mode": "accuracy_sigma", "value": 0.5}}))?;
    let first = client.expect("Volume")?.json;
    let (xy, z) = (
        first["level"]["xy"].as_u64().unwrap() as u32,
        first["level"]["z"].as_u64().unwrap() as u32,
    );
    let shape = cube::Level::new(xy, z).unwrap().shape(cube.shape());
    ensure!(
        shape.voxel_count() as u64 <= budget,
        "level ({xy}, {z}) has {} voxels > {budget}",
        shape.voxel_count()
    );
    let finer = cube
        .ladder()
        .levels()
        .into_iter()
        .filter(|l| l.shape(cube.shape()).voxel_count() as u64 <= budget)
        .map(|l| l.shape(cube.shape()).voxel_count())
        .max()
        .unwrap();
    ensure!(shape.voxel_count() == finer, "level ({xy}, {z}) is not the finest within the budget");
    client.expect("VolumeDone")?;
    let level = cube::Level::new(1, 1).unwrap();
    let last = cube.grid(level)?.brick_count() as u32 - 1;
    client.send(&json!({"type": "Volume", "request_id": 7, "level": {"xy": 1, "z": 1}, "bricks": [last, 0], "codec": {"mode": "reversible"}}))?;
    check_stream(&mut client, &cube, level, &[0, last], 0.0, false)?;
    client.close();
    Ok(())
}

fn check_image(host: &Target, data: &Path) -> Result<()> {
    let mut client = host.connect()?;
    client.expect("FileList")?;
    client.select(RADIO)?;
    let cube = cube::Cube::open(data.join(RADIO))?;
    let png = image_request(160, 120, "png", 8);
    client.send(&png)?;
    let reply = client.expect("Image")?;
    ensure!(reply.json["request_id"] == 8 && reply.json["format"] == "png", "{}", reply.json);
    let data_b64 = reply.json["data"].as_str().context("data")?;
    use base64::Engine;
    let bytes = base64::engine::general_purpose::STANDARD.decode(data_b64)?;
    let got = render::encode::decode(&bytes)?;
    let expected = local_render(&cube, &png)?;
    ensure!((got.width, got.height) == (160, 120), "size {}×{}", got.width, got.height);
    let psnr = render::psnr(&got, &expected);
    ensure!(psnr >= 60.0, "PNG against the renderer: {psnr:.1} dB");
    ensure!(got.rgba.chunks(4).any(|p| p[0] > 60), "the frame shows nothing");
    let mut jpeg = image_request(203, 97, "jpeg", 9);
    jpeg["binary"] = json!(true);
    client.send(&jpeg)?;
    let reply = client.expect("Image")?;
    ensure!(
        reply.binary && reply.json["format"] == "jpeg" && reply.json["width"] == 203,
        "{}",
        reply.json
    );
    ensure!(reply.payload.starts_with(&[0xFF, 0xD8]), "not a JPEG");
    let got = render::encode::decode(&reply.payload)?;
    jpeg.as_object_mut().unwrap().remove("binary");
    let expected = local_render(&cube, &jpeg)?;
    ensure!((got.width, got.height) == (203, 97), "JPEG size {}×{}", got.width, got.height);
    let psnr = render::psnr(&got, &expected);
    ensure!(psnr >= 32.0, "JPEG against the renderer: {psnr:.1} dB");
    for key in ["upload_ms", "render_ms", "readback_ms", "encode_ms"] {
        ensure!(reply.json["timings"][key].is_number(), "timings lack {key}");
    }
    client.close();
    Ok(())
}

fn check_burst(host: &Target, _data: &Path) -> Result<()> {
    let mut client = host.connect()?;
    client.expect("FileList")?;
    client.select(RADIO)?;
    for id in 20..30 {
        client.send(&image_request(320, 240, "jpeg", id))?;
    }
    let mut answered = Vec::new();
    while answered.last() != Some(&29) {
        let frame = client.expect("Image")?;
        answered.push(frame.json["request_id"].as_u64().context("id")?);
    }
    ensure!(answered.windows(2).all(|w| w[0] < w[1]), "frames out of order: {answered:?}");
    ensure!(answered.len() < 10, "every frame of the burst was rendered: {answered:?}");
    // Nothing after the last one.
    client.send(&json!({"type": "FileList", "request_id": 31}))?;
    let next = client.receive()?.json;
    ensure!(next["type"] == "FileList", "a stale frame arrived after the last: {next:.200}");
    client.close();
    Ok(())
}

fn check_bad_input(host: &Target, data: &Path) -> Result<()> {
    let mut client = host.connect()?;
    client.expect("FileList")?;
    let volume_before = json!({"type": "Volume", "request_id": 40, "level": {"xy": 1, "z": 1}});
    client.send(&volume_before)?;
    let error = client.expect_error("no_file_selected")?;
    ensure!(error["request_id"] == 40 && error["request_type"] == "Volume", "{error}");
    client.send_text("{not json")?;
    client.expect_error("bad_json")?;
    client.send_text("[1, 2]")?;
    client.expect_error("bad_json")?;
    client.send(&json!({"type": "Teleport", "request_id": 41}))?;
    ensure!(client.expect_error("unknown_type")?["request_id"] == 41, "id not echoed");
    client.send(&json!({"type": "FileSelect", "request_id": 42}))?;
    client.expect_error("bad_field")?;
    client.send(&json!({"type": "FileSelect", "file": 5}))?;
    client.expect_error("bad_field")?;
    for name in
        ["missing.fits", "../radio.fits", "/etc/passwd", "sub/../../etc/passwd", "notes.txt"]
    {
        client.send(&json!({"type": "FileSelect", "file": name}))?;
        let code = if name == "notes.txt" { "bad_file" } else { "unknown_file" };
        let error = client.expect_error(code).with_context(|| name.to_string())?;
        ensure!(
            !error["message"].as_str().unwrap().contains(data.to_str().unwrap()),
            "the message reveals the root: {error}"
        );
    }
    client.send(&json!({"type": "FileSelect", "file": DAMAGED}))?;
    let error = client.expect_error("bad_file")?;
    ensure!(
        error["message"].as_str().unwrap().contains(DAMAGED),
        "the message does not name the file: {error}"
    );
    client.send(&json!({"type": "FileList", "directory": ".."}))?;
    client.expect_error("unknown_file")?;
    client.select(RADIO)?;
    let bad_volumes = [
        (json!({"type": "Volume", "level": {"xy": 3, "z": 1}}), "unknown_level"),
        (json!({"type": "Volume", "level": {"xy": 1024, "z": 1}}), "unknown_level"),
        (
            json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "crop": [0, 131, 0, 97, 0, 70]}),
            "bad_crop",
        ),
        (
            json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "crop": [5, 5, 0, 97, 0, 70]}),
            "bad_crop",
        ),
        (
            json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "bricks": [0, 9999]}),
            "unknown_brick",
        ),
        (json!({"type": "Volume"}), "bad_field"),
        (
            json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "codec": {"mode": "precision", "value": 99}}),
            "bad_field",
        ),
        (json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "colour": "red"}), "bad_field"),
        (json!({"type": "Volume", "budget_voxels": 3}), "limit_exceeded"),
    ];
    for (request, code) in &bad_volumes {
        client.send(request)?;
        client.expect_error(code).with_context(|| request.to_string())?;
    }
    let mut zero = image_request(0, 10, "jpeg", 50);
    client.send(&zero)?;
    client.expect_error("bad_field")?;
    zero = image_request(100, 100, "jpeg", 51);
    zero["camera"]["view_up"] = json!([0.0, 0.0, 0.0]);
    client.send(&zero)?;
    client.expect_error("bad_field")?;
    let mut parallel_up = image_request(100, 100, "jpeg", 52);
    parallel_up["camera"]["view_up"] = json!([420.0 - 64.5, -260.0 - 48.0, 300.0 - 34.5]);
    client.send(&parallel_up)?;
    client.expect_error("bad_field")?;
    let mut unsorted = image_request(100, 100, "jpeg", 53);
    unsorted["transfer_function"]["opacity"] = json!([[30, 0.8], [2.5, 0]]);
    client.send(&unsorted)?;
    client.expect_error("bad_field")?;
    client.send(&image_request(100_000, 100_000, "jpeg", 54))?;
    client.expect_error("bad_field")?;
    client.send_binary(vec![1, 2, 3])?;
    if host.traits.owns_binary_frames {
        // The host's, not the plugin's (CARTA drops one shorter than its 8-byte header).
        client.send(&json!({"type": "FileList", "request_id": 43}))?;
        let next = client.receive()?.json;
        ensure!(next["request_id"] == 43, "the plugin answered a binary frame: {next:.300}");
        // CARTA's REGISTER_VIEWER (event type 1, ICD 28, request id 7, empty body) is the
        // host's too, answered by its REGISTER_VIEWER_ACK: event type 18, the same request id.
        let mut register = vec![1u8, 0, 28, 0];
        register.extend_from_slice(&7u32.to_le_bytes());
        client.send_binary(register)?;
        let ack = client.receive_raw_binary()?;
        ensure!(ack.len() >= 8, "a {}-byte answer to REGISTER_VIEWER", ack.len());
        let (event, request) = (
            u16::from_le_bytes([ack[0], ack[1]]),
            u32::from_le_bytes([ack[4], ack[5], ack[6], ack[7]]),
        );
        ensure!(
            (event, request) == (18, 7),
            "REGISTER_VIEWER answered with event type {event}, request id {request}: \
             CARTA's REGISTER_VIEWER_ACK is type 18 with the request's id"
        );
    } else {
        client.expect_error("bad_json")?;
    }
    client
        .send_text(&format!("{{\"type\": \"FileList\", \"pad\": \"{}\"}}", "x".repeat(2 << 20)))?;
    client.expect_error("too_large")?;
    // Still working.
    client.send(&json!({"type": "Volume", "request_id": 60, "budget_voxels": 50_000}))?;
    let done = client.expect("VolumeDone")?.json;
    ensure!(done["request_id"] == 60, "{done}");
    client.send(&image_request(64, 48, "png", 61))?;
    ensure!(client.expect("Image")?.json["request_id"] == 61, "no image after the errors");
    client.close();
    Ok(())
}

fn check_concurrent(host: &Target, data: &Path) -> Result<()> {
    let files = [RADIO, GALAXY, SMALL];
    let handles: Vec<_> = (0..20)
        .map(|index| {
            let host = host.clone();
            let data = data.to_path_buf();
            std::thread::spawn(move || -> Result<()> {
                let file = files[index % files.len()];
                let mut client = host.connect()?;
                client.expect("FileList")?;
                let reply = client.select(file)?;
                let cube = cube::Cube::open(data.join(file))?;
                ensure!(reply["dimensions"] == json!(cube.shape().to_array()), "session {index}: dimensions of another file");
                let coarsest = cube.ladder().coarsest();
                client.send(&json!({"type": "Volume", "request_id": index, "level": reply["coarsest"], "codec": {"mode": "reversible"}, "binary": index % 2 == 0}))?;
                let all: Vec<u32> = (0..cube.grid(coarsest)?.brick_count() as u32).collect();
                check_stream(&mut client, &cube, coarsest, &all, 0.0, index % 2 == 0).with_context(|| format!("session {index} ({file})"))?;
                client.close();
                Ok(())
            })
        })
        .collect();
    for handle in handles {
        handle.join().map_err(|_| anyhow!("a session thread panicked"))??;
    }
    Ok(())
}

fn check_disconnect(host: &Target, data: &Path) -> Result<()> {
    for _ in 0..3 {
        let mut client = host.connect()?;
        client.expect("FileList")?;
        client.select(RADIO)?;
        client.send(
            &json!({"type": "Volume", "level": {"xy": 1, "z": 1}, "codec": {"mode": "reversible"}}),
        )?;
        client.send(&image_request(640, 480, "jpeg", 70))?;
        client.expect("Volume")?;
        drop(client);
    }
    check_coarsest_volume(host, data)
}

/// Prints the outcomes; true when all passed.
pub fn report(outcomes: &[Outcome]) -> bool {
    for outcome in outcomes {
        match &outcome.failure {
            None => println!("PASS  {:<55} {:>6.2} s", outcome.name, outcome.seconds),
            Some(why) => {
                println!("FAIL  {:<55} {:>6.2} s\n      {why}", outcome.name, outcome.seconds)
            }
        }
    }
    let failed = outcomes.iter().filter(|o| o.failure.is_some()).count();
    println!("{} checks, {failed} failed", outcomes.len());
    failed == 0
}

/// Where a test binary may write the fixture folder.
pub fn fixture_dir(base: &Path) -> PathBuf {
    base.join("conformance-data")
}
