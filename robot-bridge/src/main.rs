//! The `robot-bridge` binary: a thin shell over the library.

fn main() {}
