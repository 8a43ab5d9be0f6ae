//! Order statistics for timings and errors, in one convention: every median and p99 that
//! Sightline prints (the evaluation, the benches, the demo, the status lines) comes from
//! [`quantile`].

/// The `q` quantile (0 ≤ q ≤ 1) of ascending `sorted` values, at the rounded linear index
/// `round((n − 1)·q)`; 0 when there are none.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let index = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[index.min(sorted.len() - 1)]
}

/// [`quantile`] of values in any order (non-finite ones dropped).
pub fn quantile_of(values: &[f64], q: f64) -> f64 {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    sorted.sort_by(f64::total_cmp);
    quantile(&sorted, q)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_at_the_rounded_linear_index() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&v, 0.5), 51.0);
        assert_eq!(quantile(&v, 0.99), 99.0);
        assert_eq!(quantile(&v, 1.0), 100.0);
        assert_eq!(quantile(&[], 0.5), 0.0);
        assert_eq!(quantile_of(&[3.0, f64::NAN, 1.0, 2.0], 0.5), 2.0);
    }
}
