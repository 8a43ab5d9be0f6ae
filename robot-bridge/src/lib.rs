//! Robot bridge: a safety gate in front of the arm controller, with a watchdog that stops the arm smoothly.
