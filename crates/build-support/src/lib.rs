//! What carta-volume's build scripts share: the folder cargo keeps a dependency's source in,
//! from `cargo metadata` (so a registry, a vendored copy or a git checkout all work), for the
//! build scripts that compile C or C++ a crate bundles — uWebSockets from
//! `libuwebsockets-sys` (`crates/uwebsockets-sys`), libzfp from `zfp-sys`, SZ3's headers from
//! `sz3-sys` and zstd from `zstd-sys` (`crates/codec`, and `crates/web` for WebAssembly).
//!
//! It must not know what the scripts build: it finds folders and nothing else.

use std::path::{Path, PathBuf};
use std::process::Command;

/// The folder holding the manifest of `package`, as the build script now running sees the
/// workspace: offline (the package is a dependency, hence fetched already) and for the target
/// being built only (packages for other platforms need not be). Panics with the reason when it
/// cannot tell, or when the workspace holds `package` more than once (two versions would leave
/// it open which one the crate's Rust side links).
pub fn package_dir(package: &str) -> PathBuf {
    let target = std::env::var("TARGET").expect("cargo sets TARGET");
    find_package(package, Some(&target))
}

/// The folder of `package` where it is a dependency for no platform the crate is built for: a
/// source-only dependency, which cargo fetches and the lock pins but never compiles (the codec
/// takes SZ3's headers from `sz3-sys` this way and compiles only the part it uses).
pub fn source_only_package_dir(package: &str) -> PathBuf {
    find_package(package, None)
}

fn find_package(package: &str, platform: Option<&str>) -> PathBuf {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let manifest =
        PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"))
            .join("Cargo.toml");
    let mut command = Command::new(cargo);
    command.args(["metadata", "--format-version", "1", "--offline"]);
    if let Some(platform) = platform {
        command.args(["--filter-platform", platform]);
    }
    let output =
        command.arg("--manifest-path").arg(&manifest).output().expect("running cargo metadata");
    assert!(
        output.status.success(),
        "cargo metadata failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    let metadata: serde_json::Value =
        serde_json::from_slice(&output.stdout).expect("cargo metadata prints JSON");
    let found: Vec<&serde_json::Value> = metadata["packages"]
        .as_array()
        .expect("a package list")
        .iter()
        .filter(|p| p["name"] == package)
        .collect();
    assert_eq!(found.len(), 1, "expected exactly one {package} in cargo metadata's package list");
    let manifest_path = found[0]["manifest_path"].as_str().expect("manifest_path");
    Path::new(manifest_path).parent().expect("a folder").to_path_buf()
}
