//! `cvol` end to end, one binary: the commands, access control, the conformance suite against
//! `cvol serve`, big FITS cubes, and the browser pages in headless Chromium.

mod access;
mod browser;
mod cli;
mod conformance;
mod masks;
mod quick_open;
mod viewer;
