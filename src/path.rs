//! Paths: line and arc segments, Dubins planning.
