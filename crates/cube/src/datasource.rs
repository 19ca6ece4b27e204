//! What a cube is read through: one [`Datasource`] per format. FITS (`fits.rs`), IDIA HDF5
//! (`idia.rs`) and a host's image (`host.rs`) each implement it in their own file; `Cube`
//! knows only this trait, and [`open_file`] is the one place that says which reader opens
//! which detected format. A new format is a new file implementing the trait, a `Format`
//! variant and its line in `open_file`.

use std::path::Path;

use ndarray::Array3;

use crate::cube::Format;
use crate::error::Result;
use crate::fits::FitsCube;
use crate::geometry::{Region, Shape3};
use crate::header::{AxesDescription, Header};
use crate::idia::IdiaCube;
use crate::level::Level;
use crate::stats::Statistics;

/// A cube's reads and description, as its format provides them. Called from several threads
/// at once: an implementation serialises its own file access.
pub(crate) trait Datasource: Send + Sync {
    /// Full-resolution shape.
    fn shape(&self) -> Shape3;
    /// The header cards.
    fn header(&self) -> &Header;
    /// The axis description.
    fn axes(&self) -> &AxesDescription;
    /// The axis of the file (0-based, FITS order) along which the voxel grid's z runs; `None`
    /// for a 2-D image.
    fn z_axis(&self) -> Option<usize>;
    /// What a user should be told about how this source is served.
    fn notes(&self) -> &[String];
    /// True when the source stores `level` itself; every source stores the full cube.
    fn stores(&self, level: Level) -> bool {
        level == Level::FULL
    }
    /// A box of a level it stores, in that level's voxels, `[z][y][x]`, NaN for blanks.
    fn read_stored(&self, level: Level, region: &Region) -> Result<Array3<f32>>;
    /// A full-resolution box as float64, `[z][y][x]`, NaN for blanks: what mask labels are
    /// read as, so that a source stored with more than float32's 24 bits of integer (a FITS
    /// BITPIX 32 mask) keeps them. By default the float32 read, widened.
    fn read_labels(&self, region: &Region) -> Result<Array3<f64>> {
        Ok(self.read_stored(Level::FULL, region)?.mapv(f64::from))
    }
    /// Statistics the source carries, exact (IDIA's stored ones), when it has them.
    fn stored_statistics(&self) -> Option<Statistics> {
        None
    }
    /// A full-resolution box, `[z][y][x]`, from a copy of the cube stored z fastest (IDIA's
    /// `SwizzledData`), when the source has one: spectra read from it cheaply.
    fn read_spectral(&self, _region: &Region) -> Option<Result<Array3<f32>>> {
        None
    }
    /// True once the source's owner closed it (a host's image): every read fails from now on.
    fn is_released(&self) -> bool {
        false
    }
    /// The FITS reader, when the source is one (the converter needs its BITPIX and header).
    fn as_fits(&self) -> Option<&FitsCube> {
        None
    }
}

/// Opens the file at `path` in its detected `format` with that format's reader.
pub(crate) fn open_file(path: &Path, format: Format) -> Result<Box<dyn Datasource>> {
    Ok(match format {
        Format::Fits | Format::FitsGzip => Box::new(FitsCube::open(path)?),
        Format::Hdf5 => Box::new(IdiaCube::open_checked(path)?),
        Format::Host => unreachable!("detect_format names files, never a host's image"),
    })
}
