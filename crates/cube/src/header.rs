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

/// What a client needs to place and label a cube: one [`Axis`] per FITS axis (x, y, spectral
/// and, for 4-D files, Stokes), the brightness unit and the beam.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AxesDescription {
    /// Axes in FITS order (NAXIS1 first).
    pub axes: Vec<Axis>,
    /// BUNIT, empty when absent.
    pub bunit: String,
    /// The beam, when BMAJ and BMIN are present and positive (a beam of -1 means none).
    pub beam: Option<Beam>,
}

impl AxesDescription {
    /// Reads the description out of a header for `rank` axes.
    pub fn from_header(header: &Header, rank: usize) -> Self {
        let axes = (1..=rank)
            .map(|n| Axis {
                ctype: header.string(&format!("CTYPE{n}")).unwrap_or_default().to_string(),
                cunit: header.string(&format!("CUNIT{n}")).unwrap_or_default().to_string(),
                crval: header.number(&format!("CRVAL{n}")).unwrap_or(0.0),
                cdelt: header.number(&format!("CDELT{n}")).unwrap_or(1.0),
                crpix: header.number(&format!("CRPIX{n}")).unwrap_or(0.0),
            })
            .collect();
        let beam = match (header.number("BMAJ"), header.number("BMIN")) {
            (Some(major), Some(minor)) if major > 0.0 && minor > 0.0 => Some(Beam {
                major_deg: major,
                minor_deg: minor,
                position_angle_deg: header.number("BPA").unwrap_or(0.0),
            }),
            _ => None,
        };
        Self { axes, bunit: header.string("BUNIT").unwrap_or_default().to_string(), beam }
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
