//! Stitch-size compensation: the inverse geometry M̃ (paper §5.1).
