//! The messages on the wire: one JSON object per text frame, `"type"` naming it; the brick and
//! image replies may instead travel as binary frames (layout in `docs/protocol.md`).

use serde::{Deserialize, Serialize};

use crate::error::{ErrorCode, ProtocolError, Result};

/// A level of detail on the wire: downsampling factors in XY and Z.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
pub struct LevelRequest {
    /// XY factor (a power of two on the cube's ladder).
    pub xy: u32,
    /// Z factor.
    pub z: u32,
}

/// The codec a Volume request asks for.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CodecRequest {
    /// The codec family, `zfp` (the default) or `sz3` (`BigFileDimensions.codecs` lists what the
    /// server encodes).
    #[serde(default)]
    pub kind: Option<String>,
    /// `precision`, `accuracy`, `accuracy_sigma`, `rate` or `reversible` (ZFP); `accuracy` or
    /// `accuracy_sigma` (SZ3).
    pub mode: String,
    /// The mode's parameter (bits, tolerance, tolerance in noise σ, bits per voxel; ignored
    /// for reversible).
    #[serde(default)]
    pub value: f64,
}

/// `FileList`: the cubes and folders in a folder of the served root.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FileListRequest {
    #[serde(rename = "type")]
    _type: String,
    /// Echoed in the reply.
    #[serde(default)]
    pub request_id: Option<u64>,
    /// A folder relative to the root (default: the root).
    #[serde(default)]
    pub directory: String,
}

/// `FileSelect`: open a cube and describe it.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FileSelectRequest {
    #[serde(rename = "type")]
    _type: String,
    /// Echoed in the reply.
    #[serde(default)]
    pub request_id: Option<u64>,
    /// The cube, relative to the served root; or give `file_id`.
    #[serde(default)]
    pub file: Option<String>,
    /// An image the host opened and registered under this id (CARTA's `file_id`).
    #[serde(default, deserialize_with = "file_id")]
    pub file_id: Option<i64>,
    /// A source finder's mask on the cube's grid (integer labels, 0 for no source), relative to
    /// the served root; or give `mask_file_id`.
    #[serde(default)]
    pub mask: Option<String>,
    /// A mask the host opened and registered under this id.
    #[serde(default, deserialize_with = "file_id")]
    pub mask_file_id: Option<i64>,
}

/// `Sources`: every source the selection's mask labels, measured from the full resolution.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SourcesRequest {
    #[serde(rename = "type")]
    _type: String,
    /// Echoed in the reply.
    #[serde(default)]
    pub request_id: Option<u64>,
    /// The host's image whose mask is meant (FileSelect with it first); default: the selection.
    #[serde(default, deserialize_with = "file_id")]
    pub file_id: Option<i64>,
}

/// `Movie`: frames of a camera turning about the view's up axis, or along a path of cameras,
/// drawn by the still renderer and sent as one MP4 file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MovieRequest {
    #[serde(rename = "type")]
    _type: String,
    /// Echoed in every reply.
    #[serde(default)]
    pub request_id: Option<u64>,
    /// The first frame's view, as an Image request (its size, quality, transfer function,
    /// crop, mode, mask…).
    pub request: render::ImageRequest,
    /// Degrees the camera turns about the view-up axis through the focal point over the movie;
    /// or give `path`.
    #[serde(default)]
    pub orbit: Option<f64>,
    /// Key cameras (at least two), interpolated; or give `orbit`.
    #[serde(default)]
    pub path: Option<Vec<render::request::CameraRequest>>,
    /// Frames, 1 to 3600.
    pub frames: u32,
    /// Frames per second of the file (default 30).
    #[serde(default = "default_fps")]
    pub fps: u32,
    /// The host's image to draw (FileSelect with it first); default: the selection.
    #[serde(default, deserialize_with = "file_id")]
    pub file_id: Option<i64>,
}

fn default_fps() -> u32 {
    30
}

/// `Volume`: the bricks of one level over a crop box.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct VolumeRequest {
    #[serde(rename = "type")]
    _type: String,
    /// Echoed in every reply.
    #[serde(default)]
    pub request_id: Option<u64>,
    /// Half-open box in full-resolution voxels `[x0, x1, y0, y1, z0, z1]` (default: the cube).
    #[serde(default)]
    pub crop: Option<[u64; 6]>,
    /// The level; or give a budget.
    #[serde(default)]
    pub level: Option<LevelRequest>,
    /// Pick the finest level whose crop holds at most this many voxels.
    #[serde(default)]
    pub budget_voxels: Option<u64>,
    /// Pick the finest level whose crop holds at most this many bytes of float32.
    #[serde(default)]
    pub budget_bytes: Option<u64>,
    /// Only these bricks of the level (ids), instead of all those the crop touches.
    #[serde(default)]
    pub bricks: Option<Vec<u64>>,
    /// The codec (default precision 12).
    #[serde(default)]
    pub codec: Option<CodecRequest>,
    /// Bricks in binary frames instead of JSON with base64.
    #[serde(default)]
    pub binary: bool,
    /// Each brick also carries the selection's mask labels over it (losslessly).
    #[serde(default)]
    pub labels: bool,
    /// The host's image to stream (FileSelect with it first); default: the selected cube.
    #[serde(default, deserialize_with = "file_id")]
    pub file_id: Option<i64>,
}

/// `FileStatus`: whether the selected cube's exact statistics and coarsest level are ready
/// (a big cube's are computed in the background after FileSelect answered with estimates).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FileStatusRequest {
    #[serde(rename = "type")]
    _type: String,
    /// Echoed in the reply.
    #[serde(default)]
    pub request_id: Option<u64>,
    /// The host's image asked about (FileSelect with it first); default: the selected cube.
    #[serde(default, deserialize_with = "file_id")]
    pub file_id: Option<i64>,
}

/// `Coordinates`: points converted between 0-based voxel positions and world coordinates
/// through the cube's WCS (wcslib), one way per request: `pixels` in, `world` out, or the
/// reverse. The cube is `file` (relative to the root; opened, not selected), the host's image
/// `file_id`, or the session's selection.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CoordinatesRequest {
    #[serde(rename = "type")]
    _type: String,
    /// Echoed in the reply.
    #[serde(default)]
    pub request_id: Option<u64>,
    /// A file of the served root.
    #[serde(default)]
    pub file: Option<String>,
    /// The host's image (FileSelect with it first).
    #[serde(default, deserialize_with = "file_id")]
    pub file_id: Option<i64>,
    /// Voxel positions `[x, y, z]`, 0-based at full resolution (a voxel's centre is integral).
    #[serde(default)]
    pub pixels: Option<Vec<[f64; 3]>>,
    /// World points: every WCS axis of the cube in the header's order, or only the served
    /// axes' (x, y, z), in the units the reply's `axes` name.
    #[serde(default)]
    pub world: Option<Vec<Vec<f64>>>,
}

/// `Catalogue`: a source list of the served root (CSV with named columns, or SoFiA-2's text
/// catalogue) placed in the cube through its WCS: each row's voxel position, or why not.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CatalogueRequest {
    #[serde(rename = "type")]
    _type: String,
    /// Echoed in the reply.
    #[serde(default)]
    pub request_id: Option<u64>,
    /// The catalogue, relative to the root.
    pub catalogue: String,
    /// The host's image to place it in (FileSelect with it first); default: the selection.
    #[serde(default, deserialize_with = "file_id")]
    pub file_id: Option<i64>,
    /// The rest frequency (Hz) for converting between frequency and velocity; default: the
    /// cube's header's.
    #[serde(default)]
    pub rest_frequency: Option<f64>,
}

/// `Slice`: a plane through the full-resolution cube, sampled on a `width × height` grid:
/// pixel `(i, j)` (row `j` from the top) at voxel position `origin + i·u + j·v`. The cube is
/// `file` (opened, not selected), the host's image `file_id`, or the session's selection.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SliceRequest {
    #[serde(rename = "type")]
    _type: String,
    /// Echoed in the reply.
    #[serde(default)]
    pub request_id: Option<u64>,
    /// A file of the served root.
    #[serde(default)]
    pub file: Option<String>,
    /// The host's image (FileSelect with it first).
    #[serde(default, deserialize_with = "file_id")]
    pub file_id: Option<i64>,
    /// The position of pixel (0, 0), `[x, y, z]`.
    pub origin: [f64; 3],
    /// The step from one column to the next.
    pub u: [f64; 3],
    /// The step from one row to the next.
    pub v: [f64; 3],
    /// Pixels per row.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// The values after the JSON header in one binary frame (default), or base64 in `data`.
    #[serde(default = "default_true")]
    pub binary: bool,
}

fn default_true() -> bool {
    true
}

/// The most pixels one Slice samples (4096²).
pub const MAX_SLICE_PIXELS: u64 = 4096 * 4096;

/// Points along each of a slice's edges whose world coordinates the reply gives.
pub const SLICE_EDGE_POINTS: usize = 17;

/// A `Spectrum` request's region: exactly one of a box, an ellipse and a polygon.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RegionRequest {
    /// `[x0, x1, y0, y1]`, half-open as a crop.
    #[serde(default, rename = "box")]
    pub bounds: Option<[i64; 4]>,
    /// `[cx, cy, a, b, angle_deg]`: semi-axis `a` along `angle_deg` (from +x towards +y).
    #[serde(default)]
    pub ellipse: Option<[f64; 5]>,
    /// Vertices `[[x, y], …]`, at least three; inside by the even–odd rule.
    #[serde(default)]
    pub polygon: Option<Vec<[f64; 2]>>,
}

/// `Spectrum`: the values along the spectral axis at one spaxel (`x`, `y`, integral), or a
/// statistic over a region's spaxels, optionally over `channels` `[z0, z1]` (half-open). The
/// cube is named as for [`SliceRequest`].
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SpectrumRequest {
    #[serde(rename = "type")]
    _type: String,
    /// Echoed in the reply.
    #[serde(default)]
    pub request_id: Option<u64>,
    /// A file of the served root.
    #[serde(default)]
    pub file: Option<String>,
    /// The host's image (FileSelect with it first).
    #[serde(default, deserialize_with = "file_id")]
    pub file_id: Option<i64>,
    /// The spaxel's x (with `y`; instead of `region`).
    #[serde(default)]
    pub x: Option<f64>,
    /// The spaxel's y.
    #[serde(default)]
    pub y: Option<f64>,
    /// The region (instead of `x`, `y`).
    #[serde(default)]
    pub region: Option<RegionRequest>,
    /// `mean` (default), `sum` or `max` over each channel's finite voxels inside.
    #[serde(default)]
    pub statistic: Option<String>,
    /// `[z0, z1]`, half-open; default every channel.
    #[serde(default)]
    pub channels: Option<[i64; 2]>,
}

/// The most vertices a Spectrum's polygon may have.
pub const MAX_POLYGON_VERTICES: usize = 10_000;

/// The most points one Coordinates request converts.
pub const MAX_COORDINATE_POINTS: usize = 100_000;

/// The largest file id: CARTA's are 32-bit and never negative.
pub const MAX_FILE_ID: i64 = i32::MAX as i64;

/// A `file_id` field: an integer from 0 to [`MAX_FILE_ID`].
fn file_id<'de, D: serde::Deserializer<'de>>(
    deserializer: D,
) -> std::result::Result<Option<i64>, D::Error> {
    let value = Option::<serde_json::Value>::deserialize(deserializer)?;
    match value {
        None | Some(serde_json::Value::Null) => Ok(None),
        Some(value) => check_file_id(&value).map(Some).map_err(serde::de::Error::custom),
    }
}

/// Whether `id` can be a host's file id (0 to [`MAX_FILE_ID`]).
pub(crate) fn is_file_id(id: i64) -> bool {
    (0..=MAX_FILE_ID).contains(&id)
}

fn check_file_id(value: &serde_json::Value) -> std::result::Result<i64, String> {
    value.as_i64().filter(|&id| is_file_id(id)).ok_or_else(|| {
        format!(
            "file_id must be an integer from 0 to {MAX_FILE_ID} (a host's file id), not {value}"
        )
    })
}

/// A parsed client message.
#[derive(Clone, Debug, PartialEq)]
pub enum Request {
    /// List a folder.
    FileList(FileListRequest),
    /// Open a cube.
    FileSelect(FileSelectRequest),
    /// How far the selected cube's exact statistics and coarsest level are.
    FileStatus(FileStatusRequest),
    /// Stream bricks.
    Volume(VolumeRequest),
    /// Convert points between voxel and world coordinates.
    Coordinates(CoordinatesRequest),
    /// Place a source catalogue in the cube.
    Catalogue(CatalogueRequest),
    /// Sample a plane through the cube.
    Slice(SliceRequest),
    /// The spectrum of a spaxel or a region.
    Spectrum(SpectrumRequest),
    /// Measure the sources of the selection's mask.
    Sources(SourcesRequest),
    /// Make a movie.
    Movie(Box<MovieRequest>),
    /// Render a frame.
    Image {
        /// The view, as the renderer takes it.
        view: Box<render::ImageRequest>,
        /// How the JPEG/PNG travels (the request's `binary`).
        framing: Framing,
        /// The host's image to draw (FileSelect with it first); default: the selected cube.
        file_id: Option<i64>,
    },
}

/// How a reply's encoded bytes travel: after its JSON header in one binary frame, or as base64
/// inside its JSON (layouts in `docs/protocol.md`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Framing {
    /// A binary frame: `CVOL`, the header's length, the JSON header, the bytes.
    Binary,
    /// A text frame: the JSON header with the bytes as base64 in `data`.
    #[default]
    Json,
}

impl Request {
    /// The request's type name.
    pub fn type_name(&self) -> &'static str {
        match self {
            Request::FileList(_) => "FileList",
            Request::FileSelect(_) => "FileSelect",
            Request::FileStatus(_) => "FileStatus",
            Request::Coordinates(_) => "Coordinates",
            Request::Catalogue(_) => "Catalogue",
            Request::Slice(_) => "Slice",
            Request::Spectrum(_) => "Spectrum",
            Request::Sources(_) => "Sources",
            Request::Movie(_) => "Movie",
            Request::Volume(_) => "Volume",
            Request::Image { .. } => "Image",
        }
    }

    /// The request id, if the client gave one.
    pub fn request_id(&self) -> Option<u64> {
        match self {
            Request::FileList(r) => r.request_id,
            Request::FileSelect(r) => r.request_id,
            Request::FileStatus(r) => r.request_id,
            Request::Coordinates(r) => r.request_id,
            Request::Catalogue(r) => r.request_id,
            Request::Slice(r) => r.request_id,
            Request::Spectrum(r) => r.request_id,
            Request::Sources(r) => r.request_id,
            Request::Movie(r) => r.request_id,
            Request::Volume(r) => r.request_id,
            Request::Image { view, .. } => view.request_id,
        }
    }
}

/// What can be said about a frame that failed to parse: its type and id when readable.
#[derive(Clone, Debug, PartialEq)]
pub struct ParseFailure {
    /// `type`, when it was a string.
    pub request_type: Option<String>,
    /// `request_id`, when it was a number.
    pub request_id: Option<u64>,
    /// Why it failed.
    pub error: ProtocolError,
}

/// Parses one text frame.
pub fn parse(text: &str) -> std::result::Result<Request, ParseFailure> {
    let value: serde_json::Value = serde_json::from_str(text).map_err(|error| ParseFailure {
        request_type: None,
        request_id: None,
        error: ProtocolError::new(ErrorCode::BadJson, format!("not JSON: {error}")),
    })?;
    let Some(object) = value.as_object() else {
        return Err(ParseFailure {
            request_type: None,
            request_id: None,
            error: ProtocolError::new(ErrorCode::BadJson, "a request must be a JSON object"),
        });
    };
    let request_type = object.get("type").and_then(|t| t.as_str()).map(str::to_owned);
    let request_id = object.get("request_id").and_then(|t| t.as_u64());
    let fail = |code: ErrorCode, message: String| ParseFailure {
        request_type: request_type.clone(),
        request_id,
        error: ProtocolError::new(code, message),
    };
    if let Some(id) = object.get("request_id") {
        if !id.is_null() && id.as_u64().is_none() {
            return Err(fail(
                ErrorCode::BadField,
                format!("request_id must be a non-negative integer, not {id}"),
            ));
        }
    }
    let field_error = |error: serde_json::Error| {
        fail(ErrorCode::BadField, format!("{}: {error}", request_type.as_deref().unwrap_or("?")))
    };
    match request_type.as_deref() {
        Some("FileList") => {
            serde_json::from_value(value.clone()).map(Request::FileList).map_err(field_error)
        }
        Some("FileSelect") => {
            serde_json::from_value(value.clone()).map(Request::FileSelect).map_err(field_error)
        }
        Some("FileStatus") => {
            serde_json::from_value(value.clone()).map(Request::FileStatus).map_err(field_error)
        }
        Some("Coordinates") => {
            serde_json::from_value(value.clone()).map(Request::Coordinates).map_err(field_error)
        }
        Some("Catalogue") => {
            serde_json::from_value(value.clone()).map(Request::Catalogue).map_err(field_error)
        }
        Some("Slice") => {
            serde_json::from_value(value.clone()).map(Request::Slice).map_err(field_error)
        }
        Some("Spectrum") => {
            serde_json::from_value(value.clone()).map(Request::Spectrum).map_err(field_error)
        }
        Some("Movie") => serde_json::from_value(value.clone())
            .map(|movie| Request::Movie(Box::new(movie)))
            .map_err(field_error),
        Some("Sources") => {
            serde_json::from_value(value.clone()).map(Request::Sources).map_err(field_error)
        }
        Some("Volume") => {
            serde_json::from_value(value.clone()).map(Request::Volume).map_err(field_error)
        }
        Some("Image") => {
            // `binary` belongs to the transport, not to the renderer's request.
            let mut value = value.clone();
            let framing = match value.as_object_mut().and_then(|o| o.remove("binary")) {
                None | Some(serde_json::Value::Bool(false)) => Framing::Json,
                Some(serde_json::Value::Bool(true)) => Framing::Binary,
                Some(other) => {
                    return Err(fail(
                        ErrorCode::BadField,
                        format!("Image: binary must be true or false, not {other}"),
                    ))
                }
            };
            // So is the image it names: the renderer draws what it is given.
            let file_id =
                match value.as_object_mut().and_then(|o| o.remove("file_id")) {
                    None | Some(serde_json::Value::Null) => None,
                    Some(id) => Some(check_file_id(&id).map_err(|message| {
                        fail(ErrorCode::BadField, format!("Image: {message}"))
                    })?),
                };
            serde_json::from_value::<render::ImageRequest>(value)
                .map(|view| Request::Image { view: Box::new(view), framing, file_id })
                .map_err(field_error)
        }
        Some(other) => Err(fail(
            ErrorCode::UnknownType,
            format!(
                "unknown request type {other:?} (FileList, FileSelect, FileStatus, Coordinates, \
                 Catalogue, Slice, Spectrum, Sources, Volume, Image or Movie)"
            ),
        )),
        None => Err(fail(ErrorCode::UnknownType, "the request has no string \"type\"".into())),
    }
}

/// An entry of a `FileList` reply.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct FileEntry {
    /// Name inside the listed folder.
    pub name: String,
    /// `"file"` or `"directory"`.
    pub kind: &'static str,
    /// `"fits"` or `"hdf5"` for files.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub format: Option<&'static str>,
    /// Size in bytes for files.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub size: Option<u64>,
}

/// The `FileList` reply.
#[derive(Clone, Debug, Serialize)]
pub struct FileListReply {
    #[serde(rename = "type")]
    pub(crate) message_type: &'static str,
    /// The request's id.
    pub request_id: Option<u64>,
    /// The folder listed, relative to the root (`""` for the root).
    pub directory: String,
    /// Its folders then its cubes, each sorted by name.
    pub entries: Vec<FileEntry>,
}

/// A level in `BigFileDimensions`.
#[derive(Clone, Debug, Serialize)]
pub struct LevelDescription {
    /// XY factor.
    pub xy: u32,
    /// Z factor.
    pub z: u32,
    /// Shape in the level's voxels `[x, y, z]`.
    pub dimensions: [usize; 3],
    /// Bricks along x, y, z.
    pub bricks: [usize; 3],
    /// True when the file stores the level (otherwise it is computed on first use).
    pub stored: bool,
    /// True while its bricks are approximated from one plane per slab (a big cube's coarsest
    /// level until the exact pass has read the whole file).
    pub approximate: bool,
}

/// How estimated statistics were made (`StatisticsDescription.estimated`).
#[derive(Clone, Debug, Serialize)]
pub struct EstimateDescription {
    /// Planes read, evenly spaced along z.
    pub planes: usize,
    /// Of how many.
    pub of_planes: usize,
    /// Voxels read.
    pub voxels: u64,
    /// The noise σ's relative standard error: the spread of the sampled planes' robust σ
    /// and the histogram's bin width (null when neither can be said).
    pub noise_sigma_relative_error: Option<f64>,
}

/// Statistics in `BigFileDimensions`.
#[derive(Clone, Debug, Serialize)]
pub struct StatisticsDescription {
    /// Smallest finite value.
    pub min: Option<f64>,
    /// Largest finite value.
    pub max: Option<f64>,
    /// Mean of the finite values.
    pub mean: Option<f64>,
    /// Their standard deviation.
    pub std_dev: Option<f64>,
    /// A robust noise σ estimate from the histogram (1.4826 × MAD), for transfer-function
    /// defaults and `accuracy_sigma`.
    pub noise_sigma: Option<f64>,
    /// Finite voxels.
    pub finite_count: u64,
    /// NaN voxels.
    pub nan_count: u64,
    /// ±Inf voxels.
    pub infinite_count: u64,
    /// The histogram of finite values, when there is one.
    pub histogram: Option<cube::Histogram>,
    /// Null for exact statistics; how they were estimated otherwise (counts, sums and the
    /// histogram scaled to the whole cube, min and max the sample's).
    pub estimated: Option<EstimateDescription>,
}

/// The `FileStatus` reply.
#[derive(Clone, Debug, Serialize)]
pub struct FileStatusReply {
    #[serde(rename = "type")]
    pub(crate) message_type: &'static str,
    /// The request's id.
    pub request_id: Option<u64>,
    /// The selected cube.
    pub file: String,
    /// The host's id of the image, when the request named one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file_id: Option<i64>,
    /// True when the statistics are exact and no level is approximate.
    pub exact: bool,
    /// The background pass's progress, 0 to 1 (1 when there is none to wait for).
    pub progress: f64,
    /// Why the background pass failed, if it did (the estimates then stay).
    pub error: Option<String>,
    /// The statistics now.
    pub statistics: StatisticsDescription,
    /// The levels now (`approximate` cleared once the exact pass is done).
    pub levels: Vec<LevelDescription>,
}

/// One WCS axis of a cube, as a `Coordinates` reply names it.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct CoordinateAxis {
    /// CTYPEi as wcslib read it (e.g. `RA---SIN`, `FREQ`, `VRAD`).
    pub name: String,
    /// The unit of its world values: `deg` on celestial axes, SI on spectral ones.
    pub unit: String,
    /// Which voxel coordinate runs along it (`x`, `y`, `z`), or none for an axis not served
    /// (a Stokes axis: its first plane).
    pub voxel: Option<&'static str>,
}

/// A point a `Coordinates` request could not convert.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct CoordinateFailure {
    /// Its index in the request's list.
    pub index: usize,
    /// Why.
    pub reason: String,
}

/// The `Coordinates` reply: the converted points in the request's order, `null` where a point
/// did not convert (its reason in `failures`).
#[derive(Clone, Debug, Serialize)]
pub struct CoordinatesReply {
    #[serde(rename = "type")]
    pub(crate) message_type: &'static str,
    /// The request's id.
    pub request_id: Option<u64>,
    /// The cube (relative to the root; for a host's image, the name the host gave it).
    pub file: String,
    /// The host's id of the image, when the request named one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file_id: Option<i64>,
    /// The cube's WCS axes in the header's order.
    pub axes: Vec<CoordinateAxis>,
    /// For `pixels` in: world coordinates, every axis.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub world: Option<Vec<Option<Vec<f64>>>>,
    /// For `world` in: voxel positions `[x, y, z]`, 0-based, fractional.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pixels: Option<Vec<Option<[f64; 3]>>>,
    /// The points that did not convert.
    pub failures: Vec<CoordinateFailure>,
}

/// World coordinates along a slice, for labelling its axes: `Coordinates`' conversion of
/// chosen pixels of the plane.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct SliceWorld {
    /// The cube's WCS axes in the header's order (as `Coordinates` names them).
    pub axes: Vec<CoordinateAxis>,
    /// The four corner pixels: `(0, 0)`, `(width − 1, 0)`, `(0, height − 1)`,
    /// `(width − 1, height − 1)`; `null` where a point does not convert.
    pub corners: Vec<Option<Vec<f64>>>,
    /// Pixel columns `i` along the top row…
    pub along_u_pixels: Vec<f64>,
    /// …and their world coordinates.
    pub along_u: Vec<Option<Vec<f64>>>,
    /// Rows `j` along the left column…
    pub along_v_pixels: Vec<f64>,
    /// …and their world coordinates.
    pub along_v: Vec<Option<Vec<f64>>>,
}

/// The `Slice` reply's header: `width · height` float32 values (little-endian, row-major from
/// the top row, NaN for blanks and outside the cube) follow it in the binary frame, or are in
/// `data` as base64.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct SliceHeader {
    #[serde(rename = "type")]
    pub(crate) message_type: &'static str,
    /// The request's id.
    pub request_id: Option<u64>,
    /// The cube (relative to the root; for a host's image, the name the host gave it).
    pub file: String,
    /// The host's id of the image, when the request named one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file_id: Option<i64>,
    /// Pixels per row.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// The plane as asked.
    pub origin: [f64; 3],
    /// The step between columns.
    pub u: [f64; 3],
    /// The step between rows.
    pub v: [f64; 3],
    /// `float32_le`.
    pub encoding: &'static str,
    /// How many values are finite.
    pub finite: usize,
    /// True when the plane misses the cube, or crosses only blanks: every value is NaN.
    pub all_nan: bool,
    /// Full-resolution bricks the plane needed.
    pub bricks: usize,
    /// `bricks` (through the brick cache) or `swizzled` (IDIA's z-fastest copy, for an XZ or
    /// YZ plane through voxel centres).
    pub read_from: &'static str,
    /// For labels; `null` when the header has no world coordinates.
    pub world: Option<SliceWorld>,
}

/// The `Spectrum` reply.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct SpectrumReply {
    #[serde(rename = "type")]
    pub(crate) message_type: &'static str,
    /// The request's id.
    pub request_id: Option<u64>,
    /// The cube (relative to the root; for a host's image, the name the host gave it).
    pub file: String,
    /// The host's id of the image, when the request named one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file_id: Option<i64>,
    /// `[z0, z1]`, half-open: the channels of `values`.
    pub channels: [usize; 2],
    /// `value` (one spaxel), `mean`, `sum` or `max`.
    pub statistic: &'static str,
    /// Spaxels inside the region.
    pub spaxels: usize,
    /// One per channel; `null` where no voxel inside is finite.
    pub values: Vec<Option<f64>>,
    /// The brightness unit (BUNIT), empty when the header has none.
    pub unit: String,
    /// The spectral axis (`Coordinates`' name and unit), when the header has world coordinates.
    pub spectral_axis: Option<CoordinateAxis>,
    /// Each channel's spectral world value (at the region's centre), in that unit.
    pub world: Vec<Option<f64>>,
    /// Where the voxels came from: `swizzled` (IDIA's z-fastest copy) or `cube`.
    pub read_from: &'static str,
    /// What the client should know (a self-intersecting polygon's even–odd rule).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// A catalogue row placed in the cube.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct CatalogueSource {
    /// Its line in the file (1-based).
    pub line: usize,
    /// Its voxel position `[x, y, z]`, 0-based, fractional.
    pub voxel: [f64; 3],
    /// Its fields as the file has them, in the reply's `columns` order.
    pub fields: Vec<String>,
}

/// A catalogue row not placed, and why.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct CatalogueRejection {
    /// Its line in the file (1-based).
    pub line: usize,
    /// Why: a field missing or not a number, an unknown unit, outside the cube, not converted.
    pub reason: String,
}

/// The `Catalogue` reply: every row of the file is in `sources` or in `rejected`.
#[derive(Clone, Debug, Serialize)]
pub struct CatalogueReply {
    #[serde(rename = "type")]
    pub(crate) message_type: &'static str,
    /// The request's id.
    pub request_id: Option<u64>,
    /// The catalogue, relative to the root.
    pub catalogue: String,
    /// `csv` or `sofia`.
    pub format: &'static str,
    /// The cube it was placed in.
    pub file: String,
    /// The host's id of the image, when the request named one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file_id: Option<i64>,
    /// The columns, names as written (lower case) with their units.
    pub columns: Vec<CatalogueColumn>,
    /// Which columns gave the position: `[longitude, latitude, spectral or null]`.
    pub position_columns: [Option<String>; 3],
    /// The rows placed.
    pub sources: Vec<CatalogueSource>,
    /// The rows not placed.
    pub rejected: Vec<CatalogueRejection>,
    /// When only the first part of the file was read (too many rows or bytes): what was kept
    /// and why; null when the whole file was.
    pub truncated: Option<String>,
}

/// A column of a catalogue.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct CatalogueColumn {
    /// Its name, lower case.
    pub name: String,
    /// Its unit, `""` when none.
    pub unit: String,
}

/// The `BigFileDimensions` reply.
#[derive(Clone, Debug, Serialize)]
pub struct BigFileDimensions {
    #[serde(rename = "type")]
    pub(crate) message_type: &'static str,
    /// The request's id.
    pub request_id: Option<u64>,
    /// The file, relative to the root (for a host's image, the name the host gave it).
    pub file: String,
    /// The host's id of the image, when the request named one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file_id: Option<i64>,
    /// `"fits"`, `"hdf5"`, or `"host"` for an image the host reads.
    pub format: &'static str,
    /// Full-resolution shape `[x, y, z]`.
    pub dimensions: [usize; 3],
    /// Brick edge, in level voxels.
    pub brick_size: usize,
    /// Every level, finest first.
    pub levels: Vec<LevelDescription>,
    /// The coarsest level.
    pub coarsest: LevelRequest,
    /// Whole-cube statistics.
    pub statistics: StatisticsDescription,
    /// Axis description from the header.
    pub axes: cube::AxesDescription,
    /// What the reader noticed (e.g. a Stokes axis reduced to its first plane).
    pub notes: Vec<String>,
    /// The codec kinds this server encodes bricks with, and their modes.
    pub codecs: Vec<CodecDescription>,
    /// The source finder's mask selected with the cube, when one was.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mask: Option<MaskDescription>,
}

/// A codec kind the server encodes, as `BigFileDimensions.codecs` lists it.
#[derive(Clone, Debug, Serialize)]
pub struct CodecDescription {
    /// `zfp` or `sz3`.
    pub kind: &'static str,
    /// The modes a Volume request may ask of it (`accuracy_sigma` included).
    pub modes: Vec<&'static str>,
}

/// Every kind the codec has, with the request-level `accuracy_sigma` beside `accuracy`.
pub fn codec_descriptions() -> Vec<CodecDescription> {
    codec::Kind::ALL
        .into_iter()
        .map(|kind| CodecDescription {
            kind: kind.name(),
            modes: kind
                .mode_names()
                .iter()
                .flat_map(|&m| if m == "accuracy" { vec![m, "accuracy_sigma"] } else { vec![m] })
                .collect(),
        })
        .collect()
}

/// The header of a `Volume` reply (one brick); the payload follows as `payload` (JSON) or as
/// the bytes after the header (binary frame).
#[derive(Clone, Debug, Serialize)]
pub struct BrickHeader {
    #[serde(rename = "type")]
    pub(crate) message_type: &'static str,
    /// The request's id.
    pub request_id: Option<u64>,
    /// The level.
    pub level: LevelRequest,
    /// The brick's id in its level.
    pub brick: u32,
    /// First voxel `[x, y, z]`, in the level's voxels.
    pub origin: [usize; 3],
    /// Extent `[x, y, z]`, in the level's voxels.
    pub dimensions: [usize; 3],
    /// The brick's 1-based position in this request's stream, and the stream's length.
    pub index: usize,
    /// Bricks the request produces.
    pub count: usize,
    /// Present (true) when the brick is approximated from one plane per slab.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub approximate: bool,
    /// With `labels` asked for: the mask's labels over the brick, the last `bytes` bytes of a
    /// binary frame (after the brick's payload), base64 in `data` in JSON.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub labels: Option<LabelsHeader>,
}

/// Where a brick's labels travel (`docs/protocol.md`, "Masks and sources").
#[derive(Clone, Debug, Serialize)]
pub struct LabelsHeader {
    /// The labels payload's length.
    pub bytes: usize,
    /// JSON framing: the payload, base64.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub data: Option<String>,
}

/// The mask a FileSelect chose, as its reply describes it.
#[derive(Clone, Debug, Serialize)]
pub struct MaskDescription {
    /// The mask (relative to the root; for a host's image, the name the host gave it).
    pub file: String,
    /// The host's id of the mask, when it is a host's image.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file_id: Option<i64>,
    /// Its format.
    pub format: &'static str,
}

/// One source of a `Sources` reply, measured over the full resolution.
#[derive(Clone, Debug, Serialize)]
pub struct SourceRow {
    /// Its label in the mask.
    pub id: u32,
    /// Voxels carrying the label.
    pub voxels: u64,
    /// Of those, the voxels with a finite data value.
    pub finite: u64,
    /// The sum of those finite values (BUNIT × voxels).
    pub sum: f64,
    /// The largest finite value; null when none is finite.
    pub peak: Option<f64>,
    /// The value-weighted mean 0-based voxel position `[x, y, z]` over its voxels with positive
    /// finite values (SoFiA-2's x, y, z); null when there are none.
    pub centroid: Option<[f64; 3]>,
    /// The centroid's world coordinates, every WCS axis (as `Coordinates` gives them; `axes`
    /// names them); null without a WCS or a centroid.
    pub world: Option<Vec<f64>>,
    /// Half-open bounding box `[x0, x1, y0, y1, z0, z1]`, full-resolution voxels.
    pub bbox: [usize; 6],
    /// Channels holding at least one of its voxels.
    pub channels: u32,
}

/// The `Sources` reply.
#[derive(Clone, Debug, Serialize)]
pub struct SourcesReply {
    #[serde(rename = "type")]
    pub(crate) message_type: &'static str,
    /// The request's id.
    pub request_id: Option<u64>,
    /// The data cube.
    pub file: String,
    /// The host's id of the image, when the request named one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file_id: Option<i64>,
    /// The mask.
    pub mask: String,
    /// The WCS axes `world` is given in.
    pub axes: Vec<CoordinateAxis>,
    /// Every source, by label.
    pub sources: Vec<SourceRow>,
    /// Voxels with a label.
    pub labelled_voxels: u64,
    /// What a user should know (an empty mask).
    pub notes: Vec<String>,
}

/// The closing message of a Volume request.
#[derive(Clone, Debug, Serialize)]
pub struct VolumeDone {
    #[serde(rename = "type")]
    pub(crate) message_type: &'static str,
    /// The request's id.
    pub request_id: Option<u64>,
    /// The level streamed.
    pub level: LevelRequest,
    /// Bricks sent.
    pub bricks: usize,
    /// Their payload bytes in total.
    pub payload_bytes: usize,
    /// The codec kind, mode and parameter used (after converting `accuracy_sigma`).
    pub codec: codec::Codec,
    /// True when the bricks were approximate (see `LevelDescription.approximate`).
    pub approximate: bool,
}

/// Milliseconds per stage of an Image reply.
#[derive(Clone, Debug, Serialize)]
pub struct ImageTimings {
    /// Reading the level's voxels (0 when the texture was cached).
    pub read_ms: f64,
    /// Uploading the texture (0 when cached).
    pub upload_ms: f64,
    /// The ray-casting dispatch.
    pub render_ms: f64,
    /// Copying the frame back.
    pub readback_ms: f64,
    /// JPEG or PNG encoding.
    pub encode_ms: f64,
}

/// The header of an `Image` reply; the encoded frame follows as `data` (base64, JSON) or as the
/// bytes after the header (binary frame).
#[derive(Clone, Debug, Serialize)]
pub struct ImageHeader {
    #[serde(rename = "type")]
    pub(crate) message_type: &'static str,
    /// The request's id.
    pub request_id: Option<u64>,
    /// Frame width.
    pub width: u32,
    /// Frame height.
    pub height: u32,
    /// `"jpeg"` or `"png"`.
    pub format: &'static str,
    /// The level rendered.
    pub level: LevelRequest,
    /// Where the time went.
    pub timings: ImageTimings,
    /// For a progressive request: `"preview"`, then `"final"` (absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stage: Option<&'static str>,
    /// When the request asked for depth: how the depth image travels (absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub depth: Option<DepthLayout>,
}

/// A `Movie` request's progress: one per frame drawn.
#[derive(Clone, Debug, Serialize)]
pub struct MovieProgress {
    #[serde(rename = "type")]
    pub(crate) message_type: &'static str,
    /// The request's id.
    pub request_id: Option<u64>,
    /// Frames drawn so far.
    pub frame: u32,
    /// Frames in all.
    pub frames: u32,
}

/// The header of the `Movie` reply; the MP4 file follows in the binary frame.
#[derive(Clone, Debug, Serialize)]
pub struct MovieHeader {
    #[serde(rename = "type")]
    pub(crate) message_type: &'static str,
    /// The request's id.
    pub request_id: Option<u64>,
    /// Frames.
    pub frames: u32,
    /// Frame width and height.
    pub width: u32,
    /// Frame height.
    pub height: u32,
    /// Frames per second.
    pub fps: u32,
    /// `"mp4"`.
    pub container: &'static str,
    /// `"h264"`.
    pub codec: &'static str,
    /// The file's length.
    pub bytes: usize,
    /// Server time per frame: drawing (ms, median) and encoding (ms, median).
    pub frame_ms: f64,
    /// Encoding, ms per frame (median).
    pub encode_ms: f64,
}

/// How an Image reply carries its depth image: `width × height` little-endian float32, rows
/// top to bottom, after the `image_bytes` of the encoded frame in a binary frame, as
/// `depth_data` (base64) in a text frame.
#[derive(Clone, Debug, Serialize)]
pub struct DepthLayout {
    /// `"float32_le"`.
    pub encoding: &'static str,
    /// Length of the encoded frame, where the depths start in a binary frame's payload.
    pub image_bytes: usize,
}

/// The `Error` reply.
#[derive(Clone, Debug, Serialize)]
pub struct ErrorReply {
    #[serde(rename = "type")]
    pub(crate) message_type: &'static str,
    /// The failed request's id, when it had a readable one.
    pub request_id: Option<u64>,
    /// The failed request's type, when readable.
    pub request_type: Option<String>,
    /// The code.
    pub code: ErrorCode,
    /// What went wrong.
    pub message: String,
}

/// Bytes of the binary frame layout: `"CVOL"`, a u32 LE length of the JSON header, the header,
/// then the payload.
pub const BINARY_MAGIC: &[u8; 4] = b"CVOL";

/// A binary frame: magic, header length, JSON header, payload.
pub fn binary_frame(header: &impl Serialize, payload: &[u8]) -> Vec<u8> {
    let json = serde_json::to_vec(header).expect("headers serialise");
    let mut frame = Vec::with_capacity(8 + json.len() + payload.len());
    frame.extend_from_slice(BINARY_MAGIC);
    frame.extend_from_slice(&(json.len() as u32).to_le_bytes());
    frame.extend_from_slice(&json);
    frame.extend_from_slice(payload);
    frame
}

/// Splits a binary frame into its JSON header and payload (for clients and tests).
pub fn split_binary_frame(frame: &[u8]) -> Result<(serde_json::Value, &[u8])> {
    let bad = |why: &str| ProtocolError::new(ErrorCode::BadJson, format!("binary frame: {why}"));
    if frame.len() < 8 || &frame[..4] != BINARY_MAGIC {
        return Err(bad("no CVOL magic"));
    }
    let length = u32::from_le_bytes(frame[4..8].try_into().expect("4 bytes")) as usize;
    let end = 8usize
        .checked_add(length)
        .filter(|&e| e <= frame.len())
        .ok_or_else(|| bad("header length past the end"))?;
    let header = serde_json::from_slice(&frame[8..end]).map_err(|e| bad(&e.to_string()))?;
    Ok((header, &frame[end..]))
}
