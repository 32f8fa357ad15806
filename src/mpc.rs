//! Spatial model predictive control (see algorithm.md §4–§5).
