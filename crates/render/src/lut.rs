//! The transfer function as a lookup table, as every ray caster samples it: colour and
//! opacity at [`LUT_ENTRIES`] values between its first and last point, the opacity corrected
//! for the step (composite) so that no sample pays a `pow`.

use crate::request::{RenderMode, Scene};

/// Entries of the transfer-function lookup table.
pub const LUT_ENTRIES: usize = 1024;

/// The transfer function at [`LUT_ENTRIES`] values. For composite frames the opacity is already
/// corrected for the step (`1 − (1 − a)^(step / unit distance)`, as the reference does per
/// sample), which saves a `pow` per sample; MIP uses the opacity as given.
pub(crate) fn lookup_table(scene: &Scene, step: f64) -> Vec<[f32; 4]> {
    let (low, high) = scene.transfer.value_range();
    (0..LUT_ENTRIES)
        .map(|i| {
            let value = low + (high - low) * i as f64 / (LUT_ENTRIES - 1) as f64;
            let c = scene.transfer.color(value);
            let opacity = match scene.mode {
                RenderMode::Composite | RenderMode::Iso => scene.transfer.opacity_over(value, step),
                RenderMode::Mip => scene.transfer.opacity(value),
            };
            [c.x as f32, c.y as f32, c.z as f32, opacity as f32]
        })
        .collect()
}
