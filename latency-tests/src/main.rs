//! placeholder during development
fn main() {}
