//! The 3-D view as CARTA's frontend embeds it, in CARTA's own stack: the client library packed
//! as npm packs it (ES modules, the WebAssembly decoder and its worker, declarations generated
//! from the JSDoc), installed from the tarball into the test app `tests/carta-app` (React 17,
//! MobX 6, TypeScript strict, webpack 5; its other packages from the registry at the versions its
//! lock file pins), bundled, and driven in Chromium against the host: one socket, CARTA's
//! OPEN_FILE, the widget's `VolumeView` showing the proxy and, after a drag, the still, the
//! widget's MobX store following the view's camera; and the same package loaded as plain ES
//! modules, without a bundler.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use anyhow::{bail, ensure, Context, Result};

use client::browser::Browser;
use client::carta::write_casa_image;

use crate::carta::{backend_parameter, drag_across, PageServer, RADIO_CASA};
use crate::{Target, RADIO};

fn run(command: &mut Command, what: &str) -> Result<String> {
    let output = command
        .output()
        .with_context(|| format!("{what}: cannot start {:?}", command.get_program()))?;
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    if !output.status.success() {
        bail!("{what} failed:\n{text}");
    }
    Ok(text)
}

/// The client library as an npm tarball in `work`: `web::write_package`, its declarations by
/// `tsc --declaration`, then `npm pack`. Returns the tarball's path.
pub fn pack_client(work: &Path) -> Result<PathBuf> {
    let package = work.join("package");
    web::write_package(&package)?;
    run(
        Command::new("tsc")
            .args(["--allowJs", "--declaration", "--emitDeclarationOnly", "--strict"])
            .args(["--target", "es2022", "--module", "es2022", "--moduleResolution", "node"])
            .args(["--lib", "es2022,dom,dom.iterable", "--outDir", "types", "cvol/index.js"])
            .current_dir(&package),
        "tsc --declaration (scripts/install-deps installs node-typescript)",
    )?;
    let packed = run(
        Command::new("npm")
            .args(["pack", "--silent", "--pack-destination"])
            .arg(work)
            .current_dir(&package),
        "npm pack",
    )?;
    let name = packed.lines().last().unwrap_or_default().trim();
    let tarball = work.join(name);
    let listing = run(Command::new("tar").arg("tzf").arg(&tarball), "tar tzf")?;
    for wanted in [
        "package/package.json",
        "package/cvol/index.js",
        "package/cvol/view.js",
        "package/cvol/decode-worker.js",
        "package/cvol/cvol-decode.wasm",
        "package/types/index.d.ts",
        "package/types/view.d.ts",
    ] {
        ensure!(listing.lines().any(|l| l == wanted), "{wanted} is not in {name}:\n{listing}");
    }
    ensure!(
        !listing.contains("viewer.html") && !listing.contains("carta.js"),
        "the pages are not the package's:\n{listing}"
    );
    let declarations = std::fs::read_to_string(package.join("types/view.d.ts"))?;
    for api in [
        "export class VolumeView",
        "dispose(): void",
        "setCamera(camera: ImageCamera)",
        "saveFigure(",
    ] {
        ensure!(declarations.contains(api), "types/view.d.ts lacks {api:?}");
    }
    Ok(tarball)
}

/// The test app bundled by webpack from `tarball`: its folder's `dist`.
pub fn build_app(work: &Path, tarball: &Path) -> Result<PathBuf> {
    let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("../carta-app");
    let app = work.join("app");
    std::fs::create_dir_all(app.join("src"))?;
    for file in
        ["package.json", "package-lock.json", "tsconfig.json", "webpack.config.cjs", "index.html"]
    {
        std::fs::copy(source.join(file), app.join(file)).with_context(|| file.to_string())?;
    }
    for entry in std::fs::read_dir(source.join("src"))? {
        let entry = entry?;
        std::fs::copy(entry.path(), app.join("src").join(entry.file_name()))?;
    }
    let npm = |args: &[&str], what: &str| -> Result<String> {
        run(
            Command::new("npm").args(args).args(["--no-audit", "--no-fund"]).current_dir(&app),
            what,
        )
    };
    npm(&["ci", "--ignore-scripts"], "npm ci (the registry's packages the lock file pins)")?;
    npm(
        &["install", "--no-save", "--ignore-scripts", &tarball.to_string_lossy()],
        "npm install of the packed client",
    )?;
    npm(&["run", "build"], "tsc --noEmit && webpack (the app in CARTA's stack)")?;
    std::fs::copy(app.join("index.html"), app.join("dist/index.html"))?;
    Ok(app.join("dist"))
}

fn mime_of(path: &Path) -> &'static str {
    match path.extension().and_then(|e| e.to_str()) {
        Some("html") => "text/html; charset=utf-8",
        Some("js") => "text/javascript; charset=utf-8",
        Some("wasm") => "application/wasm",
        _ => "application/octet-stream",
    }
}

/// The widget in CARTA's stack against `host` (see the module's documentation).
pub fn check_carta_widget(host: &Target, data: &Path) -> Result<()> {
    write_casa_image(data, RADIO, RADIO_CASA)?;
    let work = tempfile::tempdir()?;
    let tarball = pack_client(work.path())?;
    let dist = build_app(work.path(), &tarball)?;
    // The bundle at the root; the unpacked package under /package/, for a plain module script.
    let (root, package) = (dist.clone(), work.path().join("package"));
    let server = PageServer::start(move |path| {
        let name = path.trim_start_matches('/');
        if name.contains("..") {
            return None;
        }
        let file = match name.strip_prefix("package/") {
            Some(inside) => package.join(inside),
            None if !name.is_empty() && !name.contains('/') => root.join(name),
            None => return None,
        };
        std::fs::read(&file).ok().map(|bytes| (mime_of(&file).to_string(), bytes))
    })?;
    let mut browser = Browser::launch()?;
    let url = format!(
        "http://127.0.0.1:{}/index.html?backend={}&file={RADIO_CASA}&fileId=7",
        server.port,
        backend_parameter(host)
    );
    browser.navigate(&url)?;
    let wait = Duration::from_secs(90);
    let facts = |browser: &mut Browser| -> Result<serde_json::Value> {
        Ok(browser.evaluate(
            "(({cartaEvents, noDecoder, pluginFramesInCartaDecoder, store, errors}) => ({cartaEvents, noDecoder, \
               pluginFramesInCartaDecoder, errors, store: store && {camera: store.camera, level: store.level, ready: store.ready, \
               stillsShown: store.stillsShown, proxyFrames: store.proxyFrames, errors: store.errors.slice()}}))(window.cartaApp)",
        )?)
    };
    browser.wait_for(
        "window.cartaApp && (window.cartaApp.errors.length > 0 || (window.cartaApp.store && \
         (window.cartaApp.store.errors.length > 0 || (window.cartaApp.store.ready && window.cartaApp.store.stillsShown >= 1))))",
        wait,
    )?;
    let before = facts(&mut browser)?;
    ensure!(before["errors"] == serde_json::json!([]), "the app failed: {before}");
    ensure!(before["store"]["errors"] == serde_json::json!([]), "the widget failed: {before}");
    ensure!(before["store"]["level"].is_string(), "no proxy level in the store: {before}");
    ensure!(before["store"]["proxyFrames"].as_u64() >= Some(1), "no proxy frame: {before}");
    let centre = browser.evaluate(
        "(() => { const r = document.querySelector('.cvol-proxy').getBoundingClientRect(); return [r.x + r.width / 2, r.y + r.height / 2]; })()",
    )?;
    let (x, y) = (centre[0].as_f64().context("x")?, centre[1].as_f64().context("y")?);
    drag_across(&mut browser, x, y)?;
    browser.wait_for(
        "window.cartaApp.store.stillsShown >= 2 || window.cartaApp.store.errors.length > 0",
        wait,
    )?;
    let after = facts(&mut browser)?;
    ensure!(after["store"]["errors"] == serde_json::json!([]), "the widget failed: {after}");
    ensure!(
        after["store"]["camera"] != before["store"]["camera"],
        "the MobX store did not follow the view's camera: {after}"
    );
    ensure!(
        after["store"]["proxyFrames"].as_u64() > before["store"]["proxyFrames"].as_u64(),
        "the drag drew no proxy frame: {after}"
    );
    let events = after["cartaEvents"].as_array().context("cartaEvents")?;
    ensure!(
        events.contains(&serde_json::json!(18)) && events.contains(&serde_json::json!(21)),
        "CARTA's acks not seen: {after}"
    );
    ensure!(
        after["noDecoder"] == 0,
        "frames reached CARTA's decoder with no decoder for them: {after}"
    );
    ensure!(
        after["pluginFramesInCartaDecoder"] == 0,
        "plugin frames reached CARTA's decoder: {after}"
    );
    // The package without a bundler: its modules imported as they are, the worker and the
    // WebAssembly found beside them (a pool started decodes nothing until asked; starting it
    // compiles the module and starts the worker).
    let plain = browser.evaluate(
        "(async () => { const m = await import('/package/cvol/index.js'); const pool = await m.DecoderPool.create({ size: 1 }); \
           const size = pool.size; pool.close(); return [typeof m.VolumeView, size, String(m.DECODER_URL)]; })()",
    )?;
    ensure!(
        plain[0] == "function"
            && plain[1] == 1
            && plain[2].as_str().is_some_and(|u| u.ends_with("/package/cvol/cvol-decode.wasm")),
        "the package as plain modules: {plain}"
    );
    ensure!(browser.errors.is_empty(), "console errors: {:?}", browser.errors);
    Ok(())
}
