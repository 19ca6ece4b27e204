//! What a host carries for the 3-D view beyond bricks and stills: a source finder's mask beside
//! a cube (`FileSelect` with `mask`, `Sources` as the cube crate measures it, a brick's labels
//! after its payload in a binary frame) and a `Movie` (a progress message per frame, then one
//! binary frame holding an MP4 file whose H.264 track has a sample per frame). The handlers are
//! the shared ones; what is checked is that a host forwards these frames whole, the movie's
//! large binary frame included.

use std::path::Path;

use anyhow::{ensure, Context, Result};
use serde_json::json;

use crate::{Target, RADIO};

/// The mask of the fixture's radio cube: its sources above 2σ, labels 3, 40 and 500 000.
pub const RADIO_MASK: &str = "radio_mask.fits";

/// Writes the mask beside the radio cube.
pub(crate) fn prepare(dir: &Path) -> Result<()> {
    let spec = cube::synthetic::CubeSpec::radio(cube::Shape3::new(130, 97, 70), 3);
    spec.write_mask_fits(&dir.join(RADIO_MASK), &spec.source_labels(&[3, 40, 500_000], 2.0), 32)?;
    Ok(())
}

pub(crate) fn check_sources_and_movie(host: &Target, data: &Path) -> Result<()> {
    let mut client = host.connect()?;
    client.expect("FileList")?;
    client.send(&json!({"type": "FileSelect", "file": RADIO, "mask": RADIO_MASK}))?;
    let selected = client.expect("BigFileDimensions")?;
    ensure!(selected.json["mask"]["file"] == RADIO_MASK, "{}", selected.json);

    client.send(&json!({"type": "Sources", "request_id": 4}))?;
    let reply = client.expect("Sources")?.json;
    let measured = cube::measure_sources(
        &cube::Cube::open(data.join(RADIO))?,
        &cube::Cube::open(data.join(RADIO_MASK))?,
        &|| false,
    )?
    .context("not stopped")?;
    let rows = reply["sources"].as_array().context("sources")?;
    ensure!(rows.len() == measured.sources.len() && rows.len() == 3, "{reply}");
    for (row, source) in rows.iter().zip(&measured.sources) {
        ensure!(row["id"] == source.id && row["voxels"] == source.voxels, "{row}");
        ensure!(row["world"].as_array().is_some_and(|w| w.len() == 3), "{row}");
    }

    client.send(&json!({"type": "Volume", "level": {"xy": 2, "z": 1}, "binary": true, "labels": true, "bricks": [0]}))?;
    let brick = client.expect("Volume")?;
    let bytes = brick.json["labels"]["bytes"].as_u64().context("labels.bytes")? as usize;
    ensure!(brick.binary && bytes < brick.payload.len(), "{}", brick.json);
    let dims = brick.json["dimensions"].as_array().context("dimensions")?;
    let count: usize = dims.iter().map(|d| d.as_u64().unwrap_or(0) as usize).product();
    let labels = codec::decode_labels(&brick.payload[brick.payload.len() - bytes..], count)?;
    ensure!(labels.iter().any(|&l| l != 0), "the first brick holds sources");
    client.expect("VolumeDone")?;

    let frames = 6;
    client.send(&json!({"type": "Movie", "request_id": 5, "orbit": 60, "frames": frames, "request": {
        "width": 96, "height": 64, "mask": {"dim": 0.2},
        "camera": {"position": [300, -100, 150], "focal_point": [64.5, 48, 34.5], "view_up": [0, 0, 1]},
        "transfer_function": {"colors": [[2, 0.2, 0.4, 1], [20, 1, 1, 1]], "opacity": [[2, 0], [20, 0.9]]}}}))?;
    let mut progress = Vec::new();
    let movie = loop {
        let frame = client.receive()?;
        match frame.json["type"].as_str() {
            Some("MovieProgress") => progress.push(frame.json["frame"].as_u64().unwrap_or(0)),
            Some("Movie") => break frame,
            _ => anyhow::bail!("a {} frame during a Movie", frame.json),
        }
    };
    ensure!(progress == (1..=frames).collect::<Vec<u64>>(), "progress {progress:?}");
    ensure!(movie.binary && movie.json["bytes"] == movie.payload.len(), "{}", movie.json);
    let mut reader = mp4::Mp4Reader::read_header(
        std::io::Cursor::new(&movie.payload),
        movie.payload.len() as u64,
    )
    .context("the Movie reply is an MP4 file")?;
    let track = reader.tracks().values().next().context("an MP4 track")?;
    ensure!(track.media_type()? == mp4::MediaType::H264, "the track is H.264");
    let (track_id, samples) = (track.track_id(), track.sample_count());
    ensure!(samples == frames as u32, "{samples} samples for {frames} frames");
    ensure!(
        reader.read_sample(track_id, 1)?.is_some_and(|s| s.is_sync),
        "the first frame is a key frame"
    );
    client.close();
    Ok(())
}
