//! Thinning a dense set of image states: a large collection packs its
//! states far closer than a roadmap needs, and a query's cost grows with
//! the density (`docs/benchmarks.md`, scale). [`thin`] keeps a spread-out
//! subset.

use std::collections::HashMap;

use kspace_types::{AsImageState, squared_distance};

use crate::ImageMetricError;

/// The indices of the states kept by greedy thinning, in order: each
/// state is kept unless a state kept before it lies closer than `min_px`
/// (the image-space distance, eq. 5). So no two kept states are closer
/// than `min_px`, and every state dropped lies within `min_px` of a kept
/// one. Deterministic: it depends only on the states and their order.
///
/// The kept states are found through a grid over the three coordinates
/// that vary most, cells `min_px` wide: two states closer than `min_px`
/// are so in every coordinate, so they lie in neighbouring cells, and the
/// answer is exact.
///
/// # Errors
/// [`ImageMetricError::InvalidThinning`] when `min_px` is not a positive
/// finite number; [`ImageMetricError::KeypointCountMismatch`] when the
/// states' keypoint counts differ.
pub fn thin<S: AsImageState>(states: &[S], min_px: f64) -> Result<Vec<usize>, ImageMetricError> {
    if !(min_px.is_finite() && min_px > 0.0) {
        return Err(ImageMetricError::InvalidThinning(format!(
            "the thinning distance must be a positive number of pixels, not {min_px}"
        )));
    }
    let Some(first) = states.first() else {
        return Ok(Vec::new());
    };
    let k = first.image_state().n_keypoints();
    if let Some(s) = states.iter().find(|s| s.image_state().n_keypoints() != k) {
        return Err(ImageMetricError::KeypointCountMismatch {
            from: k,
            to: s.image_state().n_keypoints(),
        });
    }
    let axes = widest_axes(states, 2 * k);
    let cell = |s: &S| -> [i64; 3] {
        let x = s.image_state().as_flat();
        // Image coordinates are bounded, so the cast cannot overflow.
        axes.map(|a| axes_cell(x.get(a).copied().unwrap_or(0.0), min_px))
    };
    let r2 = min_px * min_px;
    let mut grid: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
    let mut kept = Vec::new();
    for (i, s) in states.iter().enumerate() {
        let c = cell(s);
        let x = s.image_state().as_flat();
        let mut near = false;
        'cells: for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(others) = grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) else {
                        continue;
                    };
                    if others
                        .iter()
                        .any(|&j| squared_distance(x, states[j].image_state().as_flat()) < r2)
                    {
                        near = true;
                        break 'cells;
                    }
                }
            }
        }
        if !near {
            grid.entry(c).or_default().push(i);
            kept.push(i);
        }
    }
    Ok(kept)
}

fn axes_cell(v: f64, width: f64) -> i64 {
    (v / width).floor() as i64
}

/// The three flat coordinates of largest variance (fewer when the states
/// have fewer), largest first; ties to the lower index.
fn widest_axes<S: AsImageState>(states: &[S], dim: usize) -> [usize; 3] {
    let n = states.len() as f64;
    let mut mean = vec![0.0; dim];
    for s in states {
        for (m, v) in mean.iter_mut().zip(s.image_state().as_flat()) {
            *m += v / n;
        }
    }
    let mut var = vec![0.0; dim];
    for s in states {
        for ((w, m), v) in var.iter_mut().zip(&mean).zip(s.image_state().as_flat()) {
            *w += (v - m) * (v - m);
        }
    }
    let mut order: Vec<usize> = (0..dim).collect();
    order.sort_by(|&a, &b| var[b].total_cmp(&var[a]).then(a.cmp(&b)));
    // Past the last coordinate, `cell` reads 0: a cell of one value.
    [0, 1, 2].map(|i| order.get(i).copied().unwrap_or(usize::MAX))
}

#[cfg(test)]
mod tests {
    use super::*;
    use kspace_types::ImageState;

    fn state(points: &[[f64; 2]]) -> ImageState {
        ImageState::new(points).expect("finite")
    }

    /// Brute force: what the greedy rule keeps.
    fn brute(states: &[ImageState], min_px: f64) -> Vec<usize> {
        let mut kept: Vec<usize> = Vec::new();
        for i in 0..states.len() {
            if kept.iter().all(|&j| {
                squared_distance(states[i].as_flat(), states[j].as_flat()) >= min_px * min_px
            }) {
                kept.push(i);
            }
        }
        kept
    }

    #[test]
    fn keeps_what_the_greedy_rule_keeps() {
        // A pseudo-random cloud of three-keypoint states, dense enough
        // that thinning drops most.
        let mut x: u64 = 7;
        let mut next = || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        let states: Vec<ImageState> = (0..2000)
            .map(|_| {
                let p = [100.0 + 60.0 * next(), 200.0 + 40.0 * next()];
                state(&[
                    [320.0, 400.0],
                    p,
                    [p[0] + 30.0 * next(), p[1] - 50.0 * next()],
                ])
            })
            .collect();
        for min_px in [3.0, 10.0, 25.0] {
            let kept = thin(&states, min_px).expect("valid");
            assert_eq!(kept, brute(&states, min_px), "min_px {min_px}");
            assert!(kept.len() < states.len() && kept.len() > 1);
        }
    }

    #[test]
    fn bad_input_is_refused() {
        let a = state(&[[0.0, 0.0], [1.0, 1.0]]);
        let b = state(&[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]);
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                thin(std::slice::from_ref(&a), bad),
                Err(ImageMetricError::InvalidThinning(_))
            ));
        }
        assert!(matches!(
            thin(&[a.clone(), b], 1.0),
            Err(ImageMetricError::KeypointCountMismatch { from: 2, to: 3 })
        ));
        assert_eq!(
            thin::<ImageState>(&[], 1.0).expect("empty"),
            Vec::<usize>::new()
        );
        assert_eq!(thin(&[a.clone(), a], 1.0).expect("valid"), vec![0]);
    }
}
