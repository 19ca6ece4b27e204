//! `cvol serve` inside a memory cgroup whose limit is below the size of the cube it serves
//! (a 671 MB FITS cube under 512 MiB): every request answered, nothing killed, resident memory
//! under the limit. The long version (a 6 GiB cube under 1 GiB, every level streamed) is
//! `cvol bench memory`; `docs/benchmarks.md` has its figures.

#[test]
fn cvol_serve_answers_everything_within_a_memory_limit_below_the_cube() {
    let work = tempfile::tempdir().unwrap();
    let name = "larger-than-memory.fits";
    cube::synthetic::CubeSpec::radio(cube::Shape3::new(512, 512, 640), 23)
        .write_fits(&work.path().join(name), cube::fits_writer::FitsSpec::float32(vec![]))
        .unwrap();
    let size = std::fs::metadata(work.path().join(name)).unwrap().len();
    let limit: u64 = 512 << 20;
    assert!(size > limit, "the cube ({size} bytes) must be larger than the limit");
    let command: Vec<String> =
        [env!("CARGO_BIN_EXE_cvol"), "serve", "--threads", "2"].map(String::from).to_vec();
    let report =
        conformance::memory::serve_within(&command, work.path(), name, limit, false).unwrap();
    println!(
        "{} requests, {} bricks, stills at levels {:?}; peak RSS {} MiB, cgroup peak {:?} MiB, {} OOM kills, {:.1} s",
        report.requests,
        report.bricks,
        report.stills,
        report.peak_rss >> 20,
        report.cgroup_peak.map(|b| b >> 20),
        report.oom_kills,
        report.seconds
    );
    assert_eq!(report.oom_kills, 0);
    assert!(report.peak_rss > 0 && report.peak_rss < limit, "peak RSS {}", report.peak_rss);
    assert_eq!(report.requests, 8, "every request answered");
    assert!(report.stills[0] != (1, 1), "the whole cube at full detail is drawn coarser");
    assert_eq!(report.stills[3], (1, 1), "a small crop is drawn at full resolution");
}
