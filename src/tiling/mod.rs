//! Single-jersey jacquard tiling: pattern library, MST seams, float control (paper §5.2).

pub mod patterns;

pub use patterns::{Pattern, PatternError, PatternLibrary};
