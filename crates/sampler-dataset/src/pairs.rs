//! Training pairs for the learned distance: consecutive frames, whose joint
//! displacement is the commanded velocity times the frame period, and
//! chained pairs (first and last frame of a window of one run), whose
//! displacement is the sum over the window. With [`Labels::Executed`] the
//! displacements are the recorded joint angles' differences instead (an
//! arm with encoders during collection): no label noise from lag, rate
//! limits or drift.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::{Dataset, DatasetError};

/// Where the pairs' joint displacements come from.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Labels {
    /// The commanded velocities (as the authors train): all an arm without
    /// encoders has; they carry the arm's lag, rate limiting and drift as
    /// label noise ([`crate::LabelNoise`]).
    #[default]
    Commanded,
    /// The recorded joint angles' differences (an arm whose encoders were
    /// read during collection; runs still never read them).
    Executed,
}

impl std::str::FromStr for Labels {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "commanded" => Ok(Self::Commanded),
            "executed" => Ok(Self::Executed),
            other => Err(format!("unknown labels {other:?}: commanded or executed")),
        }
    }
}

impl std::fmt::Display for Labels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Commanded => "commanded",
            Self::Executed => "executed",
        })
    }
}

/// Which pairs to generate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairConfig {
    /// Include every consecutive pair.
    pub consecutive: bool,
    /// Chained pairs drawn per frame.
    pub chains_per_frame: usize,
    /// Longest chain, in frame periods (>= 2). Chain lengths are drawn
    /// log-uniformly from 2 to this, so pairs cover every scale of motion.
    pub max_chain_steps: usize,
    /// Also add each pair reversed, with the displacement negated.
    pub reversed: bool,
    /// Seed of the chain-length draws.
    pub seed: u64,
    /// Where the displacements come from.
    #[serde(default)]
    pub labels: Labels,
}

impl Default for PairConfig {
    fn default() -> Self {
        Self {
            consecutive: true,
            chains_per_frame: 3,
            max_chain_steps: 20_000,
            reversed: true,
            seed: 42,
            labels: Labels::Commanded,
        }
    }
}

/// A training example: two frames and the joint displacement between them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingPair {
    /// Index of the first frame.
    pub from: usize,
    /// Index of the second frame.
    pub to: usize,
    /// Joint displacement from `from` to `to`, rad (moving joints).
    pub displacement_rad: Vec<f64>,
}

/// The executed displacement of the joints `moving` from frame `a` to
/// frame `b`, from their recorded joint angles; `None` when either lacks
/// them (or one of those joints).
pub(crate) fn executed_displacement(
    a: &crate::Frame,
    b: &crate::Frame,
    moving: &[usize],
) -> Option<Vec<f64>> {
    let (a, b) = (a.joints_rad.as_ref()?, b.joints_rad.as_ref()?);
    moving
        .iter()
        .map(|&m| Some(b.as_slice().get(m)? - a.as_slice().get(m)?))
        .collect()
}

/// The first kept frame at least `len` periods after frame `i`, when it
/// lies within `2 len` periods (a chain may span dropped frames).
fn chain_end(frames: &[crate::Frame], i: usize, len: u64) -> Option<usize> {
    let target = frames[i].step + len;
    let j = i + frames[i..].partition_point(|f| f.step < target);
    (frames.get(j)?.step - frames[i].step <= 2 * len).then_some(j)
}

/// A chain from frame `i` to the first kept frame at least `len` periods
/// later, by the recorded commanded displacements (spans dropped frames).
fn commanded_chain(frames: &[crate::Frame], i: usize, len: u64) -> Option<TrainingPair> {
    let a = frames[i].commanded_rad.as_ref()?;
    let j = chain_end(frames, i, len)?;
    let b = frames[j].commanded_rad.as_ref()?;
    Some(TrainingPair {
        from: i,
        to: j,
        displacement_rad: b
            .as_slice()
            .iter()
            .zip(a.as_slice())
            .map(|(b, a)| b - a)
            .collect(),
    })
}

/// Generates training pairs, in a deterministic order for a given seed.
///
/// # Errors
/// [`DatasetError::Invalid`] when the dataset has no recorded velocities,
/// or the configuration asks for chains shorter than 2 steps.
pub fn training_pairs(ds: &Dataset, cfg: &PairConfig) -> Result<Vec<TrainingPair>, DatasetError> {
    if cfg.chains_per_frame > 0 && cfg.max_chain_steps < 2 {
        return Err(DatasetError::invalid(
            "pair config",
            format!(
                "max_chain_steps = {} must be at least 2",
                cfg.max_chain_steps
            ),
        ));
    }
    let frames = ds.frames();
    let period = ds.meta().frame_period_secs;
    let moving = &ds.meta().moving_joints;
    let n_joints = moving.len();
    let executed = |i: usize, j: usize| executed_displacement(&frames[i], &frames[j], moving);
    if cfg.labels == Labels::Executed
        && let Some(i) = (0..frames.len()).find(|&i| executed(i, i).is_none())
    {
        return Err(DatasetError::invalid(
            "dataset",
            format!(
                "frame {i} has no joint angles of its moving joints: executed labels need an arm whose encoders were read during collection (train on the commanded labels)"
            ),
        ));
    }
    // step[i] = displacement from frame i to i + 1 when both are one run.
    let mut step: Vec<Option<Vec<f64>>> = Vec::with_capacity(frames.len());
    for (i, f) in frames.iter().enumerate() {
        let next_same_run = frames.get(i + 1).is_some_and(|n| n.run == f.run);
        step.push(match (cfg.labels, &f.velocities_rad_s, next_same_run) {
            (_, _, false) | (Labels::Commanded, None, _) => None,
            (Labels::Commanded, Some(v), true) => {
                Some(v.as_slice().iter().map(|v| v * period).collect())
            }
            (Labels::Executed, _, true) => executed(i, i + 1),
        });
    }
    if step.iter().all(Option::is_none) {
        return Err(DatasetError::invalid(
            "dataset",
            "no two consecutive frames with recorded velocities: this dataset cannot make training pairs",
        ));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut pairs = Vec::new();
    for i in 0..frames.len() {
        if step[i].is_none() {
            continue;
        }
        if cfg.consecutive {
            pairs.push(TrainingPair {
                from: i,
                to: i + 1,
                displacement_rad: step[i].clone().expect("checked above"),
            });
        }
        for _ in 0..cfg.chains_per_frame {
            let log_len = rng.random_range((2.0f64).ln()..=(cfg.max_chain_steps as f64).ln());
            let len = (log_len.exp().round() as usize).clamp(2, cfg.max_chain_steps);
            let chain = match cfg.labels {
                Labels::Commanded => commanded_chain(frames, i, len as u64),
                Labels::Executed => chain_end(frames, i, len as u64).and_then(|j| {
                    executed(i, j).map(|d| TrainingPair {
                        from: i,
                        to: j,
                        displacement_rad: d,
                    })
                }),
            };
            if let Some(pair) = chain {
                pairs.push(pair);
                continue;
            }
            let mut sum = vec![0.0; n_joints];
            let mut end = i;
            while end < i + len {
                match &step[end] {
                    Some(d) => sum.iter_mut().zip(d).for_each(|(s, d)| *s += d),
                    None => break,
                }
                end += 1;
            }
            if end >= i + 2 {
                pairs.push(TrainingPair {
                    from: i,
                    to: end,
                    displacement_rad: sum,
                });
            }
        }
    }
    if cfg.reversed {
        let reversed: Vec<TrainingPair> = pairs
            .iter()
            .map(|p| TrainingPair {
                from: p.to,
                to: p.from,
                displacement_rad: p.displacement_rad.iter().map(|d| -d).collect(),
            })
            .collect();
        pairs.extend(reversed);
    }
    Ok(pairs)
}

/// Lays pairs out as a network's training rows: `inputs` holds, per pair,
/// the `from` state then the `to` state (`4N` values, raw pixels) and
/// `targets` the displacement (`J` values, radians).
pub fn flatten_pairs(ds: &Dataset, pairs: &[TrainingPair]) -> (Vec<f32>, Vec<f32>) {
    let frames = ds.frames();
    let width = 4 * ds.meta().n_keypoints;
    let n_joints = ds.meta().moving_joints.len();
    let mut inputs = Vec::with_capacity(pairs.len() * width);
    let mut targets = Vec::with_capacity(pairs.len() * n_joints);
    for p in pairs {
        let (a, b) = (&frames[p.from].keypoints, &frames[p.to].keypoints);
        inputs.extend(a.as_flat().iter().chain(b.as_flat()).map(|&v| v as f32));
        targets.extend(p.displacement_rad.iter().map(|&v| v as f32));
    }
    (inputs, targets)
}
