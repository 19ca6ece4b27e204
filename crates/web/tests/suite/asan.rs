//! The decoder the browser runs, built natively with AddressSanitizer and UBSan from the same C
//! (wasm/decode.c, libzfp's source, the codec's SZ3 decoder and zstd's decompressor), over every valid, malformed and mutated payload: no
//! out-of-bounds read or write, no undefined behaviour, and the Rust decoder's verdict on each.

use crate::common;

use std::path::Path;
use std::process::Command;

#[test]
fn the_decoder_reads_nothing_out_of_bounds_on_any_payload() {
    let dir = tempfile::tempdir().unwrap();
    let zfp = Path::new(web::ZFP_SOURCE);
    let mut sources: Vec<_> = std::fs::read_dir(zfp.join("src"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "c"))
        .collect();
    sources.sort();
    // The SZ3 decoder and the zstd decompressor, as the WebAssembly build compiles them.
    let zstd = Path::new(web::ZSTD_LIB);
    for dir in ["common", "decompress"] {
        let mut more: Vec<_> = std::fs::read_dir(zstd.join(dir))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "c"))
            .collect();
        more.sort();
        sources.extend(more);
    }
    sources.push(Path::new(web::SZ3_DECODER_DIR).join("cvol_sz3_decode.c"));
    let harness = dir.path().join("harness");
    // GCC: Debian's build-essential brings its sanitizer runtimes (clang's are a separate package).
    let output = Command::new("gcc")
        .args([
            "-O1",
            "-g",
            "-std=c99",
            "-fsanitize=address,undefined",
            "-fno-sanitize-recover=all",
        ])
        // libzfp's integer transform lets int32 arithmetic wrap on corrupt streams (its own
        // code, as in the server's copy); WebAssembly defines that wrap, so it is not checked.
        .arg("-fno-sanitize=signed-integer-overflow")
        .arg(format!("-I{}", zfp.join("include").display()))
        .arg(format!("-I{}", zstd.display()))
        .arg(format!("-I{}", web::SZ3_DECODER_DIR))
        .args(["-DZSTD_LEGACY_SUPPORT=0", "-DZSTD_NO_TRACE", "-DZSTD_DISABLE_ASM"])
        .args(&sources)
        .arg(web::DECODER_C_SOURCE)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/asan_main.c"))
        .args(["-lm", "-o"])
        .arg(&harness)
        .output()
        .expect("gcc (scripts/install-deps installs build-essential)");
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));

    let mut cases = common::valid_cases();
    cases.extend(common::malformed_cases());
    cases.extend(common::mutated_cases(300));
    let cases_dir = dir.path().join("cases");
    common::write_cases(&cases_dir, &cases);
    let mut command = Command::new(&harness);
    for case in &cases {
        command.arg(cases_dir.join(format!("{}.payload", case.name)));
        if case.decoded.is_some() {
            command.arg(cases_dir.join(format!("{}.f32", case.name)));
        } else {
            command.arg("-");
        }
    }
    let output = command.output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(output.status.success(), "{text}");
    assert!(text.contains(&format!("{} payloads, 0 failures", cases.len())), "{text}");
}
