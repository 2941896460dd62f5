//! components (under construction).
