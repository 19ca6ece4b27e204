//! The FITS header as typed cards, and the axis description a client needs to draw a cube.

use serde::Serialize;

/// A header value with the type the FITS card gives it.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum HeaderValue {
    /// A quoted string, quotes removed, trailing blanks trimmed.
    String(String),
    /// `T` or `F`.
    Logical(bool),
    /// An integer literal.
    Integer(i64),
    /// Any other number (a decimal point, an exponent, or an integer too large for i64).
    Float(f64),
}

impl HeaderValue {
    /// Parses the value field of a card as FITS writes it. Returns `None` for an empty value.
    pub fn parse(raw: &str) -> Option<HeaderValue> {
        let raw = raw.trim();
        if raw.is_empty() {
            return None;
        }
        if let Some(rest) = raw.strip_prefix('\'') {
            // A FITS string: '' inside it stands for one quote; the closing quote may be
            // followed by nothing (cfitsio already removed the comment).
            let body = rest.strip_suffix('\'').unwrap_or(rest);
            return Some(HeaderValue::String(body.replace("''", "'").trim_end().to_string()));
        }
        match raw {
            "T" => return Some(HeaderValue::Logical(true)),
            "F" => return Some(HeaderValue::Logical(false)),
            _ => {}
        }
        if let Ok(integer) = raw.parse::<i64>() {
            return Some(HeaderValue::Integer(integer));
        }
        // Fortran-style exponents (1.0D+03) are legal FITS.
        raw.replace(['D', 'd'], "E").parse::<f64>().ok().map(HeaderValue::Float)
    }

    /// The value as a FITS card writes it (what [`HeaderValue::parse`] reads back).
    pub fn to_card_value(&self) -> String {
        match self {
            HeaderValue::String(text) => format!("'{}'", text.replace('\'', "''")),
            HeaderValue::Logical(true) => "T".into(),
            HeaderValue::Logical(false) => "F".into(),
            HeaderValue::Integer(value) => value.to_string(),
            HeaderValue::Float(value) => format!("{value:E}"),
        }
    }

    /// The value as a number, if it is one.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            HeaderValue::Integer(v) => Some(*v as f64),
            HeaderValue::Float(v) => Some(*v),
            _ => None,
        }
    }

    /// The value as a string, if it is one.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            HeaderValue::String(v) => Some(v),
            _ => None,
        }
    }
}

/// A header: cards in file order. Keys are unique (a later card with the same key replaces an
/// earlier one, as FITS readers conventionally do); COMMENT, HISTORY and blank cards are dropped.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Header {
    /// `(key, value)` in file order.
    pub cards: Vec<(String, HeaderValue)>,
}

impl Header {
    /// Adds or replaces a card.
    pub fn insert(&mut self, key: &str, value: HeaderValue) {
        match self.cards.iter_mut().find(|(existing, _)| existing == key) {
            Some(card) => card.1 = value,
            None => self.cards.push((key.to_string(), value)),
        }
    }

    /// The value of `key`, if present.
    pub fn get(&self, key: &str) -> Option<&HeaderValue> {
        self.cards.iter().find(|(existing, _)| existing == key).map(|(_, value)| value)
    }

    /// The numeric value of `key`, if present and numeric.
    pub fn number(&self, key: &str) -> Option<f64> {
        self.get(key).and_then(HeaderValue::as_f64)
    }

    /// The string value of `key`, if present and a string.
    pub fn string(&self, key: &str) -> Option<&str> {
        self.get(key).and_then(HeaderValue::as_str)
    }
}

/// One world axis as the FITS WCS keywords describe it (FITS conventions: CRPIX is 1-based).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Axis {
    /// CTYPEn, e.g. `RA---SIN`, `FREQ`, `VRAD`; empty when absent.
    pub ctype: String,
    /// CUNITn as written (units such as `DEGREE` or `HZ` are kept verbatim); empty when absent.
    pub cunit: String,
    /// CRVALn, the world coordinate at the reference pixel (0 when absent).
    pub crval: f64,
    /// CDELTn, the world increment per pixel (1 when absent, as the FITS standard says).
    pub cdelt: f64,
    /// CRPIXn, the 1-based reference pixel, possibly outside the image (0 when absent).
    pub crpix: f64,
}

/// The restoring beam, in degrees as FITS stores it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Beam {
    /// BMAJ, major axis FWHM, degrees.
    pub major_deg: f64,
    /// BMIN, minor axis FWHM, degrees.
    pub minor_deg: f64,
    /// BPA, position angle, degrees.
    pub position_angle_deg: f64,
}

/// The celestial axes' scale and orientation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Celestial {
    /// 0-based indices of the longitude and latitude axes in `axes`.
    pub axes: [usize; 2],
    /// Pixel size along each celestial pixel axis (astropy's `proj_plane_pixel_scales`), in
    /// the axes' unit (degrees unless CUNIT says otherwise).
    pub pixel_scale: [f64; 2],
    /// Rotation of the latitude axis from north towards east, degrees (CROTA2's convention).
    pub rotation_deg: f64,
}

/// The spectral axis.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Spectral {
    /// 0-based index in `axes`.
    pub axis: usize,
    /// The quantity, CTYPE's first four letters: `FREQ`, `VRAD`, `VOPT`, `WAVE`, `AWAV`, `ZOPT`,
    /// `VELO`, `FELO`, …
    pub kind: String,
    /// RESTFRQ (or RESTFREQ), Hz, when present.
    pub rest_frequency_hz: Option<f64>,
    /// RESTWAV, m, when present.
    pub rest_wavelength_m: Option<f64>,
    /// SPECSYS (the reference frame, e.g. `LSRK`), when present.
    pub specsys: Option<String>,
}

/// One beam per channel (CASA's `BEAMS` table), and the one that stands for them.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ChannelBeams {
    /// The beam of each channel, channel 0 first (of the first Stokes plane).
    pub channels: Vec<Beam>,
    /// The median-area beam (CASA's representative choice).
    pub representative: Beam,
}

/// What a client needs to place and label a cube: one [`Axis`] per FITS axis (x, y, spectral
/// and, for 4-D files, Stokes), the linear transform between them (`pc`), the celestial scale
/// and rotation, the spectral axis, the brightness unit and the beams.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AxesDescription {
    /// Axes in FITS order (NAXIS1 first).
    pub axes: Vec<Axis>,
    /// PCi_j, row i, column j, one row per axis: `axes[i].cdelt · pc[i][j]` is the pixel scale
    /// matrix (astropy's `wcs.pixel_scale_matrix`). Identity when the header has none.
    pub pc: Vec<Vec<f64>>,
    /// How the header wrote the linear part: `pc` (CDELTi + PCi_j), `cd` (CDi_j, split into
    /// `cdelt` and `pc`), `crota` (legacy CROTAn) or `none` (the standard's defaults).
    pub wcs_form: String,
    /// The celestial axes, when the header has a longitude/latitude pair.
    pub celestial: Option<Celestial>,
    /// The spectral axis, when one is recognised.
    pub spectral: Option<Spectral>,
    /// BUNIT, empty when absent.
    pub bunit: String,
    /// The beam: BMAJ/BMIN when present and positive (a beam of -1 means none), else the
    /// representative of the per-channel beams.
    pub beam: Option<Beam>,
    /// Per-channel beams, when the file has them.
    pub channel_beams: Option<ChannelBeams>,
    /// Why the WCS could not be read, when wcslib refused it (then `cdelt` is CDELTn or 1 and
    /// `pc` the identity).
    pub wcs_error: Option<String>,
}

impl Beam {
    fn area(&self) -> f64 {
        self.major_deg * self.minor_deg
    }
}

impl ChannelBeams {
    /// The beams of `channels`; None when empty.
    pub fn new(channels: Vec<Beam>) -> Option<ChannelBeams> {
        let mut by_area: Vec<&Beam> = channels.iter().collect();
        by_area.sort_by(|a, b| a.area().total_cmp(&b.area()));
        let representative = **by_area.get(by_area.len().checked_sub(1)? / 2)?;
        Some(ChannelBeams { channels, representative })
    }
}

impl AxesDescription {
    /// Reads the description out of a header for `rank` axes, the WCS through wcslib.
    pub fn from_header(header: &Header, rank: usize) -> Self {
        Self::describe(header, rank, true)
    }

    /// The same from the header's own keywords only (CDELTn, no matrix): for a forked child
    /// process, where wcslib must not run (`idia.rs`).
    pub(crate) fn from_header_without_wcs(header: &Header, rank: usize) -> Self {
        Self::describe(header, rank, false)
    }

    fn describe(header: &Header, rank: usize, with_wcs: bool) -> Self {
        let mut axes: Vec<Axis> = (1..=rank)
            .map(|n| Axis {
                ctype: header.string(&format!("CTYPE{n}")).unwrap_or_default().to_string(),
                cunit: header.string(&format!("CUNIT{n}")).unwrap_or_default().to_string(),
                crval: header.number(&format!("CRVAL{n}")).unwrap_or(0.0),
                cdelt: header.number(&format!("CDELT{n}")).unwrap_or(1.0),
                crpix: header.number(&format!("CRPIX{n}")).unwrap_or(0.0),
            })
            .collect();
        let identity =
            (0..rank).map(|i| (0..rank).map(|j| f64::from(u8::from(i == j))).collect()).collect();
        let mut pc: Vec<Vec<f64>> = identity;
        let (mut wcs_form, mut celestial, mut spectral, mut wcs_error) =
            ("none".to_string(), None, None, None);
        let wcs = if with_wcs { crate::wcs::LinearWcs::read(header, rank) } else { Ok(None) };
        match wcs {
            Ok(Some(wcs)) => {
                let shared = wcs.naxis.min(rank);
                for (i, axis) in axes.iter_mut().enumerate().take(shared) {
                    // wcslib's: units translated to the standard's (`DEGREE` → `deg`) and
                    // spectral axes in SI (`Angstrom` → `m`, the increment scaled with it), as
                    // astropy reports them.
                    axis.ctype = wcs.ctype[i].clone();
                    axis.cunit = wcs.cunit[i].clone();
                    axis.cdelt = wcs.cdelt[i];
                    axis.crpix = wcs.crpix[i];
                    axis.crval = wcs.crval[i];
                    pc[i][..shared].copy_from_slice(&wcs.pc[i][..shared]);
                }
                wcs_form = wcs.form.to_string();
                celestial = wcs.celestial_scale_and_rotation().and_then(|(scale, rotation)| {
                    let (lng, lat) = wcs.celestial?;
                    (lng < rank && lat < rank).then_some(Celestial {
                        axes: [lng, lat],
                        pixel_scale: scale,
                        rotation_deg: rotation,
                    })
                });
                spectral = wcs.spectral.filter(|&axis| axis < rank).map(|axis| Spectral {
                    axis,
                    kind: wcs.ctype[axis]
                        .chars()
                        .take(4)
                        .collect::<String>()
                        .trim_end_matches('-')
                        .to_string(),
                    rest_frequency_hz: (wcs.rest_frequency > 0.0).then_some(wcs.rest_frequency),
                    rest_wavelength_m: (wcs.rest_wavelength > 0.0).then_some(wcs.rest_wavelength),
                    specsys: (!wcs.specsys.is_empty()).then(|| wcs.specsys.clone()),
                });
            }
            Ok(None) => {}
            Err(message) => wcs_error = Some(message),
        }
        let beam = match (header.number("BMAJ"), header.number("BMIN")) {
            (Some(major), Some(minor)) if major > 0.0 && minor > 0.0 => Some(Beam {
                major_deg: major,
                minor_deg: minor,
                position_angle_deg: header.number("BPA").unwrap_or(0.0),
            }),
            _ => None,
        };
        Self {
            axes,
            pc,
            wcs_form,
            celestial,
            spectral,
            bunit: header.string("BUNIT").unwrap_or_default().to_string(),
            beam,
            channel_beams: None,
            wcs_error,
        }
    }

    /// Adds per-channel beams; the representative one stands in when the header has no beam.
    pub fn with_channel_beams(mut self, channels: Vec<Beam>) -> Self {
        self.channel_beams = ChannelBeams::new(channels);
        if self.beam.is_none() {
            self.beam = self.channel_beams.as_ref().map(|beams| beams.representative);
        }
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_keep_their_fits_types() {
        assert_eq!(HeaderValue::parse("'RA---SIN'"), Some(HeaderValue::String("RA---SIN".into())));
        assert_eq!(HeaderValue::parse("'it''s  '"), Some(HeaderValue::String("it's".into())));
        assert_eq!(HeaderValue::parse("T"), Some(HeaderValue::Logical(true)));
        assert_eq!(HeaderValue::parse("-32"), Some(HeaderValue::Integer(-32)));
        assert_eq!(HeaderValue::parse("1E-05"), Some(HeaderValue::Float(1e-5)));
        assert_eq!(HeaderValue::parse("2.5D+02"), Some(HeaderValue::Float(250.0)));
        assert_eq!(HeaderValue::parse(""), None);
    }

    #[test]
    fn a_negative_beam_means_no_beam() {
        let mut header = Header::default();
        header.insert("BMAJ", HeaderValue::Float(-1.0));
        header.insert("BMIN", HeaderValue::Float(-1.0));
        assert_eq!(AxesDescription::from_header(&header, 3).beam, None);
    }
}
