//! The `planner-service` binary: a thin shell over the library.

fn main() {}
