//! The benchmarks' tests that drive `cvol-bench` itself, one binary: a host in a memory cgroup
//! below the cube it serves.

mod memory_limit;
