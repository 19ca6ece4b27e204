//! AFL++ harness: `fuzz_targets::sz3` (see `docs/fuzzing.md`).

#[global_allocator]
static ALLOCATOR: fuzz_targets::BoundedAllocator = fuzz_targets::BoundedAllocator;

fn main() {
    afl::fuzz!(|data: &[u8]| fuzz_targets::sz3(data));
}
