//! Source-finder labels in a frame: a mask's labels over the same box as the volume drawn
//! ([`LabelVolume`], each label replaced by its rank among the box's labels, so that what a
//! sample looks up is a small table), and how a sample inside or outside a source is shown
//! ([`MaskView`]): a colour per source or the transfer function's, the other samples' opacity
//! scaled by `dim`, hidden sources treated as outside.
//!
//! A sample takes the label of its nearest voxel (the voxel the NaN rule of `volume.rs` picks:
//! the upper one at a tie), so a source's boundary lies halfway between voxels, at any level.
//! Every renderer (the reference, the CPU ray caster, the wgpu shader, the browser's proxy)
//! uses the same rule and the same [`PALETTE`].

use std::sync::atomic::{AtomicU64, Ordering};

use ndarray::ArrayView3;
use serde::Deserialize;

use crate::error::{RenderError, Result};

/// Colours of sources, by `label % 12`: distinct on black and white backgrounds (Tableau's
/// twelve, brightened where they were too dark to see inside a dark cube).
pub const PALETTE: [[u8; 3]; 12] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [196, 156, 148],
    [227, 119, 194],
    [188, 189, 34],
    [23, 190, 207],
    [174, 199, 232],
    [255, 187, 120],
    [152, 223, 138],
];

/// The colour a source of label `label` is drawn in, components 0–1.
pub fn label_colour(label: u32) -> [f32; 3] {
    PALETTE[label as usize % PALETTE.len()].map(|c| f32::from(c) / 255.0)
}

/// How sources are shown.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum MaskStyle {
    /// Inside a source its colour ([`label_colour`]) with the transfer function's opacity.
    #[default]
    Labels,
    /// Inside a source the transfer function's colour.
    Inside,
}

/// The Image request's `mask`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MaskRequest {
    /// `"labels"` (default) or `"inside"`.
    #[serde(default)]
    pub style: MaskStyle,
    /// Labels drawn as if they were no source (the viewer's per-source toggles).
    #[serde(default)]
    pub hidden: Vec<u32>,
    /// The opacity of samples outside the shown sources, as a fraction of the transfer
    /// function's (default 0.15; 0 leaves only the sources).
    #[serde(default = "default_dim")]
    pub dim: f64,
}

fn default_dim() -> f64 {
    0.15
}

/// The most hidden labels one request may list.
pub const MAX_HIDDEN: usize = 100_000;

/// A validated `mask`.
#[derive(Clone, Debug, PartialEq)]
pub struct MaskView {
    /// How sources are shown.
    pub style: MaskStyle,
    /// Hidden labels, sorted.
    pub hidden: Vec<u32>,
    /// Outside opacity factor, 0–1.
    pub dim: f32,
}

impl MaskRequest {
    /// The request checked.
    pub fn validate(&self) -> Result<MaskView> {
        if !(self.dim.is_finite() && (0.0..=1.0).contains(&self.dim)) {
            return Err(RenderError::Request(format!(
                "mask.dim {} is not between 0 and 1",
                self.dim
            )));
        }
        if self.hidden.len() > MAX_HIDDEN {
            return Err(RenderError::Request(format!(
                "mask.hidden lists {} labels; at most {MAX_HIDDEN}",
                self.hidden.len()
            )));
        }
        let mut hidden = self.hidden.clone();
        hidden.sort_unstable();
        hidden.dedup();
        Ok(MaskView { style: self.style, hidden, dim: self.dim as f32 })
    }
}

static NEXT_LABELS_ID: AtomicU64 = AtomicU64::new(1);

/// A mask's labels over the box of a level drawn, by rank: `ranks[i]` is 0 outside every
/// source, else 1 + the index of its label in `labels`.
#[derive(Clone, PartialEq)]
pub struct LabelVolume {
    /// Unique in the process: what a GPU keeps its texture of the labels under.
    pub id: u64,
    /// Voxels along x, y, z: the volume's.
    pub dims: [usize; 3],
    /// Per voxel (x fastest) its rank.
    pub ranks: Vec<u32>,
    /// The labels present, sorted.
    pub labels: Vec<u32>,
}

impl std::fmt::Debug for LabelVolume {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "LabelVolume({:?}, {} labels)", self.dims, self.labels.len())
    }
}

impl LabelVolume {
    /// The labels `[z][y][x]` of the box a volume covers.
    pub fn new(labels: ArrayView3<u32>) -> LabelVolume {
        let (nz, ny, nx) = labels.dim();
        let mut present: Vec<u32> = labels.iter().copied().filter(|&l| l != 0).collect();
        present.sort_unstable();
        present.dedup();
        let ranks = labels
            .iter()
            .map(|&label| {
                if label == 0 {
                    0
                } else {
                    present.binary_search(&label).expect("every label is present") as u32 + 1
                }
            })
            .collect();
        LabelVolume {
            id: NEXT_LABELS_ID.fetch_add(1, Ordering::Relaxed),
            dims: [nx, ny, nz],
            ranks,
            labels: present,
        }
    }

    /// The rank of the voxel nearest to `position` (index space, texel centres at integers),
    /// clamped into the box.
    #[inline(always)]
    pub fn rank_at(&self, position: [f32; 3]) -> u32 {
        let nearest = |axis: usize| {
            let last = self.dims[axis] - 1;
            let p = position[axis].max(0.0);
            // floor(p) + 1 at a fraction of one half or more: the reference's tie rule.
            let floor = p as usize;
            let pick = if p - floor as f32 >= 0.5 { floor + 1 } else { floor };
            pick.min(last)
        };
        let [nx, ny, _] = self.dims;
        self.ranks[(nearest(2) * ny + nearest(1)) * nx + nearest(0)]
    }

    /// Per rank what a sample there becomes under `view`: `[r, g, b, shown]` — `shown` 1 in a
    /// shown source (then `r, g, b` its colour, or negative to keep the transfer function's),
    /// 0 where the opacity is scaled by `dim`. Rank 0 (no source) first.
    pub fn table(&self, view: &MaskView) -> Vec<[f32; 4]> {
        std::iter::once([-1.0, -1.0, -1.0, 0.0])
            .chain(self.labels.iter().map(|&label| {
                let shown = view.hidden.binary_search(&label).is_err();
                let [r, g, b] = match view.style {
                    MaskStyle::Labels => label_colour(label),
                    MaskStyle::Inside => [-1.0; 3],
                };
                [r, g, b, f32::from(u8::from(shown))]
            }))
            .collect()
    }
}

/// What a frame's samples consult of a mask: the labels and the view's table of their ranks,
/// made once per frame and shared by its tiles.
#[derive(Clone)]
pub(crate) struct MaskShading {
    labels: std::sync::Arc<LabelVolume>,
    table: std::sync::Arc<Vec<[f32; 4]>>,
    dim: f32,
}

impl MaskShading {
    /// The shading `scene` asks for over a volume of `dims` voxels; `None` without a mask. A
    /// mask without its labels, or labels of another box, is refused.
    pub(crate) fn of(scene: &crate::Scene, dims: [usize; 3]) -> Result<Option<MaskShading>> {
        let Some(view) = &scene.mask else { return Ok(None) };
        let labels = scene.labels.clone().ok_or_else(|| {
            RenderError::Request("mask: the cube was selected without a mask".into())
        })?;
        if labels.dims != dims {
            return Err(RenderError::Request(format!(
                "mask: labels of {:?} voxels for a volume of {dims:?}",
                labels.dims
            )));
        }
        let table = std::sync::Arc::new(labels.table(view));
        Ok(Some(MaskShading { labels, table, dim: view.dim }))
    }

    /// The labels it looks up (what the wgpu ray caster uploads).
    #[cfg(feature = "gpu")]
    pub(crate) fn labels(&self) -> &LabelVolume {
        &self.labels
    }

    /// The view's table, by rank (see [`LabelVolume::table`]).
    #[cfg(feature = "gpu")]
    pub(crate) fn table(&self) -> &[[f32; 4]] {
        &self.table
    }

    /// The table entry at `position` (see [`LabelVolume::table`]).
    #[inline(always)]
    pub(crate) fn entry(&self, position: [f32; 3]) -> [f32; 4] {
        self.table[self.labels.rank_at(position) as usize]
    }

    /// The opacity factor outside the shown sources.
    pub(crate) fn dim(&self) -> f32 {
        self.dim
    }

    /// `rgba` (the transfer function's, opacity step-corrected) at `position` under the mask.
    #[inline(always)]
    pub(crate) fn shade(&self, rgba: [f32; 4], position: [f32; 3]) -> [f32; 4] {
        shade_sample(rgba, self.table[self.labels.rank_at(position) as usize], self.dim)
    }

    /// The entry of a shown source at `position`, `None` outside one (what MIP keeps).
    #[inline(always)]
    pub(crate) fn shown(&self, position: [f32; 3]) -> Option<[f32; 4]> {
        let entry = self.table[self.labels.rank_at(position) as usize];
        (entry[3] > 0.0).then_some(entry)
    }
}

/// A transfer function's sample `rgba` at a voxel of rank-table entry `entry`, under `dim`.
#[inline(always)]
pub fn shade_sample(rgba: [f32; 4], entry: [f32; 4], dim: f32) -> [f32; 4] {
    if entry[3] > 0.0 {
        if entry[0] >= 0.0 {
            [entry[0], entry[1], entry[2], rgba[3]]
        } else {
            rgba
        }
    } else {
        [rgba[0], rgba[1], rgba[2], rgba[3] * dim]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_follow_the_nearest_voxel_and_the_table_the_view() {
        let labels =
            ndarray::Array3::from_shape_fn(
                (2, 2, 3),
                |(z, _, x)| if x == 2 { 900 } else { z as u32 * 7 },
            );
        let volume = LabelVolume::new(labels.view());
        assert_eq!(volume.labels, vec![7, 900]);
        assert_eq!(volume.rank_at([0.4, 0.0, 0.0]), 0);
        assert_eq!(volume.rank_at([1.5, 0.0, 0.0]), 2, "the upper voxel at a tie");
        assert_eq!(volume.rank_at([0.0, 0.0, 0.5]), 1);
        assert_eq!(volume.rank_at([-3.0, 9.0, 9.0]), 1, "clamped into the box");
        let view = MaskRequest { style: MaskStyle::Labels, hidden: vec![900], dim: 0.2 }
            .validate()
            .unwrap();
        let table = volume.table(&view);
        assert_eq!(table[1], [label_colour(7)[0], label_colour(7)[1], label_colour(7)[2], 1.0]);
        assert_eq!(table[2][3], 0.0, "hidden");
        assert_eq!(shade_sample([0.5, 0.5, 0.5, 0.8], table[2], 0.25), [0.5, 0.5, 0.5, 0.2]);
        assert!(MaskRequest { style: MaskStyle::Inside, hidden: vec![], dim: 1.5 }
            .validate()
            .is_err());
    }
}
