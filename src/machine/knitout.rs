//! knitout output for V-bed machines.
