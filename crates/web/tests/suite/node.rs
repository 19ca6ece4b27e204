//! The WebAssembly decoder and the client library's parts that run outside a page, under
//! Node's test runner: bit-identical decoding of payloads the Rust encoder writes now, every
//! refusal, frame parsing, the worker pool. Plus the type check of the whole library.

use crate::common;

use std::path::Path;
use std::process::Command;

fn run(command: &mut Command, what: &str) {
    let output = command.output().unwrap_or_else(|error| {
        panic!(
            "{what}: cannot start {:?} ({error}); scripts/install-deps installs it",
            command.get_program()
        )
    });
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    println!("{text}");
    assert!(output.status.success(), "{what} failed:\n{text}");
}

/// Frequencies and velocities converted by astropy's `doppler_radio`, `doppler_optical` and
/// `spectral` equivalencies around HI's rest frequency, for `axes.test.mjs`.
const ASTROPY_SPECTRAL: &str = r#"
import json, sys
import numpy as np
import astropy.units as u
rest = 1.420405752e9 * u.Hz
f = np.array([1.3e9, 1.4195e9, 1.420405752e9, 1.4210e9, 1.52e9]) * u.Hz
v = np.array([-3.0e5, -1.2e4, 0.0, 1.5e5, 2.9e7]) * u.m / u.s
out = {
    "rest": rest.value,
    "frequency": f.value.tolist(),
    "radio_kms": f.to(u.km / u.s, equivalencies=u.doppler_radio(rest)).value.tolist(),
    "optical_kms": f.to(u.km / u.s, equivalencies=u.doppler_optical(rest)).value.tolist(),
    "wavelength_um": f.to(u.um, equivalencies=u.spectral()).value.tolist(),
    "velocity": v.value.tolist(),
    "radio_to_ghz": v.to(u.GHz, equivalencies=u.doppler_radio(rest)).value.tolist(),
    "optical_to_ghz": v.to(u.GHz, equivalencies=u.doppler_optical(rest)).value.tolist(),
}
json.dump(out, open(sys.argv[1], "w"))
"#;

#[test]
fn node_tests_of_the_decoder_frames_pool_and_client_pass() {
    let dir = tempfile::tempdir().unwrap();
    let assets = dir.path().join("assets");
    web::write_to(&assets).unwrap();
    let mut cases = common::valid_cases();
    cases.extend(common::malformed_cases());
    cases.extend(common::mutated_cases(300));
    common::write_cases(&dir.path().join("cases"), &cases);
    // astropy's spectral equivalencies (what astronomers check against) for the axes' labels.
    let spectral = dir.path().join("spectral.json");
    run(
        Command::new("python3").arg("-c").arg(ASTROPY_SPECTRAL).arg(&spectral),
        "astropy's spectral equivalencies (scripts/install-deps installs astropy)",
    );
    let tests = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/js");
    let files: Vec<_> = [
        "decoder.test.mjs",
        "frames.test.mjs",
        "pool.test.mjs",
        "client.test.mjs",
        "axes.test.mjs",
        "widget.test.mjs",
    ]
    .iter()
    .map(|name| tests.join(name))
    .collect();
    run(
        Command::new("node")
            .arg("--test")
            .args(&files)
            .env("CVOL_WEB_ASSETS", &assets)
            .env("CVOL_WEB_CASES", dir.path().join("cases"))
            .env("CVOL_WEB_SPECTRAL", &spectral),
        "node --test",
    );
}

#[test]
fn mutated_payloads_get_the_rust_decoders_verdict_in_node() {
    // The mutated cases are in the Node run above; this checks that they are a real mix, so that
    // the agreement there means something.
    let cases = common::mutated_cases(300);
    let accepted = cases.iter().filter(|c| c.decoded.is_some()).count();
    assert!(accepted > 30 && accepted < 270, "{accepted} of 300 mutated payloads decode");
}

#[test]
fn the_library_type_checks_and_yields_declarations() {
    let assets = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets");
    run(Command::new("tsc").arg("-p").arg(assets.join("tsconfig.json")), "tsc --checkJs");
    // What a TypeScript frontend would generate to import the library with types.
    let out = tempfile::tempdir().unwrap();
    run(
        Command::new("tsc")
            .args(["--allowJs", "--declaration", "--emitDeclarationOnly", "--strict"])
            .args(["--target", "es2022", "--module", "es2022", "--moduleResolution", "node"])
            .args(["--lib", "es2022,dom,dom.iterable", "--outDir"])
            .arg(out.path())
            .arg(assets.join("cvol/index.js")),
        "tsc --declaration",
    );
    let declarations = std::fs::read_to_string(out.path().join("client.d.ts")).unwrap();
    assert!(declarations.contains("export class CvolClient"), "{declarations}");
    assert!(
        declarations
            .contains("selectFile(file: string, options?: MaskChoice | undefined): Promise<BigFileDimensions>"),
        "{declarations}"
    );
}
