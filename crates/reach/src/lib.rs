//! Reachability map: offline builder, file format and interpolated queries V(p) and V(p, R).
