//! Measuring: heap bytes (a counting global allocator) and wall-clock phases.

pub mod alloc;
