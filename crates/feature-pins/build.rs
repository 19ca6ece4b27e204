//! Empty: the crate's build-dependencies pin features of what compiles for the build machine
//! (Cargo.toml says why), and they count only for a crate with a build script.

fn main() {}
