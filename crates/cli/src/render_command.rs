//! `cvol render`: one frame of a cube, exactly as an Image request describes it.

use std::path::Path;

use anyhow::{bail, Context, Result};
use render::{
    choose_level, Cancel, ImageFormat, ImageRequest, LevelVolume, Renderer, RendererChoice,
};

/// A request that shows the whole cube from a three-quarter view, with a transfer function
/// from its statistics: transparent up to mean + 1.5 σ, then blue to white, opaque towards the
/// maximum. For a first look; real clients send their own.
fn default_request(cube: &cube::Cube, width: u32, height: u32) -> Result<ImageRequest> {
    let shape = cube.shape();
    let stats = cube.statistics()?;
    let centre =
        [(shape.x as f64 - 1.0) / 2.0, (shape.y as f64 - 1.0) / 2.0, (shape.z as f64 - 1.0) / 2.0];
    let diagonal = ((shape.x * shape.x + shape.y * shape.y + shape.z * shape.z) as f64).sqrt();
    let direction = [0.55, -0.65, 0.52];
    let distance = 1.4 * diagonal;
    let position: Vec<f64> = (0..3).map(|i| centre[i] + distance * direction[i]).collect();
    let low = stats.mean() + 1.5 * stats.std_dev();
    let high = stats.max.max(low + f64::EPSILON);
    let json = serde_json::json!({
        "type": "Image", "width": width, "height": height, "format": "png",
        "camera": {"position": position, "focal_point": centre, "view_up": [0, 0, 1], "view_angle": 30},
        "transfer_function": {
            "colors": [[low, 0.1, 0.2, 0.8], [(low + high) / 2.0, 0.4, 0.8, 1.0], [high, 1.0, 1.0, 1.0]],
            "opacity": [[low, 0.0], [high, 0.8]],
            "unit_distance": 1.0
        },
        "background": [0.02, 0.02, 0.05]
    });
    Ok(serde_json::from_value(json)?)
}

pub fn run(file: &Path, request: Option<&Path>, out: &Path, size: (u32, u32)) -> Result<()> {
    let cube = cube::Cube::open(file)?;
    let request = match request {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            ImageRequest::from_json(&text).with_context(|| path.display().to_string())?
        }
        None => default_request(&cube, size.0, size.1)?,
    };
    let shape = cube.shape();
    let scene = request.to_scene([shape.x as u64, shape.y as u64, shape.z as u64])?;
    let renderer = Renderer::shared(RendererChoice::Auto, 1 << 30)?;
    let (xy, z) = choose_level(&scene, &cube.ladder().xy, &cube.ladder().z);
    let level = cube::Level::new(xy, z).expect("ladder factors are powers of two");
    let crop = cube::Region::from_crop(scene.crop.map(|v| v as usize));
    let region = level.region_from_full(&crop);
    let read_started = std::time::Instant::now();
    let values = cube.read_region(level, &region)?;
    let read = read_started.elapsed();
    let volume = LevelVolume {
        values: values.view(),
        factors: level.factors().map(|f| f as u32),
        origin: region.start,
    };
    let (frame, timings) = renderer.render(&scene, &volume, None, &Cancel::new())?;
    let format =
        match out.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("png") => ImageFormat::Png,
            Some("jpg" | "jpeg") => ImageFormat::Jpeg,
            _ => bail!("{}: the output must end in .png, .jpg or .jpeg", out.display()),
        };
    let encode_started = std::time::Instant::now();
    let bytes = render::encode::encode(&frame, format, scene.quality)?;
    let encode = encode_started.elapsed();
    std::fs::write(out, &bytes).with_context(|| format!("writing {}", out.display()))?;
    println!(
        "{}: {}×{} {:?} frame of {} at level ({xy}, {z}) ({} voxels) on {}; read {:.1} ms, upload {:.1} ms, render {:.1} ms, readback {:.1} ms, encode {:.1} ms",
        out.display(),
        frame.width,
        frame.height,
        scene.mode,
        file.display(),
        region.shape(),
        renderer.name(),
        read.as_secs_f64() * 1e3,
        timings.upload.as_secs_f64() * 1e3,
        timings.render.as_secs_f64() * 1e3,
        timings.readback.as_secs_f64() * 1e3,
        encode.as_secs_f64() * 1e3
    );
    Ok(())
}
