//! The fuzz harnesses: one function per parser that sees bytes from outside the process — a
//! client's text frame (all four request types, through parsing and planning), a brick payload
//! (the binary and JSON forms a client decodes), a FITS file and an IDIA HDF5 file (opening
//! through shape, levels, bricks and statistics). Each takes arbitrary bytes and must return;
//! an error is the right answer to bad input, a panic or an abort is a bug.
//!
//! The AFL++ binaries in `src/bin` wrap these functions (`docs/fuzzing.md` says how to run a
//! campaign); `tests/corpus.rs` replays the committed corpora and crash reproducers, plus a
//! short deterministic mutation smoke, in every test run. This crate knows nothing of AFL.

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};

/// The most one allocation may ask for inside a harness: far more than any input up to AFL's
/// 1 MiB needs. A parser that trusts a size from the input trips it and aborts, which the
/// fuzzer records as a crash.
pub const MAX_ALLOCATION: usize = 256 << 20;

/// The system allocator, aborting on any single allocation past [`MAX_ALLOCATION`].
pub struct BoundedAllocator;

// SAFETY: forwards to the system allocator unchanged, or aborts.
unsafe impl GlobalAlloc for BoundedAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        check(layout.size());
        System.alloc(layout)
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        check(layout.size());
        System.alloc_zeroed(layout)
    }
    unsafe fn realloc(&self, pointer: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        check(new_size);
        System.realloc(pointer, layout, new_size)
    }
    unsafe fn dealloc(&self, pointer: *mut u8, layout: Layout) {
        System.dealloc(pointer, layout)
    }
}

fn check(size: usize) {
    if size > MAX_ALLOCATION {
        // No formatting (it would allocate): a fixed message, then abort.
        let message = b"fuzz harness: an allocation past MAX_ALLOCATION\n";
        // SAFETY: writing a static buffer to stderr.
        unsafe { libc_write(2, message.as_ptr(), message.len()) };
        std::process::abort();
    }
}

extern "C" {
    #[link_name = "write"]
    fn libc_write(fd: i32, buffer: *const u8, count: usize) -> isize;
}

/// The served folder and cube the request harness plans against: a small radio cube with
/// noise, sources and NaN spaxels, 70×66×20 voxels.
struct Fixture {
    _dir: tempfile::TempDir,
    root: protocol::ServedRoot,
    cube: Arc<cube::Cube>,
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let dir = tempfile::tempdir().expect("a temporary folder");
        std::fs::create_dir(dir.path().join("sub")).expect("a subfolder");
        let path = dir.path().join("cube.fits");
        cube::synthetic::CubeSpec::radio(cube::Shape3::new(70, 66, 20), 7)
            .write_fits(&path, cube::fits_writer::FitsSpec::float32(vec![]))
            .expect("the fixture cube");
        std::fs::write(dir.path().join("notes.txt"), "not a cube\n").expect("a text file");
        let root = protocol::ServedRoot::new(dir.path()).expect("the served root");
        let cube = Arc::new(cube::Cube::open(&path).expect("the fixture opens"));
        cube.statistics().expect("the fixture's statistics");
        Fixture { _dir: dir, root, cube }
    })
}

/// A client's text frame: parsed and planned as the session would, against the fixture.
pub fn request(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let fixture = fixture();
    let _ = protocol::fuzzing::plan(text, &fixture.root, &fixture.cube);
}

/// A source catalogue's text (CSV or SoFiA-2), as the Catalogue request reads a file.
pub fn catalogue(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = protocol::fuzzing::read_catalogue(text);
    }
}

/// A brick payload as a client receives it: the binary form, the JSON form, and a binary
/// frame's header split.
pub fn brick(data: &[u8]) {
    let mut decoder = codec::Decoder::new();
    let _ = decoder.decode(data);
    let _ = protocol::split_binary_frame(data);
    if let Ok(json) = serde_json::from_slice::<codec::JsonPayload>(data) {
        if let Ok(payload) = codec::Payload::from_json(&json) {
            let _ = decoder.decode_payload(&payload);
        }
    }
}

/// An SZ3 stream inside a brick payload, with the payload's checks out of the way so that the
/// search spends itself in SZ3's own format: the first three bytes are the brick's extents
/// (each 1 to 64), the rest is the stream our SZ3 decoder reads.
pub fn sz3(data: &[u8]) {
    let [nx, ny, nz, stream @ ..] = data else { return };
    let extent = |b: u8| (b % 64) as usize + 1;
    let shape = codec::BrickShape::new(extent(*nx), extent(*ny), extent(*nz));
    let payload = codec::Payload {
        kind: codec::Kind::Sz3,
        shape,
        mode: codec::Mode::Accuracy(1.0),
        mask: codec::NonFiniteMask::of(&vec![0.0; shape.voxel_count()]).0,
        stream: stream.to_vec(),
    };
    if let Ok(brick) = codec::Decoder::new().decode_payload(&payload) {
        assert_eq!(brick.values.len(), shape.voxel_count());
    }
}

/// Most voxels a harness reads in full (statistics, every brick): the inputs AFL makes are at
/// most 1 MiB, but an HDF5 file may declare a large dataset of unwritten chunks.
const MAX_VOXELS_READ: usize = 1 << 22;

/// A FITS file: opened, described, and its coarsest brick, a full-resolution brick and its
/// statistics read. gzip input is left out (cfitsio inflates it whole into memory at open, a
/// limit `docs/protocol.md` states).
pub fn fits(data: &[u8]) {
    if data.starts_with(&[0x1f, 0x8b]) {
        return;
    }
    open_and_read(&scratch_file("input.fits", data));
}

/// An IDIA HDF5 file: opened, described, bricks and statistics read. The crash probe gives up
/// on a file after 2 s here (20 s in a server), within the fuzzer's 5 s limit: a file libhdf5
/// loops on is refused, which is the answer a harness run must reach.
pub fn idia(data: &[u8]) {
    static SHORT_PROBE: std::sync::Once = std::sync::Once::new();
    SHORT_PROBE.call_once(|| cube::set_probe_wait(std::time::Duration::from_secs(2)));
    open_and_read(&scratch_file("input.hdf5", data));
}

fn scratch_file(name: &str, data: &[u8]) -> PathBuf {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    let dir = DIR.get_or_init(|| {
        // In memory where there is a tmpfs: the harness writes a file per execution.
        let shm = Path::new("/dev/shm");
        let builder = tempfile::Builder::new().prefix("cvol-fuzz-").tempdir_in(shm);
        builder.or_else(|_| tempfile::tempdir()).expect("a scratch folder")
    });
    // One file per thread: libhdf5 keeps a file's metadata cached while it is open, and a
    // file rewritten under it by another test thread's input crashed it (a harness fault, not
    // a finding; the server's answer to a rewritten file is `Cube`'s identity check).
    static THREADS: AtomicUsize = AtomicUsize::new(0);
    thread_local!(static THREAD: usize = THREADS.fetch_add(1, Ordering::Relaxed));
    let path = dir.path().join(format!("{}-{name}", THREAD.with(|thread| *thread)));
    std::fs::write(&path, data).expect("the scratch file");
    path
}

fn open_and_read(path: &Path) {
    let Ok(cube) = cube::Cube::open(path) else { return };
    let shape = cube.shape();
    let levels = cube.levels();
    assert!(!levels.is_empty(), "a cube without levels");
    let coarsest = cube.ladder().coarsest();
    let grid = cube.grid(coarsest).expect("the coarsest level is on the ladder");
    assert_eq!(grid.brick_count(), 1, "the coarsest level is one brick");
    let _ = cube.bricks_for_crop(cube::Level::FULL, &shape.full_region());
    if shape.voxel_count() > MAX_VOXELS_READ {
        return;
    }
    if let Ok(brick) = cube.read_brick(coarsest, cube::BrickId(0)) {
        assert_eq!(brick.values.len(), brick.region.shape().voxel_count());
    }
    let _ = cube.read_brick(cube::Level::FULL, cube::BrickId(0));
    if let Ok(stats) = cube.statistics() {
        let counted =
            stats.finite_count.saturating_add(stats.nan_count).saturating_add(stats.infinite_count);
        assert_eq!(counted, shape.voxel_count() as u64, "statistics count every voxel once");
    }
}
