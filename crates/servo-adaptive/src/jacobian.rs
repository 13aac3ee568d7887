//! [`JacobianEstimator`]: the image Jacobian from a moving window.

use std::collections::VecDeque;

use nalgebra::{DMatrix, DVector};

/// Estimates `J` (`m` features x `n` joints) with `ds ~= J dq` from the
/// last `window` samples of commanded joint displacement `dq` and observed
/// feature change `ds`, by least squares regularised towards the previous
/// estimate:
///
/// `J = (dS dQ^T + ridge J_prev)(dQ dQ^T + ridge I)^-1`
#[derive(Debug, Clone)]
pub struct JacobianEstimator {
    window: usize,
    ridge: f64,
    samples: VecDeque<(DVector<f64>, DVector<f64>)>,
    jacobian: DMatrix<f64>,
}

impl JacobianEstimator {
    /// An estimator for `m` features and `n` joints, starting from zero.
    pub fn new(m: usize, n: usize, window: usize, ridge: f64) -> Self {
        Self {
            window,
            ridge,
            samples: VecDeque::with_capacity(window + 1),
            jacobian: DMatrix::zeros(m, n),
        }
    }

    /// The current estimate.
    pub fn jacobian(&self) -> &DMatrix<f64> {
        &self.jacobian
    }

    /// Samples in the window.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// True when the window is empty.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Empties the window, keeping the estimate (done at every new waypoint).
    pub fn flush(&mut self) {
        self.samples.clear();
    }

    /// Adds a sample and re-estimates. Non-finite samples are ignored.
    pub fn push(&mut self, dq: DVector<f64>, ds: DVector<f64>) {
        if dq.iter().chain(ds.iter()).any(|v| !v.is_finite())
            || dq.len() != self.jacobian.ncols()
            || ds.len() != self.jacobian.nrows()
        {
            return;
        }
        self.samples.push_back((dq, ds));
        while self.samples.len() > self.window {
            self.samples.pop_front();
        }
        self.estimate();
    }

    fn estimate(&mut self) {
        let (m, n) = self.jacobian.shape();
        let mut qq = DMatrix::<f64>::identity(n, n) * self.ridge;
        let mut sq = &self.jacobian * self.ridge;
        for (dq, ds) in &self.samples {
            qq += dq * dq.transpose();
            sq += ds * dq.transpose();
        }
        if let Some(inv) = qq.try_inverse() {
            let j = sq * inv;
            if j.iter().all(|v| v.is_finite()) && j.shape() == (m, n) {
                self.jacobian = j;
            }
        }
    }

    /// Singular values, largest first.
    pub fn singular_values(&self) -> Vec<f64> {
        let mut s: Vec<f64> = self
            .jacobian
            .clone()
            .svd(false, false)
            .singular_values
            .iter()
            .copied()
            .collect();
        s.sort_by(|a, b| b.total_cmp(a));
        s
    }

    /// Condition number (infinite when rank-deficient).
    pub fn condition(&self) -> f64 {
        let s = self.singular_values();
        match (s.first(), s.last()) {
            (Some(&hi), Some(&lo)) if lo > 0.0 => hi / lo,
            _ => f64::INFINITY,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_linear_map_from_exciting_samples() {
        let truth = DMatrix::from_row_slice(4, 2, &[1.0, 2.0, -3.0, 0.5, 0.0, 1.0, 4.0, -1.0]);
        let mut est = JacobianEstimator::new(4, 2, 20, 1e-6);
        for k in 0..20 {
            let t = f64::from(k);
            let dq = DVector::from_vec(vec![(0.7 * t).sin(), (1.3 * t).cos()]);
            let ds = &truth * &dq;
            est.push(dq, ds);
        }
        assert!((est.jacobian() - &truth).abs().max() < 1e-4);
        assert!(est.condition().is_finite());
    }

    #[test]
    fn flushing_keeps_the_estimate_and_nan_is_ignored() {
        let mut est = JacobianEstimator::new(2, 1, 5, 1e-6);
        est.push(
            DVector::from_vec(vec![1.0]),
            DVector::from_vec(vec![2.0, 3.0]),
        );
        let before = est.jacobian().clone();
        est.flush();
        assert!(est.is_empty());
        assert_eq!(est.jacobian(), &before);
        est.push(
            DVector::from_vec(vec![f64::NAN]),
            DVector::from_vec(vec![2.0, 3.0]),
        );
        assert!(est.is_empty());
    }
}
