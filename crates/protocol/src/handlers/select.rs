//! The FileSelect handler: a cube of the served root opened (or found open), or an image a host
//! registered, described — shape, levels, statistics with a robust noise σ (estimated for a big
//! FITS file or host image, see `estimates.rs`), axes — in the BigFileDimensions reply; and
//! [`Selected`], what the later requests of the session work on, with the source finder's mask
//! the FileSelect named beside the cube ([`Mask`]: checked to lie on the cube's grid).

use std::sync::{Arc, OnceLock};

use cube::{Cube, Level, Region};
use parking_lot::Mutex;

use crate::error::{ErrorCode, ProtocolError, Result};
use crate::estimates::{self, ExactPass};
use crate::messages;
use crate::service::Service;

/// The cube a session selected.
pub(crate) struct Selected {
    pub(crate) name: String,
    pub(crate) cube: Arc<Cube>,
    /// Robust noise σ, for `accuracy_sigma`.
    pub(crate) noise_sigma: Option<f64>,
    /// The background pass computing the exact statistics and coarsest level, while one runs.
    pub(crate) pass: Option<Arc<ExactPass>>,
    /// The mask selected with it.
    pub(crate) mask: Option<Mask>,
}

/// A mask a FileSelect named, opened, before it is checked against the cube.
pub(crate) struct NamedMask {
    /// Relative to the root, or the host's name for it.
    pub(crate) name: String,
    /// The host's id, for a host's image.
    pub(crate) file_id: Option<i64>,
    pub(crate) cube: Arc<Cube>,
}

/// A source finder's mask on the selected cube's grid.
pub(crate) struct Mask {
    pub(crate) name: String,
    pub(crate) file_id: Option<i64>,
    pub(crate) cube: Arc<Cube>,
    /// Its sources once measured: the full-resolution pass is made once per selection.
    pub(crate) measured: OnceLock<Arc<cube::MeasuredSources>>,
    /// The labels of the box the last still drew: the next still of the same view (every
    /// frame of a drag) reads nothing.
    last_labels: Mutex<Option<(Level, Region, Arc<render::LabelVolume>)>>,
}

impl Mask {
    /// The mask a FileSelect named, for `data`: refused when it lies on another grid.
    pub(crate) fn new(named: NamedMask, data: &Cube) -> Result<Mask> {
        let NamedMask { name, file_id, cube } = named;
        if let Some(why) = cube::mask_grid_mismatch(data, &cube) {
            return Err(ProtocolError::new(
                ErrorCode::BadField,
                format!("FileSelect: mask {name}: {why}"),
            ));
        }
        Ok(Mask { name, file_id, cube, measured: OnceLock::new(), last_labels: Mutex::new(None) })
    }

    /// Its labels over `region` of `level`, as a still draws them.
    pub(crate) fn labels_over(
        &self,
        level: Level,
        region: &Region,
    ) -> Result<Arc<render::LabelVolume>> {
        if let Some((l, r, labels)) = &*self.last_labels.lock() {
            if *l == level && r == region {
                return Ok(Arc::clone(labels));
            }
        }
        let labels =
            Arc::new(render::LabelVolume::new(self.cube.read_level_labels(level, region)?.view()));
        *self.last_labels.lock() = Some((level, *region, Arc::clone(&labels)));
        Ok(labels)
    }
}

/// The mask `selected` carries, or the Error that says how to select one.
pub(crate) fn require_mask<'a>(selected: &'a Selected, kind: &str) -> Result<&'a Mask> {
    selected.mask.as_ref().ok_or_else(|| no_mask(kind, &selected.name))
}

/// The Error of a request of `kind` that needs a mask the cube `name` was selected without.
pub(crate) fn no_mask(kind: &str, name: &str) -> ProtocolError {
    ProtocolError::new(
        ErrorCode::BadField,
        format!("{kind}: {name} was selected without a mask: FileSelect with \"mask\" (or \"mask_file_id\")"),
    )
}

/// The selection a request needs, or the Error that says to select first.
pub(crate) fn require_selected(selected: Option<Arc<Selected>>) -> Result<Arc<Selected>> {
    selected.ok_or_else(|| {
        ProtocolError::new(ErrorCode::NoFileSelected, "no cube selected: send FileSelect first")
    })
}

pub(crate) fn file_select(
    service: &Service,
    request: &messages::FileSelectRequest,
    mask: Option<NamedMask>,
) -> Result<(Arc<Selected>, messages::BigFileDimensions)> {
    let Some(file) = &request.file else {
        return Err(ProtocolError::new(
            ErrorCode::BadField,
            "FileSelect: name a file (\"file\", relative to the root) or a host's image (\"file_id\")",
        ));
    };
    let (path, cube) = open_named(service, file)?;
    let mask = mask.map(|named| Mask::new(named, &cube)).transpose()?;
    let (stats, pass) = service.estimates.statistics_for(&cube, &path)?;
    Ok(describe(service.root.relative_name(&path), None, cube, stats, pass, mask, request))
}

/// The cube a request names by `file` (relative to the root), opened or found open, with its
/// path.
pub(crate) fn open_named(service: &Service, file: &str) -> Result<(std::path::PathBuf, Arc<Cube>)> {
    let path = service.root.resolve(file)?;
    if !path.is_file() {
        return Err(ProtocolError::new(ErrorCode::UnknownFile, format!("{file:?} is not a file")));
    }
    let cube = service.open_cube(&path)?;
    Ok((path, cube))
}

/// FileSelect of the image a host registered under `file_id`: exact statistics, or for a big
/// image estimates with the background pass reading it through the host (`estimates.rs`); no
/// derived cache (there may be no file).
pub(crate) fn file_select_host(
    service: &Service,
    file_id: i64,
    cube: Arc<Cube>,
    request: &messages::FileSelectRequest,
    mask: Option<NamedMask>,
) -> Result<(Arc<Selected>, messages::BigFileDimensions)> {
    if request.file.is_some() {
        return Err(ProtocolError::new(
            ErrorCode::BadField,
            "FileSelect: \"file\" and \"file_id\" name two images; give one",
        ));
    }
    let mask = mask.map(|named| Mask::new(named, &cube)).transpose()?;
    let (stats, pass) = service.estimates.statistics_for_host(&cube)?;
    let name = cube.path().display().to_string();
    Ok(describe(name, Some(file_id), cube, stats, pass, mask, request))
}

fn describe(
    name: String,
    file_id: Option<i64>,
    cube: Arc<Cube>,
    stats: cube::Statistics,
    pass: Option<Arc<ExactPass>>,
    mask: Option<Mask>,
    request: &messages::FileSelectRequest,
) -> (Arc<Selected>, messages::BigFileDimensions) {
    let statistics = estimates::describe(&stats, pass.as_ref().map(|p| &p.estimate));
    let noise_sigma = statistics.noise_sigma;
    let ladder = cube.ladder();
    let coarsest = ladder.coarsest();
    let reply = messages::BigFileDimensions {
        message_type: "BigFileDimensions",
        request_id: request.request_id,
        file: name,
        file_id,
        format: cube.format().name(),
        dimensions: cube.shape().to_array(),
        brick_size: cube::BRICK_SIZE,
        levels: estimates::levels(&cube, pass.as_deref()),
        coarsest: messages::LevelRequest { xy: coarsest.xy, z: coarsest.z },
        statistics,
        axes: cube.axes().clone(),
        notes: cube.notes().to_vec(),
        codecs: messages::codec_descriptions(),
        mask: mask.as_ref().map(|mask| messages::MaskDescription {
            file: mask.name.clone(),
            file_id: mask.file_id,
            format: mask.cube.format().name(),
        }),
    };
    let selected = Arc::new(Selected { name: reply.file.clone(), cube, noise_sigma, pass, mask });
    (selected, reply)
}
