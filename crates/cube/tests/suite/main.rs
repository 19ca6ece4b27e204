//! The cube crate's tests, one binary: formats, host images, the pyramid, the real cubes, the
//! axes against astropy, and planes and spectra through the cube.

mod common;
mod formats;
mod host;
mod pyramid;
mod real_data;
mod slice;
mod wcs;
