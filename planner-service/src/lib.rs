//! Planner service: fuses cameras into the map, solves the pose optimisation and IK, publishes joint commands.
