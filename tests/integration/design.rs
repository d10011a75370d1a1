//! Integration tests: design.
