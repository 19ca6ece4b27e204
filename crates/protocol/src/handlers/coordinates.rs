//! The Coordinates handler: points converted between 0-based voxel positions and world
//! coordinates through the cube's WCS, by wcslib (`cube::wcs`), for the client's axes, labels and
//! catalogue markers. One conversion per request; a point that does not convert is `null` with
//! its reason, the others unaffected.

use std::sync::Arc;

use cube::Cube;

use crate::error::{ErrorCode, ProtocolError, Result};
use crate::messages::{self, CoordinateAxis, CoordinateFailure, MAX_COORDINATE_POINTS};
use crate::service::Service;

/// The cube a Coordinates request names by `file`, opened (not selected); `None` when it names
/// none (then the caller takes `file_id` or the selection).
pub(crate) fn named_cube(
    service: &Service,
    request: &messages::CoordinatesRequest,
) -> Result<Option<(String, Arc<Cube>)>> {
    cube_named("Coordinates", service, request.file.as_deref(), request.file_id)
}

/// The cube a request of `kind` names by `file` (opened, not selected), refusing `file` beside
/// `file_id`; `None` when it names no file.
pub(crate) fn cube_named(
    kind: &str,
    service: &Service,
    file: Option<&str>,
    file_id: Option<i64>,
) -> Result<Option<(String, Arc<Cube>)>> {
    let Some(file) = file else { return Ok(None) };
    if file_id.is_some() {
        return Err(ProtocolError::new(
            ErrorCode::BadField,
            format!("{kind}: \"file\" and \"file_id\" name two images; give one"),
        ));
    }
    let (path, cube) = super::select::open_named(service, file)?;
    Ok(Some((service.root.relative_name(&path), cube)))
}

/// The cube's WCS axes as `Coordinates` names them: wcslib's CTYPE and unit, and the voxel
/// coordinate that runs along each.
pub(crate) fn axes_of(cube: &Cube, converted: &cube::wcs::Converted) -> Vec<CoordinateAxis> {
    let z_axis = cube.z_axis();
    converted
        .ctype
        .iter()
        .zip(&converted.cunit)
        .enumerate()
        .map(|(axis, (name, unit))| CoordinateAxis {
            name: name.clone(),
            unit: unit.clone(),
            voxel: match axis {
                0 => Some("x"),
                1 => Some("y"),
                _ if Some(axis) == z_axis => Some("z"),
                _ => None,
            },
        })
        .collect()
}

pub(crate) fn coordinates(
    name: String,
    cube: &Cube,
    request: &messages::CoordinatesRequest,
) -> Result<messages::CoordinatesReply> {
    let bad = |message: String| ProtocolError::new(ErrorCode::BadField, message);
    let count = match (&request.pixels, &request.world) {
        (Some(pixels), None) => pixels.len(),
        (None, Some(world)) => world.len(),
        _ => {
            return Err(bad(
                "Coordinates: give \"pixels\" (to convert to world) or \"world\" (to pixels), one of them"
                    .into(),
            ))
        }
    };
    if count > MAX_COORDINATE_POINTS {
        return Err(ProtocolError::new(
            ErrorCode::LimitExceeded,
            format!("Coordinates: {count} points; at most {MAX_COORDINATE_POINTS} in one request"),
        ));
    }
    let no_wcs = || {
        ProtocolError::new(
            ErrorCode::BadFile,
            format!("{name}: the header has no world coordinates"),
        )
    };
    let cube_error =
        |error: cube::CubeError| ProtocolError::new(ErrorCode::BadFile, error.to_string());
    let mut failures = Vec::new();
    let mut fail =
        |index: usize, reason: String| failures.push(CoordinateFailure { index, reason });
    let (converted, world, pixels) = if let Some(pixels) = &request.pixels {
        let converted = cube.voxels_to_world(pixels).map_err(cube_error)?.ok_or_else(no_wcs)?;
        let world = converted
            .points
            .iter()
            .enumerate()
            .map(|(index, point)| {
                point.as_ref().map_err(|reason| fail(index, reason.clone())).ok().cloned()
            })
            .collect();
        (converted, Some(world), None)
    } else {
        let world = request.world.as_deref().unwrap_or_default();
        let (converted, voxels) =
            cube.world_to_voxels(world).map_err(|e| bad(e.to_string()))?.ok_or_else(no_wcs)?;
        let pixels = voxels
            .into_iter()
            .enumerate()
            .map(|(index, point)| point.map_err(|reason| fail(index, reason)).ok())
            .collect();
        (converted, None, Some(pixels))
    };
    let axes = axes_of(cube, &converted);
    Ok(messages::CoordinatesReply {
        message_type: "Coordinates",
        request_id: request.request_id,
        file: name,
        file_id: request.file_id,
        axes,
        world,
        pixels,
        failures,
    })
}
