//! Edge camera agent: a depth source, fiducial detection, compression and publication over Zenoh.
