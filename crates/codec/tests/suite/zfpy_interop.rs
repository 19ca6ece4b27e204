//! The ZFP streams this codec writes decode with zfpy (PyPI), an independent implementation, to
//! the same values. `scripts/test` installs zfpy and sets `CVOL_REQUIRE_ZFPY=1`, so in the
//! test suite a missing zfpy is a failure; elsewhere the test says it was not run.

use crate::common;

use std::process::Command;

use codec::{BrickShape, Decoder, Encoder, Mode};
use common::{radio, random, smooth};

fn zfpy_available() -> bool {
    Command::new("python3")
        .args(["-c", "import zfpy, numpy"])
        .output()
        .is_ok_and(|o| o.status.success())
}

#[test]
fn zfpy_decodes_our_streams_to_the_same_values() {
    if !zfpy_available() {
        assert!(
            std::env::var_os("CVOL_REQUIRE_ZFPY").is_none(),
            "CVOL_REQUIRE_ZFPY is set but python3 cannot import zfpy and numpy"
        );
        eprintln!("zfpy is not installed: interoperability not checked (scripts/test installs it)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mut encoder = Encoder::new();
    let mut decoder = Decoder::new();
    let shapes = [
        BrickShape::new(64, 64, 64),
        BrickShape::new(63, 11, 5),
        BrickShape::new(1, 1, 1),
        BrickShape::new(7, 64, 3),
    ];
    let modes = [
        Mode::Precision(9),
        Mode::Precision(12),
        Mode::Precision(16),
        Mode::Accuracy(1e-3),
        Mode::Rate(8.0),
    ];
    let mut cases = 0;
    for (shape_index, shape) in shapes.iter().enumerate() {
        let mut blanked = radio(*shape, shape_index as u64);
        for index in (0..blanked.len()).step_by(5) {
            blanked[index] = f32::NAN;
        }
        if blanked.len() > 2 {
            blanked[1] = f32::INFINITY;
        }
        let kinds = [
            ("smooth", smooth(*shape)),
            ("radio", radio(*shape, 8)),
            ("random", random(*shape, 2)),
            ("blanked", blanked),
        ];
        for (kind, values) in &kinds {
            for mode in modes {
                let payload = encoder.encode(values, *shape, mode).unwrap();
                let decoded = decoder.decode(&payload).unwrap();
                let name = format!(
                    "{kind}-{}x{}x{}-{}-{}",
                    shape.nx,
                    shape.ny,
                    shape.nz,
                    mode.name(),
                    mode.parameter()
                );
                std::fs::write(dir.path().join(format!("{name}.payload")), &payload).unwrap();
                let expected: Vec<u8> =
                    decoded.values.iter().flat_map(|v| v.to_le_bytes()).collect();
                std::fs::write(dir.path().join(format!("{name}.expected")), expected).unwrap();
                cases += 1;
            }
        }
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/interop/zfpy_decode.py");
    let output = Command::new("python3").arg(script).arg(dir.path()).output().unwrap();
    let report = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "zfpy disagrees:\n{report}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(report.contains(&format!("{cases} passed, 0 failed")), "{report}");
}
