//! Every committed corpus entry and crash reproducer through its harness, then a short
//! deterministic mutation smoke of each (the CI stand-in for a campaign: `docs/fuzzing.md`).
//! A harness that panics fails the test and names the input; one that aborts (the bounded
//! allocator, a C library) fails the whole run.

use std::path::{Path, PathBuf};

/// A harness by name.
type Harness = (&'static str, fn(&[u8]));

const HARNESSES: [Harness; 6] = [
    ("request", fuzz_targets::request),
    ("catalogue", fuzz_targets::catalogue),
    ("brick", fuzz_targets::brick),
    ("sz3", fuzz_targets::sz3),
    ("fits", fuzz_targets::fits),
    ("idia", fuzz_targets::idia),
];

fn inputs(harness: &str) -> Vec<PathBuf> {
    files_in(harness, &["corpus", "regressions"])
}

fn files_in(harness: &str, folders: &[&str]) -> Vec<PathBuf> {
    let base = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for folder in folders {
        if let Ok(entries) = std::fs::read_dir(base.join(folder).join(harness)) {
            files.extend(entries.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.is_file()));
        }
    }
    files.sort();
    files
}

fn run(harness: &str, target: fn(&[u8]), name: &str, data: &[u8]) {
    let outcome = std::panic::catch_unwind(|| target(data));
    assert!(outcome.is_ok(), "{harness}: {name} panicked the harness");
}

#[test]
fn every_corpus_entry_and_reproducer_runs_clean() {
    for (harness, target) in HARNESSES {
        let files = inputs(harness);
        assert!(!files.is_empty(), "{harness} has no corpus");
        for file in files {
            run(harness, target, &file.display().to_string(), &std::fs::read(&file).unwrap());
        }
    }
}

/// xorshift64*: the same mutations on every run, so a failure here reproduces.
struct Mutator(u64);

impl Mutator {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }

    /// A few of AFL's havoc steps: bit flips, interesting values, copies, truncation.
    fn mutate(&mut self, seed: &[u8]) -> Vec<u8> {
        let mut data = seed.to_vec();
        for _ in 0..1 + self.below(4) {
            if data.is_empty() {
                data.push(self.next() as u8);
                continue;
            }
            let at = self.below(data.len());
            match self.below(6) {
                0 => data[at] ^= 1 << self.below(8),
                1 => data[at] = [0, 1, 0x7f, 0x80, 0xff, b'9', b'-', b'"'][self.below(8)],
                2 => {
                    let word = [0u32, 1, u32::MAX, 1 << 31, 65, 4096][self.below(6)];
                    let end = (at + 4).min(data.len());
                    data[at..end].copy_from_slice(&word.to_le_bytes()[..end - at]);
                }
                3 => data.truncate(at),
                4 => {
                    let from = self.below(data.len());
                    let len = self.below(16).min(data.len() - from.max(at));
                    data.copy_within(from..from + len, at);
                }
                _ => {
                    let digits = b"123456789012345678901234567890";
                    let len = 1 + self.below(digits.len());
                    data.splice(at..at, digits[..len].iter().copied());
                }
            }
        }
        data
    }
}

#[test]
fn a_mutation_smoke_of_each_harness_runs_clean() {
    // Executions per harness: enough to walk past the seeds' first error paths in seconds;
    // the coverage-guided campaigns of docs/fuzzing.md are the real search.
    let budget = [
        ("request", 20_000),
        ("catalogue", 20_000),
        ("brick", 20_000),
        ("sz3", 20_000),
        ("fits", 2_000),
        ("idia", 1_000),
    ];
    for (harness, target) in HARNESSES {
        // By name: a list zipped by position once paired the catalogue with the brick's budget
        // and left the last harness out.
        let (_, executions) = *budget.iter().find(|(name, _)| *name == harness).expect("a budget");
        // The corpus only: a reproducer's mutations would mostly repeat its slow path (the
        // HDF5 loop takes the probe's whole wait each time).
        let seeds: Vec<Vec<u8>> = files_in(harness, &["corpus"])
            .iter()
            .map(|file| std::fs::read(file).unwrap())
            .collect();
        let mut mutator = Mutator(0x9e37_79b9_7f4a_7c15 ^ harness.len() as u64);
        for execution in 0..executions {
            let seed = &seeds[execution % seeds.len()];
            let data = mutator.mutate(seed);
            run(harness, target, &format!("mutation {execution}"), &data);
        }
    }
}

#[test]
fn a_brick_whose_extents_overflow_64_bits_is_refused() {
    // Found by the mutation smoke: 2^32 − 1 voxels on every axis wrapped the size check.
    let seed = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus/brick/seed-0.bin"))
        .unwrap();
    let mut data = seed.clone();
    for offset in [16, 20, 24] {
        data[offset..offset + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    }
    let error = codec::Decoder::new().decode(&data).unwrap_err().to_string();
    assert!(error.contains("larger than"), "{error}");
    let committed =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("regressions/brick/extents-overflow.bin");
    assert_eq!(std::fs::read(committed).unwrap(), data, "the committed reproducer is this input");
}
