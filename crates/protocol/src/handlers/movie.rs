//! The Movie handler: the cameras of an orbit about the view's up axis (or of a path of key
//! cameras, interpolated), each frame drawn as a still is (`image::draw`: the same level
//! choice, caches, limits, mask and isosurfaces) and encoded at once into an MP4 file
//! (`render::movie`), a progress message per frame; the file travels in one binary reply.
//! Frames are not kept (memory is one frame and the encoder's), the file is an anonymous
//! temporary one (nothing is left behind whatever happens), and a newer Image or Movie request
//! stops it between frames.

use std::io::{Read, Seek, Write};
use std::time::Instant;

use glam::DVec3;
use render::request::CameraRequest;
use render::{Cancel, ImageRequest};

use crate::error::{ErrorCode, ProtocolError, Result};
use crate::handlers::image::draw;
use crate::handlers::select::Mask;
use crate::messages::{MovieHeader, MovieRequest};
use crate::service::Service;

/// The most pixels all the frames of one movie may have together (a 1080p movie of two
/// minutes is 7.5·10⁹): past it a movie would take hours.
pub const MAX_MOVIE_PIXELS: u64 = 1 << 33;

fn bad(message: String) -> ProtocolError {
    ProtocolError::new(ErrorCode::BadField, format!("Movie: {message}"))
}

/// The camera of each frame.
pub(crate) fn cameras(movie: &MovieRequest) -> Result<Vec<CameraRequest>> {
    let frames = movie.frames;
    if !(1..=render::movie::MAX_FRAMES).contains(&frames) {
        return Err(bad(format!("frames {frames} is not 1 to {}", render::movie::MAX_FRAMES)));
    }
    let first = &movie.request.camera;
    match (movie.orbit, &movie.path) {
        (Some(_), Some(_)) => Err(bad("give orbit or path, not both".into())),
        (None, None) => {
            Err(bad("give orbit (degrees about the view's up axis) or path (key cameras)".into()))
        }
        (Some(degrees), None) => {
            if !degrees.is_finite() || degrees.abs() > 36_000.0 {
                return Err(bad(format!("orbit {degrees} is not a number of degrees up to 36000")));
            }
            let focal = DVec3::from_array(first.focal_point);
            let position = DVec3::from_array(first.position);
            let forward = (focal - position).normalize_or_zero();
            let up = DVec3::from_array(first.view_up);
            // The axis VTK's azimuth turns about: view up made orthogonal to the view direction
            // (the Image request's validation refuses the degenerate cases).
            let axis = (up - up.dot(forward) * forward).normalize_or_zero();
            Ok((0..frames)
                .map(|i| {
                    let angle = (degrees * i as f64 / frames as f64).to_radians();
                    let turned = glam::DQuat::from_axis_angle(axis, angle) * (position - focal);
                    CameraRequest { position: (focal + turned).to_array(), ..first.clone() }
                })
                .collect())
        }
        (None, Some(path)) => {
            if path.len() < 2 {
                return Err(bad(format!(
                    "path has {} camera; give at least two key cameras",
                    path.len()
                )));
            }
            let keys = path.len() - 1;
            Ok((0..frames)
                .map(|i| {
                    let s = if frames == 1 {
                        0.0
                    } else {
                        keys as f64 * i as f64 / (frames - 1) as f64
                    };
                    let segment = (s.floor() as usize).min(keys - 1);
                    let f = s - segment as f64;
                    let (a, b) = (&path[segment], &path[segment + 1]);
                    let mix = |p: [f64; 3], q: [f64; 3]| -> [f64; 3] {
                        std::array::from_fn(|k| p[k] + f * (q[k] - p[k]))
                    };
                    let up = DVec3::from_array(mix(a.view_up, b.view_up));
                    CameraRequest {
                        position: mix(a.position, b.position),
                        focal_point: mix(a.focal_point, b.focal_point),
                        view_up: up.normalize_or(DVec3::from_array(a.view_up)).to_array(),
                        view_angle: a.view_angle + f * (b.view_angle - a.view_angle),
                        parallel: a.parallel,
                        parallel_scale: a.parallel_scale
                            + f * (b.parallel_scale - a.parallel_scale),
                    }
                })
                .collect())
        }
    }
}

/// The movie's frames drawn from `cube` and encoded into `out`; `progress` hears of each.
pub(crate) fn write_movie<W: Write + Seek>(
    service: &Service,
    cube: &cube::Cube,
    mask: Option<&Mask>,
    movie: &MovieRequest,
    cancel: &Cancel,
    out: W,
    progress: &mut dyn FnMut(u32, u32),
) -> Result<(MovieHeader, W)> {
    let cameras = cameras(movie)?;
    let (width, height) = (movie.request.width, movie.request.height);
    if width as u64 * height as u64 * movie.frames as u64 > MAX_MOVIE_PIXELS {
        return Err(ProtocolError::new(
            ErrorCode::LimitExceeded,
            format!(
                "Movie: {} frames of {width}×{height} are more than {MAX_MOVIE_PIXELS} pixels in all: fewer frames or smaller ones",
                movie.frames
            ),
        ));
    }
    let shape = cube.shape();
    // The first frame's view checked before anything is drawn (its size against the still limit).
    movie.request.to_scene([shape.x as u64, shape.y as u64, shape.z as u64])?;
    let mut writer =
        render::movie::MovieWriter::new(out, width, height, movie.fps, movie.request.quality)?;
    let (mut draw_ms, mut encode_ms) = (Vec::new(), Vec::new());
    for (index, camera) in cameras.into_iter().enumerate() {
        if cancel.is_cancelled() {
            return Err(ProtocolError::new(
                ErrorCode::Cancelled,
                format!(
                    "Movie: stopped by a newer request after {index} of {} frames",
                    movie.frames
                ),
            ));
        }
        let request =
            ImageRequest { camera, progressive: false, depth: false, ..movie.request.clone() };
        let started = Instant::now();
        let drawn = draw(service, cube, mask, &request, cancel, render::Pixels::All)?;
        draw_ms.push(started.elapsed().as_secs_f64() * 1e3);
        let started = Instant::now();
        writer.push(&drawn.frame)?;
        encode_ms.push(started.elapsed().as_secs_f64() * 1e3);
        progress(index as u32 + 1, movie.frames);
    }
    let out = writer.finish()?;
    let median = |values: &mut Vec<f64>| {
        values.sort_by(f64::total_cmp);
        (values[values.len() / 2] * 1e3).round() / 1e3
    };
    let header = MovieHeader {
        message_type: "Movie",
        request_id: movie.request_id,
        frames: movie.frames,
        width,
        height,
        fps: movie.fps,
        container: "mp4",
        codec: "h264",
        bytes: 0,
        frame_ms: median(&mut draw_ms),
        encode_ms: median(&mut encode_ms),
    };
    Ok((header, out))
}

/// The movie as the bytes of its MP4 file, written through an anonymous temporary file (gone
/// with the process, whatever ends the movie).
pub(crate) fn movie_bytes(
    service: &Service,
    cube: &cube::Cube,
    mask: Option<&Mask>,
    movie: &MovieRequest,
    cancel: &Cancel,
    progress: &mut dyn FnMut(u32, u32),
) -> Result<(MovieHeader, Vec<u8>)> {
    let internal =
        |error: std::io::Error| ProtocolError::new(ErrorCode::Internal, format!("Movie: {error}"));
    let file = tempfile::tempfile().map_err(internal)?;
    let (mut header, mut file) = write_movie(service, cube, mask, movie, cancel, file, progress)?;
    file.rewind().map_err(internal)?;
    let mut bytes = Vec::new();
    file.read_to_end(&mut bytes).map_err(internal)?;
    header.bytes = bytes.len();
    Ok((header, bytes))
}

/// `cvol movie`: the movie `movie` asks for of the cube at `cube` (with the source finder's
/// `mask` beside it, for a request that shows one), written to `out` through a temporary file
/// beside it that is renamed at the end (so nothing is left of a movie that fails); `progress`
/// hears of each frame.
pub fn movie_file(
    service: &Service,
    cube: &std::path::Path,
    mask: Option<&std::path::Path>,
    movie: &MovieRequest,
    out: &std::path::Path,
    progress: &mut dyn FnMut(u32, u32),
) -> Result<MovieHeader> {
    let io = |error: std::io::Error| {
        ProtocolError::new(ErrorCode::Internal, format!("{}: {error}", out.display()))
    };
    let cube = service.open_cube(cube)?;
    let mask = match mask {
        Some(path) => {
            let named = crate::handlers::NamedMask {
                name: path.display().to_string(),
                file_id: None,
                cube: service.open_cube(path)?,
            };
            Some(Mask::new(named, &cube)?)
        }
        None => None,
    };
    let folder =
        out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
    let file = tempfile::Builder::new()
        .prefix(".cvol-movie-")
        .suffix(".mp4")
        .tempfile_in(folder)
        .map_err(io)?;
    let (mut header, file) =
        write_movie(service, &cube, mask.as_ref(), movie, &Cancel::new(), file, progress)?;
    header.bytes = file.as_file().metadata().map_err(io)?.len() as usize;
    // A temporary file is its owner's alone; the movie is an ordinary file.
    use std::os::unix::fs::PermissionsExt;
    file.as_file().set_permissions(std::fs::Permissions::from_mode(0o644)).map_err(io)?;
    file.persist(out).map_err(|error| io(error.error))?;
    Ok(header)
}
