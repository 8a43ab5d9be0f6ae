//! The code `flatc` generated from `fbs/`: every type of the `sightline.wire` namespace
//! in one module.

#[rustfmt::skip]
#[allow(unsafe_code, unused_imports, dead_code, non_camel_case_types, non_snake_case, deprecated)]
#[allow(clippy::all, clippy::unwrap_used, clippy::pedantic)]
#[path = "generated/mod.rs"]
mod generated;

pub(crate) use generated::*;
