//! Isosurfaces (`"mode": "iso"`): the surfaces where the trilinear field crosses each of up to
//! [`MAX_LEVELS`] levels, shaded with the field's gradient as normal (Blinn–Phong, a headlight)
//! and composited front to back, each crossing at its level's opacity.
//!
//! One rule for every ray caster: along a ray's samples (the step and jitter of composite
//! frames), a level is crossed between two consecutive finite samples that lie on either side
//! of it (`value ≥ level` or not); the crossing is found by bisection of that interval until it
//! is shorter than [`BISECTION_VOXELS`] (a NaN midpoint drops the crossing: a blank lies between
//! the samples), and placed at the final interval's middle. Crossings of one interval are
//! taken in the order the ray meets them. The normal is the field's gradient by central
//! differences half a voxel either way (one-sided where a side is blank), turned to face the
//! eye. The depth image holds the crossing at which the accumulated opacity first reaches one
//! half. The transfer function is not used.

use glam::DVec3;
use serde::Deserialize;

use crate::error::{RenderError, Result};

/// The most levels one frame draws.
pub const MAX_LEVELS: usize = 8;

/// Bisection stops once the interval is shorter than this, in the level's voxels.
pub const BISECTION_VOXELS: f64 = 1e-3;

/// Ambient, diffuse and specular weights and the specular exponent of the shading.
pub const AMBIENT: f64 = 0.25;
/// Diffuse weight.
pub const DIFFUSE: f64 = 0.75;
/// Specular weight (white).
pub const SPECULAR: f64 = 0.25;
/// Specular exponent.
pub const SHININESS: i32 = 32;

/// The Image request's `iso`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct IsoRequest {
    /// `[value, r, g, b, a]` per level: data units, components and opacity 0–1.
    pub levels: Vec<[f64; 5]>,
}

/// One level, validated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IsoLevel {
    /// The data value of the surface.
    pub value: f64,
    /// Its colour.
    pub colour: DVec3,
    /// Its opacity.
    pub opacity: f64,
}

impl IsoRequest {
    /// The levels checked: 1 to [`MAX_LEVELS`], finite values, components and opacities 0–1.
    pub fn validate(&self) -> Result<Vec<IsoLevel>> {
        let bad = |text: String| Err(RenderError::Request(text));
        if self.levels.is_empty() || self.levels.len() > MAX_LEVELS {
            return bad(format!(
                "iso.levels has {} levels; give 1 to {MAX_LEVELS}",
                self.levels.len()
            ));
        }
        let mut levels = Vec::with_capacity(self.levels.len());
        for (index, &[value, r, g, b, a]) in self.levels.iter().enumerate() {
            if !value.is_finite() {
                return bad(format!(
                    "iso.levels[{index}]: the value {value} is not a finite number"
                ));
            }
            if ![r, g, b, a].iter().all(|c| (0.0..=1.0).contains(c)) {
                return bad(format!(
                    "iso.levels[{index}]: colour and opacity must be 0–1, not {:?}",
                    [r, g, b, a]
                ));
            }
            levels.push(IsoLevel { value, colour: DVec3::new(r, g, b), opacity: a });
        }
        Ok(levels)
    }
}

/// The values a block must reach for a crossing of the scene's levels to be in it: from just
/// below the lowest level to just above the highest (an open interval, as the skip blocks'
/// occupancy takes it); `None` without levels.
pub fn reaching(scene: &crate::Scene) -> Option<(f64, f64)> {
    let levels = scene.iso.as_deref()?;
    let low = levels.iter().map(|l| l.value).fold(f64::INFINITY, f64::min);
    let high = levels.iter().map(|l| l.value).fold(f64::NEG_INFINITY, f64::max);
    // A block's range is float32: a margin of its rounding either way.
    let margin = |v: f64| v.abs() * 1e-6 + f64::MIN_POSITIVE;
    Some((low - margin(low), high + margin(high)))
}

/// The lit colour of a surface of `colour` with field gradient `gradient` (world units) seen
/// along `direction` (unit, eye to point), lit from the eye.
pub fn shade(colour: DVec3, gradient: DVec3, direction: DVec3) -> DVec3 {
    let length = gradient.length();
    let facing = if length > 0.0 && length.is_finite() {
        let normal = gradient / length;
        normal.dot(-direction).abs()
    } else {
        1.0
    };
    colour * (AMBIENT + DIFFUSE * facing) + DVec3::splat(SPECULAR * facing.powi(SHININESS))
}

/// The crossing of `level` between ray parameters `a` (value `fa`) and `b` (value `fb`), the
/// two on either side of it, by bisection of `field` until the interval is shorter than
/// `stop` (in ray parameter); `None` where a midpoint is blank.
pub fn bisect(
    level: f64,
    mut a: f64,
    fa: f64,
    mut b: f64,
    stop: f64,
    field: impl Fn(f64) -> f64,
) -> Option<f64> {
    let inside_a = fa >= level;
    while b - a > stop {
        let middle = 0.5 * (a + b);
        let value = field(middle);
        if value.is_nan() {
            return None;
        }
        if (value >= level) == inside_a {
            a = middle;
        } else {
            b = middle;
        }
    }
    Some(0.5 * (a + b))
}

/// Central differences of `field` half a voxel either way along each axis (`offsets`: the
/// three half-voxel steps, in the caller's coordinates), one-sided where a side is blank; the
/// result per unit of those coordinates.
pub fn gradient(at: DVec3, offsets: [DVec3; 3], field: impl Fn(DVec3) -> f64) -> DVec3 {
    let centre = field(at);
    let mut g = DVec3::ZERO;
    for axis in 0..3 {
        let step = offsets[axis];
        let (plus, minus) = (field(at + step), field(at - step));
        let span = step.length();
        g[axis] = match (plus.is_nan(), minus.is_nan()) {
            (false, false) => (plus - minus) / (2.0 * span),
            (false, true) if !centre.is_nan() => (plus - centre) / span,
            (true, false) if !centre.is_nan() => (centre - minus) / span,
            _ => 0.0,
        };
    }
    g
}
