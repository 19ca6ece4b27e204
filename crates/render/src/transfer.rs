//! The transfer function: piecewise-linear colour and opacity of a data value, as VTK's
//! `vtkColorTransferFunction` and `vtkPiecewiseFunction` define them (values beyond the first
//! or last point take that point's value), with VTK's opacity unit distance.

use glam::DVec3;
use serde::Deserialize;

use crate::error::{RenderError, Result};

/// The transfer function as sent: colour and opacity points in data units.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TransferRequest {
    /// `[value, r, g, b]`, components 0–1, sorted by value.
    pub colors: Vec<[f64; 4]>,
    /// `[value, opacity]`, opacity 0–1, sorted by value.
    pub opacity: Vec<[f64; 2]>,
    /// World distance over which a sample's opacity applies as given (VTK's scalar opacity unit
    /// distance; default 1).
    #[serde(default = "default_unit_distance")]
    pub unit_distance: f64,
}

fn default_unit_distance() -> f64 {
    1.0
}

/// A validated transfer function.
#[derive(Clone, Debug, PartialEq)]
pub struct TransferFunction {
    colors: Vec<(f64, DVec3)>,
    opacity: Vec<(f64, f64)>,
    /// World distance over which an opacity applies as given.
    pub unit_distance: f64,
}

fn interpolate<T: Copy + std::ops::Mul<f64, Output = T> + std::ops::Add<Output = T>>(
    points: &[(f64, T)],
    value: f64,
) -> T {
    let first = points[0];
    if value <= first.0 {
        return first.1;
    }
    let last = points[points.len() - 1];
    if value >= last.0 {
        return last.1;
    }
    // Points are few (tens): a linear search beats the bookkeeping of anything cleverer.
    let next = points.iter().position(|(v, _)| *v > value).expect("value is below the last point");
    let (v0, a) = points[next - 1];
    let (v1, b) = points[next];
    let t = if v1 > v0 { (value - v0) / (v1 - v0) } else { 1.0 };
    a * (1.0 - t) + b * t
}

impl TransferFunction {
    /// Checks the points: at least one of each, finite, sorted by value (equal values allowed,
    /// for a step), components and opacities in 0–1, a positive unit distance.
    pub fn new(request: &TransferRequest) -> Result<Self> {
        let bad = |text: String| Err(RenderError::Request(format!("transfer_function: {text}")));
        if request.colors.is_empty() || request.opacity.is_empty() {
            return bad("needs at least one colour point and one opacity point".into());
        }
        for (index, point) in request.colors.iter().enumerate() {
            if !point.iter().all(|v| v.is_finite())
                || point[1..].iter().any(|c| !(0.0..=1.0).contains(c))
            {
                return bad(format!(
                    "colour point {index} {point:?} is not [value, r, g, b] with r, g, b in 0–1"
                ));
            }
        }
        for (index, point) in request.opacity.iter().enumerate() {
            if !point.iter().all(|v| v.is_finite()) || !(0.0..=1.0).contains(&point[1]) {
                return bad(format!(
                    "opacity point {index} {point:?} is not [value, opacity] with opacity in 0–1"
                ));
            }
        }
        if request.colors.windows(2).any(|w| w[1][0] < w[0][0]) {
            return bad("colour points are not sorted by value".into());
        }
        if request.opacity.windows(2).any(|w| w[1][0] < w[0][0]) {
            return bad("opacity points are not sorted by value".into());
        }
        if !(request.unit_distance.is_finite() && request.unit_distance > 0.0) {
            return bad(format!(
                "unit_distance {} is not a positive number",
                request.unit_distance
            ));
        }
        Ok(Self {
            colors: request.colors.iter().map(|p| (p[0], DVec3::new(p[1], p[2], p[3]))).collect(),
            opacity: request.opacity.iter().map(|p| (p[0], p[1])).collect(),
            unit_distance: request.unit_distance,
        })
    }

    /// Colour of a value.
    pub fn color(&self, value: f64) -> DVec3 {
        interpolate(&self.colors, value)
    }

    /// Opacity of a value per unit distance.
    pub fn opacity(&self, value: f64) -> f64 {
        interpolate(&self.opacity, value)
    }

    /// Opacity of a sample that stands for `step` world units of the ray: the opacity
    /// correction that keeps a frame's brightness independent of the sampling step.
    pub fn opacity_over(&self, value: f64, step: f64) -> f64 {
        1.0 - (1.0 - self.opacity(value)).powf(step / self.unit_distance)
    }

    /// The value range over which the opacity is not zero (`None` when it is zero everywhere):
    /// what empty-space skipping tests bricks against.
    pub fn visible_range(&self) -> Option<(f64, f64)> {
        let points = &self.opacity;
        let visible: Vec<usize> = (0..points.len()).filter(|&i| points[i].1 > 0.0).collect();
        let (&first, &last) = (visible.first()?, visible.last()?);
        // Opacity ramps from the neighbouring zero point, and is constant beyond the ends.
        let low = if first == 0 { f64::NEG_INFINITY } else { points[first - 1].0 };
        let high = if last == points.len() - 1 { f64::INFINITY } else { points[last + 1].0 };
        Some((low, high))
    }

    /// From the first to the last point of either function: beyond it nothing changes, so a
    /// lookup table over it is exact at its ends.
    pub fn value_range(&self) -> (f64, f64) {
        let (colors, opacity) = (&self.colors, &self.opacity);
        (
            colors[0].0.min(opacity[0].0),
            colors[colors.len() - 1].0.max(opacity[opacity.len() - 1].0),
        )
    }
}
