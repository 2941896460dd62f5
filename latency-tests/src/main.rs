//! Reproduction of the OPRoS paper's Table 1 (under construction).

fn main() {}
