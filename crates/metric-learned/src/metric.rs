//! [`LearnedMetric`]: a TorchScript model as a [`Metric`].

use std::path::{Path, PathBuf};

use tch::{CModule, Kind, Tensor};

use kspace_types::{AsImageState, ImageState, Metric, MetricError, fnv1a64};

use crate::folded::{AS_FROM, AS_TO, FirstLayer, FoldedMlp};
use crate::{LearnedError, ModelCard};

/// How a [`LearnedMetric`] runs its model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Inference {
    /// The built-in inference of the folded weights beside the model
    /// (`MODEL.folded.ot`).
    Folded,
    /// The TorchScript model through libtorch.
    TorchScript,
}

impl std::fmt::Display for Inference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Folded => "folded",
            Self::TorchScript => "torchscript",
        })
    }
}

/// Why a probe failed.
enum Probe {
    /// The archive does not load.
    Load(String),
    /// The forward pass failed.
    Forward(String),
}

/// Loads a module from `bytes` and runs it on two plausible rows (two
/// states of keypoints spread over a 640x480 image); returns the module,
/// the output's shape and whether it is finite.
fn probe(bytes: &[u8], n_keypoints: usize) -> Result<(CModule, Vec<i64>, bool), Probe> {
    let mut module = CModule::load_data(&mut std::io::Cursor::new(bytes))
        .map_err(|e| Probe::Load(first_line(&e.to_string())))?;
    module.set_eval();
    let row = |shift: f32| {
        (0..n_keypoints).flat_map(move |k| {
            let t = k as f32 / n_keypoints as f32;
            [200.0 + 250.0 * t + shift, 400.0 - 200.0 * t]
        })
    };
    let rows: Vec<f32> = row(0.0)
        .chain(row(15.0))
        .chain(row(-10.0))
        .chain(row(5.0))
        .collect();
    let input = Tensor::from_slice(&rows).view([2, 4 * n_keypoints as i64]);
    let out = tch::no_grad(|| module.forward_ts(&[input]))
        .map_err(|e| Probe::Forward(first_line(&e.to_string())))?;
    let size = out.size();
    let finite = out.to_kind(Kind::Double).isfinite().all().int64_value(&[]) == 1;
    Ok((module, size, finite))
}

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
    card: Option<ModelCard>,
    /// The built-in inference, when the model's folded weights were found
    /// and agree with it.
    folded: Option<FoldedMlp>,
}

impl std::fmt::Debug for LearnedMetric {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LearnedMetric")
            .field("path", &self.path)
            .field("n_keypoints", &self.n_keypoints)
            .field("n_joints", &self.n_joints)
            .field("inference", &self.inference())
            .finish_non_exhaustive()
    }
}

/// How long a model may take by default to load and answer its first,
/// two-row probe before it is refused as one that never returns (a debug
/// build of a large model on a busy machine takes a few seconds).
pub const PROBE_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(60);

/// Probe threads left running by models that never answered.
static STUCK_PROBES: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// How many models' probe threads are still inside libtorch because the
/// model never answered its probe (each such load was refused).
pub fn stuck_probes() -> usize {
    STUCK_PROBES.load(std::sync::atomic::Ordering::SeqCst)
}

/// Ends the process with `code`, safely even after a model that never
/// answered: standard output and error are flushed, then, when a probe
/// thread is still stuck inside libtorch, the process ends without running
/// libtorch's static destructors (`_exit`), which otherwise tear the
/// interpreter down under that thread and crash the process at exit
/// (SIGSEGV instead of `code`) about one time in twenty. With no stuck
/// probe it is [`std::process::exit`].
// The project's one `unsafe`: std has no `_exit`, and a stuck libtorch
// thread cannot be stopped any other way.
#[allow(unsafe_code)]
pub fn exit(code: i32) -> ! {
    use std::io::Write;
    let _ = std::io::stdout().flush();
    let _ = std::io::stderr().flush();
    if stuck_probes() > 0 {
        // SAFETY: `_exit` ends the process at once; nothing runs after it,
        // and the buffers that matter were flushed above.
        unsafe { libc::_exit(code) }
    }
    std::process::exit(code)
}

/// Why [`on_probe_thread`] has no answer.
#[derive(Debug)]
pub enum ProbeWait {
    /// The thread could not be started.
    Spawn(String),
    /// No answer within the timeout (the thread is counted in
    /// [`stuck_probes`] and left to the process's exit).
    TimedOut,
    /// The thread panicked.
    Panicked,
}

/// Runs `work` (a model's load and first forward pass) on a thread of its
/// own and waits at most `timeout` for its answer, so that a model that
/// never returns is an error instead of a hang. A thread that never
/// answers is counted in [`stuck_probes`]; end the process with [`exit`].
///
/// # Errors
/// [`ProbeWait`]: no thread, no answer in time, or a panic.
pub fn on_probe_thread<T: Send + 'static>(
    name: &str,
    timeout: std::time::Duration,
    work: impl FnOnce() -> T + Send + 'static,
) -> Result<T, ProbeWait> {
    let (tx, rx) = std::sync::mpsc::channel();
    let thread = std::thread::Builder::new()
        .name(name.to_owned())
        .spawn(move || {
            let _ = tx.send(work());
        })
        .map_err(|e| ProbeWait::Spawn(e.to_string()))?;
    match rx.recv_timeout(timeout) {
        Ok(answer) => Ok(answer),
        Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
            STUCK_PROBES.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            Err(ProbeWait::TimedOut)
        }
        Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
            let _ = thread.join();
            Err(ProbeWait::Panicked)
        }
    }
}

/// What [`LearnedMetric::load_with`] does with the model card beside a model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CardPolicy {
    /// Verify the model against its card when there is one (the default).
    #[default]
    VerifyIfPresent,
    /// Refuse a model without a card.
    Require,
    /// Do not read the card.
    Ignore,
}

/// How [`LearnedMetric::load_with`] loads and checks a model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoadOptions {
    /// What to do with the model's card.
    pub card: CardPolicy,
    /// How long loading and the probe may take.
    pub probe_timeout: std::time::Duration,
    /// Run the folded weights beside the model (`MODEL.folded.ot`) when
    /// they belong to it and agree with it (the default); `false` runs the
    /// TorchScript model always.
    pub folded: bool,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self {
            card: CardPolicy::default(),
            probe_timeout: PROBE_TIMEOUT,
            folded: true,
        }
    }
}

/// The most keypoints per state a model may be asked to take (a probe
/// allocates rows of `4N` values; the study's largest datasets use 20).
pub const MAX_MODEL_KEYPOINTS: usize = kspace_types::MAX_KEYPOINTS;

impl LearnedMetric {
    /// Loads a TorchScript model, checks it against its card when one lies
    /// beside it ([`ModelCard::path_for`]), and checks that it takes states
    /// of `n_keypoints` keypoints and answers a probe.
    ///
    /// The card check matters because libtorch does not verify its
    /// archive's CRCs: a byte flipped in a weight loads and silently changes
    /// every distance. With a card, the file's checksum, keypoint count,
    /// input width and joint count must all match it. A model without a
    /// card (one trained in PyTorch, say) loads unverified;
    /// [`LearnedMetric::card`] says which.
    ///
    /// # Errors
    /// [`LearnedError::Load`] for a missing or unreadable file or card,
    /// [`LearnedError::Signature`] when the model does not match its card,
    /// rejects `[B, 4N]` inputs, does not return a finite `[B, J]` tensor,
    /// or does not answer within [`PROBE_TIMEOUT`], or for `n_keypoints` outside
    /// `2..=`[`MAX_MODEL_KEYPOINTS`].
    pub fn load(path: &Path, n_keypoints: usize) -> Result<Self, LearnedError> {
        Self::load_with(path, n_keypoints, &LoadOptions::default())
    }

    /// As [`LearnedMetric::load`] but ignores any card: for a model just
    /// written whose card is yet to be (training writes the card from the
    /// loaded model's checksum), or to inspect a model whose card is wrong.
    ///
    /// # Errors
    /// As [`LearnedMetric::load`], less the card's.
    pub fn load_without_card(path: &Path, n_keypoints: usize) -> Result<Self, LearnedError> {
        let options = LoadOptions {
            card: CardPolicy::Ignore,
            ..LoadOptions::default()
        };
        Self::load_with(path, n_keypoints, &options)
    }

    /// [`LearnedMetric::load`] with a chosen card policy and probe timeout.
    ///
    /// # Errors
    /// As [`LearnedMetric::load`]; with [`CardPolicy::Require`], a model
    /// without a card is a [`LearnedError::Load`].
    pub fn load_with(
        path: &Path,
        n_keypoints: usize,
        options: &LoadOptions,
    ) -> Result<Self, LearnedError> {
        let card_path = ModelCard::path_for(path);
        let card = match options.card {
            CardPolicy::Ignore => None,
            policy => match std::fs::symlink_metadata(&card_path) {
                Ok(_) => Some(ModelCard::read(&card_path)?),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                    if policy == CardPolicy::Require {
                        return Err(LearnedError::Load {
                            path: path.to_owned(),
                            reason: format!(
                                "its card {} is required and does not exist",
                                card_path.display()
                            ),
                        });
                    }
                    None
                }
                Err(e) => {
                    return Err(LearnedError::Load {
                        path: card_path,
                        reason: e.to_string(),
                    });
                }
            },
        };
        let bytes =
            kspace_types::input::read_bounded(path, kspace_types::input::limits::MODEL_BYTES)
                .map_err(|e| LearnedError::Load {
                    path: path.to_owned(),
                    reason: e.to_string(),
                })?;
        let checksum = fnv1a64(&bytes);
        // The checksum first: a damaged archive is named as such, not by
        // whatever libtorch makes of it.
        if let Some(card) = &card {
            card.check_checksum(&card_path, checksum)?;
        }
        let mut metric = Self::probed(path, bytes, checksum, n_keypoints, options.probe_timeout)?;
        if let Some(card) = card {
            card.check(&card_path, &metric)?;
            metric.card = Some(card);
        }
        if options.folded {
            metric.folded = metric.folded_beside();
        }
        Ok(metric)
    }

    /// The model's folded weights, when they lie beside it, belong to it
    /// and give its answers on [`agreement_rows`]; else `None`, with a
    /// warning when a file was there.
    fn folded_beside(&self) -> Option<FoldedMlp> {
        let file = FoldedMlp::path_for(&self.path);
        if std::fs::symlink_metadata(&file).is_err() {
            return None;
        }
        let checked = FoldedMlp::load(&file, self.checksum).and_then(|f| {
            if f.n_in() != 4 * self.n_keypoints || f.n_out() != self.n_joints {
                return Err(format!(
                    "it takes {} inputs and gives {}, the model {} and {}",
                    f.n_in(),
                    f.n_out(),
                    4 * self.n_keypoints,
                    self.n_joints
                ));
            }
            agrees(&f, self.n_keypoints, |rows| {
                self.run_torchscript(rows).map_err(|e| e.to_string())
            })?;
            Ok(f)
        });
        match checked {
            Ok(f) => Some(f),
            Err(why) => {
                tracing::warn!(
                    "{}: not used ({why}); the model runs as TorchScript",
                    file.display()
                );
                None
            }
        }
    }

    /// Where a model's folded weights lie (`MODEL.folded.ot`).
    pub fn folded_path(model: &Path) -> PathBuf {
        FoldedMlp::path_for(model)
    }

    /// How the model is run.
    pub fn inference(&self) -> Inference {
        if self.folded.is_some() {
            Inference::Folded
        } else {
            Inference::TorchScript
        }
    }

    /// Loads and probes the model (`bytes`, whose FNV-1a 64 is
    /// `checksum`), card aside.
    fn probed(
        path: &Path,
        bytes: Vec<u8>,
        checksum: u64,
        n_keypoints: usize,
        timeout: std::time::Duration,
    ) -> Result<Self, LearnedError> {
        let sig = |reason: String| LearnedError::Signature {
            path: path.to_owned(),
            reason,
        };
        if !(2..=MAX_MODEL_KEYPOINTS).contains(&n_keypoints) {
            return Err(sig(format!(
                "{n_keypoints} keypoints per state asked, a model takes 2 to {MAX_MODEL_KEYPOINTS}"
            )));
        }
        let load_err = |reason: String| LearnedError::Load {
            path: path.to_owned(),
            reason,
        };
        let width = 4 * n_keypoints;
        // Loading and the first forward pass run on a thread of their own,
        // so a model that never returns is an error after PROBE_TIMEOUT
        // (its thread is left to the process's exit, counted in
        // `stuck_probes`; see `exit`) instead of a hang.
        let answer = on_probe_thread("model-probe", timeout, move || probe(&bytes, n_keypoints));
        let (module, size, finite) = match answer {
            Ok(Ok(answer)) => answer,
            Ok(Err(Probe::Load(reason))) => return Err(load_err(reason)),
            Ok(Err(Probe::Forward(reason))) => {
                return Err(sig(format!(
                    "the model does not accept [B, {width}] inputs (two states of {n_keypoints} keypoints): {reason}"
                )));
            }
            Err(ProbeWait::TimedOut) => {
                return Err(sig(format!(
                    "the model did not answer a [2, {width}] probe within {:.1} s",
                    timeout.as_secs_f64()
                )));
            }
            Err(ProbeWait::Spawn(e)) => {
                return Err(load_err(format!("cannot start the probe thread: {e}")));
            }
            Err(ProbeWait::Panicked) => {
                return Err(load_err("the model's probe thread panicked".into()));
            }
        };
        if size.len() != 2 || size[0] != 2 || size[1] < 1 || size[1] > 1_000 {
            return Err(sig(format!(
                "the model returned shape {size:?} for a [2, {width}] input, expected [2, J]"
            )));
        }
        if !finite {
            return Err(sig(format!(
                "the model returned a non-finite value for a [2, {width}] probe of two states in a 640x480 image"
            )));
        }
        Ok(Self {
            module,
            n_keypoints,
            n_joints: size[1] as usize,
            checksum,
            path: path.to_owned(),
            card: None,
            folded: None,
        })
    }

    /// The card the model was verified against, `None` when it has none.
    pub fn card(&self) -> Option<&ModelCard> {
        self.card.as_ref()
    }

    /// Keypoints per state the model takes.
    pub fn n_keypoints(&self) -> usize {
        self.n_keypoints
    }

    /// Joints it predicts.
    pub fn n_joints(&self) -> usize {
        self.n_joints
    }

    /// The model file it was loaded from.
    pub fn path(&self) -> &Path {
        &self.path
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
        let out = match &self.folded {
            Some(f) => f.run(inputs, BATCH_ROWS).map_err(LearnedError::Inference)?,
            None => self.run_torchscript(inputs)?,
        };
        finite(out)
    }

    /// [`LearnedMetric::run`] through the TorchScript model.
    fn run_torchscript(&self, inputs: &[f32]) -> Result<Vec<f32>, LearnedError> {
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
        Ok(self.norms(&self.run(inputs)?))
    }

    /// The norm of each `J`-row of the model's output: the distances.
    fn norms(&self, out: &[f32]) -> Vec<f64> {
        out.chunks_exact(self.n_joints)
            .map(|r| {
                r.iter()
                    .map(|&v| f64::from(v) * f64::from(v))
                    .sum::<f64>()
                    .sqrt()
            })
            .collect()
    }
}

impl LearnedMetric {
    /// The distance of each pair, laid out `block_passes` forward passes
    /// ([`BATCH_ROWS`] rows each) at a time: memory stays bounded however
    /// many pairs there are, and since blocks are whole forward passes,
    /// every pass sees the rows it would see with all of them at once (the
    /// same distances for any `block_passes`).
    pub(crate) fn distances_streamed<'s>(
        &self,
        pairs: impl IntoIterator<Item = (&'s ImageState, &'s ImageState)>,
        block_passes: usize,
    ) -> Result<Vec<f64>, LearnedError> {
        let width = 4 * self.n_keypoints;
        let flush_rows = block_passes.max(1) * BATCH_ROWS;
        let pairs = pairs.into_iter();
        let mut d = Vec::with_capacity(pairs.size_hint().0);
        let mut inputs = Vec::with_capacity((flush_rows + 1) * width);
        for (from, to) in pairs {
            push_pair(&mut inputs, from, to);
            if inputs.len() >= flush_rows * width {
                d.extend(self.distances_of_rows(&inputs)?);
                inputs.clear();
            }
        }
        d.extend(self.distances_of_rows(&inputs)?);
        Ok(d)
    }

    /// The distance of each pair of `states` by index, laid out as
    /// [`LearnedMetric::distances_streamed`] lays them out, the same
    /// distances for any `block_passes`. Through the folded weights, each
    /// state's share of the first layer is computed once a call (as a
    /// `to`) or once a block ([`FoldedMlp::first_layer`],
    /// [`LearnedMetric::indexed_through`]) and each pair's first layer is
    /// then the sum of two shares (the 36-wide product and its ReLU took about
    /// an eighth of the network's time on the demo's model; the sum takes
    /// a third of that).
    pub(crate) fn distances_indexed<I>(
        &self,
        states: &[&ImageState],
        pairs: I,
        block_passes: usize,
    ) -> Result<Vec<f64>, LearnedError>
    where
        I: IntoIterator<Item = (usize, usize)>,
        I::IntoIter: Clone,
    {
        let Some(f) = &self.folded else {
            let pairs = pairs
                .into_iter()
                .map(|(a, b)| match (states.get(a), states.get(b)) {
                    (Some(&from), Some(&to)) => Ok((from, to)),
                    _ => Err(outside(a, b, states.len())),
                })
                .collect::<Result<Vec<_>, _>>()?;
            return self.distances_streamed(pairs, block_passes);
        };
        self.indexed_through(f, states, pairs, block_passes, false)
    }

    /// [`LearnedMetric::distances_indexed`] screened in bfloat16 through
    /// the folded weights ([`crate::LearnedScreenedKnn`]; the first layer,
    /// the float32 search's own); `None` for a model without them.
    pub(crate) fn screen_indexed<I>(
        &self,
        states: &[&ImageState],
        pairs: I,
        block_passes: usize,
    ) -> Option<Result<Vec<f64>, LearnedError>>
    where
        I: IntoIterator<Item = (usize, usize)>,
        I::IntoIter: Clone,
    {
        let f = self.folded.as_ref()?;
        Some(self.indexed_through(f, states, pairs, block_passes, true))
    }

    /// Pairs by index through the folded weights `f`, a block of
    /// `block_passes` forward passes at a time. Over more than one block,
    /// the `to` shares of every state some pair takes as its `to` are
    /// computed once, before the first block, when they and room for the
    /// most sources a block has fit [`TO_TABLE_BYTES`]; each block then
    /// computes only its sources' `from` shares, into that room. Otherwise
    /// a block computes every share its pairs take. A share does not
    /// depend on the states beside it ([`FoldedMlp::first_layer`]), so both
    /// give the same distances.
    ///
    /// The callers' pairs come grouped by source (a node's candidates, a
    /// node's row), and at 295,247 nodes a block's `to`s come from all
    /// over the table: computed again by every block, they were close to
    /// a share a pair, and the fast roadmap took 100.8 s (32.3 s with the
    /// table, the same roadmap).
    fn indexed_through<I>(
        &self,
        f: &FoldedMlp,
        states: &[&ImageState],
        pairs: I,
        block_passes: usize,
        screen: bool,
    ) -> Result<Vec<f64>, LearnedError>
    where
        I: IntoIterator<Item = (usize, usize)>,
        I::IntoIter: Clone,
    {
        let flush_rows = block_passes.max(1) * BATCH_ROWS;
        let pairs = pairs.into_iter();
        // A first pass: the pairs are in range, which states are a `to`,
        // and the most sources a block has.
        let mut is_to = vec![false; states.len()];
        let mut source_block = vec![usize::MAX; states.len()];
        let (mut count, mut sources, mut most_sources) = (0usize, 0usize, 0usize);
        for (a, b) in pairs.clone() {
            if a >= states.len() || b >= states.len() {
                return Err(outside(a, b, states.len()));
            }
            if count % flush_rows == 0 {
                sources = 0;
            }
            if source_block[a] != count / flush_rows {
                source_block[a] = count / flush_rows;
                sources += 1;
                most_sources = most_sources.max(sources);
            }
            is_to[b] = true;
            count += 1;
        }
        drop(source_block);
        let tos = is_to.iter().filter(|&&t| t).count();
        let mut every_to = if count > flush_rows
            && FirstLayer::bytes(tos + most_sources, f.first_width()) <= TO_TABLE_BYTES
        {
            let mut flat = Vec::with_capacity(states.len() * 2 * self.n_keypoints);
            for s in states {
                flat.extend(s.as_flat().iter().map(|&v| v as f32));
            }
            let sides: Vec<u8> = is_to.iter().map(|&t| if t { AS_TO } else { 0 }).collect();
            Some(
                f.first_layer_with_room(&flat, &sides, most_sources)
                    .map_err(LearnedError::Inference)?,
            )
        } else {
            None
        };
        drop(is_to);
        let global_tos = every_to.is_some();
        let mut d = Vec::with_capacity(count);
        // This block's states: `local[i]` is state `i`'s row in it.
        let mut local = vec![u32::MAX; states.len()];
        let mut members: Vec<usize> = Vec::new();
        // The shares each member needs (`folded::AS_FROM`, `AS_TO`).
        let mut sides: Vec<u8> = Vec::new();
        let mut block: Vec<(usize, usize)> = Vec::with_capacity(flush_rows.min(count));
        let mut flat: Vec<f32> = Vec::new();
        let mut run = |members: &mut Vec<usize>,
                       sides: &mut Vec<u8>,
                       block: &mut Vec<(usize, usize)>,
                       local: &mut [u32]|
         -> Result<(), LearnedError> {
            if block.is_empty() {
                return Ok(());
            }
            flat.clear();
            for &m in members.iter() {
                flat.extend(states[m].as_flat().iter().map(|&v| v as f32));
            }
            let first = f
                .first_layer(&flat, sides)
                .map_err(LearnedError::Inference)?;
            let table = match &mut every_to {
                Some(table) => {
                    table.set_sources(&first).map_err(LearnedError::Inference)?;
                    &*table
                }
                None => &first,
            };
            let out = f
                .run_pairs(table, block, BATCH_ROWS, screen)
                .map_err(LearnedError::Inference)?;
            d.extend(self.norms(&finite(out)?));
            for &m in members.iter() {
                local[m] = u32::MAX;
            }
            members.clear();
            sides.clear();
            block.clear();
            Ok(())
        };
        for (a, b) in pairs {
            let mut row = |i: usize, side: u8| {
                if local[i] == u32::MAX {
                    local[i] = members.len() as u32;
                    members.push(i);
                    sides.push(0);
                }
                sides[local[i] as usize] |= side;
                local[i] as usize
            };
            let from = row(a, AS_FROM);
            let to = if global_tos { b } else { row(b, AS_TO) };
            block.push((from, to));
            if block.len() >= flush_rows {
                run(&mut members, &mut sides, &mut block, &mut local)?;
            }
        }
        run(&mut members, &mut sides, &mut block, &mut local)?;
        Ok(d)
    }
}

/// The most memory [`LearnedMetric::distances_indexed`] gives the `to`
/// shares of every state at once: 1 GiB, about 520,000 states of the
/// demo's 512-wide first layer.
const TO_TABLE_BYTES: usize = 1 << 30;

/// How far the folded weights may differ from the model, relative to
/// `1 + |output|` (folding changes the rounding, about 1e-6).
const FOLDED_TOLERANCE: f64 = 1e-4;

/// Checks the folded weights `f` against the model (`model` runs rows as
/// the TorchScript does) on [`agreement_rows`] and on rows spread about
/// the training inputs' mean ([`spread_rows`]), so that every first-layer
/// unit the data can reach is active on some of them: a weight changed in
/// a unit that the chain's rows leave dead still shows.
///
/// # Errors
/// The largest relative difference, when over [`FOLDED_TOLERANCE`].
fn agrees(
    f: &FoldedMlp,
    n_keypoints: usize,
    model: impl Fn(&[f32]) -> Result<Vec<f32>, String>,
) -> Result<(), String> {
    let mut rows = agreement_rows(n_keypoints);
    rows.extend(spread_rows(f.in_mean()));
    let ours = f.run(&rows, BATCH_ROWS)?;
    let theirs = model(&rows)?;
    let worst = ours
        .iter()
        .zip(&theirs)
        .map(|(a, b)| f64::from((a - b).abs()) / (1.0 + f64::from(b.abs())))
        .fold(0.0, f64::max);
    if ours.len() != theirs.len() || !worst.is_finite() || worst > FOLDED_TOLERANCE {
        return Err(format!(
            "it differs from the model by {worst:e} on the check rows"
        ));
    }
    Ok(())
}

/// Rows about the training inputs' mean `in_mean` (one value an input):
/// each value moved by up to 300 px either way, the second state of half
/// of the rows within 20 px of the first, deterministic.
fn spread_rows(in_mean: &[f32]) -> Vec<f32> {
    let width = in_mean.len();
    let half = width / 2;
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut uniform = || {
        x = x
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((x >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    };
    let mut rows = Vec::with_capacity(SPREAD_ROWS * width);
    for r in 0..SPREAD_ROWS {
        let start = rows.len();
        for &m in in_mean {
            rows.push(m + 300.0 * uniform());
        }
        if r % 2 == 0 && half > 0 {
            for c in 0..half.min(width - half) {
                let from = rows[start + c];
                rows[start + half + c] = from + 20.0 * uniform();
            }
        }
    }
    rows
}

/// Rows of [`spread_rows`].
const SPREAD_ROWS: usize = 2_048;

/// Rows the folded weights are checked on: `from` and `to` states of `n`
/// keypoints along a chain over a 640x480 image, near each other and far
/// apart, deterministic.
fn agreement_rows(n: usize) -> Vec<f32> {
    let state = |a: f32, b: f32| {
        (0..n).flat_map(move |k| {
            let t = k as f32 / n as f32;
            [
                100.0 + 440.0 * t + 30.0 * (a + t).sin(),
                420.0 - 300.0 * t + 40.0 * (b * t).cos(),
            ]
        })
    };
    (0..64)
        .flat_map(|i| {
            let (a, b) = (i as f32 * 0.37, i as f32 * 0.11);
            let near = if i % 2 == 0 { 0.05 } else { 1.5 };
            state(a, b).chain(state(a + near, b + near))
        })
        .collect()
}

/// Forward passes laid out at a time by [`Metric::distances_of_pairs`].
const PAIR_BLOCK_PASSES: usize = 16;

/// `out`, or the error for its first non-finite value.
fn finite(out: Vec<f32>) -> Result<Vec<f32>, LearnedError> {
    match out.iter().find(|v| !v.is_finite()) {
        Some(bad) => Err(LearnedError::Inference(format!(
            "model returned a non-finite value {bad}"
        ))),
        None => Ok(out),
    }
}

/// Appends one input row: `from` then `to`, as f32.
pub(crate) fn push_pair(inputs: &mut Vec<f32>, from: &ImageState, to: &ImageState) {
    inputs.extend(from.as_flat().iter().chain(to.as_flat()).map(|&v| v as f32));
}

/// A pair of indices outside the states.
fn outside(a: usize, b: usize, n: usize) -> LearnedError {
    LearnedError::Inference(format!("pair ({a}, {b}) of {n} states"))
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

    // One state against many: the pairs laid out as rows, so the first
    // layer is one float32 product. The shares (`distances_indexed`) pay
    // off only where states recur across pairs; here each of the many is
    // in one pair, and summing its share in `f64` cost more than the
    // product: a learned query with state endpoints (512 candidates each
    // way, 2,954 nodes) took 4.8 ms through the shares, 2.4 ms as rows.
    fn distances_from(&self, from: &S, to: &[S]) -> Result<Vec<f64>, MetricError> {
        let states = self.one_and_many(from, to)?;
        let mut inputs = Vec::with_capacity(to.len() * 4 * self.n_keypoints);
        for t in &states[1..] {
            push_pair(&mut inputs, states[0], t);
        }
        self.distances_of_rows(&inputs).map_err(metric_err)
    }

    fn distances_to(&self, from: &[S], to: &S) -> Result<Vec<f64>, MetricError> {
        let states = self.one_and_many(to, from)?;
        let mut inputs = Vec::with_capacity(from.len() * 4 * self.n_keypoints);
        for f in &states[1..] {
            push_pair(&mut inputs, f, states[0]);
        }
        self.distances_of_rows(&inputs).map_err(metric_err)
    }

    fn distances_of_pairs(
        &self,
        nodes: &[S],
        pairs: &[(usize, usize)],
    ) -> Result<Vec<f64>, MetricError> {
        for &(a, b) in pairs {
            let (from, to) = kspace_types::pair_of(nodes, a, b, "learned")?;
            self.check(from.image_state()).map_err(metric_err)?;
            self.check(to.image_state()).map_err(metric_err)?;
        }
        let states: Vec<&ImageState> = nodes.iter().map(AsImageState::image_state).collect();
        self.distances_indexed(&states, pairs.iter().copied(), PAIR_BLOCK_PASSES)
            .map_err(metric_err)
    }
}

impl LearnedMetric {
    /// `one` then `many`, each checked: the states of a one-to-many call.
    fn one_and_many<'s, S: AsImageState>(
        &self,
        one: &'s S,
        many: &'s [S],
    ) -> Result<Vec<&'s ImageState>, MetricError> {
        let states: Vec<&ImageState> = std::iter::once(one)
            .chain(many)
            .map(AsImageState::image_state)
            .collect();
        for s in &states {
            self.check(s).map_err(metric_err)?;
        }
        Ok(states)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two keypoints (8 inputs, centred on 320 px), 3 hidden units, 2
    /// outputs. Unit 0 answers only when the `to` state's first x lies
    /// left of 50 px (`50 - x`, plus `w_y (y - 320)` of its y): dead on
    /// every chain row of [`agreement_rows`].
    fn network(w_y: f32) -> FoldedMlp {
        let mut w0 = vec![0.01f32; 3 * 8];
        w0[..8].fill(0.0);
        w0[4] = -1.0;
        w0[5] = w_y;
        let b0 = vec![50.0 - 320.0, 1.0, 1.0];
        let w1 = vec![1.0f32; 2 * 3];
        let b1 = vec![0.0; 2];
        FoldedMlp::from_parts(vec![320.0; 8], vec![(w0, b0, [3, 8]), (w1, b1, [2, 3])])
            .expect("a valid network")
    }

    /// Regression (hostile input round 2): a folded file resealed with a
    /// first-layer weight changed by 1.0 passed the check ("matches its
    /// card") and built another roadmap. The weight was in a unit that the
    /// chain-shaped check rows never activate; rows spread about the
    /// training mean do.
    #[test]
    fn a_weight_changed_in_a_unit_the_chain_rows_leave_dead_is_caught() {
        let truth = network(0.0);
        let model = |rows: &[f32]| truth.run(rows, 64);
        assert_eq!(agrees(&truth, 2, model), Ok(()));
        let tampered = network(-1.0);
        let chain = agreement_rows(2);
        assert_eq!(
            tampered.run(&chain, 64),
            truth.run(&chain, 64),
            "the chain rows alone cannot see this change"
        );
        let e = agrees(&tampered, 2, model).expect_err("the change shows");
        assert!(e.contains("differs from the model"), "{e}");
    }
}
