//! Benchmark of one loop tick (being written).
fn main() {}
