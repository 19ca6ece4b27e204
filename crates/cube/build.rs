//! Compiles the small wcslib shim (`src/wcs_shim.c`) and links the system wcslib (Debian:
//! wcslib-dev), found with pkg-config.

use std::process::Command;

fn pkg_config(arguments: &[&str]) -> Option<Vec<String>> {
    let output = Command::new("pkg-config").args(arguments).arg("wcslib").output().ok()?;
    output.status.success().then(|| {
        String::from_utf8_lossy(&output.stdout).split_whitespace().map(String::from).collect()
    })
}

fn main() {
    let include_flags = pkg_config(&["--cflags-only-I"]).unwrap_or_default();
    let mut build = cc::Build::new();
    build.file("src/wcs_shim.c").std("c99").warnings(true).warnings_into_errors(true);
    for flag in &include_flags {
        if let Some(dir) = flag.strip_prefix("-I") {
            // The shim includes <wcslib/wcs.h>: the folder above wcslib's own.
            build.include(std::path::Path::new(dir).parent().unwrap_or(std::path::Path::new(dir)));
        }
    }
    build.compile("cvol_wcs_shim");
    let libs = pkg_config(&["--libs"]).unwrap_or_else(|| vec!["-lwcs".into()]);
    for flag in libs {
        if let Some(dir) = flag.strip_prefix("-L") {
            println!("cargo:rustc-link-search=native={dir}");
        } else if let Some(lib) = flag.strip_prefix("-l") {
            if lib != "m" {
                println!("cargo:rustc-link-lib=dylib={lib}");
            }
        }
    }
    println!("cargo:rerun-if-changed=src/wcs_shim.c");
}
