//! The `edge-camera` binary: a thin shell over the library.

fn main() {}
