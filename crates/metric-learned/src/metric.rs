//! [`LearnedMetric`]: a TorchScript model as a [`Metric`].

use std::path::{Path, PathBuf};

use tch::{CModule, Kind, Tensor};

use kspace_types::{AsImageState, ImageState, Metric, MetricError, fnv1a64};

use crate::LearnedError;

/// Rows per forward pass: large enough to amortise the call, small enough
/// for the activations to stay in cache (measured fastest on 2 cores).
pub(crate) const BATCH_ROWS: usize = 2_048;

/// The learned distance: `||NN(from, to)||_2`, the norm of the predicted
/// joint displacement (radians) from one image state to another.
///
/// The model takes `[B, 4N]` raw pixel coordinates (`from` then `to`, each
/// `x0, y0, x1, y1, ...`) and returns `[B, J]` joint displacements.
pub struct LearnedMetric {
    module: CModule,
    n_keypoints: usize,
    n_joints: usize,
    checksum: u64,
    path: PathBuf,
}

impl std::fmt::Debug for LearnedMetric {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LearnedMetric")
            .field("path", &self.path)
            .field("n_keypoints", &self.n_keypoints)
            .field("n_joints", &self.n_joints)
            .finish_non_exhaustive()
    }
}

impl LearnedMetric {
    /// Loads a TorchScript model and checks that it takes states of
    /// `n_keypoints` keypoints.
    ///
    /// # Errors
    /// [`LearnedError::Load`] for a missing or unreadable file,
    /// [`LearnedError::Signature`] when the model rejects `[B, 4N]` inputs
    /// or does not return a finite `[B, J]` tensor.
    pub fn load(path: &Path, n_keypoints: usize) -> Result<Self, LearnedError> {
        let load_err = |reason: String| LearnedError::Load {
            path: path.to_owned(),
            reason,
        };
        let bytes = std::fs::read(path).map_err(|e| load_err(e.to_string()))?;
        let mut module = CModule::load_data(&mut std::io::Cursor::new(&bytes))
            .map_err(|e| load_err(first_line(&e.to_string())))?;
        module.set_eval();
        let width = 4 * n_keypoints;
        let probe = Tensor::zeros([2, width as i64], (Kind::Float, tch::Device::Cpu));
        let sig = |reason: String| LearnedError::Signature {
            path: path.to_owned(),
            reason,
        };
        let out = tch::no_grad(|| module.forward_ts(&[probe])).map_err(|e| {
            sig(format!(
                "the model does not accept [B, {width}] inputs (two states of {n_keypoints} keypoints): {}",
                first_line(&e.to_string())
            ))
        })?;
        let size = out.size();
        if size.len() != 2 || size[0] != 2 || size[1] < 1 {
            return Err(sig(format!(
                "the model returned shape {size:?} for a [2, {width}] input, expected [2, J]"
            )));
        }
        Ok(Self {
            module,
            n_keypoints,
            n_joints: size[1] as usize,
            checksum: fnv1a64(&bytes),
            path: path.to_owned(),
        })
    }

    /// Keypoints per state the model takes.
    pub fn n_keypoints(&self) -> usize {
        self.n_keypoints
    }

    /// Joints it predicts.
    pub fn n_joints(&self) -> usize {
        self.n_joints
    }

    /// FNV-1a 64 of the model file, stored in roadmaps built with it.
    pub fn checksum(&self) -> u64 {
        self.checksum
    }

    pub(crate) fn check(&self, s: &ImageState) -> Result<(), LearnedError> {
        if s.n_keypoints() == self.n_keypoints {
            Ok(())
        } else {
            Err(LearnedError::KeypointCountMismatch {
                expected: self.n_keypoints,
                found: s.n_keypoints(),
            })
        }
    }

    /// Runs the model on `rows` input rows of width 4N; returns `rows x J`.
    pub(crate) fn run(&self, inputs: &[f32]) -> Result<Vec<f32>, LearnedError> {
        let width = 4 * self.n_keypoints;
        let n_rows = inputs.len() / width;
        let mut out = Vec::with_capacity(n_rows * self.n_joints);
        for chunk in inputs.chunks(BATCH_ROWS * width) {
            let rows = (chunk.len() / width) as i64;
            let x = Tensor::from_slice(chunk).view([rows, width as i64]);
            let y = tch::no_grad(|| self.module.forward_ts(&[x]))?;
            let y = y.to_kind(Kind::Float).contiguous().view([-1]);
            let v = Vec::<f32>::try_from(&y).map_err(|e| LearnedError::Inference(e.to_string()))?;
            if v.len() != rows as usize * self.n_joints {
                return Err(LearnedError::Inference(format!(
                    "model returned {} values for {rows} rows of {} joints",
                    v.len(),
                    self.n_joints
                )));
            }
            out.extend_from_slice(&v);
        }
        if let Some(bad) = out.iter().find(|v| !v.is_finite()) {
            return Err(LearnedError::Inference(format!(
                "model returned a non-finite value {bad}"
            )));
        }
        Ok(out)
    }

    /// Predicted joint displacements for each `(from, to)` pair, radians.
    ///
    /// # Errors
    /// [`LearnedError::KeypointCountMismatch`], [`LearnedError::Inference`].
    pub fn predict(
        &self,
        pairs: &[(&ImageState, &ImageState)],
    ) -> Result<Vec<Vec<f64>>, LearnedError> {
        let mut inputs = Vec::with_capacity(pairs.len() * 4 * self.n_keypoints);
        for (a, b) in pairs {
            self.check(a)?;
            self.check(b)?;
            push_pair(&mut inputs, a, b);
        }
        let out = self.run(&inputs)?;
        Ok(out
            .chunks_exact(self.n_joints)
            .map(|r| r.iter().map(|&v| f64::from(v)).collect())
            .collect())
    }

    /// Distances for rows already laid out as model inputs.
    pub(crate) fn distances_of_rows(&self, inputs: &[f32]) -> Result<Vec<f64>, LearnedError> {
        let out = self.run(inputs)?;
        Ok(out
            .chunks_exact(self.n_joints)
            .map(|r| {
                r.iter()
                    .map(|&v| f64::from(v) * f64::from(v))
                    .sum::<f64>()
                    .sqrt()
            })
            .collect())
    }
}

/// Appends one input row: `from` then `to`, as f32.
pub(crate) fn push_pair(inputs: &mut Vec<f32>, from: &ImageState, to: &ImageState) {
    inputs.extend(from.as_flat().iter().chain(to.as_flat()).map(|&v| v as f32));
}

fn first_line(s: &str) -> String {
    s.lines().next().unwrap_or_default().to_owned()
}

fn metric_err(e: LearnedError) -> MetricError {
    MetricError::new("learned", e)
}

impl<S: AsImageState> Metric<S> for LearnedMetric {
    fn name(&self) -> &str {
        "learned"
    }

    fn is_symmetric(&self) -> bool {
        false
    }

    fn is_true_metric(&self) -> bool {
        false
    }

    fn distance(&self, from: &S, to: &S) -> Result<f64, MetricError> {
        let d = self
            .predict(&[(from.image_state(), to.image_state())])
            .map_err(metric_err)?;
        Ok(d[0].iter().map(|v| v * v).sum::<f64>().sqrt())
    }

    fn distances_from(&self, from: &S, to: &[S]) -> Result<Vec<f64>, MetricError> {
        let a = from.image_state();
        self.check(a).map_err(metric_err)?;
        let mut inputs = Vec::with_capacity(to.len() * 4 * self.n_keypoints);
        for t in to {
            self.check(t.image_state()).map_err(metric_err)?;
            push_pair(&mut inputs, a, t.image_state());
        }
        self.distances_of_rows(&inputs).map_err(metric_err)
    }

    fn distances_to(&self, from: &[S], to: &S) -> Result<Vec<f64>, MetricError> {
        let b = to.image_state();
        self.check(b).map_err(metric_err)?;
        let mut inputs = Vec::with_capacity(from.len() * 4 * self.n_keypoints);
        for f in from {
            self.check(f.image_state()).map_err(metric_err)?;
            push_pair(&mut inputs, f.image_state(), b);
        }
        self.distances_of_rows(&inputs).map_err(metric_err)
    }
}
