//! Small statistics for the study's tables.

use serde::Serialize;

/// `successes` out of `trials` with a 95 % Wilson score interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Rate {
    /// Successes.
    pub successes: usize,
    /// Trials.
    pub trials: usize,
    /// `successes / trials` (NaN for no trials).
    pub rate: f64,
    /// The 95 % Wilson interval's lower end.
    pub low: f64,
    /// Its upper end.
    pub high: f64,
}

/// The two-sided 95 % normal quantile.
const Z95: f64 = 1.959_963_984_540_054;

impl Rate {
    /// The rate and its 95 % Wilson score interval (which, unlike the
    /// normal approximation, stays inside [0, 1] and is sound for rates
    /// near 0 or 1 and for few trials). No trials: NaN, interval [0, 1].
    pub fn wilson(successes: usize, trials: usize) -> Self {
        if trials == 0 {
            return Self {
                successes,
                trials,
                rate: f64::NAN,
                low: 0.0,
                high: 1.0,
            };
        }
        let n = trials as f64;
        let p = successes.min(trials) as f64 / n;
        let z2 = Z95 * Z95;
        let centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n);
        let half = Z95 / (1.0 + z2 / n) * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
        Self {
            successes,
            trials,
            rate: p,
            // Exact at the ends (the formula gives them up to rounding).
            low: if successes == 0 {
                0.0
            } else {
                (centre - half).max(0.0)
            },
            high: if successes >= trials {
                1.0
            } else {
                (centre + half).min(1.0)
            },
        }
    }

    /// "25/26 (96 %, 81-99 %)".
    pub fn describe(&self) -> String {
        if self.trials == 0 {
            return "0/0".into();
        }
        format!(
            "{}/{} ({:.0} %, {:.0}-{:.0} %)",
            self.successes,
            self.trials,
            100.0 * self.rate,
            100.0 * self.low,
            100.0 * self.high
        )
    }
}

/// The mean; NaN for none.
pub fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// The `q` quantile of sorted values (nearest rank); NaN for none.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_published_values() {
        // Newcombe (1998), Table I: 81/263 -> 0.2553-0.3662.
        let r = Rate::wilson(81, 263);
        assert!(
            (r.low - 0.2553).abs() < 5e-4 && (r.high - 0.3662).abs() < 5e-4,
            "{r:?}"
        );
        // All successes: the upper end is 1, the lower end well below.
        let r = Rate::wilson(10, 10);
        assert_eq!(r.high, 1.0);
        assert!((r.low - 0.7225).abs() < 5e-4, "{r:?}");
        let r = Rate::wilson(0, 20);
        assert_eq!(r.low, 0.0);
        assert!((r.high - 0.1611).abs() < 5e-4, "{r:?}");
        assert!(Rate::wilson(0, 0).rate.is_nan());
        assert_eq!(Rate::wilson(25, 26).describe(), "25/26 (96 %, 81-99 %)");
    }

    #[test]
    fn means_and_quantiles() {
        assert!(mean(&[]).is_nan());
        assert_eq!(mean(&[1.0, 2.0, 6.0]), 3.0);
        assert_eq!(quantile(&[1.0, 2.0, 3.0, 4.0, 5.0], 0.5), 3.0);
        assert!(quantile(&[], 0.5).is_nan());
    }
}
