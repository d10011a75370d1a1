//! Design bundles: `design.toml` and the files it names; loading and validation.

pub mod material;
