//! The Volume handler: which level and bricks a request means, and the stream that reads,
//! encodes and sends them in order, a batch at a time, so the first bricks leave while the
//! rest are still being read.

use std::collections::VecDeque;
use std::sync::Arc;

use cube::{BrickCache, BrickId, Level, Region};
use rayon::prelude::*;

use crate::error::{ErrorCode, ProtocolError, Result};
use crate::handlers::Selected;
use crate::messages::{self, LevelRequest, VolumeRequest};
use crate::outbound::Outbound;

/// A Volume request under way.
pub(crate) struct VolumeStream {
    pub(crate) request_id: Option<u64>,
    /// The host's image the request named, for its errors.
    pub(crate) file_id: Option<i64>,
    selected: Arc<Selected>,
    level: Level,
    bricks: Vec<BrickId>,
    next: usize,
    codec: codec::Codec,
    binary: bool,
    pub(crate) ready: VecDeque<Outbound>,
    payload_bytes: usize,
    /// Bricks approximated from one plane per slab (a big cube's coarsest level while its
    /// exact pass runs).
    approximate: bool,
    /// Each brick carries the mask's labels over it.
    labels: bool,
}

fn codec_choice(request: &VolumeRequest, selected: &Selected) -> Result<codec::Codec> {
    let Some(codec) = &request.codec else { return Ok(codec::Mode::default().into()) };
    let kind = match codec.kind.as_deref() {
        None => codec::Kind::Zfp,
        Some(name) => codec::Kind::from_name(name).map_err(|_| {
            let kinds: Vec<&str> = codec::Kind::ALL.iter().map(|k| k.name()).collect();
            ProtocolError::new(
                ErrorCode::BadField,
                format!("codec: unknown kind {name:?}; this server encodes {}", kinds.join(", ")),
            )
        })?,
    };
    let mode = codec_mode(codec, selected)?;
    Ok(codec::Codec { kind, mode }.validate()?)
}

fn codec_mode(codec: &messages::CodecRequest, selected: &Selected) -> Result<codec::Mode> {
    if codec.mode == "accuracy_sigma" {
        let sigma = selected.noise_sigma.ok_or_else(|| {
            ProtocolError::new(
                ErrorCode::BadField,
                format!("codec: {} has no noise estimate for accuracy_sigma", selected.name),
            )
        })?;
        if !(codec.value.is_finite() && codec.value > 0.0) {
            return Err(ProtocolError::new(
                ErrorCode::BadField,
                format!("codec: accuracy_sigma must be positive, not {}", codec.value),
            ));
        }
        return Ok(codec::Mode::Accuracy(codec.value * sigma));
    }
    Ok(codec::Mode::from_name(&codec.mode, codec.value)?)
}

/// The finest level whose part of `crop` holds at most `budget` voxels (most voxels; among
/// equals the smaller XY factor).
fn level_for_budget(cube: &cube::Cube, crop: &Region, budget: u64) -> Result<Level> {
    let count = |level: Level| level.region_from_full(crop).shape().voxel_count() as u64;
    let levels = cube.ladder().levels();
    levels
        .iter()
        .copied()
        .filter(|&level| count(level) <= budget)
        .max_by(|a, b| count(*a).cmp(&count(*b)).then(b.xy.cmp(&a.xy)))
        .ok_or_else(|| {
            let coarsest = cube.ladder().coarsest();
            ProtocolError::new(
                ErrorCode::LimitExceeded,
                format!(
                    "no level fits a budget of {budget} voxels: the coarsest, ({}, {}), holds {} for this crop",
                    coarsest.xy,
                    coarsest.z,
                    count(coarsest)
                ),
            )
        })
}

/// What a Volume request asks for, checked: the stream that will read, encode and send it.
pub(crate) fn plan_volume(
    request: &VolumeRequest,
    selected: Arc<Selected>,
    max_bricks: usize,
) -> Result<VolumeStream> {
    let cube = &selected.cube;
    let shape = cube.shape();
    let crop = match request.crop {
        None => Region { start: [0; 3], end: shape.to_array() },
        Some(c) => {
            let region = Region::from_crop(c.map(|v| v.min(usize::MAX as u64) as usize));
            if region.is_empty() || !region.fits_in(shape) {
                return Err(ProtocolError::new(
                    ErrorCode::BadCrop,
                    format!(
                        "crop {c:?} must be a non-empty half-open box inside the cube's {shape} voxels"
                    ),
                ));
            }
            region
        }
    };
    let choices =
        [request.level.is_some(), request.budget_voxels.is_some(), request.budget_bytes.is_some()];
    if choices.iter().filter(|&&c| c).count() != 1 {
        return Err(ProtocolError::new(
            ErrorCode::BadField,
            "Volume: give exactly one of level, budget_voxels or budget_bytes",
        ));
    }
    let level = if let Some(LevelRequest { xy, z }) = request.level {
        let level = Level::new(xy, z).ok_or_else(|| {
            ProtocolError::new(
                ErrorCode::UnknownLevel,
                format!("level ({xy}, {z}): factors must be powers of two"),
            )
        })?;
        cube.check_level(level)?;
        level
    } else if let Some(budget) = request.budget_voxels {
        level_for_budget(cube, &crop, budget)?
    } else {
        level_for_budget(cube, &crop, request.budget_bytes.unwrap_or(0) / 4)?
    };
    let bricks = match &request.bricks {
        None => cube.bricks_for_crop(level, &crop)?,
        Some(ids) => {
            let grid = cube.grid(level)?;
            let count = grid.brick_count() as u64;
            if let Some(bad) = ids.iter().find(|&&id| id >= count) {
                return Err(ProtocolError::new(
                    ErrorCode::UnknownBrick,
                    format!(
                        "level ({}, {}) has {count} bricks (ids 0–{}); there is no brick {bad}",
                        level.xy,
                        level.z,
                        count.saturating_sub(1)
                    ),
                ));
            }
            ids.iter().map(|&id| BrickId(id as u32)).collect()
        }
    };
    if bricks.len() > max_bricks {
        return Err(ProtocolError::new(
            ErrorCode::LimitExceeded,
            format!(
                "the request makes {} bricks, more than the limit of {max_bricks}: crop, or ask for a coarser level",
                bricks.len()
            ),
        ));
    }
    let codec = codec_choice(request, &selected)?;
    if request.labels {
        super::select::require_mask(&selected, "Volume: labels")?;
    }
    let approximate =
        crate::estimates::is_approximate(&selected.cube, selected.pass.as_deref(), level);
    Ok(VolumeStream {
        request_id: request.request_id,
        file_id: request.file_id,
        approximate,
        selected,
        level,
        bricks,
        next: 0,
        codec,
        binary: request.binary,
        ready: VecDeque::new(),
        payload_bytes: 0,
        labels: request.labels,
    })
}

/// A brick read, its payload, and its labels' payload when asked for.
type EncodedBrick = (cube::SharedBrick, Vec<u8>, Option<Vec<u8>>);

thread_local! {
    static ENCODER: std::cell::RefCell<codec::Encoder> = std::cell::RefCell::new(codec::Encoder::new());
}

impl VolumeStream {
    pub(crate) fn brick_count(&self) -> usize {
        self.bricks.len()
    }

    pub(crate) fn finished(&self) -> bool {
        self.next >= self.bricks.len() && self.ready.is_empty()
    }

    pub(crate) fn next_message_bytes(&self) -> usize {
        self.ready.front().map_or(0, |m| m.bytes.len())
    }

    fn level_request(&self) -> LevelRequest {
        LevelRequest { xy: self.level.xy, z: self.level.z }
    }

    pub(crate) fn done(&self) -> messages::VolumeDone {
        messages::VolumeDone {
            message_type: "VolumeDone",
            request_id: self.request_id,
            level: self.level_request(),
            bricks: self.bricks.len(),
            payload_bytes: self.payload_bytes,
            codec: self.codec,
            approximate: self.approximate,
        }
    }

    /// Reads and encodes the next `batch` bricks in parallel (on the calling pool), queueing
    /// their messages in order.
    pub(crate) fn encode_next(&mut self, batch: usize, cache: &BrickCache) -> Result<()> {
        let end = (self.next + batch).min(self.bricks.len());
        let ids = &self.bricks[self.next..end];
        let cube = &self.selected.cube;
        let (level, codec, approximate) = (self.level, self.codec, self.approximate);
        let mask = self.selected.mask.as_ref().filter(|_| self.labels);
        let encoded: Vec<Result<EncodedBrick>> = ids
            .par_iter()
            .map(|&id| {
                let brick = if approximate {
                    cube.approximate_brick(level, id, cache)?
                } else {
                    cube.brick(level, id, cache)?
                };
                let values = brick.values.as_slice().expect("bricks are contiguous");
                let shape = brick.region.shape();
                let payload = ENCODER.with(|encoder| {
                    encoder.borrow_mut().encode(
                        values,
                        codec::BrickShape::new(shape.x, shape.y, shape.z),
                        codec,
                    )
                })?;
                let labels = match mask {
                    Some(mask) => {
                        let labels = mask.cube.read_level_labels(level, &brick.region)?;
                        Some(codec::encode_labels(labels.as_slice().expect("a new array")))
                    }
                    None => None,
                };
                Ok((brick, payload, labels))
            })
            .collect();
        let count = self.bricks.len();
        for (offset, result) in encoded.into_iter().enumerate() {
            let (brick, payload, labels) = result?;
            self.payload_bytes += payload.len() + labels.as_ref().map_or(0, Vec::len);
            let header = messages::BrickHeader {
                message_type: "Volume",
                request_id: self.request_id,
                level: self.level_request(),
                brick: brick.id.0,
                origin: brick.region.start,
                dimensions: brick.region.shape().to_array(),
                index: self.next + offset + 1,
                count,
                approximate,
                labels: labels.as_ref().map(|labels| messages::LabelsHeader {
                    bytes: labels.len(),
                    data: (!self.binary).then(|| {
                        use base64::Engine;
                        base64::engine::general_purpose::STANDARD.encode(labels)
                    }),
                }),
            };
            let message = if self.binary {
                let bytes = match &labels {
                    Some(labels) => {
                        messages::binary_frame(&header, &[&payload[..], labels].concat())
                    }
                    None => messages::binary_frame(&header, &payload),
                };
                Outbound { bytes, binary: true, compress: false }
            } else {
                let mut json = serde_json::to_value(&header).expect("headers serialise");
                let parsed = codec::Payload::parse(&payload)?;
                json["payload"] = serde_json::to_value(parsed.to_json()).expect("payload JSON");
                Outbound {
                    bytes: serde_json::to_vec(&json).expect("serialise"),
                    binary: false,
                    compress: false,
                }
            };
            self.ready.push_back(message);
        }
        self.next = end;
        Ok(())
    }
}
