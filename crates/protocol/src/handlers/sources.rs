//! The Sources handler: every source the selection's mask labels (`cube::measure_sources`, one
//! full-resolution pass, kept with the selection), each with its centroid's world coordinates
//! through the cube's WCS as `Coordinates` gives them.

use std::sync::Arc;

use crate::error::{ErrorCode, ProtocolError, Result};
use crate::handlers::coordinates::axes_of;
use crate::handlers::select::{require_mask, Selected};
use crate::messages::{self, SourceRow, SourcesReply};

pub(crate) fn sources(
    selected: &Selected,
    request: &messages::SourcesRequest,
    stop: &dyn Fn() -> bool,
) -> Result<SourcesReply> {
    let mask = require_mask(selected, "Sources")?;
    let measured = match mask.measured.get() {
        Some(measured) => Arc::clone(measured),
        None => {
            let measured =
                cube::measure_sources(&selected.cube, &mask.cube, stop)?.ok_or_else(|| {
                    ProtocolError::new(
                        ErrorCode::Internal,
                        "Sources: stopped as the session closed",
                    )
                })?;
            Arc::clone(mask.measured.get_or_init(|| Arc::new(measured)))
        }
    };
    let centroids: Vec<[f64; 3]> =
        measured.sources.iter().filter_map(|source| source.centroid).collect();
    let converted = selected.cube.voxels_to_world(&centroids)?;
    let mut world = converted.as_ref().map(|c| c.points.iter());
    let sources = measured
        .sources
        .iter()
        .map(|source| SourceRow {
            id: source.id,
            voxels: source.voxels,
            finite: source.finite,
            sum: source.sum,
            peak: source.peak,
            centroid: source.centroid,
            world: source
                .centroid
                .and_then(|_| world.as_mut().and_then(|points| points.next()))
                .and_then(|point| point.as_ref().ok().cloned()),
            bbox: source.bbox,
            channels: source.channels,
        })
        .collect();
    let mut notes = Vec::new();
    if measured.sources.is_empty() {
        notes.push(format!("{} labels no voxel: the source finder found no source", mask.name));
    }
    Ok(SourcesReply {
        message_type: "Sources",
        request_id: request.request_id,
        file: selected.name.clone(),
        file_id: request.file_id,
        mask: mask.name.clone(),
        axes: converted.as_ref().map(|c| axes_of(&selected.cube, c)).unwrap_or_default(),
        sources,
        labelled_voxels: measured.labelled_voxels,
        notes,
    })
}
