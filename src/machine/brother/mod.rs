//! Brother single-bed machines over the AYAB API v6 wire protocol (KH868 board, KH-9xx).
