//! The one integration-test binary (ripgrep style): each area has a module, all share `util`.

#[macro_use]
mod util;

mod console;
mod daemon;
mod design;
mod elastic;
mod field;
mod hardening;
mod hil;
mod machine;
mod pipeline;
mod plan;
mod sim;
mod tidy;
mod tiling;
