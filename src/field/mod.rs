//! Geodesic distance field F on the garment mesh and the per-triangle course/wale frames.
