//! The browser side of carta-volume, embedded for `cvol serve`: the client library (ES modules
//! under `assets/cvol/`, JavaScript with JSDoc types that `tsc --checkJs` checks) — `VolumeView`,
//! the 3-D view as one component (`cvol/view.js`), made of controllers (`camera.js`, `loader.js`,
//! `hybrid.js`, `transfer.js`, `axes.js`, `markers.js`, `slices.js`, `store.js`) over the protocol's
//! client (`client.js`) — the brick decoder compiled to WebAssembly from libzfp's, zstd's and the
//! codec's SZ3 decoder's own sources (`build.rs`, `wasm/decode.c`), and the pages over it: the
//! hybrid viewer served at `/` (`viewer.html`, `viewer.js`), the streaming page (`stream.html`,
//! `app.js`) and the 3-D view as a CARTA frontend embeds it on CARTA's one socket (`carta.html`,
//! `carta.js`).
//!
//! This crate only holds files and their types: it knows nothing of sockets, HTTP or the
//! handlers. `cvol serve` answers GET requests from [`asset`]; the plugin inside CARTA does not
//! link it (CARTA serves its own frontend), so the CMake build never needs the browser toolchain.

/// One file the page needs.
#[derive(Clone, Copy, Debug)]
pub struct Asset {
    /// Its bytes.
    pub bytes: &'static [u8],
    /// Its MIME type (`application/wasm`, so that browsers compile it while it streams).
    pub mime: &'static str,
}

/// The WebAssembly brick decoder.
pub const DECODER_WASM: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/cvol-decode.wasm"));

/// The libzfp source the decoder was compiled from (the zfp-sys package's copy).
pub const ZFP_SOURCE: &str = env!("CVOL_ZFP_SOURCE");

/// zstd's `lib` folder the decoder's zstd was compiled from (the zstd-sys package's copy).
pub const ZSTD_LIB: &str = env!("CVOL_ZSTD_LIB");

/// The folder of the codec's SZ3 decoder (`cvol_sz3_decode.c`) the decoder was compiled with.
pub const SZ3_DECODER_DIR: &str = env!("CVOL_SZ3_DECODER_DIR");

/// The decoder's C source, for builds of the same decoder outside WebAssembly (the tests build
/// it natively under AddressSanitizer).
pub const DECODER_C_SOURCE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/wasm/decode.c");

macro_rules! assets {
    ($($path:literal),* $(,)?) => {
        &[$(($path, include_bytes!(concat!("../assets/", $path)) as &[u8])),*]
    };
}

/// Every file under `assets/`, by the path it is served at (without the leading `/`).
const FILES: &[(&str, &[u8])] = assets![
    "stream.html",
    "app.js",
    "app.css",
    "bench.html",
    "bench.js",
    "viewer.html",
    "viewer.js",
    "carta.html",
    "carta.js",
    "cvol/index.js",
    "cvol/client.js",
    "cvol/frames.js",
    "cvol/decoder.js",
    "cvol/pool.js",
    "cvol/decode-worker.js",
    "cvol/proxy.js",
    "cvol/hybrid.js",
    "cvol/loader.js",
    "cvol/axes.js",
    "cvol/slices.js",
    "cvol/view.js",
    "cvol/camera.js",
    "cvol/transfer.js",
    "cvol/markers.js",
    "cvol/sources.js",
    "cvol/store.js",
    "cvol/carta-icd.js",
    "package.json",
];

fn mime_of(path: &str) -> &'static str {
    match path.rsplit('.').next() {
        Some("html") => "text/html; charset=utf-8",
        Some("js") => "text/javascript; charset=utf-8",
        Some("css") => "text/css; charset=utf-8",
        Some("json") => "application/json",
        Some("wasm") => "application/wasm",
        _ => "application/octet-stream",
    }
}

/// The file served at `path` (the URL's path, query stripped), or `None`. `/` is the viewer.
pub fn asset(path: &str) -> Option<Asset> {
    let path = path.strip_prefix('/').unwrap_or(path);
    let path = if path.is_empty() { "viewer.html" } else { path };
    if path == "cvol/cvol-decode.wasm" {
        return Some(Asset { bytes: DECODER_WASM, mime: mime_of(path) });
    }
    FILES
        .iter()
        .find(|(name, _)| *name == path)
        .map(|(name, bytes)| Asset { bytes, mime: mime_of(name) })
}

/// Every served path, for tests and for writing the files out.
pub fn paths() -> impl Iterator<Item = &'static str> {
    FILES.iter().map(|(name, _)| *name).chain(std::iter::once("cvol/cvol-decode.wasm"))
}

/// Writes every asset under `dir` (for Node, which reads files, not URLs).
pub fn write_to(dir: &std::path::Path) -> std::io::Result<()> {
    for path in paths() {
        let target = dir.join(path);
        if let Some(parent) = target.parent() {
            std::fs::create_dir_all(parent)?;
        }
        std::fs::write(target, asset(path).expect("listed").bytes)?;
    }
    Ok(())
}

/// Writes the client library as an npm package folder under `dir`: `package.json`, the ES
/// modules and the WebAssembly decoder under `cvol/` (the worker and the module found beside
/// `cvol/index.js` through `import.meta.url`, as bundlers resolve them), and a README. Its
/// `types/` (declarations `tsc --declaration` generates from the JSDoc) are the packer's to add.
pub fn write_package(dir: &std::path::Path) -> std::io::Result<()> {
    std::fs::create_dir_all(dir.join("cvol"))?;
    for path in paths().filter(|p| p.starts_with("cvol/") || *p == "package.json") {
        std::fs::write(dir.join(path), asset(path).expect("listed").bytes)?;
    }
    std::fs::write(dir.join("README.md"), PACKAGE_README)
}

const PACKAGE_README: &str = "# @carta-volume/client\n\n\
carta-volume's browser side: `VolumeView`, the 3-D view of a spectral-line cube as one \
component (a proxy drawn locally while the user moves, the server's still once they pause), \
and `CvolClient`, the protocol's client, with ZFP and SZ3 brick decoding in WebAssembly. \
The guide is carta-volume's `docs/client.md`; embedding it in CARTA's frontend, \
`docs/integrating-with-carta-frontend.md`.\n";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_library_keeps_no_module_level_mutable_state() {
        // Every piece of state belongs to an instance (a view, a pool, a worker's one object):
        // two views on a page, or a view disposed and made again, share nothing.
        for path in paths().filter(|p| p.starts_with("cvol/") && p.ends_with(".js")) {
            let text = std::str::from_utf8(asset(path).unwrap().bytes).unwrap();
            for (number, line) in text.lines().enumerate() {
                let top_level_binding = line.starts_with("let ") || line.starts_with("var ");
                let top_level_collection = line.starts_with("const ")
                    && [" = [];", " = {};", " = new Map", " = new Set"]
                        .iter()
                        .any(|c| line.contains(c));
                assert!(
                    !top_level_binding && !top_level_collection,
                    "{path}:{}: module-level mutable state: {line}",
                    number + 1
                );
            }
        }
    }

    #[test]
    fn the_page_and_the_decoder_are_served_with_their_types() {
        assert_eq!(asset("/").unwrap().mime, "text/html; charset=utf-8");
        let wasm = asset("/cvol/cvol-decode.wasm").unwrap();
        assert_eq!(wasm.mime, "application/wasm");
        assert_eq!(&wasm.bytes[..4], b"\0asm");
        assert_eq!(asset("/cvol/client.js").unwrap().mime, "text/javascript; charset=utf-8");
        assert!(asset("/nothing.js").is_none());
        assert!(asset("/../Cargo.toml").is_none());
    }
}
