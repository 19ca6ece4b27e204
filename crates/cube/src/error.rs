//! The crate's one error type: every variant names the file it concerns.

use std::path::PathBuf;

use crate::geometry::Region;
use crate::level::Level;

/// Why a cube could not be opened, read or written.
#[derive(Debug, thiserror::Error)]
pub enum CubeError {
    /// The file could not be read or written at the operating-system level.
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        cause: std::io::Error,
    },
    /// The file is neither FITS, gzip-compressed FITS nor HDF5.
    #[error("{path}: not a FITS or HDF5 file ({reason})")]
    UnknownFormat {
        /// The file.
        path: PathBuf,
        /// What was found instead.
        reason: String,
    },
    /// The file is FITS or HDF5 but its content cannot be served.
    #[error("{path}: {reason}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// cfitsio reported an error.
    #[error("{path}: FITS error: {message}")]
    Fits {
        /// The file.
        path: PathBuf,
        /// cfitsio's status text.
        message: String,
    },
    /// The HDF5 library reported an error.
    #[error("{path}: HDF5 error: {cause}")]
    Hdf5 {
        /// The file.
        path: PathBuf,
        /// The library's error.
        cause: hdf5::Error,
    },
    /// A level that this cube's ladder does not have.
    #[error("{path}: no level {level} (the ladder is XY {xy:?} × Z {z:?})")]
    UnknownLevel {
        /// The file.
        path: PathBuf,
        /// The level asked for.
        level: Level,
        /// The XY factors the cube has.
        xy: Vec<u32>,
        /// The Z factors the cube has.
        z: Vec<u32>,
    },
    /// A box that does not lie inside the level it was asked of.
    #[error("{path}: region {region} is outside level {level} of shape {shape}")]
    RegionOutside {
        /// The file.
        path: PathBuf,
        /// The box asked for, in level voxels.
        region: Region,
        /// The level.
        level: Level,
        /// The level's shape.
        shape: crate::Shape3,
    },
    /// A brick id past the end of its level.
    #[error("{path}: level {level} has {count} bricks; there is no brick {id}")]
    UnknownBrick {
        /// The file.
        path: PathBuf,
        /// The level.
        level: Level,
        /// The id asked for.
        id: u32,
        /// How many bricks the level has.
        count: usize,
    },
}

/// The crate's result type.
pub type Result<T, E = CubeError> = std::result::Result<T, E>;

pub(crate) trait Hdf5Context<T> {
    fn in_file(self, path: &std::path::Path) -> Result<T>;
}

impl<T> Hdf5Context<T> for hdf5::Result<T> {
    fn in_file(self, path: &std::path::Path) -> Result<T> {
        self.map_err(|cause| CubeError::Hdf5 { path: path.to_path_buf(), cause })
    }
}

pub(crate) fn invalid(path: &std::path::Path, reason: impl Into<String>) -> CubeError {
    CubeError::Invalid { path: path.to_path_buf(), reason: reason.into() }
}
