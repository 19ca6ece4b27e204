//! The cube crate's tests, one binary: formats, host images, the pyramid, the real cubes and the
//! axes against astropy.

mod common;
mod formats;
mod host;
mod pyramid;
mod real_data;
mod wcs;
