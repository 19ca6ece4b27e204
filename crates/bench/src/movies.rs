//! `cvol-bench movie`: what a movie costs and which H.264 encoder makes it. The frames of an
//! orbit of a cube (the demo galaxy, or a file given) are drawn by the CPU ray caster as stills
//! are, then encoded by OpenH264 (the encoder `render::movie` links, at the quantiser of the
//! default quality) and by libx264 through Debian's `ffmpeg` at CRF 18 (presets veryfast and
//! medium), when it is installed: seconds per frame against the still's time, bytes per second
//! of video, and SSIM of every decoded frame against the frame drawn (ffmpeg decodes all).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use render::movie::MovieWriter;
use render::{ssim, Cancel, Frame, ImageRequest, LevelVolume, Renderer, RendererChoice};

/// One encoder's row of `movie.csv`.
#[derive(serde::Serialize)]
struct Row {
    encoder: String,
    frames: u32,
    width: u32,
    height: u32,
    #[serde(serialize_with = "crate::table::fixed::<2, _>")]
    draw_ms: f64,
    #[serde(serialize_with = "crate::table::fixed::<2, _>")]
    encode_ms_per_frame: f64,
    bytes: u64,
    #[serde(serialize_with = "crate::table::fixed::<3, _>")]
    mbit_per_s: f64,
    #[serde(serialize_with = "crate::table::fixed::<4, _>")]
    ssim_min: f64,
    #[serde(serialize_with = "crate::table::fixed::<4, _>")]
    ssim_mean: f64,
}

/// Every frame of a video file as RGB, decoded by ffmpeg.
fn decode_all(path: &Path) -> Result<Vec<u8>> {
    let output = Command::new("ffmpeg")
        .args(["-v", "error", "-i"])
        .arg(path)
        .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
        .output()
        .context("ffmpeg (Debian's ffmpeg) decodes the movies to compare them")?;
    if !output.status.success() {
        bail!("ffmpeg: {}", String::from_utf8_lossy(&output.stderr));
    }
    Ok(output.stdout)
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

pub struct Options {
    pub file: Option<PathBuf>,
    pub frames: u32,
    pub size: (u32, u32),
    pub out_dir: PathBuf,
}

pub fn run(options: Options) -> Result<()> {
    let work = tempfile::tempdir()?;
    let cube_path = match &options.file {
        Some(path) => path.clone(),
        None => {
            let path = work.path().join("demo-galaxy.fits");
            cube::synthetic::CubeSpec::disk_galaxy(cube::Shape3::new(250, 230, 120), 1)
                .write_fits(&path, cube::fits_writer::FitsSpec::float32(vec![]))?;
            path
        }
    };
    let cube = cube::Cube::open(&cube_path)?;
    let stats = cube.statistics()?;
    let sigma = stats.std_dev();
    let shape = cube.shape();
    let centre =
        [(shape.x as f64 - 1.0) / 2.0, (shape.y as f64 - 1.0) / 2.0, (shape.z as f64 - 1.0) / 2.0];
    let diagonal = ((shape.x * shape.x + shape.y * shape.y + shape.z * shape.z) as f64).sqrt();
    let (width, height) = options.size;
    let (low, high) = (stats.mean() + 2.5 * sigma, stats.max);
    let request: ImageRequest = serde_json::from_value(serde_json::json!({
        "width": width, "height": height, "quality": 90,
        "camera": {"position": [centre[0] + 1.2 * diagonal * 0.6, centre[1] - 1.2 * diagonal * 0.6, centre[2] + 1.2 * diagonal * 0.5],
                   "focal_point": centre, "view_up": [0, 0, 1], "view_angle": 30},
        "transfer_function": {"colors": [[low, 0.15, 0.3, 0.9], [(low + high) / 2.0, 0.95, 0.6, 0.2], [high, 1, 1, 1]],
                              "opacity": [[low, 0], [(low + high) / 2.0, 0.6], [high, 0.9]], "unit_distance": 5}
    }))?;
    let renderer = Renderer::shared(RendererChoice::Cpu, 1 << 30)?;
    let values = cube.read_region(cube::Level::FULL, &shape.full_region())?;
    let volume = LevelVolume { values: values.view(), factors: [1, 1, 1], origin: [0; 3] };
    let key =
        render::VolumeKey { data: cube.id(), xy: 1, z: 1, start: [0; 3], extent: shape.to_array() };
    // The frames of one turn, drawn as stills; the first drawn twice so that every timed frame
    // is warm.
    let mut frames: Vec<Frame> = Vec::new();
    let mut draw_ms = Vec::new();
    let first = request.to_scene([shape.x as u64, shape.y as u64, shape.z as u64])?;
    renderer.render(&first, &volume, Some(key), &Cancel::new())?;
    for i in 0..options.frames {
        let angle = 360.0 * i as f64 / options.frames as f64;
        let (s, c) = angle.to_radians().sin_cos();
        let p = request.camera.position;
        let d = [p[0] - centre[0], p[1] - centre[1]];
        let mut view = request.clone();
        view.camera.position =
            [centre[0] + c * d[0] - s * d[1], centre[1] + s * d[0] + c * d[1], p[2]];
        let scene = view.to_scene([shape.x as u64, shape.y as u64, shape.z as u64])?;
        let started = Instant::now();
        let (frame, _) = renderer.render(&scene, &volume, Some(key), &Cancel::new())?;
        draw_ms.push(started.elapsed().as_secs_f64() * 1e3);
        frames.push(frame);
    }
    let still_ms = median(&mut draw_ms.clone());
    println!(
        "{} frames of {width}×{height} of {} ({}×{}×{}), CPU ray caster: {still_ms:.1} ms per frame drawn (median)",
        options.frames,
        cube_path.file_name().unwrap_or_default().to_string_lossy(),
        shape.x,
        shape.y,
        shape.z
    );
    let seconds = options.frames as f64 / 30.0;
    let mut rows = Vec::new();
    let mut report = |name: &str, path: &Path, encode_ms: f64| -> Result<()> {
        let bytes = std::fs::metadata(path)?.len();
        let decoded = decode_all(path)?;
        let per = (width * height * 3) as usize;
        let scores: Vec<f64> = frames
            .iter()
            .enumerate()
            .map(|(i, f)| {
                ssim(
                    &f.rgba,
                    4,
                    &decoded[i * per..(i + 1) * per],
                    3,
                    width as usize,
                    height as usize,
                )
            })
            .collect();
        let (min, mean) = (
            scores.iter().copied().fold(1.0, f64::min),
            scores.iter().sum::<f64>() / scores.len() as f64,
        );
        let rate = bytes as f64 * 8.0 / 1e6 / seconds;
        println!(
            "  {name:<28} encode {encode_ms:6.1} ms/frame ({:.2}× the draw)   {bytes:>9} bytes  {rate:6.2} Mbit/s at 30 fps   SSIM min {min:.4} mean {mean:.4}",
            encode_ms / still_ms
        );
        rows.push(Row {
            encoder: name.into(),
            frames: options.frames,
            width,
            height,
            draw_ms: still_ms,
            encode_ms_per_frame: encode_ms,
            bytes,
            mbit_per_s: rate,
            ssim_min: min,
            ssim_mean: mean,
        });
        Ok(())
    };
    let ours = work.path().join("openh264.mp4");
    let started = Instant::now();
    let mut writer = MovieWriter::new(std::fs::File::create(&ours)?, width, height, 30, 90)?;
    for frame in &frames {
        writer.push(frame)?;
    }
    writer.finish()?;
    let ours_ms = started.elapsed().as_secs_f64() * 1e3 / options.frames as f64;
    report("OpenH264 QP 18 (linked)", &ours, ours_ms)?;
    for preset in ["veryfast", "medium"] {
        let out = work.path().join(format!("x264-{preset}.mp4"));
        let started = Instant::now();
        let child = Command::new("ffmpeg")
            .args([
                "-v",
                "error",
                "-y",
                "-f",
                "rawvideo",
                "-pix_fmt",
                "rgba",
                "-s",
                &format!("{width}x{height}"),
                "-r",
                "30",
                "-i",
                "-",
            ])
            .args([
                "-c:v", "libx264", "-preset", preset, "-crf", "18", "-pix_fmt", "yuv420p",
                "-threads", "1",
            ])
            .arg(&out)
            .stdin(Stdio::piped())
            .spawn();
        let Ok(mut child) = child else {
            println!("  libx264: no ffmpeg here (Debian's ffmpeg), not measured");
            break;
        };
        let mut stdin = child.stdin.take().expect("piped");
        for frame in &frames {
            stdin.write_all(&frame.rgba)?;
        }
        drop(stdin);
        if !child.wait()?.success() {
            bail!("ffmpeg libx264 {preset} failed");
        }
        let ms = started.elapsed().as_secs_f64() * 1e3 / options.frames as f64;
        report(&format!("libx264 CRF 18 {preset} (ffmpeg)"), &out, ms)?;
    }
    let path = options.out_dir.join("movie.csv");
    crate::table::write(&path, rows)?;
    println!("wrote {}", path.display());
    Ok(())
}
