//! The paper's planner: objective terms, box-constrained pose optimisation and the control step.
