//! The conformance suite against `cvol serve`, one test per check (so `cargo test` can run
//! one alone): each starts a real server process on loopback on the fixture folder, runs its
//! check and stops it with SIGTERM, which must end it cleanly. One at a time: the memory and
//! slow-reader checks measure the host, and other hosts beside it would be noise. CTest runs
//! every check against the C++ hosts the same way.

use parking_lot::Mutex;

static ONE_HOST_AT_A_TIME: Mutex<()> = Mutex::new(());

fn check(slug: &str) {
    let _alone = ONE_HOST_AT_A_TIME.lock();
    let work = tempfile::tempdir().unwrap();
    let command: Vec<String> =
        [env!("CARGO_BIN_EXE_cvol"), "serve", "--threads", "2"].map(String::from).to_vec();
    let passed =
        conformance::check_host(&command, work.path(), &Default::default(), &[slug.into()])
            .unwrap();
    assert!(passed, "conformance check {slug} failed (see above)");
}

macro_rules! checks {
    ($($test:ident => $slug:literal,)*) => {
        $(#[test] fn $test() { check($slug) })*

        #[test]
        fn every_check_of_the_suite_has_a_test_here() {
            let here = [$($slug),*];
            let suite: Vec<&str> =
                conformance::checks(&Default::default()).iter().map(|c| c.slug).collect();
            assert_eq!(here.to_vec(), suite);
        }
    };
}

checks! {
    file_list => "file-list",
    file_select => "file-select",
    coarsest_volume => "coarsest-volume",
    cropped_volume => "cropped-volume",
    budget_and_ids => "budget-and-ids",
    image => "image",
    burst => "burst",
    fair_frames => "fair-frames",
    closed_frame => "closed-frame",
    progressive => "progressive",
    frame_budget => "frame-budget",
    bad_input => "bad-input",
    sources_and_movie => "sources-and-movie",
    concurrent => "concurrent",
    disconnect => "disconnect",
    deflate => "deflate",
    vanishing_clients => "vanishing-clients",
    slow_reader => "slow-reader",
    changing_file => "changing-file",
    short_soak => "short-soak",
    stop_while_busy => "stop-while-busy",
}
