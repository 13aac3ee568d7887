//! The keypoint chain: how far apart consecutive keypoints along the arm
//! lie in the image, learned from a detector's training labels
//! (`MODEL.chain.json` beside the model), and the choice of one heatmap
//! peak per keypoint that keeps those distances.
//!
//! A heatmap sometimes peaks on the wrong part of the arm (a wrist
//! keypoint on the elbow, 150 px away) while a lower peak sits on the
//! right one. Consecutive keypoints lie a link apart, and in the paper's
//! set-up (planar joints seen from the side) a link's length in pixels
//! hardly changes: the shipped model's labels keep every consecutive
//! distance within 1 px. [`KeypointChain::choose`] takes each keypoint's
//! few highest local peaks and finds, by dynamic programming along the
//! chain, the choice with the highest product of confidences in which no
//! two consecutive chosen peaks are further from their labels' range than
//! [`KeypointChain::margin_px`]; a keypoint with no such peak is reported
//! missing rather than misplaced. Ranges learned from arms that move in
//! 3-D are wide, and then the chain rarely overrules the highest peak.

use std::path::{Path, PathBuf};

use kspace_types::Detection;
use serde::{Deserialize, Serialize};

/// The file's `format` field.
pub const CHAIN_FORMAT: &str = "kspace-keypoint-chain";
/// The file's `version` field.
pub const CHAIN_VERSION: u32 = 1;
/// The default slack beyond the labels' range, pixels: detection errors
/// reach a few pixels each (measured on 300 fresh frames: 7 px rejected 7
/// true detections, 10 px none; on 900, one; `docs/detector.md`).
pub const DEFAULT_MARGIN_PX: f64 = 10.0;
/// Peaks considered per keypoint.
pub const CANDIDATES: usize = 8;
/// Peaks lower than this are not candidates.
const MIN_PEAK: f32 = 0.01;
/// The score of reporting a keypoint missing: as if it had a peak of
/// [`MIN_PEAK`], so any peak that keeps the chain is preferred.
const MISSING_SCORE: f64 = -4.605_170_185_988_091; // ln(0.01)
/// The cost of keeping a pair of peaks that breaks the chain: more than
/// any two peaks' confidences can make up.
const BREAK_COST: f64 = 20.0;

/// Each consecutive pair's range of distances, pixels. See the
/// [module docs](self).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct KeypointChain {
    /// [`CHAIN_FORMAT`].
    pub format: String,
    /// [`CHAIN_VERSION`].
    pub version: u32,
    /// FNV-1a 64 of the detector model this chain belongs to, hexadecimal.
    pub model_fnv1a64: String,
    /// Keypoints along the arm.
    pub n_keypoints: usize,
    /// For each pair `(k, k + 1)`, the shortest and longest distance in the
    /// labels where both were seen, pixels; `null` where no label saw both.
    pub lengths_px: Vec<Option<[f64; 2]>>,
    /// Slack beyond each range, pixels.
    pub margin_px: f64,
    /// Labelled images the ranges come from.
    pub n_images: usize,
}

impl KeypointChain {
    /// The chain file beside a model.
    pub fn path_for(model: &Path) -> PathBuf {
        model.with_extension("chain.json")
    }

    /// The ranges of `labels` (each image's keypoints, `None` where
    /// hidden), for the model whose FNV-1a 64 is `model_checksum`.
    ///
    /// # Errors
    /// No keypoints, a label of another length, a non-finite label or
    /// margin.
    pub fn fit<'a>(
        labels: impl IntoIterator<Item = &'a [Option<[f64; 2]>]>,
        n_keypoints: usize,
        margin_px: f64,
        model_checksum: u64,
    ) -> Result<Self, String> {
        if n_keypoints == 0 {
            return Err("a chain of no keypoints".into());
        }
        if !margin_px.is_finite() || margin_px < 0.0 {
            return Err(format!("margin {margin_px} px must be finite and >= 0"));
        }
        let mut lengths: Vec<Option<[f64; 2]>> = vec![None; n_keypoints - 1];
        let mut n_images = 0;
        for (i, l) in labels.into_iter().enumerate() {
            if l.len() != n_keypoints {
                return Err(format!(
                    "label {i} has {} keypoints, not {n_keypoints}",
                    l.len()
                ));
            }
            if l.iter().flatten().flatten().any(|v| !v.is_finite()) {
                return Err(format!("label {i} has a non-finite position"));
            }
            n_images += 1;
            for (k, r) in lengths.iter_mut().enumerate() {
                if let (Some(a), Some(b)) = (l[k], l[k + 1]) {
                    let d = (a[0] - b[0]).hypot(a[1] - b[1]);
                    *r = Some(r.map_or([d, d], |[lo, hi]| [lo.min(d), hi.max(d)]));
                }
            }
        }
        Ok(Self {
            format: CHAIN_FORMAT.into(),
            version: CHAIN_VERSION,
            model_fnv1a64: format!("{model_checksum:016x}"),
            n_keypoints,
            lengths_px: lengths,
            margin_px,
            n_images,
        })
    }

    /// Checks a chain read from a file against the model it is to serve.
    ///
    /// # Errors
    /// The reason it does not serve that model.
    pub fn check(&self, n_keypoints: usize, model_checksum: u64) -> Result<(), String> {
        if self.format != CHAIN_FORMAT || self.version != CHAIN_VERSION {
            return Err(format!(
                "format {} version {}, this build reads {CHAIN_FORMAT} {CHAIN_VERSION}",
                self.format, self.version
            ));
        }
        if self.model_fnv1a64 != format!("{model_checksum:016x}") {
            return Err(format!(
                "it belongs to the model with FNV-1a 64 {}, this one is {model_checksum:016x}",
                self.model_fnv1a64
            ));
        }
        if self.n_keypoints != n_keypoints || self.lengths_px.len() + 1 != n_keypoints {
            return Err(format!(
                "{} keypoints and {} lengths for a model of {n_keypoints} keypoints",
                self.n_keypoints,
                self.lengths_px.len()
            ));
        }
        if !self.margin_px.is_finite() || self.margin_px < 0.0 {
            return Err(format!("margin {} px", self.margin_px));
        }
        for (k, r) in self.lengths_px.iter().enumerate() {
            if let Some([lo, hi]) = r
                && !(lo.is_finite() && hi.is_finite() && *lo >= 0.0 && lo <= hi)
            {
                return Err(format!("pair {k}'s range [{lo}, {hi}] px"));
            }
        }
        Ok(())
    }

    /// Reads and checks the chain file at `path`.
    ///
    /// # Errors
    /// An unreadable or malformed file, or one for another model.
    pub fn load(path: &Path, n_keypoints: usize, model_checksum: u64) -> Result<Self, String> {
        let text = kspace_types::input::read_text_bounded(
            path,
            kspace_types::input::limits::SMALL_JSON_BYTES,
        )
        .map_err(|e| e.to_string())?;
        let chain: Self = serde_json::from_str(&text).map_err(|e| e.to_string())?;
        chain.check(n_keypoints, model_checksum)?;
        Ok(chain)
    }

    /// Writes the chain as JSON (atomically).
    ///
    /// # Errors
    /// The write's.
    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        kspace_types::container::write_atomic(path, text.as_bytes())
    }

    /// Whether peaks `a` of keypoint `k` and `b` of keypoint `k + 1` keep
    /// the chain.
    pub fn keeps(&self, k: usize, a: [f64; 2], b: [f64; 2]) -> bool {
        match self.lengths_px.get(k).copied().flatten() {
            Some([lo, hi]) => {
                let d = (a[0] - b[0]).hypot(a[1] - b[1]);
                d >= lo - self.margin_px && d <= hi + self.margin_px
            }
            None => true,
        }
    }

    /// One peak per keypoint from each keypoint's candidates (highest
    /// first), or `None`: the choice of highest summed log-confidence
    /// among those that keep the chain (a missing keypoint scores as a
    /// peak of 0.01 and constrains nothing). Ties keep the higher peak.
    /// With as many candidate lists as keypoints; others are returned
    /// unchanged (each its highest peak).
    pub fn choose(&self, candidates: &[Vec<Detection>]) -> Vec<Option<usize>> {
        if candidates.len() != self.n_keypoints {
            return candidates
                .iter()
                .map(|c| (!c.is_empty()).then_some(0))
                .collect();
        }
        // score[k][c]: the best sum over keypoints 0..=k with k choosing
        // c (the last index: missing); back[k][c]: keypoint k - 1's choice.
        let mut score: Vec<Vec<f64>> = Vec::with_capacity(candidates.len());
        let mut back: Vec<Vec<usize>> = Vec::with_capacity(candidates.len());
        for (k, cands) in candidates.iter().enumerate() {
            let n = cands.len() + 1;
            let mut s = vec![f64::NEG_INFINITY; n];
            let mut b = vec![0; n];
            for c in 0..n {
                let unary = cands
                    .get(c)
                    .map_or(MISSING_SCORE, |d| d.confidence.max(1e-6).ln());
                if k == 0 {
                    s[c] = unary;
                    continue;
                }
                let prev = &candidates[k - 1];
                for (p, &sp) in score[k - 1].iter().enumerate() {
                    let broken = match (prev.get(p), cands.get(c)) {
                        (Some(a), Some(d)) => !self.keeps(k - 1, a.px, d.px),
                        _ => false,
                    };
                    let v = sp + unary - if broken { BREAK_COST } else { 0.0 };
                    if v > s[c] {
                        s[c] = v;
                        b[c] = p;
                    }
                }
            }
            score.push(s);
            back.push(b);
        }
        let Some(last) = score.last() else {
            return Vec::new();
        };
        let mut c = (0..last.len()).fold(0, |best, i| if last[i] > last[best] { i } else { best });
        let mut out = vec![None; candidates.len()];
        for k in (0..candidates.len()).rev() {
            out[k] = (c < candidates[k].len()).then_some(c);
            c = back[k][c];
        }
        out
    }
}

/// The `n` highest local maxima (3 x 3, ties to the first in row order) of
/// a `w x h` heatmap at or above 0.01, as `(row, column, value)`, highest
/// first.
pub(crate) fn local_peaks(heat: &[f32], w: usize, h: usize, n: usize) -> Vec<(usize, usize, f32)> {
    let mut out = Vec::new();
    for i in 0..h {
        for j in 0..w {
            let v = heat[i * w + j];
            // NaN is no peak.
            if v.is_nan() || v < MIN_PEAK {
                continue;
            }
            let mut top = true;
            'n: for di in -1i64..=1 {
                for dj in -1i64..=1 {
                    let (a, b) = (i as i64 + di, j as i64 + dj);
                    if (di, dj) == (0, 0) || a < 0 || b < 0 || a >= h as i64 || b >= w as i64 {
                        continue;
                    }
                    let o = heat[a as usize * w + b as usize];
                    // An equal neighbour earlier in row order takes the peak.
                    if o > v || (o == v && (di, dj) < (0, 0)) {
                        top = false;
                        break 'n;
                    }
                }
            }
            if top {
                out.push((i, j, v));
            }
        }
    }
    out.sort_by(|a, b| b.2.total_cmp(&a.2));
    out.truncate(n);
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    fn det(x: f64, y: f64, c: f64) -> Detection {
        Detection {
            px: [x, y],
            confidence: c,
        }
    }

    /// Three keypoints 50 px apart along x.
    fn chain() -> KeypointChain {
        let labels: Vec<Vec<Option<[f64; 2]>>> = vec![
            vec![Some([0.0, 0.0]), Some([50.0, 0.0]), Some([100.0, 0.0])],
            vec![Some([0.0, 10.0]), Some([0.0, 61.0]), None],
        ];
        KeypointChain::fit(labels.iter().map(Vec::as_slice), 3, 10.0, 7).unwrap()
    }

    #[test]
    fn fitting_takes_each_pairs_range_where_both_were_seen() {
        let c = chain();
        assert_eq!(c.lengths_px, vec![Some([50.0, 51.0]), Some([50.0, 50.0])]);
        assert_eq!(c.n_images, 2);
        assert!(c.check(3, 7).is_ok());
        assert!(c.check(3, 8).unwrap_err().contains("0000000000000007"));
        assert!(c.check(4, 7).is_err());
        let short: Vec<Vec<Option<[f64; 2]>>> = vec![vec![None, None]];
        assert!(KeypointChain::fit(short.iter().map(Vec::as_slice), 3, 10.0, 7).is_err());
        let nan: Vec<Vec<Option<[f64; 2]>>> = vec![vec![Some([f64::NAN, 0.0]), None, None]];
        assert!(KeypointChain::fit(nan.iter().map(Vec::as_slice), 3, 10.0, 7).is_err());
    }

    #[test]
    fn a_confident_peak_off_the_chain_gives_way_to_a_lower_one_on_it() {
        let c = chain();
        // Keypoint 1's highest peak is 150 px off; its second is in place.
        let cands = vec![
            vec![det(0.0, 0.0, 0.9)],
            vec![det(200.0, 0.0, 0.8), det(51.0, 1.0, 0.3)],
            vec![det(100.0, 0.0, 0.9)],
        ];
        assert_eq!(c.choose(&cands), vec![Some(0), Some(1), Some(0)]);
        // Peaks that keep the chain are left alone, the highest first.
        let ok = vec![
            vec![det(0.0, 0.0, 0.9)],
            vec![det(50.0, 0.0, 0.8), det(45.0, 3.0, 0.7)],
            vec![det(100.0, 0.0, 0.9)],
        ];
        assert_eq!(c.choose(&ok), vec![Some(0), Some(0), Some(0)]);
        // Nothing on the chain: missing, not misplaced; the rest stand.
        let lost = vec![
            vec![det(0.0, 0.0, 0.9)],
            vec![det(200.0, 0.0, 0.8)],
            vec![det(100.0, 0.0, 0.9)],
        ];
        assert_eq!(c.choose(&lost), vec![Some(0), None, Some(0)]);
        // No peaks at all.
        assert_eq!(
            c.choose(&[vec![], vec![det(50.0, 0.0, 0.5)], vec![]]),
            vec![None, Some(0), None]
        );
    }

    #[test]
    fn local_peaks_are_the_highest_maxima_first() {
        // 5 x 3: maxima at (0, 0) = 0.5 and (2, 4) = 0.9; a plateau of
        // two equal cells at (1, 2)-(1, 3) counts once.
        let mut heat = vec![0.0f32; 15];
        heat[0] = 0.5;
        heat[5 + 2] = 0.3;
        heat[5 + 3] = 0.3;
        heat[10 + 4] = 0.9;
        let p = local_peaks(&heat, 5, 3, 8);
        assert_eq!(p, vec![(2, 4, 0.9), (0, 0, 0.5), (1, 2, 0.3)]);
        assert_eq!(local_peaks(&heat, 5, 3, 1), vec![(2, 4, 0.9)]);
        assert!(local_peaks(&[f32::NAN; 4], 2, 2, 8).is_empty());
    }
}
