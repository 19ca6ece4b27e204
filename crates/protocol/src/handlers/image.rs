//! The Image handler: exactly the client's view, at the level of detail it needs, read only when
//! the renderer does not already hold that level, and then from the brick cache when it holds
//! every brick of the crop (a still after its level was streamed).

use std::time::Instant;

use base64::Engine;
use cube::{Cube, Level, Region};
use render::{Cancel, CpuRenderer, ImageFormat, ImageRequest, LevelVolume, Renderer};

use crate::error::Result;
use crate::messages::{self, Framing, ImageTimings, LevelRequest};
use crate::outbound::Outbound;
use crate::service::Service;

fn milliseconds(duration: std::time::Duration) -> f64 {
    (duration.as_secs_f64() * 1e6).round() / 1e3
}

/// The level the view needs (`render::choose_level`), or the finest coarser one whose crop the
/// renderer can hold (texture limits and budget): what is read and uploaded is then bounded
/// however far the camera zooms into however large a cube. The reply names the level drawn.
fn level_to_draw(
    renderer: &Renderer,
    cube: &Cube,
    scene: &render::Scene,
    crop: &Region,
) -> Result<(Level, Region)> {
    let ladder = cube.ladder();
    let (xy, z) = render::choose_level(scene, &ladder.xy, &ladder.z);
    let wanted = Level::new(xy, z).expect("ladder factors are powers of two");
    let mut candidates: Vec<Level> = ladder
        .levels()
        .into_iter()
        .filter(|level| level.xy >= wanted.xy && level.z >= wanted.z)
        .collect();
    // Finest first: the most voxels, then the smaller XY factor.
    candidates.sort_by_key(|level| {
        let voxels = level.region_from_full(crop).shape().voxel_count();
        (std::cmp::Reverse(voxels), level.xy)
    });
    candidates
        .into_iter()
        .map(|level| (level, level.region_from_full(crop)))
        .find(|(_, region)| renderer.can_hold(region.shape().to_array()))
        .ok_or_else(|| {
            crate::error::ProtocolError::new(
                crate::error::ErrorCode::LimitExceeded,
                format!(
                    "no level of {} fits the renderer's memory budget for this crop",
                    cube.path().file_name().unwrap_or_default().to_string_lossy()
                ),
            )
        })
}

/// The samples a frame takes at most: every pixel's ray through the whole crop box's diagonal
/// at the level's step (what `limits.max_frame_samples` bounds).
pub(crate) fn frame_cost(scene: &render::Scene, factors: [u32; 3]) -> u64 {
    let (low, high) = render::geometry::world_bounds(scene);
    let side = |axis: usize| factors[axis] as f64 * scene.spacing[axis];
    let step = scene.step * side(0).min(side(1)).min(side(2));
    let along = ((high - low).length() / step).floor() + 1.0;
    (scene.width as f64 * scene.height as f64 * along).min(u64::MAX as f64) as u64
}

/// A frame drawn: the frame, its scene, the level drawn, the read's milliseconds and the
/// renderer's timings.
pub(crate) struct Drawn {
    pub(crate) frame: render::Frame,
    pub(crate) scene: render::Scene,
    pub(crate) level: Level,
    pub(crate) read_ms: f64,
    pub(crate) timings: render::Timings,
}

/// Draws `request` from `cube` (with the selection's `mask` when it shows one) at the level the
/// view needs, as a still is drawn; `cancel` stops the frame in progress (then the result is
/// `RenderError::Cancelled`). What Image and Movie share.
pub(crate) fn draw(
    service: &Service,
    cube: &Cube,
    mask: Option<&super::select::Mask>,
    request: &ImageRequest,
    cancel: &Cancel,
    pixels: render::Pixels,
) -> Result<Drawn> {
    let renderer = &service.renderer()?;
    let max_frame_samples = service.limits.max_frame_samples;
    let shape = cube.shape();
    let mut scene = request.to_scene([shape.x as u64, shape.y as u64, shape.z as u64])?;
    // A preview is drawn at its frame's level, from its frame's rays, so that the frame does
    // not trace them again.
    scene.pixels = pixels;
    if let (Some(levels), Some(statistics)) = (&scene.iso, cube.statistics_if_known()) {
        // A level outside the data draws nothing: said, not drawn as an empty frame.
        for (index, level) in levels.iter().enumerate() {
            if !(statistics.min..=statistics.max).contains(&level.value) {
                return Err(crate::error::ProtocolError::new(
                    crate::error::ErrorCode::BadField,
                    format!(
                        "Image: iso.levels[{index}]: {} is outside the data's range {} to {}: no surface there",
                        level.value, statistics.min, statistics.max
                    ),
                ));
            }
        }
    }
    let mask = match (&scene.mask, mask) {
        (None, _) => None,
        (Some(_), Some(mask)) => Some(mask),
        (Some(_), None) => {
            let name = cube.path().file_name().unwrap_or_default().to_string_lossy();
            return Err(super::select::no_mask("Image: mask", &name));
        }
    };
    let crop = Region::from_crop(scene.crop.map(|v| v as usize));
    // A level past a GPU's 3-D texture limit (2048 per axis on llvmpipe, as in WebGL2) is
    // drawn by the CPU ray caster, which has none: the picture shows the whole crop at the
    // level it needs, however many channels the cube has.
    let cpu_fallback;
    let (renderer, (level, region)) = match level_to_draw(renderer, cube, &scene, &crop) {
        Err(_) if renderer.is_gpu() => {
            cpu_fallback = Renderer::Cpu(CpuRenderer::shared());
            (&cpu_fallback, level_to_draw(&cpu_fallback, cube, &scene, &crop)?)
        }
        chosen => (renderer, chosen?),
    };
    let (xy, z) = (level.xy, level.z);
    let factors = level.factors().map(|f| f as u32);
    let cost = frame_cost(&scene, factors);
    if cost > max_frame_samples {
        return Err(crate::error::ProtocolError::new(
            crate::error::ErrorCode::LimitExceeded,
            format!(
                "the frame would take up to {cost} samples ({}×{} pixels at level ({xy}, {z}), \
                 step {}), past the budget max_frame_samples = {max_frame_samples}: ask for \
                 fewer pixels or a larger step",
                scene.width, scene.height, scene.step
            ),
        ));
    }
    if let Some(mask) = mask {
        scene.labels = Some(mask.labels_over(level, &region)?);
    }
    let key = render::VolumeKey {
        data: cube.id(),
        xy,
        z,
        start: region.start,
        extent: region.shape().to_array(),
    };
    let mut read_ms = 0.0;
    let (frame, timings) = match renderer.render_cached(&scene, key, cancel)? {
        Some(rendered) => rendered,
        None => {
            let started = Instant::now();
            let values = cube.read_region_cached(level, &region, service.brick_cache())?;
            read_ms = milliseconds(started.elapsed());
            let volume = LevelVolume { values: values.view(), factors, origin: region.start };
            let drawn = renderer.render(&scene, &volume, Some(key), cancel);
            // Released while it was drawn: the volume it just kept is of no use to anyone.
            if cube.is_released() {
                renderer.forget(cube.id());
            }
            drawn?
        }
    };
    Ok(Drawn { frame, scene, level, read_ms, timings })
}

/// Which part of a request a reply draws: all of it, or one of a progressive request's stages
/// (the final one finishing the preview's frame).
pub(crate) enum Stage {
    Only,
    Preview,
    Final(Option<std::sync::Arc<render::Frame>>),
}

/// Renders `request` (the part `stage` says) from `cube` and builds the reply, with the frame
/// drawn; `cancel` stops the frame in progress (then the result is `RenderError::Cancelled`,
/// never sent).
pub(crate) fn render_reply(
    service: &Service,
    cube: &Cube,
    mask: Option<&super::select::Mask>,
    request: &ImageRequest,
    framing: Framing,
    cancel: &Cancel,
    stage: Stage,
) -> Result<(Outbound, render::Frame)> {
    let (pixels, stage) = match stage {
        Stage::Only => (render::Pixels::All, None),
        Stage::Preview => (render::Pixels::Preview, Some("preview")),
        Stage::Final(preview) => {
            (preview.map_or(render::Pixels::All, render::Pixels::Rest), Some("final"))
        }
    };
    let Drawn { frame, scene, level, read_ms, timings } =
        draw(service, cube, mask, request, cancel, pixels)?;
    let (xy, z) = (level.xy, level.z);
    let started = Instant::now();
    let encoded = render::encode::encode(&frame, scene.format, scene.quality)?;
    let encode_ms = milliseconds(started.elapsed());
    let header = messages::ImageHeader {
        message_type: "Image",
        request_id: request.request_id,
        width: frame.width,
        height: frame.height,
        format: match scene.format {
            ImageFormat::Jpeg => "jpeg",
            ImageFormat::Png => "png",
        },
        level: LevelRequest { xy, z },
        timings: ImageTimings {
            read_ms,
            upload_ms: milliseconds(timings.upload),
            render_ms: milliseconds(timings.render),
            readback_ms: milliseconds(timings.readback),
            encode_ms,
        },
        stage,
        depth: frame
            .depth
            .as_ref()
            .map(|_| messages::DepthLayout { encoding: "float32_le", image_bytes: encoded.len() }),
    };
    let depth: Vec<u8> = frame.depth.iter().flatten().flat_map(|d| d.to_le_bytes()).collect();
    let outbound = if framing == Framing::Binary {
        let mut payload = encoded;
        payload.extend_from_slice(&depth);
        Outbound { bytes: messages::binary_frame(&header, &payload), binary: true, compress: false }
    } else {
        let mut json = serde_json::to_value(&header).expect("headers serialise");
        json["data"] = base64::engine::general_purpose::STANDARD.encode(&encoded).into();
        if frame.depth.is_some() {
            json["depth_data"] = base64::engine::general_purpose::STANDARD.encode(&depth).into();
        }
        Outbound {
            bytes: serde_json::to_vec(&json).expect("serialise"),
            binary: false,
            compress: false,
        }
    };
    Ok((outbound, frame))
}
