//! (skeleton, being written)
fn main() {}
