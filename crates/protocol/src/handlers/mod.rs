//! The handlers: each request turned into its reply, as a function of the service and (for
//! the requests after FileSelect) the cube the session selected. They know nothing of sessions,
//! lanes or pacing; `session/` decides when each runs and sends what it returns.
//!
//! `list.rs` (FileList), `select.rs` (FileSelect → BigFileDimensions, and [`Selected`]),
//! `status.rs` (FileStatus), `coordinates.rs` (Coordinates: voxel ↔ world), `catalogue.rs` (Catalogue: a source list placed), `volume.rs` (Volume: the plan and the brick stream it encodes),
//! `slice.rs` (Slice: a plane through the cube; Spectrum: a spaxel's or a region's spectrum),
//! `sources.rs` (Sources: the selection's mask measured per source),
//! `image.rs` (Image: the still), `movie.rs` (Movie: stills along an orbit or a path, as MP4).

mod catalogue;
mod coordinates;
pub(crate) mod image;
mod list;
pub(crate) mod movie;
mod select;
mod slice;
mod sources;
mod status;
pub(crate) mod volume;

pub(crate) use catalogue::catalogue;
pub(crate) use coordinates::{coordinates, cube_named, named_cube};
pub(crate) use image::{render_reply, Stage};
pub(crate) use list::file_list;
pub(crate) use select::{
    file_select, file_select_host, open_named, require_selected, NamedMask, Selected,
};
pub(crate) use slice::{plane_of, slice, spectrum};
pub(crate) use sources::sources;
pub(crate) use status::file_status;
pub(crate) use volume::{plan_volume, VolumeStream};
