//! cris (under construction).
