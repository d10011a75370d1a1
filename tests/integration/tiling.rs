//! Integration tests: tiling.
