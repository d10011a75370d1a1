//! The design pipeline from a loaded design to a plan, and writing a plan folder.
