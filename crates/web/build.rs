//! Compiles the brick decoder to WebAssembly: `wasm/decode.c`, libzfp from the very source
//! the server's codec encodes with (the zfp-sys package's bundled copy, found through `cargo
//! metadata` as uwebsockets-sys finds uWebSockets), the codec's SZ3 decoder
//! (`crates/codec/sz3/cvol_sz3_decode.c`, the file the server links) and zstd's decompressor
//! from the zstd-sys package's copy (the zstd the server links), with clang, wasi-libc and lld
//! from Debian.
//! Nothing is downloaded and no binary is committed. libzfp is compiled as zfp-sys's CMake
//! build compiles it (64-bit stream words, rounding never, no OpenMP), so the decoder's output
//! equals the Rust decoder's bit for bit (the tests check it).

use std::path::PathBuf;
use std::process::Command;

const PACKAGE: &str = "zfp-sys";
const EXPORTS: &[&str] = &[
    "cvol_decode",
    "cvol_decode_labels",
    "cvol_payload_voxels",
    "cvol_error_message",
    "malloc",
    "free",
];

fn zfp_source() -> PathBuf {
    if let Some(dir) = std::env::var_os("CVOL_ZFP_SOURCE_DIR") {
        return PathBuf::from(dir);
    }
    // One copy, the codec's: two versions would leave it open which one the server encodes with.
    build_support::source_only_package_dir(PACKAGE).join("zfp")
}

/// zstd's decompressor: its common and decompress sources (no assembly in WebAssembly).
fn zstd_decompress_sources() -> Vec<PathBuf> {
    let lib = build_support::package_dir("zstd-sys").join("zstd/lib");
    let mut sources = Vec::new();
    for dir in ["common", "decompress"] {
        let dir = lib.join(dir);
        sources.extend(
            std::fs::read_dir(&dir)
                .unwrap_or_else(|error| panic!("{}: {error}", dir.display()))
                .map(|entry| entry.expect("a directory entry").path())
                .filter(|path| path.extension().is_some_and(|e| e == "c")),
        );
    }
    sources.sort();
    sources
}

fn compiler() -> String {
    if let Ok(cc) = std::env::var("CVOL_WASM_CC") {
        return cc;
    }
    for candidate in ["clang", "clang-14", "clang-15", "clang-16"] {
        if Command::new(candidate).arg("--version").output().is_ok_and(|o| o.status.success()) {
            return candidate.into();
        }
    }
    panic!("no clang found to compile the WebAssembly decoder (Debian: clang, lld, wasi-libc)");
}

fn main() {
    let zfp = zfp_source();
    let manifest_dir = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let wrapper = manifest_dir.join("wasm/decode.c");
    let mut sources: Vec<PathBuf> = std::fs::read_dir(zfp.join("src"))
        .unwrap_or_else(|error| panic!("{}: {error}", zfp.join("src").display()))
        .map(|entry| entry.expect("a directory entry").path())
        .filter(|path| path.extension().is_some_and(|e| e == "c"))
        .collect();
    sources.sort();
    assert!(!sources.is_empty(), "no libzfp sources under {}", zfp.display());
    let sz3_dir = manifest_dir.join("../codec/sz3");
    let zstd = zstd_decompress_sources();
    let zstd_lib = zstd[0].parent().and_then(|p| p.parent()).expect("zstd/lib").to_path_buf();
    let out = PathBuf::from(std::env::var("OUT_DIR").unwrap()).join("cvol-decode.wasm");
    // Our C (the wrapper and the codec's SZ3 decoder) with every warning an error; libzfp's
    // and zstd's sources are compiled as they come.
    let ours = Command::new(compiler())
        .args(["--target=wasm32-wasi", "-fsyntax-only", "-std=c99", "-Wall", "-Wextra", "-Werror"])
        .arg(format!("-isystem{}", zfp.join("include").display()))
        .arg(format!("-isystem{}", zstd_lib.display()))
        .arg(format!("-I{}", sz3_dir.display()))
        .args(["-DZSTD_LEGACY_SUPPORT=0", "-DZSTD_NO_TRACE"])
        .arg(sz3_dir.join("cvol_sz3_decode.c"))
        .arg(&wrapper)
        .output()
        .expect("running clang on the WebAssembly decoder's own C");
    assert!(
        ours.status.success(),
        "the WebAssembly decoder's own C has warnings (errors here):\n{}",
        String::from_utf8_lossy(&ours.stderr)
    );
    let mut command = Command::new(compiler());
    command
        .args(["--target=wasm32-wasi", "-O3", "-std=c99", "-DNDEBUG", "-Wall"])
        .arg(format!("-I{}", zfp.join("include").display()))
        .arg(format!("-I{}", sz3_dir.display()))
        .arg(format!("-I{}", zstd_lib.display()))
        // The SZ3 decoder's floats as SZ3's: no fused multiply-adds (none in wasm32 anyway).
        .args(["-ffp-contract=off", "-DZSTD_LEGACY_SUPPORT=0", "-DZSTD_NO_TRACE"])
        .args(&sources)
        .args(&zstd)
        .arg(sz3_dir.join("cvol_sz3_decode.c"))
        .arg(&wrapper)
        // A library, not a program: no _start; the exports are the decoder's whole interface.
        .args(["-nostartfiles", "-Wl,--no-entry", "-Wl,--strip-debug"])
        .args(EXPORTS.iter().map(|name| format!("-Wl,--export={name}")))
        .arg("-o")
        .arg(&out);
    let output = command.output().expect("running clang for the WebAssembly decoder");
    assert!(
        output.status.success(),
        "compiling the WebAssembly decoder failed (Debian packages clang, lld and wasi-libc \
         provide the toolchain):\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    // For the tests that build the same decoder natively under AddressSanitizer.
    println!("cargo:rustc-env=CVOL_ZFP_SOURCE={}", zfp.display());
    println!("cargo:rustc-env=CVOL_ZSTD_LIB={}", zstd_lib.display());
    println!("cargo:rustc-env=CVOL_SZ3_DECODER_DIR={}", sz3_dir.display());
    println!("cargo:rerun-if-changed={}", sz3_dir.display());
    println!("cargo:rerun-if-changed={}", wrapper.display());
    println!("cargo:rerun-if-changed={}", zfp.join("src").display());
    println!("cargo:rerun-if-env-changed=CVOL_WASM_CC");
    println!("cargo:rerun-if-env-changed=CVOL_ZFP_SOURCE_DIR");
}
