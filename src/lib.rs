//! knitd — a controller daemon for computational knitting.
//!
//! The library holds every stage of the pipeline of Liu et al., "Knitting 4D Garments with
//! Elasticity Controlled for Body Motion" (ACM TOG 2021), the machine back-ends and the daemon.
//! The binary (`src/main.rs`) is a thin command-line layer over it.
//!
//! The pipeline core (`mesh`, `field`, `stitch`, `courses`, `tiling`, `compensate`,
//! `machine::stream`, `machine::knitout`, `machine::shima`) does no IO and has no clock or
//! randomness: the same design gives the same bytes out. Files, ports, the share and the clock
//! live at the edges: `design` (loading), `pipeline` (writing a plan), `machine::brother`
//! (serial driver), `mock`, `daemon`.
#![forbid(unsafe_code)]

pub mod atomic;
pub mod bench;
pub mod body;
pub mod cli;
pub mod compensate;
pub mod courses;
pub mod daemon;
pub mod design;
pub mod elastic;
pub mod field;
pub mod knitmap;
pub mod machine;
pub mod material;
pub mod mesh;
pub mod mock;
pub mod pipeline;
pub mod progress;
pub mod render;
pub mod sim;
pub mod stitch;
pub mod text;
pub mod tiling;
