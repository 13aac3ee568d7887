//! The paper's control metrics, from a run's log (its 10 Hz samples).
//!
//! The authors' scripts define them on the logged error; for a path of
//! several waypoints we score the *remaining path error*
//! `r(t) = | |e(t)| + sum of |e0_w| over the waypoints after the current one |`,
//! with `e0_w` each segment's initial error vector (absolute values summed
//! coordinate-wise, then the norm). It starts at the reference
//! `|sum_w |e0_w||` and falls to the goal error.
//!
//! * rise time: from `r` first below 90 % of the reference to first below 10 %;
//! * settling time: from the start of servoing until `r` stays within 4 % of the reference;
//! * overshoot: in the final segment, the largest |error coordinate| after
//!   that coordinate's last sign change, over the reference (percent);
//! * execution time: servoing samples / rate.
//!
//! The end-effector variants use only the last feature keypoint's two
//! coordinates.
//!
//! [`ControlMetrics::authors`] holds the same figures computed as the
//! authors' script (`compute_perf_results.py` in their repository) computes
//! them, which is what the paper's Tables IV-V report. It scores each
//! feature keypoint separately, on its own `(x, y)` error, against that
//! keypoint's reference `|(sum_w |x0_w|, sum_w |y0_w|)|`:
//!
//! * rise time: from the first sample of the whole run with the keypoint's
//!   error norm within 10 % of its reference to the first sample *of the
//!   final segment* within 90 % (the script's pairing; it is negative when
//!   the run came within 10 % before the final segment began);
//! * settling time: the first sample of the final segment within 4 % of the
//!   reference, counted from the start of servoing;
//! * overshoot: when both coordinates change sign in the final segment, the
//!   norm of their largest |value| after their last sign change; otherwise
//!   the steady-state error (the most frequent of the segment's last 10
//!   values of each coordinate); over the reference, percent;
//! * system: the mean over the feature keypoints (`None` when one of them
//!   has none); end effector: the last feature keypoint.
//!
//! Where the script fails (a keypoint that never settles makes it raise an
//! error), the figure here is `None`.

use serde::Serialize;

use crate::{RunLog, StepLog};

/// Rise, settling and overshoot of one error signal.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Transient {
    /// Seconds.
    pub rise_secs: Option<f64>,
    /// Seconds.
    pub settling_secs: Option<f64>,
    /// Percent of the reference.
    pub overshoot_pct: f64,
}

impl Transient {
    /// No figures (no servoing, or a zero reference).
    const NONE: Self = Self {
        rise_secs: None,
        settling_secs: None,
        overshoot_pct: 0.0,
    };
}

/// The servoing steps (initialisation excluded) that logged an error.
fn servoing(log: &RunLog) -> Vec<&StepLog> {
    log.steps
        .iter()
        .filter(|s| s.waypoint.is_some() && !s.error.is_empty())
        .collect()
}

/// The paper's metrics for one run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct ControlMetrics {
    /// All features.
    pub system: Transient,
    /// The end effector's feature only.
    pub end_effector: Transient,
    /// Servoing time (initialisation excluded), seconds.
    pub execution_secs: f64,
    /// The same, as the authors' script computes them (module docs).
    pub authors: AuthorsMetrics,
}

/// The control metrics as the authors' script computes them (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct AuthorsMetrics {
    /// The mean over the feature keypoints.
    pub system: Transient,
    /// The last feature keypoint.
    pub end_effector: Transient,
}

/// One feature keypoint's figures, by the authors' script.
fn authors_feature(errors: &[(usize, [f64; 2])], rate_hz: f64) -> Transient {
    let Some(&(last_w, _)) = errors.last() else {
        return Transient::NONE;
    };
    // Each segment's first error, absolute, summed per coordinate.
    let mut sums = [0.0_f64; 2];
    for (i, (w, e)) in errors.iter().enumerate() {
        if i == 0 || errors[i - 1].0 != *w {
            sums[0] += e[0].abs();
            sums[1] += e[1].abs();
        }
    }
    let reference = sums[0].hypot(sums[1]);
    if reference <= 0.0 {
        return Transient::NONE;
    }
    let norm = |e: &[f64; 2]| e[0].hypot(e[1]);
    let final_start = errors
        .iter()
        .position(|(w, _)| *w == last_w)
        .expect("the last sample is in the final segment");
    let first_within = |from: usize, frac: f64| {
        (from..errors.len()).find(|&i| norm(&errors[i].1) <= frac * reference)
    };
    let rise_secs = match (first_within(0, 0.1), first_within(final_start, 0.9)) {
        (Some(lower), Some(upper)) => Some((upper as f64 - lower as f64) / rate_hz),
        _ => None,
    };
    let settling_secs = first_within(final_start, 0.04).map(|i| i as f64 / rate_hz);
    let segment = &errors[final_start..];
    // np.diff(np.signbit(v)): a change of sign bit between neighbours.
    let after_last_crossing = |c: usize| {
        let last = (1..segment.len()).rev().find(|&i| {
            segment[i].1[c].is_sign_negative() != segment[i - 1].1[c].is_sign_negative()
        })?;
        Some(
            segment[last..]
                .iter()
                .fold(0.0_f64, |a, (_, e)| a.max(e[c].abs())),
        )
    };
    let overshoot = match (after_last_crossing(0), after_last_crossing(1)) {
        (Some(x), Some(y)) => x.hypot(y),
        _ => {
            // Counter(last 10).most_common(1): the most frequent value, the
            // earliest of equally frequent ones.
            let tail = &segment[segment.len().saturating_sub(10)..];
            let mode = |c: usize| {
                let mut best = (0, 0.0);
                for (_, e) in tail {
                    let n = tail.iter().filter(|(_, f)| f[c] == e[c]).count();
                    if n > best.0 {
                        best = (n, e[c]);
                    }
                }
                best.1
            };
            mode(0).hypot(mode(1))
        }
    };
    Transient {
        rise_secs,
        settling_secs,
        overshoot_pct: 100.0 * overshoot / reference,
    }
}

fn authors(log: &RunLog, rate_hz: f64) -> AuthorsMetrics {
    let steps = servoing(log);
    let n_features = steps.first().map_or(0, |s| s.error.len() / 2);
    let features: Vec<Transient> = (0..n_features)
        .map(|f| {
            let errors: Vec<(usize, [f64; 2])> = steps
                .iter()
                .filter(|s| s.error.len() == 2 * n_features)
                .map(|s| {
                    (
                        s.waypoint.unwrap_or(0),
                        [s.error[2 * f], s.error[2 * f + 1]],
                    )
                })
                .collect();
            authors_feature(&errors, rate_hz)
        })
        .collect();
    let mean = |f: &dyn Fn(&Transient) -> Option<f64>| -> Option<f64> {
        let v: Option<Vec<f64>> = features.iter().map(f).collect();
        v.filter(|v| !v.is_empty())
            .map(|v| v.iter().sum::<f64>() / v.len() as f64)
    };
    AuthorsMetrics {
        system: Transient {
            rise_secs: mean(&|t| t.rise_secs),
            settling_secs: mean(&|t| t.settling_secs),
            overshoot_pct: mean(&|t| Some(t.overshoot_pct)).unwrap_or(0.0),
        },
        end_effector: features.last().copied().unwrap_or(Transient::NONE),
    }
}

fn transient(log: &RunLog, coords: Option<std::ops::Range<usize>>) -> Transient {
    let steps = servoing(log);
    let Some(first) = steps.first() else {
        return Transient::NONE;
    };
    let pick = |e: &[f64]| -> Vec<f64> {
        match &coords {
            Some(r) => e[r.clone()].to_vec(),
            None => e.to_vec(),
        }
    };
    let m = pick(&first.error).len();
    // Initial error of each segment.
    let mut initial: Vec<(usize, Vec<f64>)> = Vec::new();
    for s in &steps {
        let w = s.waypoint.unwrap_or(0);
        if initial.last().is_none_or(|(lw, _)| *lw != w) {
            initial.push((w, pick(&s.error).iter().map(|v| v.abs()).collect()));
        }
    }
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    let mut total = vec![0.0; m];
    for (_, e0) in &initial {
        total.iter_mut().zip(e0).for_each(|(t, e)| *t += e);
    }
    let reference = norm(&total);
    if reference <= 0.0 {
        return Transient::NONE;
    }
    let t0 = first.t_secs;
    let remaining: Vec<(f64, f64)> = steps
        .iter()
        .map(|s| {
            let w = s.waypoint.unwrap_or(0);
            let mut r: Vec<f64> = pick(&s.error).iter().map(|v| v.abs()).collect();
            for (lw, e0) in &initial {
                if *lw > w {
                    r.iter_mut().zip(e0).for_each(|(a, b)| *a += b);
                }
            }
            (s.t_secs - t0, norm(&r))
        })
        .collect();
    let first_below = |frac: f64| {
        remaining
            .iter()
            .find(|(_, r)| *r <= frac * reference)
            .map(|(t, _)| *t)
    };
    let rise_secs = match (first_below(0.9), first_below(0.1)) {
        (Some(a), Some(b)) => Some(b - a),
        _ => None,
    };
    let settling_secs = remaining
        .iter()
        .rposition(|(_, r)| *r > 0.04 * reference)
        .and_then(|i| remaining.get(i + 1))
        .map(|(t, _)| *t)
        .or_else(|| {
            remaining
                .first()
                .filter(|(_, r)| *r <= 0.04 * reference)
                .map(|(t, _)| *t)
        });
    let last_w = steps.last().and_then(|s| s.waypoint).unwrap_or(0);
    let final_seg: Vec<Vec<f64>> = steps
        .iter()
        .filter(|s| s.waypoint == Some(last_w))
        .map(|s| pick(&s.error))
        .collect();
    let mut overshoot: f64 = 0.0;
    for c in 0..m {
        let series: Vec<f64> = final_seg.iter().map(|e| e[c]).collect();
        if let Some(change) = (1..series.len())
            .rev()
            .find(|&i| series[i] * series[i - 1] < 0.0)
        {
            let peak = series[change..].iter().fold(0.0f64, |a, v| a.max(v.abs()));
            overshoot = overshoot.max(peak);
        }
    }
    Transient {
        rise_secs,
        settling_secs,
        overshoot_pct: 100.0 * overshoot / reference,
    }
}

/// Scores a run's log.
pub fn score(log: &RunLog, rate_hz: f64) -> ControlMetrics {
    let servo_steps = log.steps.iter().filter(|s| s.waypoint.is_some()).count();
    let m = log
        .steps
        .iter()
        .find(|s| !s.error.is_empty())
        .map_or(0, |s| s.error.len());
    ControlMetrics {
        system: transient(log, None),
        end_effector: transient(log, (m >= 2).then(|| m - 2..m)),
        execution_secs: servo_steps as f64 / rate_hz,
        authors: authors(log, rate_hz),
    }
}

#[cfg(test)]
mod tests {
    use kspace_types::ImageState;

    use super::*;

    /// Two feature keypoints over three segments of 8, 6 and 14 samples,
    /// damped oscillations; `steady` keeps the final segment's y errors
    /// from changing sign.
    fn log(steady: bool) -> RunLog {
        let a = [[90.0, -60.0], [40.0, 30.0], [70.0, -50.0]];
        let b = [[-50.0, 80.0], [20.0, -35.0], [-45.0, 60.0]];
        let mut steps = Vec::new();
        for (w, n) in [8, 6, 14].into_iter().enumerate() {
            for t in 0..n {
                let t_f = f64::from(t);
                let mut error = Vec::new();
                for f in 0..2 {
                    let f_f = f64::from(f as u8);
                    let x = a[w][f] * (-0.35 * t_f).exp() * (0.8 * t_f + 0.3 * f_f).cos();
                    let y = if steady && w == 2 {
                        b[w][f] * (-0.3 * t_f).exp() + 0.5
                    } else {
                        b[w][f] * (-0.3 * t_f).exp() * (0.6 * t_f + 0.5 + 0.2 * f_f).cos()
                    };
                    error.extend([x, y]);
                }
                steps.push(StepLog {
                    t_secs: steps.len() as f64 / 10.0,
                    waypoint: Some(w),
                    error_px: 0.0,
                    ee_error_px: 0.0,
                    error,
                    qdot_rad_s: vec![0.0; 3],
                    state: ImageState::from_flat(vec![0.0; 4]).expect("a state"),
                });
            }
        }
        RunLog {
            steps,
            ..RunLog::default()
        }
    }

    fn close(a: Option<f64>, b: f64) -> bool {
        a.is_some_and(|a| (a - b).abs() < 1e-9)
    }

    /// The expected figures are what the authors' `compute_perf_results.py`
    /// (pandas 2.2) prints for the same errors written as its `err.csv`.
    #[test]
    fn the_authors_metrics_match_their_script() {
        for (steady, overshoot, settling, rise) in [
            (
                false,
                [0.5671262530499094, 0.6582591782143878],
                [1.6, 2.0],
                [1.2, 1.2],
            ),
            (
                true,
                [9.552072140721696, 10.94406876130881],
                [2.0, 2.2],
                [1.2, 1.2],
            ),
        ] {
            let m = score(&log(steady), 10.0);
            let (s, ee) = (m.authors.system, m.authors.end_effector);
            assert!(
                (ee.overshoot_pct - overshoot[1]).abs() < 1e-9,
                "{steady}: {ee:?}"
            );
            assert!(close(ee.settling_secs, settling[1]), "{steady}: {ee:?}");
            assert!(close(ee.rise_secs, rise[1]), "{steady}: {ee:?}");
            let mean = |v: [f64; 2]| (v[0] + v[1]) / 2.0;
            assert!(
                (s.overshoot_pct - mean(overshoot)).abs() < 1e-9,
                "{steady}: {s:?}"
            );
            assert!(close(s.settling_secs, mean(settling)), "{steady}: {s:?}");
            assert!(close(s.rise_secs, mean(rise)), "{steady}: {s:?}");
            assert!((m.execution_secs - 2.8).abs() < 1e-12);
        }
    }

    #[test]
    fn a_keypoint_that_never_settles_has_no_authors_settling_time() {
        let mut log = log(false);
        for s in log.steps.iter_mut().rev().take(14) {
            s.error[2] += 40.0;
        }
        let m = score(&log, 10.0);
        assert_eq!(m.authors.end_effector.settling_secs, None);
        assert_eq!(m.authors.system.settling_secs, None);
        assert!(m.authors.end_effector.rise_secs.is_some());
    }
}
