//! Compiles the SZ3 kind's two halves: `sz3/cvol_sz3_decode.c`, the decoder of our own that
//! every client runs on outside bytes (the browser compiles the same file to WebAssembly), and
//! `sz3/cvol_sz3_encode.cpp`, SZ3's own compressor instantiated for float32 3-D bricks only,
//! from the headers of the sz3-sys package (a source-only dependency: see Cargo.toml). Both
//! link the zstd that zstd-sys builds. And libzfp, from the zfp-sys package's bundled source
//! (also source-only), configured as zfp's CMake build is by default: no OpenMP, 64-bit stream
//! words, no rounding mode or tight error; `src/zfp.rs` declares the calls the codec makes.

use std::path::{Path, PathBuf};

/// SZ3's `version.hpp`, which its CMake writes from `version.hpp.in` and the project line.
fn write_version_header(sz3: &Path, out: &Path) {
    let cmake = std::fs::read_to_string(sz3.join("CMakeLists.txt")).expect("SZ3's CMakeLists.txt");
    let version = cmake
        .lines()
        .find_map(|l| l.trim().strip_prefix("project(SZ3 VERSION "))
        .and_then(|rest| rest.split(|c: char| c == ')' || c.is_whitespace()).next())
        .expect("SZ3's project version in CMakeLists.txt");
    let data_version = cmake
        .lines()
        .find_map(|l| l.trim().strip_prefix("set(SZ3_DATA_VERSION "))
        .and_then(|rest| rest.strip_suffix(')'))
        .expect("SZ3_DATA_VERSION in CMakeLists.txt");
    let parts: Vec<&str> = version.split('.').collect();
    let part = |i: usize| parts.get(i).copied().unwrap_or("0");
    let template = std::fs::read_to_string(sz3.join("include/SZ3/version.hpp.in"))
        .expect("SZ3's version.hpp.in");
    let header = template
        .replace("@PROJECT_NAME@", "SZ3")
        .replace("@PROJECT_VERSION@", version)
        .replace("@PROJECT_VERSION_MAJOR@", part(0))
        .replace("@PROJECT_VERSION_MINOR@", part(1))
        .replace("@PROJECT_VERSION_PATCH@", part(2))
        .replace("@PROJECT_VERSION_TWEAK@", part(3))
        .replace("@SZ3_DATA_VERSION@", data_version);
    // The decoder reads exactly this data version; a newer SZ3 must be looked at first.
    assert_eq!(data_version, "3.3.2", "SZ3 data version changed: check sz3/cvol_sz3_decode.c");
    std::fs::create_dir_all(out.join("SZ3")).expect("creating OUT_DIR/SZ3");
    std::fs::write(out.join("SZ3/version.hpp"), header).expect("writing SZ3/version.hpp");
}

fn main() {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let out = PathBuf::from(std::env::var("OUT_DIR").unwrap());
    let zstd_include =
        PathBuf::from(std::env::var("DEP_ZSTD_ROOT").expect("zstd-sys's root")).join("include");
    let sz3 = build_support::source_only_package_dir("sz3-sys").join("SZ3");
    let generated = out.join("include");
    write_version_header(&sz3, &generated);

    cc::Build::new()
        .file(manifest.join("sz3/cvol_sz3_decode.c"))
        .include(&zstd_include)
        .flag_if_supported("-std=c11")
        .flag_if_supported("-ffp-contract=off")
        .warnings(true)
        .warnings_into_errors(true)
        .compile("cvol_sz3_decode");
    cc::Build::new()
        .cpp(true)
        .std("c++17")
        .file(manifest.join("sz3/cvol_sz3_encode.cpp"))
        .include(manifest.join("sz3"))
        // SZ3's and zstd's headers as system headers: their warnings are theirs; ours are
        // errors.
        .flag("-isystem")
        .flag(generated.to_str().expect("a UTF-8 OUT_DIR"))
        .flag("-isystem")
        .flag(sz3.join("include").to_str().expect("a UTF-8 cargo home"))
        .flag("-isystem")
        .flag(zstd_include.to_str().expect("a UTF-8 cargo home"))
        .flag_if_supported("-ffp-contract=off")
        // At -O3 (release) GCC 12 warns that SZ3's HuffmanEncoder may use members
        // uninitialised, inside code inlined from SZ3's headers into ours: theirs, not ours.
        .flag_if_supported("-Wno-maybe-uninitialized")
        .warnings(true)
        .warnings_into_errors(true)
        .compile("cvol_sz3_encode");
    println!("cargo:rerun-if-changed={}", manifest.join("sz3").display());
    compile_libzfp();
}

fn compile_libzfp() {
    let zfp = build_support::source_only_package_dir("zfp-sys").join("zfp");
    let mut sources: Vec<PathBuf> = std::fs::read_dir(zfp.join("src"))
        .unwrap_or_else(|error| panic!("{}: {error}", zfp.join("src").display()))
        .map(|entry| entry.expect("a directory entry").path())
        .filter(|path| path.extension().is_some_and(|e| e == "c"))
        .collect();
    sources.sort();
    assert!(sources.iter().any(|s| s.ends_with("zfp.c")), "no libzfp under {}", zfp.display());
    cc::Build::new()
        .files(&sources)
        .include(zfp.join("include"))
        .flag_if_supported("-std=c99")
        .flag_if_supported("-ffp-contract=off")
        // As its CMake Release build: brick encoding is the server's hot loop, in tests too.
        .opt_level(3)
        .define("NDEBUG", None)
        .warnings(false)
        .compile("zfp");
}
