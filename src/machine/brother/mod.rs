//! Brother single-bed machines over the AYAB API v6 wire protocol (KH868 board, KH-9xx).
//!
//! - [`protocol`], [`slip`], [`message`]: the wire format (spec: `firmware-protocols/`).
//! - [`link`]: the serial port (tokio-serial) with DTR reset and disconnect detection.
//! - [`board`]: how the board is reset before a job ([`ResetMethod`]).
//! - [`session`]: [`run_job`], the course-by-course session with resume and operator controls.
//! - [`assist`]: [`run_assist`], the same job stepped by hand on a machine without the board.
//! - [`cursor`]: the durable row cursor.

pub mod assist;
pub mod board;
pub mod cursor;
pub mod error;
pub mod lines;
pub mod link;
pub mod message;
pub mod plan;
pub mod protocol;
pub mod realtime;
pub mod session;
pub mod slip;
pub mod stream_file;

#[cfg(test)]
mod vectors;

pub use assist::run_assist;
pub use board::{BoardOptions, ResetMethod};
pub use cursor::Cursor;
pub use error::DriverError;
pub use session::{run_job, KnitJob, KnitOutcome, Timeouts};
