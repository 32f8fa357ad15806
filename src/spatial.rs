//! Spatial coordinates (s, e_y, e_ψ) by projection onto a path.
