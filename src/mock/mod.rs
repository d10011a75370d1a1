//! The mock machine: the firmware side of the AYAB protocol on a pseudo-terminal.
