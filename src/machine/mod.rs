//! Machine back-ends: needle-selection streams for Brother single-bed machines (and the serial
//! driver that knits them), knitout, and Shima Seiki DAT.

pub mod brother;
pub mod control;
pub mod knitout;
pub mod outputs;
pub mod profile;
pub mod shima;
pub mod stream;
pub mod synthetic;
