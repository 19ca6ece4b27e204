//! The Slice and Spectrum handlers: a plane through the full-resolution cube (any orientation:
//! an XZ plane is RA–velocity, a plane containing the spectral axis a position–velocity
//! diagram) and the spectrum of a spaxel or a sky region, answered exactly from the cube's
//! bricks and reads (`cube::Cube::sample_plane`, `cube::Cube::spectrum`), with the world
//! coordinates a client labels them with.

use base64::Engine;
use cube::{BrickCache, Cube, Plane, SkyRegion, Statistic};

use super::coordinates::axes_of;
use crate::error::{ErrorCode, ProtocolError, Result};
use crate::messages::{
    self, SliceHeader, SliceRequest, SliceWorld, SpectrumReply, SpectrumRequest,
    MAX_POLYGON_VERTICES, MAX_SLICE_PIXELS, SLICE_EDGE_POINTS,
};
use crate::outbound::Outbound;

/// The most voxels one Spectrum reads (its region's bounding box times its channels): 2³⁰,
/// 4 GiB of float32.
pub(crate) const MAX_SPECTRUM_VOXELS: u64 = 1 << 30;

fn bad(message: String) -> ProtocolError {
    ProtocolError::new(ErrorCode::BadField, message)
}

fn length(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Checks a Slice request's plane: finite, non-empty, within the pixel limit, `u` and `v`
/// neither zero nor parallel.
pub(crate) fn plane_of(request: &SliceRequest) -> Result<Plane> {
    let finite = |name: &str, v: [f64; 3]| {
        if v.iter().all(|c| c.is_finite() && c.abs() <= 1e9) {
            Ok(())
        } else {
            Err(bad(format!("Slice: {name} must be three finite numbers within ±1e9, not {v:?}")))
        }
    };
    finite("origin", request.origin)?;
    finite("u", request.u)?;
    finite("v", request.v)?;
    let pixels = request.width as u64 * request.height as u64;
    if pixels == 0 {
        return Err(bad(format!(
            "Slice: width and height must be at least 1 ({}×{})",
            request.width, request.height
        )));
    }
    if pixels > MAX_SLICE_PIXELS {
        return Err(ProtocolError::new(
            ErrorCode::LimitExceeded,
            format!(
                "Slice: {}×{} pixels; at most {MAX_SLICE_PIXELS} (4096²) in one request",
                request.width, request.height
            ),
        ));
    }
    let (u, v) = (request.u, request.v);
    for (name, step) in [("u", u), ("v", v)] {
        if length(step) == 0.0 {
            return Err(bad(format!("Slice: {name} is zero; a plane needs two steps")));
        }
    }
    let normal = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
    if length(normal) <= 1e-9 * length(u) * length(v) {
        return Err(bad(format!("Slice: u {u:?} and v {v:?} are parallel; they span no plane")));
    }
    Ok(Plane {
        origin: request.origin,
        u,
        v,
        width: request.width as usize,
        height: request.height as usize,
    })
}

/// World coordinates of the plane's corners and of points along its top and left edges.
fn slice_world(cube: &Cube, plane: &Plane) -> Result<Option<SliceWorld>> {
    let (w, h) = (plane.width - 1, plane.height - 1);
    let along = |n: usize| -> Vec<f64> {
        let points = SLICE_EDGE_POINTS.min(n + 1);
        (0..points)
            .map(|k| if points == 1 { 0.0 } else { (k * n) as f64 / (points - 1) as f64 })
            .collect()
    };
    let (along_u_pixels, along_v_pixels) = (along(w), along(h));
    let at = |i: f64, j: f64| {
        [0, 1, 2].map(|axis| plane.origin[axis] + i * plane.u[axis] + j * plane.v[axis])
    };
    let mut voxels =
        vec![at(0.0, 0.0), at(w as f64, 0.0), at(0.0, h as f64), at(w as f64, h as f64)];
    voxels.extend(along_u_pixels.iter().map(|&i| at(i, 0.0)));
    voxels.extend(along_v_pixels.iter().map(|&j| at(0.0, j)));
    let Some(converted) = cube.voxels_to_world(&voxels).map_err(ProtocolError::from)? else {
        return Ok(None);
    };
    let mut points = converted.points.iter().map(|point| point.as_ref().ok().cloned());
    let mut take = |n: usize| points.by_ref().take(n).collect::<Vec<_>>();
    let corners = take(4);
    let along_u = take(along_u_pixels.len());
    let along_v = take(along_v_pixels.len());
    Ok(Some(SliceWorld {
        axes: axes_of(cube, &converted),
        corners,
        along_u_pixels,
        along_u,
        along_v_pixels,
        along_v,
    }))
}

/// Samples the request's plane through `cube` (named `name` in the reply).
pub(crate) fn slice(
    bricks: &BrickCache,
    name: String,
    cube: &Cube,
    request: &SliceRequest,
) -> Result<Outbound> {
    let plane = plane_of(request)?;
    let sampled = cube.sample_plane(&plane, bricks).map_err(ProtocolError::from)?;
    let header = SliceHeader {
        message_type: "Slice",
        request_id: request.request_id,
        file: name,
        file_id: request.file_id,
        width: request.width,
        height: request.height,
        origin: request.origin,
        u: request.u,
        v: request.v,
        encoding: "float32_le",
        finite: sampled.finite,
        all_nan: sampled.finite == 0,
        bricks: sampled.bricks,
        read_from: sampled.read_from,
        world: slice_world(cube, &plane)?,
    };
    let payload: Vec<u8> = sampled.values.iter().flat_map(|v| v.to_le_bytes()).collect();
    Ok(if request.binary {
        Outbound { bytes: messages::binary_frame(&header, &payload), binary: true, compress: false }
    } else {
        let mut json = serde_json::to_value(&header).expect("headers serialise");
        json["data"] = base64::engine::general_purpose::STANDARD.encode(&payload).into();
        Outbound {
            bytes: serde_json::to_vec(&json).expect("serialise"),
            binary: false,
            compress: true,
        }
    })
}

/// The region a Spectrum request names, checked against the cube's `nx × ny` spaxels.
fn region_of(
    request: &SpectrumRequest,
    nx: usize,
    ny: usize,
) -> Result<(SkyRegion, Option<String>)> {
    match (request.x, request.y, &request.region) {
        (Some(x), Some(y), None) => {
            let integral = |c: f64, n: usize| c.fract() == 0.0 && c >= 0.0 && c < n as f64;
            if !integral(x, nx) || !integral(y, ny) {
                return Err(bad(format!(
                    "Spectrum: x {x} and y {y} must name a spaxel: integers from 0 to {} and {}",
                    nx - 1,
                    ny - 1
                )));
            }
            Ok((SkyRegion::Column { x: x as usize, y: y as usize }, None))
        }
        (None, None, Some(region)) => {
            let given = [region.bounds.is_some(), region.ellipse.is_some(), region.polygon.is_some()];
            if given.iter().filter(|&&g| g).count() != 1 {
                return Err(bad(
                    "Spectrum: region takes exactly one of \"box\", \"ellipse\" and \"polygon\"".into(),
                ));
            }
            if let Some([x0, x1, y0, y1]) = region.bounds {
                if x0 >= x1 || y0 >= y1 {
                    return Err(bad(format!(
                        "Spectrum: box [{x0}, {x1}, {y0}, {y1}] is empty (half-open: x0 < x1, y0 < y1)"
                    )));
                }
                let clip = |c: i64, n: usize| c.clamp(0, n as i64) as usize;
                let bounds = [clip(x0, nx), clip(x1, nx), clip(y0, ny), clip(y1, ny)];
                return Ok((SkyRegion::Box { bounds }, None));
            }
            if let Some(parameters) = region.ellipse {
                let [_, _, a, b, _] = parameters;
                if parameters.iter().any(|p| !p.is_finite() || p.abs() > 1e9) || a <= 0.0 || b <= 0.0 {
                    return Err(bad(format!(
                        "Spectrum: ellipse {parameters:?} needs finite numbers and semi-axes a, b > 0"
                    )));
                }
                return Ok((SkyRegion::Ellipse { parameters }, None));
            }
            let vertices = region.polygon.clone().unwrap_or_default();
            if vertices.len() < 3 {
                return Err(bad(format!(
                    "Spectrum: a polygon needs at least three vertices, not {}",
                    vertices.len()
                )));
            }
            if vertices.len() > MAX_POLYGON_VERTICES {
                return Err(ProtocolError::new(
                    ErrorCode::LimitExceeded,
                    format!(
                        "Spectrum: a polygon of {} vertices; at most {MAX_POLYGON_VERTICES}",
                        vertices.len()
                    ),
                ));
            }
            if vertices.iter().flatten().any(|c| !c.is_finite() || c.abs() > 1e9) {
                return Err(bad("Spectrum: polygon vertices must be finite numbers within ±1e9".into()));
            }
            let note = cube::self_intersecting(&vertices).then(|| {
                "the polygon's edges cross: a spaxel is inside by the even–odd rule (where the \
                 polygon overlaps itself an even number of times, it is outside)"
                    .to_string()
            });
            Ok((SkyRegion::Polygon { vertices }, note))
        }
        _ => Err(bad(
            "Spectrum: give \"x\" and \"y\" (a spaxel) or \"region\" (box, ellipse or polygon), one of them"
                .into(),
        )),
    }
}

/// The spectrum the request asks for, from `cube` (named `name` in the reply).
pub(crate) fn spectrum(
    bricks: &BrickCache,
    name: String,
    cube: &Cube,
    request: &SpectrumRequest,
) -> Result<SpectrumReply> {
    let shape = cube.shape();
    let (region, note) = region_of(request, shape.x, shape.y)?;
    let (statistic, label) = match request.statistic.as_deref() {
        None if matches!(region, SkyRegion::Column { .. }) => (Statistic::Mean, "value"),
        None | Some("mean") => (Statistic::Mean, "mean"),
        Some("sum") => (Statistic::Sum, "sum"),
        Some("max") => (Statistic::Max, "max"),
        Some(other) => {
            return Err(bad(format!(
                "Spectrum: statistic {other:?}: expected \"mean\", \"sum\" or \"max\""
            )))
        }
    };
    let [z0, z1] = request.channels.unwrap_or([0, shape.z as i64]);
    if z0 < 0 || z1 > shape.z as i64 || z0 >= z1 {
        return Err(bad(format!(
            "Spectrum: channels [{z0}, {z1}] must be a non-empty half-open range within [0, {}]",
            shape.z
        )));
    }
    let (z0, z1) = (z0 as usize, z1 as usize);
    let ([x0, x1, y0, y1], inside) = region.spaxels(shape.x, shape.y);
    if !inside.contains(&true) {
        return Err(bad(
            "Spectrum: the region holds no spaxel of the cube (a spaxel is inside when its centre is)"
                .into(),
        ));
    }
    let voxels = ((x1 - x0) * (y1 - y0)) as u64 * (z1 - z0) as u64;
    if voxels > MAX_SPECTRUM_VOXELS {
        return Err(ProtocolError::new(
            ErrorCode::LimitExceeded,
            format!(
                "Spectrum: the region's box times its channels is {voxels} voxels; at most \
                 {MAX_SPECTRUM_VOXELS}: ask for fewer channels or a smaller region"
            ),
        ));
    }
    let spectrum =
        cube.spectrum(&region, statistic, z0..z1, bricks).map_err(ProtocolError::from)?;
    // The spectral axis's world value of each channel, at the region's centre.
    let (cx, cy) = ((x0 + x1 - 1) as f64 / 2.0, (y0 + y1 - 1) as f64 / 2.0);
    let points: Vec<[f64; 3]> = (z0..z1).map(|z| [cx, cy, z as f64]).collect();
    let (spectral_axis, world) =
        match (cube.voxels_to_world(&points).map_err(ProtocolError::from)?, cube.z_axis()) {
            (Some(converted), Some(z_axis)) => {
                let axis = axes_of(cube, &converted).into_iter().nth(z_axis);
                let world = converted
                    .points
                    .iter()
                    .map(|point| point.as_ref().ok().and_then(|p| p.get(z_axis).copied()))
                    .collect();
                (axis, world)
            }
            _ => (None, vec![None; z1 - z0]),
        };
    Ok(SpectrumReply {
        message_type: "Spectrum",
        request_id: request.request_id,
        file: name,
        file_id: request.file_id,
        channels: [z0, z1],
        statistic: label,
        spaxels: spectrum.spaxels,
        values: spectrum.values,
        unit: cube.header().string("BUNIT").unwrap_or_default().trim().to_string(),
        spectral_axis,
        world,
        read_from: spectrum.read_from,
        note,
    })
}
