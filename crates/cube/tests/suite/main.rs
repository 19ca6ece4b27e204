//! The cube crate's tests, one binary: formats, host images, the pyramid, the real cubes, the
//! axes against astropy, planes and spectra through the cube, and source-finder masks against
//! scipy.

mod common;
mod formats;
mod host;
mod masks;
mod pyramid;
mod real_data;
mod slice;
mod wcs;
