//! Wire benchmark (filled in below).
fn main() {}
