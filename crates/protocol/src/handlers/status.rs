//! The FileStatus handler: how far a big cube's background pass is, with the estimates that
//! stand until it is done or the exact numbers after (see `estimates.rs`).

use crate::error::Result;
use crate::estimates::{describe, is_approximate, levels};
use crate::handlers::Selected;
use crate::messages;
use crate::service::Service;

pub(crate) fn file_status(
    service: &Service,
    selected: &Selected,
    request: &messages::FileStatusRequest,
) -> Result<messages::FileStatusReply> {
    let cube = &selected.cube;
    let pass = service.estimates.pass_of(cube);
    let exact = cube.statistics_if_known();
    let (statistics, pass) = match (exact, &pass) {
        // Done: the exact numbers, and the pass forgotten.
        (Some(stats), _) => (describe(stats, None), None),
        (None, Some(pass)) => (describe(&pass.statistics, Some(&pass.estimate)), Some(pass)),
        (None, None) => (describe(cube.statistics()?, None), None),
    };
    Ok(messages::FileStatusReply {
        message_type: "FileStatus",
        request_id: request.request_id,
        file: selected.name.clone(),
        file_id: request.file_id,
        exact: statistics.estimated.is_none()
            && !is_approximate(cube, pass.map(|p| p.as_ref()), cube.ladder().coarsest()),
        progress: pass.map_or(1.0, |p| p.progress()),
        error: pass.and_then(|p| p.failure()),
        levels: levels(cube, pass.map(|p| p.as_ref())),
        statistics,
    })
}
