//! A small streaming FITS image writer, written from the FITS standard independently of the
//! cfitsio reader, so tests check one against the other. It writes the cubes tests, benchmarks
//! and the demo need: BITPIX -32, -64, 8, 16, 32 or 64 with BSCALE, BZERO and BLANK, in the
//! primary HDU or an image extension, optionally gzip-compressed, one plane at a time.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;

use crate::header::HeaderValue;

const BLOCK: usize = 2880;
const CARD: usize = 80;

/// What to write.
#[derive(Clone, Debug)]
pub struct FitsSpec {
    /// Axis lengths in FITS order (NAXIS1 first).
    pub naxes: Vec<usize>,
    /// BITPIX: -32, -64, 8, 16, 32 or 64.
    pub bitpix: i32,
    /// BSCALE for integer data (physical = raw · BSCALE + BZERO).
    pub bscale: f64,
    /// BZERO for integer data.
    pub bzero: f64,
    /// BLANK for integer data: the raw value written for NaN. Also written (and meant to be
    /// ignored by readers) on float data when set, to reproduce a common header quirk.
    pub blank: Option<i64>,
    /// Further cards, written after the structural ones.
    pub cards: Vec<(String, HeaderValue)>,
    /// Put the image in the first extension after an empty primary HDU.
    pub in_extension: bool,
    /// gzip the whole file.
    pub gzip: bool,
}

impl FitsSpec {
    /// A float32 cube in the primary HDU with no extra cards.
    pub fn float32(naxes: Vec<usize>) -> Self {
        Self {
            naxes,
            bitpix: -32,
            bscale: 1.0,
            bzero: 0.0,
            blank: None,
            cards: Vec::new(),
            in_extension: false,
            gzip: false,
        }
    }

    fn data_bytes(&self) -> usize {
        self.naxes.iter().product::<usize>() * (self.bitpix.unsigned_abs() as usize / 8)
    }
}

fn card(key: &str, value: &HeaderValue) -> String {
    let value = match value {
        HeaderValue::String(text) => {
            format!("{:<20}", format!("'{:<8}'", text.replace('\'', "''")))
        }
        HeaderValue::Logical(flag) => format!("{:>20}", if *flag { "T" } else { "F" }),
        HeaderValue::Integer(number) => format!("{number:>20}"),
        HeaderValue::Float(number) => format!("{:>20}", format_float(*number)),
    };
    let mut text = format!("{key:<8}= {value}");
    text.truncate(CARD);
    format!("{text:<80}")
}

fn format_float(value: f64) -> String {
    // Always with a decimal point or exponent, so a reader types it as a float.
    let text = format!("{value:E}");
    if text.contains('.') {
        text
    } else {
        text.replacen('E', ".0E", 1)
    }
}

fn padded_header(cards: &[String]) -> Vec<u8> {
    let mut bytes: Vec<u8> = cards.concat().into_bytes();
    bytes.extend_from_slice(format!("{:<80}", "END").as_bytes());
    bytes.resize(bytes.len().div_ceil(BLOCK) * BLOCK, b' ');
    bytes
}

enum Output {
    Plain(BufWriter<File>),
    Gzip(flate2::write::GzEncoder<BufWriter<File>>),
}

impl Output {
    fn write_all(&mut self, bytes: &[u8]) -> io::Result<()> {
        match self {
            Output::Plain(out) => out.write_all(bytes),
            Output::Gzip(out) => out.write_all(bytes),
        }
    }

    fn finish(self) -> io::Result<()> {
        match self {
            Output::Plain(mut out) => out.flush(),
            Output::Gzip(out) => out.finish()?.flush(),
        }
    }
}

/// Writes one FITS file plane by plane; call [`FitsWriter::finish`] at the end.
pub struct FitsWriter {
    out: Output,
    spec: FitsSpec,
    written: usize,
}

impl FitsWriter {
    /// Creates `path` and writes the headers.
    pub fn create(path: &Path, spec: FitsSpec) -> io::Result<FitsWriter> {
        let file = BufWriter::with_capacity(1 << 20, File::create(path)?);
        let mut out = if spec.gzip {
            Output::Gzip(flate2::write::GzEncoder::new(file, flate2::Compression::fast()))
        } else {
            Output::Plain(file)
        };
        let mut cards = Vec::new();
        if spec.in_extension {
            let primary = [
                card("SIMPLE", &HeaderValue::Logical(true)),
                card("BITPIX", &HeaderValue::Integer(8)),
                card("NAXIS", &HeaderValue::Integer(0)),
                card("EXTEND", &HeaderValue::Logical(true)),
            ];
            out.write_all(&padded_header(&primary))?;
            cards.push(card("XTENSION", &HeaderValue::String("IMAGE".into())));
        } else {
            cards.push(card("SIMPLE", &HeaderValue::Logical(true)));
        }
        cards.push(card("BITPIX", &HeaderValue::Integer(spec.bitpix as i64)));
        cards.push(card("NAXIS", &HeaderValue::Integer(spec.naxes.len() as i64)));
        for (index, length) in spec.naxes.iter().enumerate() {
            cards.push(card(&format!("NAXIS{}", index + 1), &HeaderValue::Integer(*length as i64)));
        }
        if spec.in_extension {
            cards.push(card("PCOUNT", &HeaderValue::Integer(0)));
            cards.push(card("GCOUNT", &HeaderValue::Integer(1)));
        }
        if spec.bitpix > 0 {
            cards.push(card("BSCALE", &HeaderValue::Float(spec.bscale)));
            cards.push(card("BZERO", &HeaderValue::Float(spec.bzero)));
        }
        if let Some(blank) = spec.blank {
            cards.push(card("BLANK", &HeaderValue::Integer(blank)));
        }
        for (key, value) in &spec.cards {
            cards.push(card(key, value));
        }
        out.write_all(&padded_header(&cards))?;
        Ok(FitsWriter { out, spec, written: 0 })
    }

    /// Appends physical values (x fastest), converting to BITPIX. For integer BITPIX, NaN is
    /// written as BLANK and other values as `round((v - BZERO) / BSCALE)`.
    pub fn write_values(&mut self, values: &[f32]) -> io::Result<()> {
        let mut bytes = Vec::with_capacity(values.len() * 8);
        let (bscale, bzero) = (self.spec.bscale, self.spec.bzero);
        let raw = |v: f32| -> i64 {
            if v.is_nan() {
                self.spec.blank.unwrap_or(0)
            } else {
                ((v as f64 - bzero) / bscale).round() as i64
            }
        };
        for &value in values {
            match self.spec.bitpix {
                -32 => bytes.extend_from_slice(&value.to_be_bytes()),
                -64 => bytes.extend_from_slice(&(value as f64).to_be_bytes()),
                8 => bytes.push(raw(value) as u8),
                16 => bytes.extend_from_slice(&(raw(value) as i16).to_be_bytes()),
                32 => bytes.extend_from_slice(&(raw(value) as i32).to_be_bytes()),
                64 => bytes.extend_from_slice(&raw(value).to_be_bytes()),
                other => {
                    return Err(io::Error::new(
                        io::ErrorKind::InvalidInput,
                        format!("BITPIX {other} is not a FITS data type"),
                    ))
                }
            }
        }
        self.written += bytes.len();
        self.out.write_all(&bytes)
    }

    /// Appends raw integers (x fastest) for an integer BITPIX: a source finder's labels, which
    /// float32 would round above 2²⁴.
    pub fn write_integers(&mut self, values: &[i64]) -> io::Result<()> {
        let width = match self.spec.bitpix {
            8 | 16 | 32 | 64 => self.spec.bitpix as usize / 8,
            other => {
                return Err(io::Error::new(
                    io::ErrorKind::InvalidInput,
                    format!("raw integers need an integer BITPIX, not {other}"),
                ))
            }
        };
        let mut bytes = Vec::with_capacity(values.len() * width);
        for &value in values {
            bytes.extend_from_slice(&value.to_be_bytes()[8 - width..]);
        }
        self.written += bytes.len();
        self.out.write_all(&bytes)
    }

    /// Pads the data to a whole FITS block and closes the file.
    pub fn finish(mut self) -> io::Result<()> {
        let expected = self.spec.data_bytes();
        if self.written != expected {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("wrote {} data bytes, the header promises {expected}", self.written),
            ));
        }
        let padding = expected.div_ceil(BLOCK) * BLOCK - expected;
        self.out.write_all(&vec![0u8; padding])?;
        self.out.finish()
    }
}
