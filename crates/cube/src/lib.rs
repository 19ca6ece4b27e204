//! Cube access for carta-volume: the one crate that knows file formats.
//!
//! A [`Cube`] is an open FITS, gzip-compressed FITS or IDIA-schema HDF5 file (or an image a host
//! opened and reads for it, [`HostImage`]: CARTA's loaders), seen as a pyramid
//! of [`Level`]s (power-of-two NaN-ignoring means, with independent XY and Z factors), each cut
//! into 64³ bricks named by a stable [`BrickId`]. Bricks are read alone through box reads, so a
//! cube far larger than memory can be served; levels a file does not store are averaged from
//! the full cube on demand, only for the bricks asked for, and kept in a shared
//! [`BrickCache`] with a byte budget. A big FITS cube opens without a full read: statistics
//! estimated from a sample of planes, its coarsest level approximated from one plane per slab,
//! the exact ones from one background pass, kept in a [`DerivedCache`] folder. [`convert`] writes a FITS cube as an IDIA HDF5 file that
//! CARTA opens, plus the whole pyramid, in a single bounded-memory stream.
//!
//! Each format is a `Datasource` in its own file (`fits.rs`, `idia.rs`, `host.rs`), registered
//! in `datasource.rs`; `Cube` knows only that trait.
//!
//! The crate must not know about sockets, codecs, rendering or any host: it hands out plain
//! `ndarray` arrays indexed `[z][y][x]` (x fastest) with NaN for blanks.
//!
//! ```no_run
//! use cube::{BrickCache, Cube, Region};
//! let cube = Cube::open("galaxy.fits")?;
//! let cache = BrickCache::new(256 << 20);
//! let level = cube.ladder().coarsest();
//! for id in cube.bricks_for_crop(level, &cube.shape().full_region())? {
//!     let brick = cube.brick(level, id, &cache)?;
//!     println!("brick {} covers {}", id.0, brick.region);
//! }
//! # Ok::<(), cube::CubeError>(())
//! ```
#![deny(missing_docs)]

mod bricks;
mod cache;
pub mod convert;
mod cube;
mod datasource;
mod derived;
mod error;
mod fits;
pub mod fits_writer;
mod geometry;
mod header;
mod host;
pub mod idia;
mod level;
mod mask;
mod probe;
mod quick;
mod slice;
mod stats;
pub mod synthetic;
pub mod wcs;

pub use crate::cache::{BrickCache, BrickKey, CacheCounters};
pub use bricks::{Brick, BrickGrid, BrickId, SharedBrick, BRICK_SIZE};
pub use convert::{convert, ConvertOptions, ConvertReport};
pub use cube::{detect_format, Cube, Format, LevelInfo, STREAMING_SLAB_BYTES};
pub use derived::{Derived, DerivedCache, Identity};
pub use error::{CubeError, Result};
pub use fits::{serialise_all_fits_calls, FitsCube};
pub use geometry::{Region, Shape3, MAX_AXIS_LENGTH, MAX_VOXELS};
pub use header::{
    AxesDescription, Axis, Beam, Celestial, ChannelBeams, Header, HeaderValue, Spectral,
};
pub use host::{stop_host_reads, HostImage, HostImageInfo, MemoryImage, Release};
pub use level::{downsample, Level, LevelLadder, SumCount};
pub use mask::{
    mask_grid_mismatch, measure_sources, MeasuredSource, MeasuredSources, MAX_LABEL, MAX_SOURCES,
};
pub use probe::{set_probe_wait, PROBE_WAIT};
pub use quick::{Estimate, APPROXIMATE_READ_BYTES};
pub use slice::{self_intersecting, Plane, SampledPlane, SkyRegion, Spectrum, Statistic};
pub use stats::{Histogram, Statistics, StatsAccumulator};
