// A build script makes cargo take this crate's [build-dependencies] into account (hakari).
fn main() {}
