//! The FileSelect handler: a cube of the served root opened (or found open), and described —
//! shape, levels, statistics with a robust noise σ, axes — in the BigFileDimensions reply.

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
        let stats = cube.statistics()?;
        let finite = |v: f64| v.is_finite().then_some(v);
        let noise_sigma = stats.histogram.as_ref().and_then(crate::volume::histogram_noise_sigma);
        let ladder = cube.ladder();
        let coarsest = ladder.coarsest();
        let reply = messages::BigFileDimensions {
            message_type: "BigFileDimensions",
            request_id: request.request_id,
            file: self.service.root.relative_name(&path),
            format: cube.format().name(),
            dimensions: cube.shape().to_array(),
            brick_size: cube::BRICK_SIZE,
            levels: cube
                .levels()
                .into_iter()
                .map(|info| messages::LevelDescription {
                    xy: info.level.xy,
                    z: info.level.z,
                    dimensions: info.dimensions,
                    bricks: info.bricks,
                    stored: info.stored,
                })
                .collect(),
            coarsest: messages::LevelRequest { xy: coarsest.xy, z: coarsest.z },
            statistics: messages::StatisticsDescription {
                min: finite(stats.min),
                max: finite(stats.max),
                mean: finite(stats.mean()),
                std_dev: finite(stats.std_dev()),
                noise_sigma,
                finite_count: stats.finite_count,
                nan_count: stats.nan_count,
                infinite_count: stats.infinite_count,
                histogram: stats.histogram.clone(),
            },
            axes: cube.axes().clone(),
            notes: cube.notes().to_vec(),
        };
        let selected =
            Arc::new(Selected { name: reply.file.clone(), cube: Arc::clone(&cube), noise_sigma });
        Ok((selected, reply))
    }
}
