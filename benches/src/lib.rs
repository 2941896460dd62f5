//! Criterion benchmarks of the platform (see `benches/`).
