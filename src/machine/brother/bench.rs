//! `knitd bench serial` (filled in below).
