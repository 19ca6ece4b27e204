//! Images a host has opened and reads for the plugin: CARTA's, through its casacore loaders
//! (CASA images, MIRIAD, FITS, HDF5, images it made itself), named by the host's file id. A
//! [`Cube`](crate::Cube) built on one makes levels, bricks and statistics from the host's box
//! reads exactly as from its own readers.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use ndarray::Array3;

use crate::error::{invalid, CubeError, Result};
use crate::geometry::{Region, Shape3};
use crate::header::{AxesDescription, Header, HeaderValue};

/// What a host knows of an image it opened.
#[derive(Clone, Debug)]
pub struct HostImageInfo {
    /// The name messages and logs give it (the host's file name).
    pub name: String,
    /// Its shape `[x, y, z]`: the two celestial axes and the spectral one (a host with more
    /// axes, CARTA's Stokes, hands one plane of them).
    pub shape: [usize; 3],
    /// FITS-style header entries, `(key, raw value)` as a FITS card holds them (`'deg'` with its
    /// quotes, `1.42040575E+09`): CARTA has them for every format it reads.
    pub header: Vec<(String, String)>,
}

/// An image a host opened. The plugin calls `read` from its own threads, several at a time:
/// a host must make its reads thread-safe (CARTA's loaders hold a mutex per image).
pub trait HostImage: Send + Sync {
    /// What the host knows of the image.
    fn info(&self) -> HostImageInfo;
    /// The voxels of `region` (full resolution, half-open, `[x, y, z]`) into `out`, `[z][y][x]`
    /// with x fastest, NaN for blanks; `out` holds exactly the region's voxels. An `Err` is
    /// the host's reason, named in the plugin's Error.
    fn read(&self, region: &Region, out: &mut [f32]) -> std::result::Result<(), String>;
}

/// A host's image as a cube source: its header parsed once, reads refused once released.
pub(crate) struct HostCube {
    image: Arc<dyn HostImage>,
    pub(crate) name: String,
    pub(crate) shape: Shape3,
    pub(crate) header: Header,
    pub(crate) axes: AxesDescription,
    pub(crate) notes: Vec<String>,
    /// Set when the host closed the image: no read reaches it afterwards, even from a stream or
    /// a still that was under way.
    released: Arc<AtomicBool>,
}

impl HostCube {
    pub(crate) fn new(image: Arc<dyn HostImage>) -> Result<(HostCube, Release)> {
        let info = image.info();
        let path = std::path::Path::new(&info.name);
        let [x, y, z] = info.shape;
        let shape = Shape3::checked(x, y, z)
            .map_err(|reason| invalid(path, format!("the host's image: {reason}")))?;
        let mut header = Header::default();
        for (key, raw) in &info.header {
            if let Some(value) = HeaderValue::parse(raw) {
                header.insert(key.trim(), value);
            }
        }
        let rank = if z > 1 { 3 } else { 2 };
        let axes = AxesDescription::from_header(&header, rank);
        let released = Arc::new(AtomicBool::new(false));
        let cube = HostCube {
            image,
            name: info.name,
            shape,
            header,
            axes,
            notes: Vec::new(),
            released: Arc::clone(&released),
        };
        Ok((cube, Release(released)))
    }

    pub(crate) fn read_region(&self, region: &Region) -> Result<Array3<f32>> {
        let path = std::path::Path::new(&self.name);
        if !region.fits_in(self.shape) {
            return Err(CubeError::RegionOutside {
                path: path.to_path_buf(),
                region: *region,
                level: crate::Level::FULL,
                shape: self.shape,
            });
        }
        let mut out = Array3::<f32>::zeros(region.shape().array_dim());
        if region.is_empty() {
            return Ok(out);
        }
        if self.released.load(Ordering::Acquire) {
            return Err(invalid(path, "the host closed this image"));
        }
        if HOST_READS_STOPPED.load(Ordering::Acquire) {
            return Err(invalid(path, "the process is exiting"));
        }
        let values = out.as_slice_mut().expect("a new array is contiguous");
        self.image.read(region, values).map_err(|reason| {
            invalid(path, format!("the host's read of {region} failed: {reason}"))
        })?;
        Ok(out)
    }
}

/// Set by [`stop_host_reads`].
static HOST_READS_STOPPED: AtomicBool = AtomicBool::new(false);

/// From now on no read of any host image starts, in any thread: for a process about to exit,
/// whose exit handlers (casacore's, inside CARTA) must not run under a read. Reads already in
/// the host's code finish. The background passes over big images are no workers, so nothing
/// else stops them. Async-signal-safe (one atomic store); for good.
pub fn stop_host_reads() {
    HOST_READS_STOPPED.store(true, Ordering::Release);
}

/// Ends a host image's reads: what the host holds when it closes the image, so that nothing the
/// plugin has under way reads it afterwards.
#[derive(Clone, Debug)]
pub struct Release(Arc<AtomicBool>);

impl Release {
    /// From now on every read of the image fails with "the host closed this image".
    pub fn release(&self) {
        self.0.store(true, Ordering::Release);
    }
}

/// An image held in memory as a host image: what a Rust host hands the plugin for an image it
/// made itself, and what the tests read through the host path.
pub struct MemoryImage {
    info: HostImageInfo,
    values: Array3<f32>,
}

impl MemoryImage {
    /// `values` indexed `[z][y][x]`, described by `header` (key, value).
    pub fn new(
        name: impl Into<String>,
        values: Array3<f32>,
        header: &[(String, HeaderValue)],
    ) -> MemoryImage {
        let (z, y, x) = values.dim();
        let header = header.iter().map(|(k, v)| (k.clone(), v.to_card_value())).collect();
        MemoryImage { info: HostImageInfo { name: name.into(), shape: [x, y, z], header }, values }
    }
}

impl HostImage for MemoryImage {
    fn info(&self) -> HostImageInfo {
        self.info.clone()
    }

    fn read(&self, region: &Region, out: &mut [f32]) -> std::result::Result<(), String> {
        let [x0, y0, z0] = region.start;
        let [x1, y1, z1] = region.end;
        let part = self.values.slice(ndarray::s![z0..z1, y0..y1, x0..x1]);
        if part.len() != out.len() {
            return Err(format!("{} voxels asked for into {} places", part.len(), out.len()));
        }
        for (place, value) in out.iter_mut().zip(part.iter()) {
            *place = *value;
        }
        Ok(())
    }
}

impl crate::datasource::Datasource for HostCube {
    fn shape(&self) -> Shape3 {
        self.shape
    }
    fn header(&self) -> &Header {
        &self.header
    }
    fn axes(&self) -> &AxesDescription {
        &self.axes
    }
    /// A host hands the plugin x, y and the spectral axis as z, in that order.
    fn z_axis(&self) -> Option<usize> {
        (self.axes.axes.len() > 2).then_some(2)
    }
    fn notes(&self) -> &[String] {
        &self.notes
    }
    fn is_released(&self) -> bool {
        self.released.load(Ordering::Acquire)
    }

    fn read_stored(&self, level: crate::level::Level, region: &Region) -> Result<Array3<f32>> {
        debug_assert_eq!(level, crate::level::Level::FULL, "a host's image is the full cube only");
        self.read_region(region)
    }
}
