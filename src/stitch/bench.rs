//! `knitd bench pipeline`.
