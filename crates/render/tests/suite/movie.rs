//! Movies: frames written by `MovieWriter` are an MP4 file that FFmpeg's ffprobe reads as H.264
//! of the frames' size, count and duration, and whose first frame decodes (ffmpeg) to the frame
//! given within SSIM 0.95; odd sides, a wrong frame size and an empty movie are refused.

use std::process::Command;

use render::movie::MovieWriter;
use render::{ssim, Frame, RenderError};

fn frame(width: u32, height: u32, shift: u32) -> Frame {
    let mut rgba = Vec::with_capacity((width * height * 4) as usize);
    for y in 0..height {
        for x in 0..width {
            let r = ((x + shift) * 255 / width) as u8;
            let g = (y * 255 / height) as u8;
            let b = if (x / 16 + y / 16 + shift / 4) % 2 == 0 { 220 } else { 40 };
            rgba.extend_from_slice(&[r, g, b, 255]);
        }
    }
    Frame { width, height, rgba, depth: None }
}

/// ffprobe's view of a video file: codec, width, height, frames, duration.
fn probe(path: &std::path::Path) -> serde_json::Value {
    let output = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0", "-show_entries"])
        .args(["stream=codec_name,width,height,nb_read_frames,avg_frame_rate:format=duration,format_name"])
        .args(["-of", "json"])
        .arg(path)
        .output()
        .expect("ffprobe (Debian's ffmpeg; scripts/install-deps installs it)");
    assert!(output.status.success(), "ffprobe: {}", String::from_utf8_lossy(&output.stderr));
    serde_json::from_slice(&output.stdout).unwrap()
}

/// The first frame of a video file as RGB, decoded by ffmpeg.
fn first_frame(path: &std::path::Path) -> Vec<u8> {
    let output = Command::new("ffmpeg")
        .args(["-v", "error", "-i"])
        .arg(path)
        .args(["-frames:v", "1", "-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
        .output()
        .expect("ffmpeg");
    assert!(output.status.success(), "ffmpeg: {}", String::from_utf8_lossy(&output.stderr));
    output.stdout
}

#[test]
fn frames_become_an_mp4_that_ffmpeg_plays() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("movie.mp4");
    let (width, height, count) = (320u32, 240u32, 45u32);
    let mut writer =
        MovieWriter::new(std::fs::File::create(&path).unwrap(), width, height, 30, 90).unwrap();
    for i in 0..count {
        writer.push(&frame(width, height, i * 3)).unwrap();
    }
    assert_eq!(writer.frames(), count);
    writer.finish().unwrap();
    let probed = probe(&path);
    let stream = &probed["streams"][0];
    assert_eq!(stream["codec_name"], "h264", "{probed}");
    assert_eq!((stream["width"].as_u64(), stream["height"].as_u64()), (Some(320), Some(240)));
    assert_eq!(stream["nb_read_frames"], count.to_string(), "{probed}");
    assert_eq!(stream["avg_frame_rate"], "30/1", "{probed}");
    let duration: f64 = probed["format"]["duration"].as_str().unwrap().parse().unwrap();
    assert!((duration - count as f64 / 30.0).abs() < 0.05, "{duration} s");
    assert!(probed["format"]["format_name"].as_str().unwrap().contains("mp4"));
    let decoded = first_frame(&path);
    let score =
        ssim(&frame(width, height, 0).rgba, 4, &decoded, 3, width as usize, height as usize);
    assert!(score >= 0.95, "the first frame after encoding: SSIM {score:.3}");

    // The same frames give the same bytes.
    let again = dir.path().join("again.mp4");
    let mut writer =
        MovieWriter::new(std::fs::File::create(&again).unwrap(), width, height, 30, 90).unwrap();
    for i in 0..count {
        writer.push(&frame(width, height, i * 3)).unwrap();
    }
    writer.finish().unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), std::fs::read(&again).unwrap(), "deterministic");
}

#[test]
fn bad_movies_are_refused() {
    let sink = || std::io::Cursor::new(Vec::new());
    assert!(
        matches!(MovieWriter::new(sink(), 321, 240, 30, 90), Err(RenderError::Request(why)) if why.contains("even sides"))
    );
    assert!(MovieWriter::new(sink(), 320, 240, 0, 90).is_err());
    let mut writer = MovieWriter::new(sink(), 64, 48, 30, 90).unwrap();
    assert!(writer.push(&frame(32, 48, 0)).is_err());
    assert!(
        matches!(writer.finish(), Err(RenderError::Request(why)) if why.contains("at least one frame"))
    );
}
