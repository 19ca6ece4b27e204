//! The Image request as it arrives (JSON), and its validation into a [`Scene`].
//!
//! Every field, unit and default is documented in `docs/protocol.md` ("Image"); the checks here
//! are what makes a request renderable: a degenerate one is refused with the field it concerns,
//! never rendered as a black frame.

use glam::DVec3;
use serde::Deserialize;

use crate::error::{RenderError, Result};
use crate::transfer::{TransferFunction, TransferRequest};

/// Largest frame, in pixels (4096 × 4096).
pub const MAX_PIXELS: u64 = 4096 * 4096;
/// Largest side of a frame, in pixels.
pub const MAX_SIDE: u32 = 8192;

/// The camera as the client sends it: VTK's conventions, world coordinates.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraRequest {
    /// Eye position.
    pub position: [f64; 3],
    /// The point looked at.
    pub focal_point: [f64; 3],
    /// Up direction; need not be orthogonal to the view direction (it is made so).
    pub view_up: [f64; 3],
    /// Vertical view angle in degrees, perspective only (default 30, as VTK).
    #[serde(default = "default_view_angle")]
    pub view_angle: f64,
    /// Parallel (orthographic) projection instead of perspective (default false).
    #[serde(default)]
    pub parallel: bool,
    /// Half the viewport's height in world units, parallel projection only (default 1, as VTK).
    #[serde(default = "default_parallel_scale")]
    pub parallel_scale: f64,
}

fn default_view_angle() -> f64 {
    30.0
}

fn default_parallel_scale() -> f64 {
    1.0
}

/// Composite or maximum-intensity projection.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum RenderMode {
    /// Front-to-back emission–absorption compositing (default).
    #[default]
    Composite,
    /// The largest value along each ray, mapped through the transfer function.
    Mip,
    /// Isosurfaces at the request's `iso` levels (`iso.rs`).
    Iso,
}

/// Encoded frame format.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ImageFormat {
    /// JPEG at `quality` (default).
    #[default]
    Jpeg,
    /// Lossless PNG.
    Png,
}

/// An Image request, as the protocol carries it and `cvol render --request` reads it.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ImageRequest {
    /// `"Image"` when present.
    #[serde(rename = "type", default)]
    pub message_type: Option<String>,
    /// Echoed in the reply.
    #[serde(default)]
    pub request_id: Option<u64>,
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// `"jpeg"` (default) or `"png"`.
    #[serde(default)]
    pub format: ImageFormat,
    /// JPEG quality 1–100 (default 90).
    #[serde(default = "default_quality")]
    pub quality: u8,
    /// `"composite"` (default), `"mip"` or `"iso"` (with `iso`).
    #[serde(default)]
    pub mode: RenderMode,
    /// The isosurfaces of `"mode": "iso"`.
    #[serde(default)]
    pub iso: Option<crate::iso::IsoRequest>,
    /// The camera.
    pub camera: CameraRequest,
    /// World units per full-resolution voxel along x, y, z (default `[1, 1, 1]`).
    #[serde(default = "default_spacing")]
    pub spacing: [f64; 3],
    /// Half-open crop box in full-resolution voxels `[x0, x1, y0, y1, z0, z1]` (default: all).
    #[serde(default)]
    pub crop: Option<[u64; 6]>,
    /// Background colour, components 0–1 (default black).
    #[serde(default)]
    pub background: [f64; 3],
    /// The transfer function.
    pub transfer_function: TransferRequest,
    /// Level-of-detail quality factor: a level's voxels may be up to this many pixels wide
    /// (default 1; larger is coarser and faster).
    #[serde(default = "default_lod_factor")]
    pub lod_factor: f64,
    /// Sampling step in units of the chosen level's smallest voxel side (default 0.5).
    #[serde(default = "default_step")]
    pub step: f64,
    /// Seed of the per-pixel jitter of ray starts (default 0), so frames are repeatable.
    #[serde(default)]
    pub jitter_seed: u32,
    /// Two replies instead of one (default false): first a preview, the frame's pixels of even
    /// column and row (a quarter of its rays, at its level; [`Pixels::Preview`]), then the frame
    /// asked for, which does not trace those again, unless a newer request arrives first. The
    /// caller draws the two stages through [`Scene::pixels`].
    #[serde(default)]
    pub progressive: bool,
    /// A depth image with the frame (default false): per pixel the distance along the view
    /// direction where the ray's accumulated opacity first passes one half (see [`Frame::depth`]).
    ///
    /// [`Frame::depth`]: crate::Frame::depth
    #[serde(default)]
    pub depth: bool,
    /// Sources of a mask shown (`labels.rs`); the labels come with the volume.
    #[serde(default)]
    pub mask: Option<crate::labels::MaskRequest>,
    /// Every pixel traced (default false). Otherwise the CPU ray caster fills the pixels of a
    /// magnified composite or MIP view that lie amid equal pixels 2–8 apart (`cpu/fill.rs`),
    /// which can lose a feature that barely shows between them: a figure wants every ray.
    #[serde(default)]
    pub trace_all: bool,
}

fn default_quality() -> u8 {
    90
}

fn default_spacing() -> [f64; 3] {
    [1.0, 1.0, 1.0]
}

fn default_lod_factor() -> f64 {
    1.0
}

fn default_step() -> f64 {
    0.5
}

/// A validated camera: an orthonormal frame and the projection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Eye position.
    pub position: DVec3,
    /// Unit view direction.
    pub forward: DVec3,
    /// Unit right vector.
    pub right: DVec3,
    /// Unit up vector, orthogonal to `forward`.
    pub up: DVec3,
    /// Distance from the eye to the focal point.
    pub focal_distance: f64,
    /// Vertical view angle, radians (perspective).
    pub view_angle: f64,
    /// Parallel projection.
    pub parallel: bool,
    /// Half the viewport height in world units (parallel).
    pub parallel_scale: f64,
}

impl Camera {
    /// The ray through the centre of pixel `(column, row)` of a `width × height` frame (row 0 at
    /// the top): origin and unit direction, in world coordinates.
    pub fn ray(&self, column: f64, row: f64, width: u32, height: u32) -> (DVec3, DVec3) {
        self.ray_with(column, row, width, height, self.half_tan())
    }

    /// `tan(view_angle / 2)`, which [`Camera::ray_with`] takes so that a frame's millions of
    /// rays compute it once.
    pub fn half_tan(&self) -> f64 {
        (0.5 * self.view_angle).tan()
    }

    /// [`Camera::ray`] with [`Camera::half_tan`] given.
    pub fn ray_with(
        &self,
        column: f64,
        row: f64,
        width: u32,
        height: u32,
        half: f64,
    ) -> (DVec3, DVec3) {
        let aspect = width as f64 / height as f64;
        let ndc_x = 2.0 * (column + 0.5) / width as f64 - 1.0;
        let ndc_y = 1.0 - 2.0 * (row + 0.5) / height as f64;
        if self.parallel {
            let offset = self.parallel_scale * (ndc_y * self.up + ndc_x * aspect * self.right);
            (self.position + offset, self.forward)
        } else {
            let direction = self.forward + half * (ndc_y * self.up + ndc_x * aspect * self.right);
            (self.position, direction.normalize())
        }
    }

    /// How far `point` is from the eye along the view direction: the depth a frame's depth
    /// image holds, and what a client's own projection of the point gives.
    pub fn depth_of(&self, point: DVec3) -> f64 {
        (point - self.position).dot(self.forward)
    }

    /// World size of one pixel at distance `depth` along the view direction.
    pub fn pixel_size_at(&self, depth: f64, height: u32) -> f64 {
        if self.parallel {
            2.0 * self.parallel_scale / height as f64
        } else {
            2.0 * depth.max(0.0) * (0.5 * self.view_angle).tan() / height as f64
        }
    }
}

/// Everything a frame needs, validated.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// Frame width.
    pub width: u32,
    /// Frame height.
    pub height: u32,
    /// Encoded format.
    pub format: ImageFormat,
    /// JPEG quality.
    pub quality: u8,
    /// Composite, MIP or isosurfaces.
    pub mode: RenderMode,
    /// The isosurfaces, in iso mode (and only then).
    pub iso: Option<Vec<crate::iso::IsoLevel>>,
    /// The camera.
    pub camera: Camera,
    /// World units per full-resolution voxel.
    pub spacing: DVec3,
    /// Crop box in full-resolution voxels, half-open, clipped to the cube.
    pub crop: [u64; 6],
    /// Background colour.
    pub background: DVec3,
    /// Transfer function.
    pub transfer: TransferFunction,
    /// Level-of-detail factor.
    pub lod_factor: f64,
    /// Step in units of the level's smallest voxel side.
    pub step: f64,
    /// Jitter seed.
    pub jitter_seed: u32,
    /// A depth image is wanted with the frame.
    pub depth: bool,
    /// Every pixel is traced: none filled from its neighbours (see [`ImageRequest::trace_all`]).
    pub trace_all: bool,
    /// How a mask's sources are shown, when the request asks for them.
    pub mask: Option<crate::labels::MaskView>,
    /// The mask's labels over the volume's box, which the caller attaches after validation
    /// (they come with the data, not the request); required when `mask` is given.
    pub labels: Option<std::sync::Arc<crate::labels::LabelVolume>>,
    /// Which of the frame's pixels are drawn (a progressive request's two stages share them).
    pub pixels: Pixels,
}

/// The pixels of a `width × height` frame a scene draws. A progressive request's preview is
/// a quarter of its frame's own rays, which the frame then does not trace again.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum Pixels {
    /// Every pixel (the default).
    #[default]
    All,
    /// The pixels of even column and row: a frame of `⌈width/2⌉ × ⌈height/2⌉`, its pixel
    /// `(i, j)` the whole frame's pixel `(2i, 2j)`.
    Preview,
    /// Every pixel, those of even column and row taken from this frame, the scene's `Preview`
    /// (the CPU ray caster; the others draw every pixel).
    Rest(std::sync::Arc<crate::frame::Frame>),
}

impl Pixels {
    /// The size of the frame drawn for a scene of `width × height`.
    pub fn frame_size(&self, width: u32, height: u32) -> (u32, u32) {
        match self {
            Pixels::Preview => (width.div_ceil(2), height.div_ceil(2)),
            Pixels::All | Pixels::Rest(_) => (width, height),
        }
    }
}

impl Scene {
    /// The same view on a frame of `width × height`.
    pub fn with_size(&self, width: u32, height: u32) -> Scene {
        Scene { width, height, pixels: Pixels::All, ..self.clone() }
    }

    /// The scene a ray caster that does not share rays draws instead: a preview as a frame of
    /// its own on the half-size grid (its pixel centres, not the frame's even pixels), the
    /// rest as the whole frame.
    pub fn unshared(&self) -> std::borrow::Cow<'_, Scene> {
        match self.pixels {
            Pixels::All => std::borrow::Cow::Borrowed(self),
            Pixels::Preview => {
                let (width, height) = self.pixels.frame_size(self.width, self.height);
                std::borrow::Cow::Owned(self.with_size(width, height))
            }
            Pixels::Rest(_) => {
                std::borrow::Cow::Owned(Scene { pixels: Pixels::All, ..self.clone() })
            }
        }
    }
}

fn finite3(field: &str, value: [f64; 3]) -> Result<DVec3> {
    if value.iter().all(|v| v.is_finite()) {
        Ok(DVec3::from_array(value))
    } else {
        Err(RenderError::Request(format!("{field} has a non-finite component: {value:?}")))
    }
}

impl ImageRequest {
    /// Parses a JSON request.
    pub fn from_json(text: &str) -> Result<ImageRequest> {
        serde_json::from_str(text)
            .map_err(|error| RenderError::Request(format!("not a valid Image request: {error}")))
    }

    /// Validates the request for a cube of full-resolution shape `cube` (x, y, z voxels).
    pub fn to_scene(&self, cube: [u64; 3]) -> Result<Scene> {
        let bad = |text: String| Err(RenderError::Request(text));
        if let Some(kind) = &self.message_type {
            if kind != "Image" {
                return bad(format!("type {kind:?} is not \"Image\""));
            }
        }
        if self.width == 0 || self.height == 0 {
            return bad(format!(
                "the frame is {}×{}: both sides must be at least 1 pixel",
                self.width, self.height
            ));
        }
        if self.width > MAX_SIDE
            || self.height > MAX_SIDE
            || self.width as u64 * self.height as u64 > MAX_PIXELS
        {
            return bad(format!(
                "the frame is {}×{}: at most {MAX_SIDE} pixels a side and {MAX_PIXELS} pixels in all",
                self.width, self.height
            ));
        }
        if !(1..=100).contains(&self.quality) {
            return bad(format!("quality {} is not 1–100", self.quality));
        }
        let position = finite3("camera.position", self.camera.position)?;
        let focal = finite3("camera.focal_point", self.camera.focal_point)?;
        let view_up = finite3("camera.view_up", self.camera.view_up)?;
        let to_focus = focal - position;
        let focal_distance = to_focus.length();
        if focal_distance <= 1e-12 * position.length().max(1.0) {
            return bad(
                "camera.position and camera.focal_point coincide: there is no view direction"
                    .into(),
            );
        }
        let forward = to_focus / focal_distance;
        // VTK's OrthogonalizeViewUp: keep the part of view_up across the view direction.
        let across = view_up - view_up.dot(forward) * forward;
        if view_up.length() == 0.0 || across.length() <= 1e-9 * view_up.length() {
            return bad("camera.view_up is zero or parallel to the view direction".into());
        }
        let up = across.normalize();
        let right = forward.cross(up);
        let camera = &self.camera;
        let angle = camera.view_angle;
        let angle_valid = angle.is_finite() && angle > 0.0 && angle < 180.0;
        if !camera.parallel && !angle_valid {
            return bad(format!(
                "camera.view_angle {} is not between 0 and 180 degrees",
                camera.view_angle
            ));
        }
        if camera.parallel && !(camera.parallel_scale.is_finite() && camera.parallel_scale > 0.0) {
            return bad(format!(
                "camera.parallel_scale {} is not a positive number",
                camera.parallel_scale
            ));
        }
        let spacing = finite3("spacing", self.spacing)?;
        if spacing.min_element() <= 0.0 {
            return bad(format!("spacing {:?} must be positive on every axis", self.spacing));
        }
        let crop = match self.crop {
            None => [0, cube[0], 0, cube[1], 0, cube[2]],
            Some(crop) => {
                for axis in 0..3 {
                    let (start, end) = (crop[2 * axis], crop[2 * axis + 1]);
                    if start >= end || end > cube[axis] {
                        return bad(format!(
                            "crop {crop:?} is empty or outside the cube of {}×{}×{} voxels on axis {}",
                            cube[0],
                            cube[1],
                            cube[2],
                            ["x", "y", "z"][axis]
                        ));
                    }
                }
                crop
            }
        };
        let background = finite3("background", self.background)?;
        if background.min_element() < 0.0 || background.max_element() > 1.0 {
            return bad(format!("background {:?} must have components in 0–1", self.background));
        }
        let transfer = TransferFunction::new(&self.transfer_function)?;
        if !(self.lod_factor.is_finite() && self.lod_factor > 0.0) {
            return bad(format!("lod_factor {} is not a positive number", self.lod_factor));
        }
        if !(self.step.is_finite() && self.step >= 0.01 && self.step <= 4.0) {
            return bad(format!("step {} is not between 0.01 and 4 voxels", self.step));
        }
        let iso = match (self.mode, &self.iso) {
            (RenderMode::Iso, Some(iso)) => Some(iso.validate()?),
            (RenderMode::Iso, None) => return bad("mode \"iso\" needs iso.levels".into()),
            (_, Some(_)) => return bad("iso is for \"mode\": \"iso\"".into()),
            (_, None) => None,
        };
        Ok(Scene {
            width: self.width,
            height: self.height,
            format: self.format,
            quality: self.quality,
            mode: self.mode,
            iso,
            camera: Camera {
                position,
                forward,
                right,
                up,
                focal_distance,
                view_angle: camera.view_angle.to_radians(),
                parallel: camera.parallel,
                parallel_scale: camera.parallel_scale,
            },
            spacing,
            crop,
            background,
            transfer,
            lod_factor: self.lod_factor,
            step: self.step,
            jitter_seed: self.jitter_seed,
            depth: self.depth,
            trace_all: self.trace_all,
            mask: self.mask.as_ref().map(|mask| mask.validate()).transpose()?,
            labels: None,
            pixels: Pixels::All,
        })
    }
}
