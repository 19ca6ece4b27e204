//! The frame renderer (issue #4, not yet built): a headless wgpu ray caster that renders exactly
//! the client's view at the level of detail the view needs, and a CPU reference in f64.
//!
//! It knows levels and bricks as arrays; it must not know files or sockets.
