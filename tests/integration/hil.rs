//! Integration tests: hil.
