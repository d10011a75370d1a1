//! The knitd service: design inbox, job store, planning workers, DAT spool to the Shima share,
//! machine sessions, HTTP control API, operator console (a web page), systemd integration.
//!
//! Everything here is an edge of the system (files, clock, sockets, serial ports); the design
//! pipeline and the machine driver are reached through the [`Planner`] and [`Knitter`] traits,
//! so the service can be tested with fakes and real implementations plug in at
//! [`backends::builtin`].

pub mod api;
pub mod backends;
pub mod client;
pub mod config;
pub mod console;
pub mod error;
pub mod fsutil;
pub mod http;
pub mod inbox;
pub mod knitting;
pub mod planning;
pub mod service;
pub mod spool;
pub mod store;
pub mod systemd;
pub mod worker;

pub use config::Config;
pub use error::DaemonError;
pub use knitting::{DaemonEvent, KnitRequest, KnitResult, Knitter};
pub use planning::{PlanFailure, PlanOutcome, Planner};
pub use service::{start, Backends, RunningService};
pub use store::{Job, JobState, Store};
