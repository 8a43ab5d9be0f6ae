//! Simulator: scenarios, simulated RGB-D cameras, simulated arm and ground-truth metrics.
