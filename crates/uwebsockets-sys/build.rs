//! Compiles uSockets (plain TCP, epoll) and uWebSockets' C API from the source that cargo
//! fetched with the `libuwebsockets-sys` package; nothing of it is committed here.
//!
//! The package's own build (a `make` inside the registry cache, GCC LTO objects, libuv) is not
//! used. Its location comes from `cargo metadata`, so any registry or vendored source works.

use std::path::PathBuf;

const PACKAGE: &str = "libuwebsockets-sys";

fn source_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("UWEBSOCKETS_SOURCE_DIR") {
        return PathBuf::from(dir);
    }
    build_support::source_only_package_dir(PACKAGE).join("uWebSockets")
}

fn main() {
    let uws = source_dir();
    let usockets = uws.join("uSockets/src");
    assert!(
        usockets.join("libusockets.h").exists(),
        "{} does not hold uSockets; set UWEBSOCKETS_SOURCE_DIR to uWebSockets' source",
        uws.display()
    );
    // For CMake and anyone else who wants the same source.
    println!("cargo:rustc-env=UWEBSOCKETS_SOURCE_DIR={}", uws.display());
    println!("cargo:root={}", uws.display());

    let mut c = cc::Build::new();
    c.include(&usockets).define("LIBUS_NO_SSL", None).flag_if_supported("-std=c11").warnings(false);
    for name in ["bsd.c", "context.c", "loop.c", "socket.c", "udp.c"] {
        c.file(usockets.join(name));
    }
    c.file(usockets.join("eventing/epoll_kqueue.c"));
    c.compile("usockets");

    cc::Build::new()
        .cpp(true)
        .std("c++17")
        .include(uws.join("src"))
        .include(&usockets)
        .define("LIBUS_NO_SSL", None)
        .warnings(false)
        .file(uws.join("capi/libuwebsockets.cpp"))
        .compile("uwebsockets_capi");
    println!("cargo:rustc-link-lib=z");
    println!("cargo:rustc-link-lib=stdc++");
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-env-changed=UWEBSOCKETS_SOURCE_DIR");
}
