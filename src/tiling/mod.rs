//! Single-jersey jacquard tiling: pattern library, MST seams, float control (paper §5.2).
