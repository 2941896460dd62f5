//! profiles (under construction).
