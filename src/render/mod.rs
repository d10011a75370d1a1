//! Pictures: knitting map, stitch mesh, material maps (PNG).
