//! Geodesic distance field F on the garment mesh and the per-triangle course/wale frames.

pub mod frames;

pub use frames::{triangle_frames, Frame};
