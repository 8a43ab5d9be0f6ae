//! Fiducial marker detection and pose estimation.
