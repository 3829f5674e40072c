//! Measuring: heap bytes (a counting global allocator), wall-clock phases and image
//! metrics against a reference.

pub mod alloc;
pub mod metrics;
pub mod record;
