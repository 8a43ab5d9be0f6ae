//! Helpers for the system tests: locating the built binaries, free ports, timeouts.
