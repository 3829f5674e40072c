//! lagrt: a terminal workbench for smooth-shading research in ray tracing.
//!
//! The one flow, top-down: [`mesh`] loads a polygon mesh; [`smoothing`] prepares it with
//! a [`method::Method`] (subdivision, interpolated normals); [`accel`] builds a BVH over
//! the triangles; [`render`] traces the paper's shading model with shadows and
//! reflections. [`flow`] strings these together for every front end.
//!
//! The workbench (`tui`) and the experiments' plots (`plot`) are cargo features, on by
//! default; without them the library links no terminal or plotting crate.

pub mod accel;
pub mod error;
pub mod experiment;
pub mod flow;
pub mod geometry;
pub mod measure;
pub mod mesh;
pub mod method;
pub mod render;
pub mod smoothing;
#[cfg(feature = "tui")]
pub mod tui;

pub use error::{Error, Result};
