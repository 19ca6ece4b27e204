//! Movies: frames encoded as H.264 by OpenH264 (built from its source into the crate, so a CARTA
//! node needs no system codec) and muxed into MP4 by the `mp4` crate, playable in browsers and
//! slide programs. Frames are converted from RGBA to YUV 4:2:0 (BT.601) one at a time and not
//! kept: memory stays one frame and the encoder's references, however long the movie.

use std::io::{Seek, Write};

use openh264::encoder::{
    BitRate, Encoder, EncoderConfig, FrameRate, FrameType, QpRange, RateControlMode,
};
use openh264::formats::{RgbaSliceU8, YUVBuffer};
use openh264::OpenH264API;

use crate::error::{RenderError, Result};
use crate::frame::Frame;

/// The most frames one movie may have (two minutes at 30 per second).
pub const MAX_FRAMES: u32 = 3600;

/// The quantiser of a movie of JPEG `quality` (the Image request's, 1–100): 90 → 18, where a
/// noise-dominated cube's frames keep their texture (SSIM ≥ 0.95 against the still).
fn quantiser(quality: u8) -> u8 {
    (40.0 - 0.25 * quality.clamp(1, 100) as f64).round() as u8
}

/// Writes a movie into `W`, one frame at a time.
pub struct MovieWriter<W: Write + Seek> {
    encoder: Encoder,
    mp4: Option<mp4::Mp4Writer<W>>,
    width: u32,
    height: u32,
    fps: u32,
    frames: u32,
    yuv: YUVBuffer,
}

fn failed(what: &str, error: impl std::fmt::Display) -> RenderError {
    RenderError::Encode(format!("movie: {what}: {error}"))
}

/// The NAL units of an Annex B stream, without their start codes.
fn nal_units(stream: &[u8]) -> Vec<&[u8]> {
    let mut starts = Vec::new();
    let mut i = 0;
    while i + 3 <= stream.len() {
        if stream[i] == 0 && stream[i + 1] == 0 && stream[i + 2] == 1 {
            starts.push(i + 3);
            i += 3;
        } else {
            i += 1;
        }
    }
    starts
        .iter()
        .enumerate()
        .map(|(k, &start)| {
            let mut end = starts.get(k + 1).map_or(stream.len(), |&next| next - 3);
            // A four-byte start code's leading zero belongs to no unit.
            while end > start && stream[end - 1] == 0 && k + 1 < starts.len() {
                end -= 1;
            }
            &stream[start..end]
        })
        .collect()
}

impl<W: Write + Seek> MovieWriter<W> {
    /// A movie of `width × height` (even sides: H.264's 4:2:0 chroma) at `fps` frames per second,
    /// at the quantiser of JPEG `quality` (constant: every frame as sharp, the bytes as the
    /// picture needs).
    pub fn new(
        writer: W,
        width: u32,
        height: u32,
        fps: u32,
        quality: u8,
    ) -> Result<MovieWriter<W>> {
        if width % 2 != 0 || height % 2 != 0 || width == 0 || height == 0 {
            return Err(RenderError::Request(format!(
                "a movie's frames must have even sides (H.264's 4:2:0 colour), not {width}×{height}"
            )));
        }
        if !(1..=120).contains(&fps) {
            return Err(RenderError::Request(format!("fps {fps} is not 1–120")));
        }
        let qp = quantiser(quality);
        let config = EncoderConfig::new()
            // Not a target with rate control off; the encoder wants one for its level.
            .bitrate(BitRate::from_bps(20_000_000))
            .max_frame_rate(FrameRate::from_hz(fps as f32))
            .rate_control_mode(RateControlMode::Off)
            .qp(QpRange::new(qp, qp))
            // One thread: frames are then the same bytes on every machine.
            .num_threads(1);
        let encoder = Encoder::with_api_config(OpenH264API::from_source(), config)
            .map_err(|error| failed("OpenH264 would not start", error))?;
        let config = mp4::Mp4Config {
            major_brand: str::parse("isom").expect("a FourCC"),
            minor_version: 512,
            compatible_brands: ["isom", "iso2", "avc1", "mp41"]
                .iter()
                .map(|b| str::parse(b).expect("a FourCC"))
                .collect(),
            timescale: 1000,
        };
        let mp4 = mp4::Mp4Writer::write_start(writer, &config).map_err(|e| failed("MP4", e))?;
        Ok(MovieWriter {
            encoder,
            mp4: Some(mp4),
            width,
            height,
            fps,
            frames: 0,
            yuv: YUVBuffer::new(width as usize, height as usize),
        })
    }

    /// Frames written so far.
    pub fn frames(&self) -> u32 {
        self.frames
    }

    /// Encodes the next frame (of the movie's size).
    pub fn push(&mut self, frame: &Frame) -> Result<()> {
        if (frame.width, frame.height) != (self.width, self.height) {
            return Err(RenderError::Request(format!(
                "a {}×{} frame in a {}×{} movie",
                frame.width, frame.height, self.width, self.height
            )));
        }
        if self.frames >= MAX_FRAMES {
            return Err(RenderError::Request(format!("a movie has at most {MAX_FRAMES} frames")));
        }
        let rgba = RgbaSliceU8::new(&frame.rgba, (frame.width as usize, frame.height as usize));
        self.yuv.read_rgba8(rgba);
        let stream = self.encoder.encode(&self.yuv).map_err(|e| failed("OpenH264", e))?;
        let sync = matches!(stream.frame_type(), FrameType::IDR | FrameType::I);
        let bytes = stream.to_vec();
        let units = nal_units(&bytes);
        let mp4 = self.mp4.as_mut().expect("open until finished");
        if self.frames == 0 {
            let unit = |kind: u8| {
                units
                    .iter()
                    .find(|u| u.first().is_some_and(|b| b & 0x1f == kind))
                    .map(|u| u.to_vec())
            };
            let (Some(sps), Some(pps)) = (unit(7), unit(8)) else {
                return Err(failed("OpenH264", "the first frame has no parameter sets"));
            };
            let track = mp4::TrackConfig {
                track_type: mp4::TrackType::Video,
                timescale: self.fps * 1000,
                language: "und".into(),
                media_conf: mp4::MediaConfig::AvcConfig(mp4::AvcConfig {
                    width: self.width as u16,
                    height: self.height as u16,
                    seq_param_set: sps,
                    pic_param_set: pps,
                }),
            };
            mp4.add_track(&track).map_err(|e| failed("MP4", e))?;
        }
        // MP4 keeps parameter sets in the track; each sample is its slices, length-prefixed.
        let mut sample = Vec::with_capacity(bytes.len() + 16);
        for unit in units.iter().filter(|u| u.first().is_some_and(|b| !matches!(b & 0x1f, 7..=9))) {
            sample.extend_from_slice(&(unit.len() as u32).to_be_bytes());
            sample.extend_from_slice(unit);
        }
        let duration = 1000;
        mp4.write_sample(
            1,
            &mp4::Mp4Sample {
                start_time: self.frames as u64 * duration as u64,
                duration,
                rendering_offset: 0,
                is_sync: sync || self.frames == 0,
                bytes: bytes::Bytes::from(sample),
            },
        )
        .map_err(|e| failed("MP4", e))?;
        self.frames += 1;
        Ok(())
    }

    /// Ends the file and gives back its writer.
    pub fn finish(mut self) -> Result<W> {
        let mut mp4 = self.mp4.take().expect("open until finished");
        if self.frames == 0 {
            return Err(RenderError::Request("a movie needs at least one frame".into()));
        }
        mp4.write_end().map_err(|e| failed("MP4", e))?;
        Ok(mp4.into_writer())
    }
}
