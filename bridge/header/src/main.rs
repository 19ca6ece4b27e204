//! Writes the bridge's C++ header (`carta-volume-bridge/src/lib.rs.h`) and cxx's `rust/cxx.h`
//! into a folder, from the bridge's source alone. CMake runs it before the plugin's cargo build:
//! the header depends on `bridge/src/lib.rs` only and the archive on every crate, so a host's
//! C++ that includes the header (twelve of CARTA's sources) compiles beside the Rust build
//! instead of after it. It must not know anything of the bridge but its source file.
//!
//! A file whose content did not change is left as it is, so nothing that includes it recompiles.

use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};

/// Where cxx-build puts the header for `src/lib.rs` of the crate `carta-volume-bridge`; the
/// glue compiled into the archive includes it by this name.
const BRIDGE_HEADER: &str = "carta-volume-bridge/src/lib.rs.h";
const CXX_HEADER: &str = "rust/cxx.h";

fn main() -> Result<()> {
    let mut arguments = std::env::args_os().skip(1);
    let (Some(source), Some(out), None) = (arguments.next(), arguments.next(), arguments.next())
    else {
        bail!("usage: cvol-bridge-header BRIDGE_SOURCE OUT_DIR (e.g. bridge/src/lib.rs build/generated)");
    };
    let source = Path::new(&source);
    let text =
        std::fs::read_to_string(source).with_context(|| format!("reading {}", source.display()))?;
    let tokens: proc_macro2::TokenStream =
        text.parse().map_err(|error| anyhow!("{}: {error}", source.display()))?;
    let generated = cxx_gen::generate_header_and_cc(tokens, &cxx_gen::Opt::default())
        .map_err(|error| anyhow!("{}: {error}", source.display()))?;
    let out = Path::new(&out);
    write_if_changed(&out.join(BRIDGE_HEADER), &generated.header)?;
    write_if_changed(&out.join(CXX_HEADER), cxx_gen::HEADER.as_bytes())?;
    Ok(())
}

fn write_if_changed(path: &Path, content: &[u8]) -> Result<()> {
    if std::fs::read(path).is_ok_and(|old| old == content) {
        return Ok(());
    }
    let folder = path.parent().context("a header path has a folder")?;
    std::fs::create_dir_all(folder).with_context(|| format!("creating {}", folder.display()))?;
    // Written beside and renamed, so a compiler that reads it meanwhile never sees half of it.
    let partial = path.with_extension("h.partial");
    std::fs::write(&partial, content).with_context(|| format!("writing {}", partial.display()))?;
    std::fs::rename(&partial, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
