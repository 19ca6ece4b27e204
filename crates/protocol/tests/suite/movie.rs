//! Movies through the wire: an orbit and a path of cameras drawn by the still renderer, a
//! progress message per frame, one MP4 file that ffprobe reads as H.264 of the right size,
//! frame count and duration, whose first frame is the Image still of the same view (SSIM ≥ 0.95
//! after encoding); a newer request stops a movie (`cancelled`); bad movies are refused naming
//! the field, and the session goes on.

use crate::common;

use std::process::Command;

use common::Harness;
use serde_json::{json, Value};

fn view(width: u32, height: u32) -> Value {
    json!({"width": width, "height": height, "format": "png",
           "camera": {"position": [150, -60, 90], "focal_point": [48, 34.5, 20], "view_up": [0, 0, 1]},
           "transfer_function": {"colors": [[2.5, 0.2, 0.4, 1], [10, 1, 0.9, 0.5]], "opacity": [[2.5, 0], [10, 0.8]]}})
}

fn is_final(header: &Value) -> bool {
    header["type"] == "Movie" || header["type"] == "Error"
}

fn probe(path: &std::path::Path) -> Value {
    let output = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0", "-show_entries"])
        .args(["stream=codec_name,width,height,nb_read_frames:format=duration", "-of", "json"])
        .arg(path)
        .output()
        .expect("ffprobe (scripts/install-deps installs Debian's ffmpeg)");
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    serde_json::from_slice(&output.stdout).unwrap()
}

#[test]
fn a_movie_is_an_mp4_of_its_frames_and_its_first_frame_is_the_still() {
    let mut harness = Harness::new(cube::Shape3::new(97, 70, 41));
    harness.reply(json!({"type": "FileSelect", "file": "cube.fits"}));
    let frames = harness.reply_until(
        json!({"type": "Movie", "request_id": 8, "request": view(160, 120), "orbit": 90, "frames": 12, "fps": 24}),
        is_final,
    );
    let (last, bytes) = frames.last().unwrap();
    assert_eq!(last["type"], "Movie", "{last}");
    assert_eq!(last["request_id"], 8);
    assert_eq!(last["bytes"], bytes.len());
    let progress: Vec<u64> =
        frames[..frames.len() - 1].iter().map(|(h, _)| h["frame"].as_u64().unwrap()).collect();
    assert_eq!(progress, (1..=12).collect::<Vec<u64>>(), "a progress message per frame");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("orbit.mp4");
    std::fs::write(&path, bytes).unwrap();
    let probed = probe(&path);
    let stream = &probed["streams"][0];
    assert_eq!(stream["codec_name"], "h264", "{probed}");
    assert_eq!((stream["width"].as_u64(), stream["height"].as_u64()), (Some(160), Some(120)));
    assert_eq!(stream["nb_read_frames"], "12");
    let duration: f64 = probed["format"]["duration"].as_str().unwrap().parse().unwrap();
    assert!((duration - 0.5).abs() < 0.05, "{duration} s for 12 frames at 24 per second");

    // The first frame is the still of the request's view. (A threshold at 1σ fills the frame
    // with faint noise that QP 18 smooths: SSIM 0.86 there; quality 100 keeps more.)
    let still = harness.reply(json!({"type": "Image", "binary": true, "request_id": 9, "width": 160, "height": 120,
        "format": "png", "camera": view(160, 120)["camera"], "transfer_function": view(160, 120)["transfer_function"]}));
    let still = image::load_from_memory(&still[0].1).unwrap().to_rgb8();
    let output = Command::new("ffmpeg")
        .args(["-v", "error", "-i"])
        .arg(&path)
        .args(["-frames:v", "1", "-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
        .output()
        .unwrap();
    assert!(output.status.success());
    let score = render::ssim(still.as_raw(), 3, &output.stdout, 3, 160, 120);
    assert!(score >= 0.95, "the movie's first frame against the still: SSIM {score:.3}");

    // A path of key cameras, end to end.
    let camera = |x: f64| json!({"position": [x, -60, 90], "focal_point": [48, 34.5, 20], "view_up": [0, 0, 1]});
    let frames = harness.reply_until(
        json!({"type": "Movie", "request": view(96, 64), "path": [camera(150.0), camera(40.0), camera(-50.0)], "frames": 5}),
        is_final,
    );
    assert_eq!(frames.last().unwrap().0["frames"], 5, "{}", frames.last().unwrap().0);
}

#[test]
fn a_newer_request_stops_a_movie_and_bad_movies_are_refused() {
    let mut harness = Harness::new(cube::Shape3::new(97, 70, 41));
    harness.reply(json!({"type": "FileSelect", "file": "cube.fits"}));
    // A long movie, stopped by a still asked for after its first frames.
    harness.session.on_message(
        json!({"type": "Movie", "request_id": 1, "request": view(320, 240), "orbit": 360, "frames": 600}).to_string().as_bytes(),
        false,
    );
    harness.collect_until(|header| header["type"] == "MovieProgress" && header["frame"] == 2);
    let frames = harness.reply_until(
        json!({"type": "Image", "request_id": 2, "width": 64, "height": 48, "camera": view(1, 1)["camera"],
               "transfer_function": view(1, 1)["transfer_function"]}),
        |header| header["type"] == "Image",
    );
    let stopped =
        frames.iter().find(|(h, _)| h["type"] == "Error").expect("the movie answered").0.clone();
    assert_eq!(stopped["code"], "cancelled", "{stopped}");
    assert_eq!(stopped["request_id"], 1);
    assert!(frames.iter().all(|(h, _)| h["type"] != "Movie"), "no file for a stopped movie");

    for (movie, code, words) in [
        (json!({"request": view(64, 48), "orbit": 90, "frames": 0}), "bad_field", vec!["frames 0"]),
        (
            json!({"request": view(64, 48), "orbit": 90, "frames": 1_000_000}),
            "bad_field",
            vec!["1 to 3600"],
        ),
        (
            json!({"request": view(64, 48), "path": [view(1, 1)["camera"]], "frames": 10}),
            "bad_field",
            vec!["at least two"],
        ),
        (json!({"request": view(64, 48), "frames": 10}), "bad_field", vec!["orbit", "path"]),
        (
            json!({"request": view(65, 48), "orbit": 90, "frames": 10}),
            "bad_field",
            vec!["even sides"],
        ),
        (
            json!({"request": view(4096, 4096), "orbit": 90, "frames": 3600}),
            "limit_exceeded",
            vec!["pixels in all"],
        ),
        (json!({"request": view(8192, 8192), "orbit": 90, "frames": 1}), "bad_field", vec!["8192"]),
    ] {
        let mut request = movie.clone();
        request["type"] = json!("Movie");
        let frames = harness.reply_until(request, is_final);
        let reply = &frames.last().unwrap().0;
        assert_eq!(reply["type"], "Error", "{movie}: {reply}");
        assert_eq!(reply["code"], code, "{reply}");
        for word in words {
            assert!(reply["message"].as_str().unwrap().contains(word), "{reply} lacks {word}");
        }
    }
    let frames = harness.reply_until(
        json!({"type": "Movie", "request": view(64, 48), "orbit": 30, "frames": 2}),
        is_final,
    );
    assert_eq!(frames.last().unwrap().0["type"], "Movie", "the session goes on");
}
