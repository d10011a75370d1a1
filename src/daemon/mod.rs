//! The knitd service: design inbox, job store, workers, output spool, control API.
