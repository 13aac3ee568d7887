//! The paper's control metrics, from a run's log (10 Hz samples).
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

use serde::Serialize;

use crate::RunLog;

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

/// The paper's metrics for one run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct ControlMetrics {
    /// All features.
    pub system: Transient,
    /// The end effector's feature only.
    pub end_effector: Transient,
    /// Servoing time (initialisation excluded), seconds.
    pub execution_secs: f64,
}

fn transient(log: &RunLog, coords: Option<std::ops::Range<usize>>) -> Transient {
    let steps: Vec<_> = log
        .steps
        .iter()
        .filter(|s| s.waypoint.is_some() && !s.error.is_empty())
        .collect();
    let none = Transient {
        rise_secs: None,
        settling_secs: None,
        overshoot_pct: 0.0,
    };
    let Some(first) = steps.first() else {
        return none;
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
        return none;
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
    }
}
