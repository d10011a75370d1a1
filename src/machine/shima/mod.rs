//! Shima Seiki DAT (KnitPaint) writer and reader.
