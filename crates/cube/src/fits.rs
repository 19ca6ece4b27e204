//! FITS cubes through cfitsio.
//!
//! cfitsio does the format work that is easy to get subtly wrong: BITPIX conversion, BSCALE and
//! BZERO, BLANK (honoured for integer data only, as the standard says, so a stray `BLANK` on
//! float data is ignored), gzip-compressed files and image extensions. Every read asks for
//! float32; integer BLANK pixels become NaN, and float data passes NaN and ±Inf through as is.
//!
//! A cfitsio handle is not safe to share, so each open file's calls run under its own lock.
//! cfitsio built reentrant (`fits_is_reentrant`; Debian's is) guards its shared tables itself,
//! so two files are read at once; a build that is not gets every call under one process-wide
//! lock as well (`docs/concurrency.md` has the measurement). Reads are box reads
//! (`fits_read_subset`), so a brick costs only its own voxels.
//!
//! A gzip-compressed file is decompressed into memory by cfitsio when opened: serve or convert
//! such files only when their uncompressed size fits in memory.

use parking_lot::{Mutex, MutexGuard};
use std::ffi::{CStr, CString};
use std::os::raw::{c_char, c_int, c_long, c_void};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::OnceLock;

use fitsio_sys as ffi;
use ndarray::Array3;

use crate::error::{invalid, CubeError, Result};
use crate::geometry::{Region, Shape3};
use crate::header::{AxesDescription, Header, HeaderValue};

/// Every cfitsio call of the process, where cfitsio is not reentrant; taken before a handle's
/// lock, never inside one.
static CFITSIO: Mutex<()> = Mutex::new(());

/// For the benchmark that measures what the process-wide lock costs: every call under it even
/// where cfitsio is reentrant.
static ALWAYS_SERIALISE: AtomicBool = AtomicBool::new(false);

/// The process-wide lock, when this cfitsio needs it (or a benchmark asked for it).
fn library_lock() -> Option<MutexGuard<'static, ()>> {
    static REENTRANT: OnceLock<bool> = OnceLock::new();
    // SAFETY: a query of how the library was built; no arguments, no state.
    let reentrant = *REENTRANT.get_or_init(|| unsafe { ffi::fits_is_reentrant() } != 0);
    (!reentrant || ALWAYS_SERIALISE.load(Ordering::Relaxed)).then(|| CFITSIO.lock())
}

/// Serialises every cfitsio call of the process as a non-reentrant build must (`true`), or
/// only where the build needs it (`false`, the default): for `cvol-bench fits-lock`.
#[doc(hidden)]
pub fn serialise_all_fits_calls(always: bool) {
    ALWAYS_SERIALISE.store(always, Ordering::Relaxed);
}

const IMAGE_HDU: c_int = 0;
const TFLOAT: c_int = 42;
const TDOUBLE: c_int = 82;
const READONLY: c_int = 0;
const MAX_AXES: usize = 9;

struct Handle(*mut ffi::fitsfile);

// SAFETY: the pointer is only dereferenced by cfitsio while its `FitsCube::handle` lock is held
// (and `CFITSIO` as well where cfitsio is not reentrant), so one thread at a time uses it.
unsafe impl Send for Handle {}

/// An open FITS cube: the first HDU holding an image of rank 2 or more.
pub struct FitsCube {
    path: PathBuf,
    handle: Mutex<Handle>,
    /// Every axis length, FITS order.
    naxes: Vec<usize>,
    /// Which FITS axis (0-based) is the spectral one, if the rank has one.
    pub(crate) spectral_axis: Option<usize>,
    /// BITPIX of the image.
    pub bitpix: i32,
    /// 1-based HDU number of the image (1 is the primary HDU).
    pub hdu_number: i32,
    /// The image HDU's header.
    pub header: Header,
    /// The shape served: x, y and the spectral axis.
    pub shape: Shape3,
    /// Axis description in FITS order.
    pub axes: AxesDescription,
    /// Things a user should know about how the file is served (e.g. only the first Stokes).
    pub notes: Vec<String>,
}

fn status_message(status: c_int) -> String {
    let mut text = [0 as c_char; 31];
    let mut detail = [0 as c_char; 81];
    // SAFETY: cfitsio writes at most 30 (+ NUL) and 80 (+ NUL) characters.
    let mut message = unsafe {
        ffi::ffgerr(status, text.as_mut_ptr());
        CStr::from_ptr(text.as_ptr()).to_string_lossy().into_owned()
    };
    // The error stack holds the specific reason (e.g. which keyword was illegal).
    // SAFETY: as above; ffgmsg returns 0 once the stack is empty.
    while unsafe { ffi::ffgmsg(detail.as_mut_ptr()) } != 0 {
        // SAFETY: ffgmsg wrote a NUL-terminated message of at most 80 characters into the 81.
        let line = unsafe { CStr::from_ptr(detail.as_ptr()) }.to_string_lossy();
        if !line.trim().is_empty() {
            message.push_str("; ");
            message.push_str(line.trim());
        }
    }
    message
}

fn check(path: &Path, status: c_int) -> Result<()> {
    if status == 0 {
        Ok(())
    } else {
        Err(CubeError::Fits { path: path.to_path_buf(), message: status_message(status) })
    }
}

impl FitsCube {
    /// Opens `path` and finds its image.
    pub fn open(path: &Path) -> Result<FitsCube> {
        let _library = library_lock();
        let name = CString::new(path.as_os_str().as_encoded_bytes())
            .map_err(|_| invalid(path, "file name contains a NUL byte"))?;
        let mut raw: *mut ffi::fitsfile = std::ptr::null_mut();
        let mut status: c_int = 0;
        // SAFETY: `name` is NUL-terminated; cfitsio fills `raw` on success.
        unsafe { ffi::ffopen(&mut raw, name.as_ptr(), READONLY, &mut status) };
        check(path, status)?;
        let handle = Handle(raw);
        let close_on_error = |error: CubeError| {
            let mut ignored = 0;
            // SAFETY: the handle was opened above and is not used again.
            unsafe { ffi::ffclos(handle.0, &mut ignored) };
            error
        };
        let found = Self::find_image(path, handle.0).map_err(close_on_error)?;
        let (hdu_number, bitpix, naxes, header) = found;
        let beams = Self::read_beams(path, handle.0, hdu_number).map_err(close_on_error)?;
        let mut cube = FitsCube {
            path: path.to_path_buf(),
            handle: Mutex::new(handle),
            spectral_axis: None,
            bitpix,
            hdu_number,
            axes: AxesDescription::from_header(&header, naxes.len()).with_channel_beams(beams),
            header,
            naxes,
            shape: Shape3::new(0, 0, 0),
            notes: Vec::new(),
        };
        cube.choose_axes()?;
        Ok(cube)
    }

    /// The first HDU with an image of rank ≥ 2: the primary HDU, or the first image extension
    /// when the primary holds no data (as in MUSE cubes).
    fn find_image(path: &Path, raw: *mut ffi::fitsfile) -> Result<(i32, i32, Vec<usize>, Header)> {
        let mut status: c_int = 0;
        let mut hdu_count: c_int = 0;
        // SAFETY: valid handle, out-pointers to locals.
        unsafe { ffi::ffthdu(raw, &mut hdu_count, &mut status) };
        check(path, status)?;
        for hdu in 1..=hdu_count {
            let mut hdu_type: c_int = 0;
            // SAFETY: valid handle, an HDU number cfitsio counted, out-pointers to locals.
            unsafe { ffi::ffmahd(raw, hdu, &mut hdu_type, &mut status) };
            check(path, status)?;
            if hdu_type != IMAGE_HDU {
                continue;
            }
            let mut bitpix: c_int = 0;
            let mut naxis: c_int = 0;
            let mut naxes = [0 as ffi::LONGLONG; MAX_AXES];
            // SAFETY: valid handle; `naxes` holds the MAX_AXES entries cfitsio is told it has.
            unsafe {
                ffi::ffgiprll(
                    raw,
                    MAX_AXES as c_int,
                    &mut bitpix,
                    &mut naxis,
                    naxes.as_mut_ptr(),
                    &mut status,
                )
            };
            check(path, status)?;
            if naxis < 2 {
                continue;
            }
            if naxis as usize > MAX_AXES {
                return Err(invalid(path, format!("NAXIS = {naxis} is more than {MAX_AXES}")));
            }
            let naxes: Vec<usize> = naxes[..naxis as usize]
                .iter()
                .map(|&n| usize::try_from(n).unwrap_or(usize::MAX))
                .collect();
            if naxes.contains(&0) {
                return Err(invalid(path, format!("HDU {hdu} has an empty axis: {naxes:?}")));
            }
            Self::check_data_present(path, raw, bitpix, &naxes)?;
            let header = Self::read_header(path, raw)?;
            return Ok((hdu, bitpix, naxes, header));
        }
        Err(invalid(path, "no HDU holds an image of two or more axes"))
    }

    /// A truncated file opens fine in cfitsio and fails only when the missing voxels are read;
    /// refuse it up front instead. (A gzip file's inflated length is not known from its size;
    /// a truncated gzip stream fails when cfitsio inflates it at open.)
    fn check_data_present(
        path: &Path,
        raw: *mut ffi::fitsfile,
        bitpix: c_int,
        naxes: &[usize],
    ) -> Result<()> {
        let mut status = 0;
        let (mut header_start, mut data_start, mut data_end): (
            ffi::LONGLONG,
            ffi::LONGLONG,
            ffi::LONGLONG,
        ) = (0, 0, 0);
        // SAFETY: valid handle, out-pointers to locals.
        unsafe {
            ffi::ffghadll(raw, &mut header_start, &mut data_start, &mut data_end, &mut status)
        };
        check(path, status)?;
        // The header's sizes are outside input: a product that does not fit in 64 bits is a
        // lie about a file that cannot exist, not something to wrap around.
        let data_bytes = naxes
            .iter()
            .try_fold(u64::from(bitpix.unsigned_abs() / 8), |bytes, &n| {
                bytes.checked_mul(u64::try_from(n).ok()?)
            })
            .ok_or_else(|| {
                invalid(path, format!("the header's axes {naxes:?} hold more bytes than 2^64"))
            })?;
        let needed = u64::try_from(data_start).unwrap_or(0).saturating_add(data_bytes);
        let on_disk = std::fs::metadata(path)
            .map_err(|cause| CubeError::Io { path: path.to_path_buf(), cause })?
            .len();
        let compressed = is_gzip(path);
        if !compressed && on_disk < needed {
            return Err(invalid(
                path,
                format!(
                    "truncated: the header promises {data_bytes} bytes of data from byte \
                     {data_start}, but the file has only {on_disk} bytes"
                ),
            ));
        }
        Ok(())
    }

    /// Per-channel beams from a `BEAMS` binary table (as CASA writes it: BMAJ, BMIN, BPA with
    /// their units in TUNITn, CHAN, POL), those of the first polarisation plane in channel
    /// order; empty without one. Leaves the file positioned at the image HDU again.
    fn read_beams(
        path: &Path,
        raw: *mut ffi::fitsfile,
        image_hdu: i32,
    ) -> Result<Vec<crate::header::Beam>> {
        const BINARY_TBL: c_int = 2;
        const NOT_FOUND: c_int = 301; // BAD_HDU_NUM: no HDU of that name
        let mut status: c_int = 0;
        let name = CString::new("BEAMS").expect("no NUL");
        // SAFETY: valid handle, NUL-terminated name.
        unsafe { ffi::ffmnhd(raw, BINARY_TBL, name.as_ptr() as *mut c_char, 0, &mut status) };
        if status == NOT_FOUND {
            // SAFETY: clears cfitsio's message stack of the expected miss.
            unsafe { ffi::ffcmsg() };
            return Ok(Vec::new());
        }
        check(path, status)?;
        let mut rows: c_long = 0;
        // SAFETY: valid handle on the BEAMS table, out-pointers to locals.
        unsafe { ffi::ffgnrw(raw, &mut rows, &mut status) };
        check(path, status)?;
        let column = |name: &str, status: &mut c_int| -> (c_int, f64) {
            let mut number: c_int = 0;
            let template = CString::new(name).expect("no NUL");
            // SAFETY: valid handle, NUL-terminated template, out-pointer to a local.
            unsafe { ffi::ffgcno(raw, 0, template.as_ptr() as *mut c_char, &mut number, status) };
            let mut unit = [0 as c_char; 81];
            let mut ignored = 0;
            let key = CString::new(format!("TUNIT{number}")).expect("no NUL");
            // SAFETY: as above; a missing TUNIT leaves `ignored` non-zero and the unit empty.
            unsafe {
                ffi::ffgkys(
                    raw,
                    key.as_ptr() as *mut c_char,
                    unit.as_mut_ptr(),
                    std::ptr::null_mut(),
                    &mut ignored,
                )
            };
            // SAFETY: cfitsio writes at most 71 characters and a NUL into the 81 of `unit`,
            // which starts zeroed, so it is NUL-terminated either way.
            let unit = unsafe { CStr::from_ptr(unit.as_ptr()) }
                .to_string_lossy()
                .trim()
                .to_ascii_lowercase();
            let to_degrees = match unit.as_str() {
                "arcsec" | "arcsecond" | "arcseconds" | "\"" => 1.0 / 3600.0,
                "arcmin" | "arcminute" | "'" => 1.0 / 60.0,
                "rad" | "radian" | "radians" => 180.0 / std::f64::consts::PI,
                _ => 1.0, // deg, or no unit: degrees as FITS keywords are
            };
            (number, to_degrees)
        };
        let read = |(number, scale): (c_int, f64), status: &mut c_int| -> Vec<f64> {
            let mut values = vec![0f64; rows.max(0) as usize];
            let mut any_null = 0;
            // SAFETY: `values` holds `rows` doubles; cfitsio converts the column's type.
            unsafe {
                ffi::ffgcvd(
                    raw,
                    number,
                    1,
                    1,
                    rows as ffi::LONGLONG,
                    0.0,
                    values.as_mut_ptr(),
                    &mut any_null,
                    status,
                )
            };
            values.iter().map(|v| v * scale).collect()
        };
        let major = column("BMAJ", &mut status);
        let minor = column("BMIN", &mut status);
        let angle = column("BPA", &mut status);
        check(path, status)?;
        let (major, minor, angle) =
            (read(major, &mut status), read(minor, &mut status), read(angle, &mut status));
        let plain = |name: &str, status: &mut c_int| -> Option<Vec<f64>> {
            let mut probe = 0;
            let (number, _) = column(name, &mut probe);
            (probe == 0).then(|| read((number, 1.0), status))
        };
        let channel =
            plain("CHAN", &mut status).unwrap_or_else(|| (0..rows).map(|r| r as f64).collect());
        let polarisation =
            plain("POL", &mut status).unwrap_or_else(|| vec![0.0; rows.max(0) as usize]);
        // SAFETY: clears messages of optional columns that were absent.
        unsafe { ffi::ffcmsg() };
        check(path, status)?;
        let first_pol = polarisation.iter().copied().fold(f64::INFINITY, f64::min);
        let mut beams: Vec<(i64, crate::header::Beam)> = (0..rows.max(0) as usize)
            .filter(|&row| polarisation[row] == first_pol)
            .map(|row| {
                (
                    channel[row] as i64,
                    crate::header::Beam {
                        major_deg: major[row],
                        minor_deg: minor[row],
                        position_angle_deg: angle[row],
                    },
                )
            })
            .collect();
        beams.sort_by_key(|(channel, _)| *channel);
        // SAFETY: back to the image HDU, which exists (found above).
        unsafe { ffi::ffmahd(raw, image_hdu, std::ptr::null_mut(), &mut status) };
        check(path, status)?;
        Ok(beams.into_iter().map(|(_, beam)| beam).collect())
    }

    fn read_header(path: &Path, raw: *mut ffi::fitsfile) -> Result<Header> {
        let mut status = 0;
        let (mut key_count, mut more) = (0, 0);
        // SAFETY: valid handle, out-pointers to locals.
        unsafe { ffi::ffghsp(raw, &mut key_count, &mut more, &mut status) };
        check(path, status)?;
        let mut header = Header::default();
        for index in 1..=key_count {
            let mut key = [0 as c_char; 80];
            let mut value = [0 as c_char; 80];
            let mut comment = [0 as c_char; 80];
            // SAFETY: valid handle, a key index below the count cfitsio gave; cfitsio writes at
            // most FLEN_KEYWORD (75) and FLEN_VALUE (71) bytes with their NUL into these 80.
            unsafe {
                ffi::ffgkyn(
                    raw,
                    index,
                    key.as_mut_ptr(),
                    value.as_mut_ptr(),
                    comment.as_mut_ptr(),
                    &mut status,
                )
            };
            check(path, status)?;
            // SAFETY: NUL-terminated by cfitsio (above), or still zeroed.
            let key = unsafe { CStr::from_ptr(key.as_ptr()) }.to_string_lossy().trim().to_string();
            if key.is_empty() || matches!(key.as_str(), "COMMENT" | "HISTORY" | "CONTINUE" | "END")
            {
                continue;
            }
            // SAFETY: as for `key`.
            let value = unsafe { CStr::from_ptr(value.as_ptr()) }.to_string_lossy().into_owned();
            if let Some(parsed) = HeaderValue::parse(&value) {
                header.insert(&key, parsed);
            }
        }
        Ok(header)
    }

    /// Decides which FITS axes are x, y and spectral. x and y are always axes 1 and 2. In a 4-D
    /// file the spectral axis is axis 3 unless CTYPE3 is STOKES (as some CASA exports write),
    /// in which case it is axis 4; only the first Stokes plane is served.
    fn choose_axes(&mut self) -> Result<()> {
        let rank = self.naxes.len();
        let ctype = |n: usize| self.header.string(&format!("CTYPE{n}")).unwrap_or("").trim();
        let spectral = match rank {
            2 => None,
            3 => Some(2),
            _ if ctype(3).eq_ignore_ascii_case("STOKES") => Some(3),
            _ => Some(2),
        };
        for (axis, &length) in self.naxes.iter().enumerate().skip(2) {
            if Some(axis) == spectral {
                continue;
            }
            if length > 1 {
                let name = if ctype(axis + 1).is_empty() { "unnamed" } else { ctype(axis + 1) };
                self.notes.push(format!(
                    "axis {} ({name}) has {length} planes; only the first is served",
                    axis + 1
                ));
            }
        }
        self.spectral_axis = spectral;
        let depth = spectral.map_or(1, |axis| self.naxes[axis]);
        self.shape = Shape3::checked(self.naxes[0], self.naxes[1], depth)
            .map_err(|reason| invalid(&self.path, format!("the header describes {reason}")))?;
        Ok(())
    }

    /// The file this cube was opened from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Reads a box of full-resolution voxels as float32 `[z][y][x]`, NaN for blanks.
    pub fn read_region(&self, region: &Region) -> Result<Array3<f32>> {
        self.read_as(region)
    }

    /// As [`FitsCube::read_region`] in float64, which holds every 32-bit integer exactly: a
    /// source finder's mask labels (BITPIX 32) read without float32's rounding above 2²⁴.
    pub fn read_region_f64(&self, region: &Region) -> Result<Array3<f64>> {
        self.read_as(region)
    }

    fn read_as<T: FloatSample>(&self, region: &Region) -> Result<Array3<T>> {
        self.check_inside(region)?;
        let mut out = Array3::<T>::from_elem(region.shape().array_dim(), T::ZERO);
        let buffer = out.as_slice_mut().expect("a new array is contiguous");
        // With a null value cfitsio treats every IEEE special (±Inf too) in float data as
        // undefined; float data needs no substitution since its blanks are NaN already, so only
        // integer data (where BLANK marks blanks) gets NaN as the null value.
        let mut null_value = T::NAN;
        // SAFETY: `buffer` holds the box's voxel count of T, whose cfitsio type is T::TYPE.
        unsafe {
            self.read_box(
                region,
                T::TYPE,
                buffer.as_mut_ptr().cast(),
                &mut null_value as *mut T as *mut c_void,
            )
        }?;
        Ok(out)
    }

    fn check_inside(&self, region: &Region) -> Result<()> {
        if region.fits_in(self.shape) {
            Ok(())
        } else {
            Err(CubeError::RegionOutside {
                path: self.path.clone(),
                region: *region,
                level: crate::Level::FULL,
                shape: self.shape,
            })
        }
    }

    /// Reads `region` (inside the cube) into `buffer` as cfitsio's `datatype`, integer blanks as `*null_value`.
    ///
    /// # Safety
    /// `buffer` must hold the region's voxel count of `datatype`'s values, and `null_value`
    /// point to one of them.
    unsafe fn read_box(
        &self,
        region: &Region,
        datatype: c_int,
        buffer: *mut c_void,
        null_value: *mut c_void,
    ) -> Result<()> {
        if region.is_empty() {
            return Ok(());
        }
        // cfitsio boxes are 1-based and inclusive, over every axis of the file.
        let rank = self.naxes.len();
        let mut first = vec![1 as c_long; rank];
        let mut last = vec![1 as c_long; rank];
        let mut step = vec![1 as c_long; rank];
        for axis in 0..2 {
            first[axis] = region.start[axis] as c_long + 1;
            last[axis] = region.end[axis] as c_long;
        }
        if let Some(axis) = self.spectral_axis {
            first[axis] = region.start[2] as c_long + 1;
            last[axis] = region.end[2] as c_long;
        }
        let null_pointer = if self.bitpix > 0 { null_value } else { std::ptr::null_mut() };
        let mut any_null: c_int = 0;
        let mut status: c_int = 0;
        let _library = library_lock();
        let handle = self.handle.lock();
        // SAFETY: the caller sized `buffer` for the box; cfitsio writes that many values.
        unsafe {
            ffi::ffmahd(handle.0, self.hdu_number, std::ptr::null_mut(), &mut status);
            ffi::ffgsv(
                handle.0,
                datatype,
                first.as_mut_ptr(),
                last.as_mut_ptr(),
                step.as_mut_ptr(),
                null_pointer,
                buffer,
                &mut any_null,
                &mut status,
            )
        };
        check(&self.path, status)
    }
}

/// The float types a box is read as, with cfitsio's code for each.
trait FloatSample: Copy {
    const TYPE: c_int;
    const NAN: Self;
    const ZERO: Self;
}

impl FloatSample for f32 {
    const TYPE: c_int = TFLOAT;
    const NAN: Self = f32::NAN;
    const ZERO: Self = 0.0;
}

impl FloatSample for f64 {
    const TYPE: c_int = TDOUBLE;
    const NAN: Self = f64::NAN;
    const ZERO: Self = 0.0;
}

impl Drop for FitsCube {
    fn drop(&mut self) {
        let _library = library_lock();
        let handle = self.handle.get_mut();
        let mut status = 0;
        // SAFETY: opened in `open`, closed exactly once here.
        unsafe { ffi::ffclos(handle.0, &mut status) };
    }
}

/// True when the file starts with the gzip magic bytes.
pub(crate) fn is_gzip(path: &Path) -> bool {
    use std::io::Read;
    let mut magic = [0u8; 2];
    std::fs::File::open(path).and_then(|mut file| file.read_exact(&mut magic)).is_ok()
        && magic == [0x1f, 0x8b]
}

impl crate::datasource::Datasource for FitsCube {
    fn shape(&self) -> Shape3 {
        self.shape
    }
    fn header(&self) -> &Header {
        &self.header
    }
    fn axes(&self) -> &AxesDescription {
        &self.axes
    }
    fn z_axis(&self) -> Option<usize> {
        self.spectral_axis
    }
    fn notes(&self) -> &[String] {
        &self.notes
    }
    fn read_stored(&self, level: crate::level::Level, region: &Region) -> Result<Array3<f32>> {
        debug_assert_eq!(level, crate::level::Level::FULL, "a FITS file stores the full cube only");
        self.read_region(region)
    }
    fn read_labels(&self, region: &Region) -> Result<Array3<f64>> {
        self.read_region_f64(region)
    }
    fn as_fits(&self) -> Option<&FitsCube> {
        Some(self)
    }
}
