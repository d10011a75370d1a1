//! Courses: flooding, topological sort, yarn regions and boundary post-processing (paper §4.4,
//! Appendices A–B), giving the knitting map.
