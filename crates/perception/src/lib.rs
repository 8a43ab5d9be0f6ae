//! Perception map: depth codecs, back-projection, multi-camera fusion into an occupancy map with free-space clearing, and a signed distance field.
