//! The FileSelect handler: a cube of the served root opened (or found open), and described —
//! shape, levels, statistics with a robust noise σ (estimated for a big FITS file, see
//! `quick.rs`), axes — in the BigFileDimensions reply.

use std::sync::Arc;

use crate::error::{ErrorCode, ProtocolError, Result};
use crate::messages;
use crate::service::Selected;
use crate::session::Session;

impl Session {
    pub(crate) fn file_select(
        &self,
        request: &messages::FileSelectRequest,
    ) -> Result<(Arc<Selected>, messages::BigFileDimensions)> {
        let path = self.service.root.resolve(&request.file)?;
        if !path.is_file() {
            return Err(ProtocolError::new(
                ErrorCode::UnknownFile,
                format!("{:?} is not a file", request.file),
            ));
        }
        let cube = self.service.open_cube(&path)?;
        let (stats, pass) = self.service.quick.statistics_for(&cube, &path)?;
        let statistics = crate::quick::describe(&stats, pass.as_ref().map(|p| &p.estimate));
        let noise_sigma = statistics.noise_sigma;
        let ladder = cube.ladder();
        let coarsest = ladder.coarsest();
        let reply = messages::BigFileDimensions {
            message_type: "BigFileDimensions",
            request_id: request.request_id,
            file: self.service.root.relative_name(&path),
            format: cube.format().name(),
            dimensions: cube.shape().to_array(),
            brick_size: cube::BRICK_SIZE,
            levels: crate::quick::levels(&cube, pass.as_deref()),
            coarsest: messages::LevelRequest { xy: coarsest.xy, z: coarsest.z },
            statistics,
            axes: cube.axes().clone(),
            notes: cube.notes().to_vec(),
        };
        let selected = Arc::new(Selected {
            name: reply.file.clone(),
            cube: Arc::clone(&cube),
            noise_sigma,
            pass,
        });
        Ok((selected, reply))
    }
}
