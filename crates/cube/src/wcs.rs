//! The linear part of a cube's world coordinates, read by wcslib (`wcs_shim.c`) the way the
//! FITS standard defines it: `CDELTn` with `PCi_j`, `CDi_j`, legacy `CROTAn`, defaults when
//! absent, the primary WCS only (alternate letters are ignored). wcslib, not hand parsing,
//! because the rules' corners (CD beside PC, CROTA on the latitude axis, keyword defaults,
//! the relaxations real files need) are exactly what it exists for, and CARTA reads WCS
//! through it too (casacore), so both agree.

use parking_lot::Mutex;
use std::ffi::{c_char, c_int, CStr};

use crate::header::{Header, HeaderValue};

const AXES: usize = 4;

/// wcslib promises no thread safety (`wcs.h` marks several of its functions "not
/// thread-safe"), and the server opens cubes on several worker threads at once; a conformance
/// soak once ended in heap corruption (`malloc_consolidate` abort at exit) after concurrent
/// FileSelects, not reproduced since. Calls are serialised: cubes are opened rarely, and one
/// header at a time through wcslib costs microseconds.
static WCSLIB: Mutex<()> = Mutex::new(());

#[repr(C)]
struct LinearWcsFfi {
    naxis: c_int,
    crpix: [f64; AXES],
    crval: [f64; AXES],
    cdelt: [f64; AXES],
    pc: [f64; AXES * AXES],
    ctype: [[c_char; 72]; AXES],
    cunit: [[c_char; 72]; AXES],
    from_cd: c_int,
    from_crota: c_int,
    lng: c_int,
    lat: c_int,
    spec: c_int,
    restfrq: f64,
    restwav: f64,
    specsys: [c_char; 72],
    message: [c_char; 256],
}

extern "C" {
    fn cvol_wcs_read(header: *mut c_char, ncards: c_int, out: *mut LinearWcsFfi) -> c_int;
}

/// What wcslib made of a header's primary WCS.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearWcs {
    /// Axes described (up to 4).
    pub naxis: usize,
    /// CRPIXi, 1-based.
    pub crpix: Vec<f64>,
    /// CRVALi.
    pub crval: Vec<f64>,
    /// CDELTi as the standard splits the matrix: from `CDi_j`, each row's length, signed so
    /// that the row's diagonal element of `pc` is not negative (RA's increment stays negative).
    pub cdelt: Vec<f64>,
    /// PCi_j, row i, column j; `cdelt[i] · pc[i][j]` is the pixel scale matrix (astropy's
    /// `wcs.pixel_scale_matrix`).
    pub pc: Vec<Vec<f64>>,
    /// CTYPEi.
    pub ctype: Vec<String>,
    /// CUNITi as written.
    pub cunit: Vec<String>,
    /// Which form the header used: `"pc"`, `"cd"`, `"crota"` or `"none"` (defaults).
    pub form: &'static str,
    /// 0-based celestial longitude and latitude axes.
    pub celestial: Option<(usize, usize)>,
    /// 0-based spectral axis.
    pub spectral: Option<usize>,
    /// RESTFRQ (or RESTFREQ), Hz; 0 when absent.
    pub rest_frequency: f64,
    /// RESTWAV, m; 0 when absent.
    pub rest_wavelength: f64,
    /// SPECSYS, the spectral reference frame; empty when absent.
    pub specsys: String,
}

fn card(key: &str, value: &HeaderValue) -> Option<String> {
    if key.len() > 8 || key.is_empty() {
        return None;
    }
    let value = match value {
        HeaderValue::String(text) => format!("'{}'", text.replace('\'', "''")),
        HeaderValue::Logical(true) => "T".into(),
        HeaderValue::Logical(false) => "F".into(),
        HeaderValue::Integer(number) => number.to_string(),
        // Shortest round-trip digits, with FITS's upper-case exponent.
        HeaderValue::Float(number) if number.is_finite() => {
            let text = format!("{number:E}");
            if text.contains('.') || text.contains('E') {
                text
            } else {
                format!("{text}.0")
            }
        }
        HeaderValue::Float(_) => return None,
    };
    let card = format!("{key:<8}= {value:>20}");
    (card.len() <= 80).then(|| format!("{card:<80}"))
}

/// Keywords of the primary WCS that wcslib is given, besides the per-axis ones.
const GLOBAL_KEYS: &[&str] = &[
    "RESTFRQ", "RESTFREQ", "RESTWAV", "SPECSYS", "SSYSOBS", "SSYSSRC", "VELREF", "VELOSYS",
    "ZSOURCE", "EQUINOX", "EPOCH", "RADESYS", "RADECSYS", "LONPOLE", "LATPOLE", "MJD-OBS",
    "DATE-OBS",
];

/// Whether `key` belongs to the primary WCS of a `rank`-axis image: wcslib sees only these,
/// with NAXIS the image's real rank. A damaged header (a fuzzed one crashed wcspih with a huge
/// axis count) can then neither size wcslib's arrays nor reach an alternate WCS.
fn primary_wcs_key(key: &str, rank: usize) -> bool {
    let axis = |digits: &str| {
        !digits.is_empty()
            && digits.len() <= 2
            && digits.bytes().all(|b| b.is_ascii_digit())
            && digits.parse::<usize>().is_ok_and(|n| (1..=rank).contains(&n))
    };
    if GLOBAL_KEYS.contains(&key) {
        return true;
    }
    for prefix in ["CTYPE", "CUNIT", "CRVAL", "CDELT", "CRPIX", "CROTA"] {
        if let Some(rest) = key.strip_prefix(prefix) {
            return axis(rest);
        }
    }
    for prefix in ["PC", "CD", "PV", "PS"] {
        if let Some((i, j)) = key.strip_prefix(prefix).and_then(|rest| rest.split_once('_')) {
            let parameter = j.len() <= 2 && !j.is_empty() && j.bytes().all(|b| b.is_ascii_digit());
            return axis(i) && if prefix == "PC" || prefix == "CD" { axis(j) } else { parameter };
        }
    }
    false
}

fn text(field: &[c_char]) -> String {
    // SAFETY: the shim NUL-terminates every string within its field.
    unsafe { CStr::from_ptr(field.as_ptr()) }.to_string_lossy().trim().to_string()
}

impl LinearWcs {
    /// Reads the primary WCS of a `rank`-axis image out of `header` (cards as the file had
    /// them). `Ok(None)`: no WCS keywords at all.
    pub fn read(header: &Header, rank: usize) -> Result<Option<LinearWcs>, String> {
        let rank = rank.clamp(1, AXES);
        let mut records = card("NAXIS", &HeaderValue::Integer(rank as i64)).unwrap_or_default();
        records.extend(
            header
                .cards
                .iter()
                .filter(|(key, _)| primary_wcs_key(key, rank))
                .filter_map(|(key, value)| card(key, value)),
        );
        let ncards = records.len() / 80;
        records.push('\0');
        let mut bytes = records.into_bytes();
        // SAFETY: a zeroed struct of numbers and byte arrays is valid; the shim fills it.
        let mut out: LinearWcsFfi = unsafe { std::mem::zeroed() };
        let status = {
            let _only_caller = WCSLIB.lock();
            // SAFETY: `bytes` holds `ncards` 80-byte cards and a NUL; the shim writes only
            // `out`.
            unsafe { cvol_wcs_read(bytes.as_mut_ptr().cast(), ncards as c_int, &mut out) }
        };
        match status {
            0 => {}
            1 => return Ok(None),
            _ => return Err(text(&out.message)),
        }
        let naxis = (out.naxis.max(0) as usize).min(AXES);
        let mut cdelt: Vec<f64> = out.cdelt[..naxis].to_vec();
        let mut pc: Vec<Vec<f64>> =
            (0..naxis).map(|i| out.pc[i * naxis..(i + 1) * naxis].to_vec()).collect();
        let form = if out.from_cd != 0 {
            // wcslib copies CD into PC with unit CDELT; split it as the standard allows.
            for (i, row) in pc.iter_mut().enumerate() {
                let length = row.iter().map(|v| v * v).sum::<f64>().sqrt();
                if length > 0.0 {
                    let scale = if row[i] < 0.0 { -length } else { length };
                    cdelt[i] *= scale;
                    row.iter_mut().for_each(|v| *v /= scale);
                }
            }
            "cd"
        } else if out.from_crota != 0 {
            "crota"
        } else if header.cards.iter().any(|(key, _)| key.starts_with("PC") && key.contains('_')) {
            "pc"
        } else {
            "none"
        };
        let axis =
            |index: c_int| (index >= 0 && (index as usize) < naxis).then_some(index as usize);
        Ok(Some(LinearWcs {
            naxis,
            crpix: out.crpix[..naxis].to_vec(),
            crval: out.crval[..naxis].to_vec(),
            cdelt,
            pc,
            ctype: out.ctype[..naxis].iter().map(|f| text(f)).collect(),
            cunit: out.cunit[..naxis].iter().map(|f| text(f)).collect(),
            form,
            celestial: axis(out.lng).zip(axis(out.lat)),
            spectral: axis(out.spec),
            rest_frequency: out.restfrq,
            rest_wavelength: out.restwav,
            specsys: text(&out.specsys),
        }))
    }

    /// `cdelt[i] · pc[i][j]`.
    pub fn pixel_scale_matrix(&self) -> Vec<Vec<f64>> {
        self.pc
            .iter()
            .zip(&self.cdelt)
            .map(|(row, d)| row.iter().map(|v| v * d).collect())
            .collect()
    }

    /// The celestial pixel scale along each celestial pixel axis (astropy's
    /// `proj_plane_pixel_scales`: the column lengths of the celestial 2×2 block), in the
    /// axes' units, and the rotation of the latitude axis from north, degrees (CROTA2's
    /// convention: `atan2(-M[lng][lat], M[lat][lat])` with M the pixel scale matrix, so that
    /// `CROTA2 = ρ` headers report ρ).
    pub fn celestial_scale_and_rotation(&self) -> Option<([f64; 2], f64)> {
        let (lng, lat) = self.celestial?;
        let m = self.pixel_scale_matrix();
        let column = |j: usize| (m[lng][j].powi(2) + m[lat][j].powi(2)).sqrt();
        let rotation = (-m[lng][lat]).atan2(m[lat][lat]).to_degrees();
        Some(([column(lng), column(lat)], rotation))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(cards: &[(&str, HeaderValue)]) -> Header {
        let mut header = Header::default();
        header.insert("NAXIS", HeaderValue::Integer(3));
        for (key, value) in cards {
            header.insert(key, value.clone());
        }
        header
    }

    fn f(v: f64) -> HeaderValue {
        HeaderValue::Float(v)
    }

    fn s(v: &str) -> HeaderValue {
        HeaderValue::String(v.into())
    }

    #[test]
    fn a_rotated_cd_matrix_splits_into_cdelt_and_pc() {
        let (scale, angle) = (5.6e-5, 42f64.to_radians());
        let h = header(&[
            ("CTYPE1", s("RA---TAN")),
            ("CTYPE2", s("DEC--TAN")),
            ("CTYPE3", s("AWAV")),
            // The standard's CROTA2 = ρ as a CD matrix, CDELT1 = -scale, CDELT2 = scale.
            ("CD1_1", f(-scale * angle.cos())),
            ("CD1_2", f(-scale * angle.sin())),
            ("CD2_1", f(-scale * angle.sin())),
            ("CD2_2", f(scale * angle.cos())),
            ("CD3_3", f(1.25e-10)),
        ]);
        let wcs = LinearWcs::read(&h, 3).unwrap().unwrap();
        assert_eq!(wcs.form, "cd");
        assert!((wcs.cdelt[0] + scale).abs() < 1e-18, "{:?}", wcs.cdelt);
        assert!((wcs.cdelt[1] - scale).abs() < 1e-18);
        assert!((wcs.cdelt[2] - 1.25e-10).abs() < 1e-24);
        let ([sx, sy], rotation) = wcs.celestial_scale_and_rotation().unwrap();
        assert!((sx - scale).abs() < 1e-18 && (sy - scale).abs() < 1e-18);
        assert!((rotation - 42.0).abs() < 1e-9, "{rotation}");
        assert_eq!(wcs.spectral, Some(2));
    }

    #[test]
    fn only_the_primary_wcs_of_the_images_axes_reaches_wcslib() {
        assert!(primary_wcs_key("CDELT3", 3) && primary_wcs_key("PC1_2", 3));
        assert!(primary_wcs_key("PV2_1", 3) && primary_wcs_key("RESTFRQ", 3));
        assert!(!primary_wcs_key("CDELT4", 3), "beyond the image's rank");
        assert!(!primary_wcs_key("CDELT1A", 3), "an alternate");
        assert!(!primary_wcs_key("CTYPE999999", 3) && !primary_wcs_key("PC1_9", 3));
        assert!(!primary_wcs_key("NAXIS", 3) && !primary_wcs_key("WCSAXES", 3));
        // A damaged header claiming thousands of axes gives the image's own rank.
        let mut h = header(&[("CTYPE1", s("FREQ")), ("CDELT1", f(2.0))]);
        h.insert("NAXIS", HeaderValue::Integer(2_000_000_000));
        h.insert("WCSAXES", HeaderValue::Integer(2_000_000_000));
        h.insert("CTYPE1999", s("RA---TAN"));
        let wcs = LinearWcs::read(&h, 3).unwrap().unwrap();
        assert_eq!((wcs.naxis, wcs.cdelt[0]), (3, 2.0));
    }

    #[test]
    fn no_wcs_keywords_give_the_standards_defaults() {
        let wcs = LinearWcs::read(&header(&[]), 3).unwrap();
        if let Some(wcs) = wcs {
            assert_eq!(wcs.cdelt, vec![1.0; wcs.naxis]);
            assert_eq!(wcs.form, "none");
        }
    }
}
