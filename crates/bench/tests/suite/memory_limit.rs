//! `cvol serve` inside a memory cgroup whose limit is below the size of the cube it serves
//! (a 671 MB FITS cube under 512 MiB), through `cvol-bench memory --quick`: every request
//! answered, nothing killed, resident memory under the limit. The long version (a 6 GiB cube
//! under 1 GiB, every level streamed) is `cvol-bench memory`; `docs/benchmarks.md` has its
//! figures.

use std::path::Path;

#[test]
fn cvol_serve_answers_everything_within_a_memory_limit_below_the_cube() {
    let cvol = Path::new(env!("CARGO_BIN_EXE_cvol-bench")).with_file_name("cvol");
    assert!(
        cvol.is_file(),
        "{}: build cvol too (the suite builds the workspace: cargo test --workspace)",
        cvol.display()
    );
    let work = tempfile::tempdir().unwrap();
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_cvol-bench"))
        .args(["memory", "--quick", "--shape", "512x512x640", "--limit-mib", "512"])
        .arg("--work-dir")
        .arg(work.path())
        .arg("--host-command")
        .arg(format!("{} serve --threads 2", cvol.display()))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    println!("{stdout}{}", String::from_utf8_lossy(&output.stderr));
    assert!(output.status.success(), "cvol-bench memory failed: {}", output.status);
    let size = std::fs::metadata(work.path().join("radio-512x512x640.fits")).unwrap().len();
    assert!(size > 512 << 20, "the cube ({size} bytes) must be larger than the limit");
    // "8 requests answered, N bricks, stills drawn at levels [(2, 2), …]"
    let report = stdout.lines().find(|l| l.contains("requests answered")).expect("a report");
    assert!(report.starts_with("8 requests answered"), "{report}");
    let levels = report.split("levels ").nth(1).expect("the stills' levels");
    let stills: Vec<&str> = levels.trim_matches(['[', ']']).split("), (").collect();
    assert_eq!(stills.len(), 4, "{levels}");
    assert_ne!(
        stills[0].trim_matches(['(', ')']),
        "1, 1",
        "the whole cube at full detail is drawn coarser"
    );
    assert_eq!(
        stills[3].trim_matches(['(', ')']),
        "1, 1",
        "a small crop is drawn at full resolution"
    );
    let memory = stdout.lines().find(|l| l.contains("OOM kills")).expect("a memory line");
    assert!(memory.contains("OOM kills 0"), "{memory}");
}
