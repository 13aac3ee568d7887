//! The model card beside a trained model: what it was trained on and how,
//! how it scored, and the checksum that ties it to its weights.

use super::*;

/// The model card written next to a model: where it came from and how good it is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ModelCard {
    /// Always "kspace-learned-distance".
    pub format: String,
    /// The TorchScript file.
    pub model_file: String,
    /// FNV-1a 64 of the model file, hex.
    pub model_checksum: String,
    /// Checksum of the training dataset, hex.
    pub dataset_checksum: String,
    /// Keypoints per state.
    pub n_keypoints: usize,
    /// Model input width (4N).
    pub input_width: usize,
    /// Joints predicted.
    pub n_joints: usize,
    /// Hyper-parameters.
    pub config: TrainConfig,
    /// Where the training labels came from: `commanded` (the commanded
    /// velocities; a card without the field) or `executed` (the joint
    /// angles recorded in collection).
    #[serde(default)]
    pub labels: sampler_dataset::Labels,
    /// Results.
    pub report: TrainReport,
    /// libtorch's threads in training: another count sums in another
    /// order and trains another model (0 on a card from before it was
    /// written down).
    #[serde(default)]
    pub threads: usize,
    /// The CPU kernels of the training ([`cpu_kernels`]; empty on a card
    /// from before it was written down).
    #[serde(default)]
    pub cpu_kernels: String,
}

/// The CPU kernels this process runs, as `ATEN_CPU_CAPABILITY` and
/// `MKL_CBWR` say ([`crate::pin_cpu_kernels`]): "aten=avx2 mkl=AVX2", a
/// part `unset` where the processor chooses.
pub fn cpu_kernels() -> String {
    crate::PINNED_KERNELS
        .iter()
        .zip(["aten", "mkl"])
        .map(|((var, _), short)| {
            let v = std::env::var(var).unwrap_or_else(|_| "unset".into());
            format!("{short}={v}")
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// How a training set was split into training, validation and test pairs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum SplitBy {
    /// Not recorded (a card from before splits were written down).
    #[default]
    Unknown,
    /// Pairs drawn at random (a set without its frames).
    Pairs,
    /// Blocks of this many recorded frames, a pair whose frames lie in
    /// blocks of different splits left out ([`split_by_frames`]).
    FrameBlocks {
        /// Frames a block.
        block_frames: usize,
    },
}

impl SplitBy {
    /// Whether held-out frames were kept out of training (frame blocks).
    pub fn by_frames(self) -> bool {
        matches!(self, Self::FrameBlocks { .. })
    }
}

impl std::fmt::Display for SplitBy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Unknown => Ok(()),
            Self::Pairs => f.write_str("pairs"),
            Self::FrameBlocks { block_frames } => write!(f, "frame blocks of {block_frames}"),
        }
    }
}

impl std::str::FromStr for SplitBy {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "" => Ok(Self::Unknown),
            "pairs" => Ok(Self::Pairs),
            _ => s
                .strip_prefix("frame blocks of ")
                .and_then(|n| n.parse().ok())
                .map(|block_frames| Self::FrameBlocks { block_frames })
                .ok_or_else(|| format!("unknown split {s:?}: \"pairs\" or \"frame blocks of N\"")),
        }
    }
}

// On disk a split is the words it displays as (cards stay as they were).
impl Serialize for SplitBy {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> Deserialize<'de> for SplitBy {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        String::deserialize(d)?
            .parse()
            .map_err(serde::de::Error::custom)
    }
}

impl schemars::JsonSchema for SplitBy {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "SplitBy".into()
    }

    fn json_schema(generator: &mut schemars::SchemaGenerator) -> schemars::Schema {
        let mut schema = String::json_schema(generator);
        schema.insert(
            "description".into(),
            "\"pairs\", \"frame blocks of N\", or empty (not recorded)".into(),
        );
        schema
    }
}

/// The `format` every model card carries.
pub const MODEL_CARD_FORMAT: &str = "kspace-learned-distance";

impl ModelCard {
    /// The card of a model just trained and loaded: its checksum, keypoint,
    /// input and joint counts come from `metric`, so they match it.
    pub fn describe(
        model: &Path,
        metric: &crate::LearnedMetric,
        dataset_checksum: u64,
        config: TrainConfig,
        report: TrainReport,
    ) -> Self {
        Self {
            format: MODEL_CARD_FORMAT.into(),
            model_file: model
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default(),
            model_checksum: format!("{:016x}", metric.checksum()),
            dataset_checksum: format!("{dataset_checksum:016x}"),
            n_keypoints: metric.n_keypoints(),
            input_width: 4 * metric.n_keypoints(),
            n_joints: metric.n_joints(),
            config,
            labels: sampler_dataset::Labels::Commanded,
            report,
            threads: usize::try_from(tch::get_num_threads()).unwrap_or(0),
            cpu_kernels: cpu_kernels(),
        }
    }

    /// Checks a loaded model against this card (read from `card_path`):
    /// the file's checksum, keypoints per state, input width and joints.
    ///
    /// # Errors
    /// [`LearnedError::Signature`] naming the first difference.
    pub fn check(
        &self,
        card_path: &Path,
        metric: &crate::LearnedMetric,
    ) -> Result<(), LearnedError> {
        let differs = |reason: String| {
            Err(LearnedError::Signature {
                path: card_path.to_owned(),
                reason,
            })
        };
        self.check_checksum(card_path, metric.checksum())?;
        if self.n_keypoints != metric.n_keypoints() {
            return differs(format!(
                "the card says the model takes states of {} keypoints, {} were asked",
                self.n_keypoints,
                metric.n_keypoints()
            ));
        }
        if self.n_joints != metric.n_joints() {
            return differs(format!(
                "the card says the model predicts {} joints, it returns {}",
                self.n_joints,
                metric.n_joints()
            ));
        }
        Ok(())
    }

    /// Checks a model file's checksum against this card's.
    ///
    /// # Errors
    /// [`LearnedError::Signature`] when they differ.
    pub fn check_checksum(&self, card_path: &Path, checksum: u64) -> Result<(), LearnedError> {
        let actual = format!("{checksum:016x}");
        if self.model_checksum.eq_ignore_ascii_case(&actual) {
            return Ok(());
        }
        Err(LearnedError::Signature {
            path: card_path.to_owned(),
            reason: format!(
                "the model's checksum is {actual}, its card says {}: the model changed after its card was written \
                 (libtorch does not verify its archive, so a damaged file would load), or the card is another model's",
                self.model_checksum
            ),
        })
    }

    /// Writes the card as pretty JSON.
    ///
    /// # Errors
    /// [`LearnedError::Write`].
    pub fn write(&self, path: &Path) -> Result<(), LearnedError> {
        let text = serde_json::to_string_pretty(self).expect("a model card always serialises");
        kspace_types::container::write_atomic(path, text.as_bytes()).map_err(|e| {
            LearnedError::Write {
                path: path.to_owned(),
                reason: e.to_string(),
            }
        })
    }

    /// Reads a card.
    ///
    /// # Errors
    /// [`LearnedError::Load`] for a missing or malformed file.
    pub fn read(path: &Path) -> Result<Self, LearnedError> {
        let err = |reason: String| LearnedError::Load {
            path: path.to_owned(),
            reason,
        };
        let text =
            kspace_types::input::read_bounded(path, kspace_types::input::limits::SMALL_JSON_BYTES)
                .map_err(|e| err(e.to_string()))?;
        let card: Self = serde_json::from_slice(&text).map_err(|e| err(e.to_string()))?;
        if card.format != MODEL_CARD_FORMAT {
            return Err(err(format!(
                "format is {:?}, expected {MODEL_CARD_FORMAT:?}",
                card.format
            )));
        }
        if card.model_checksum.len() != 16 || u64::from_str_radix(&card.model_checksum, 16).is_err()
        {
            return Err(err(format!(
                "model_checksum {:?} is not 16 hexadecimal digits",
                card.model_checksum
            )));
        }
        if !(2..=kspace_types::MAX_KEYPOINTS).contains(&card.n_keypoints)
            || card.input_width != 4 * card.n_keypoints
            || card.n_joints == 0
        {
            return Err(err(format!(
                "{} keypoints, input width {} and {} joints do not fit together (the width is 4 per keypoint)",
                card.n_keypoints, card.input_width, card.n_joints
            )));
        }
        Ok(card)
    }

    /// The card's path for a model path: `model.pt` -> `model.card.json`.
    pub fn path_for(model: &Path) -> PathBuf {
        model.with_extension("card.json")
    }
}
