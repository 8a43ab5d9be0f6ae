//! Zenoh session set-up shared by every Sightline process.
