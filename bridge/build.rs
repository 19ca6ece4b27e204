//! Generates the C++ side of the bridge (`carta-volume-bridge/src/lib.rs.h` and its glue) and
//! compiles the glue into this crate, so the static library is all a host links. Hosts include the
//! same header from `bridge/header` (cvol-bridge-header), which CMake runs before this build;
//! CTest `bridge_header_is_cxx_builds` holds the two equal.

fn main() {
    cxx_build::bridge("src/lib.rs")
        .include("../cpp/include")
        .std("c++17")
        .compile("carta_volume_bridge_cxx");
    println!("cargo:rerun-if-changed=src/lib.rs");
    println!("cargo:rerun-if-changed=../cpp/include/carta_volume/sink.h");
    println!("cargo:rerun-if-changed=../cpp/include/carta_volume/host_image.h");
}
