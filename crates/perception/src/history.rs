//! A short joint-state history, interpolated at a depth frame's stamp.
//!
//! An eye-in-hand camera's pose at a frame's stamp is FK of the joint state at that stamp;
//! the joint state arrives at its own rate, so the caller keeps a few recent states here,
//! asks for the state at the frame's stamp and runs FK on it.

use std::collections::VecDeque;

/// Recent joint states (stamp in ns, positions in rad), oldest first, at most `capacity`.
#[derive(Debug, Clone)]
pub struct JointHistory {
    capacity: usize,
    states: VecDeque<(i64, Vec<f64>)>,
}

impl JointHistory {
    /// A history that keeps the `capacity` newest states (at least 2).
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity: capacity.max(2),
            states: VecDeque::new(),
        }
    }

    pub fn len(&self) -> usize {
        self.states.len()
    }

    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// Adds a state. States older than the newest, with a different joint count, or with a
    /// non-finite position are refused (returns false).
    pub fn push(&mut self, stamp_ns: i64, positions_rad: &[f64]) -> bool {
        if !positions_rad.iter().all(|q| q.is_finite()) {
            return false;
        }
        if let Some((last_stamp, last)) = self.states.back()
            && (stamp_ns <= *last_stamp || last.len() != positions_rad.len())
        {
            return false;
        }
        if self.states.len() == self.capacity {
            self.states.pop_front();
        }
        self.states.push_back((stamp_ns, positions_rad.to_vec()));
        true
    }

    /// The joint state at `stamp_ns`, interpolated linearly between the two states around
    /// it. `None` outside the history's span, except that a stamp at most `tolerance_ns`
    /// past either end takes that end's state.
    pub fn at(&self, stamp_ns: i64, tolerance_ns: i64) -> Option<Vec<f64>> {
        let (first_stamp, first) = self.states.front()?;
        let (last_stamp, last) = self.states.back()?;
        if stamp_ns <= *first_stamp {
            return (first_stamp - stamp_ns <= tolerance_ns).then(|| first.clone());
        }
        if stamp_ns >= *last_stamp {
            return (stamp_ns - last_stamp <= tolerance_ns).then(|| last.clone());
        }
        let after = self.states.partition_point(|(s, _)| *s <= stamp_ns);
        let (s0, q0) = &self.states[after - 1];
        let (s1, q1) = &self.states[after];
        let w = (stamp_ns - s0) as f64 / (s1 - s0) as f64;
        Some(q0.iter().zip(q1).map(|(a, b)| a + (b - a) * w).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_between_states_and_refuses_outside() {
        let mut history = JointHistory::new(3);
        assert!(history.push(100, &[0.0, 1.0]));
        assert!(history.push(200, &[1.0, 3.0]));
        assert!(!history.push(150, &[0.0, 0.0]));
        assert!(!history.push(300, &[0.0]));
        assert!(!history.push(300, &[f64::NAN, 0.0]));
        assert_eq!(history.at(150, 0).unwrap(), vec![0.5, 2.0]);
        assert_eq!(history.at(210, 10).unwrap(), vec![1.0, 3.0]);
        assert!(history.at(211, 10).is_none());
        assert!(history.at(50, 10).is_none());
        history.push(300, &[2.0, 5.0]);
        history.push(400, &[3.0, 7.0]);
        assert_eq!(history.len(), 3);
        assert!(history.at(150, 0).is_none());
    }
}
