//! Wale curves and the knittable stitch mesh between them (paper §4.1–4.3).
