//! Lock-step evaluation: reproduces the paper's Tables I and II.
