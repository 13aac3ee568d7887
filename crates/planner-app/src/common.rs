//! Shared pieces of the commands: progress bars, metric loading, endpoints.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};

use kspace_types::{ImageState, Sample};
use lazy_prm::{Endpoint, Roadmap};

/// The process's stop request: the first Ctrl-C triggers it (a loop that
/// drives the robot then stops it at once and the command says so); a
/// second Ctrl-C exits at once. The handler is installed on first use.
pub fn interrupt() -> kspace_types::Interrupt {
    static STOP: std::sync::OnceLock<kspace_types::Interrupt> = std::sync::OnceLock::new();
    STOP.get_or_init(|| {
        let stop = kspace_types::Interrupt::new();
        let handler = stop.clone();
        if let Err(e) = ctrlc::set_handler(move || {
            if handler.is_triggered() {
                eprintln!("second Ctrl-C: exiting now");
                metric_learned::exit(130);
            }
            eprintln!("Ctrl-C: stopping the robot (press again to exit at once)");
            INTERRUPTED.store(true, std::sync::atomic::Ordering::SeqCst);
            handler.trigger();
        }) {
            tracing::warn!("cannot install the Ctrl-C handler: {e}");
        }
        stop
    })
    .clone()
}

/// Writes to standard output without ever panicking. When the reader
/// goes away (`planner-app dataset info D | head -1`), a command that only
/// prints ends at once, quietly, with status 0 (as `ripgrep` does); any
/// other command, which may be driving a robot, goes on to the end of its
/// job (its zero-velocity stop included) with its output discarded, and
/// its exit code still says whether the job succeeded.
pub fn out(args: std::fmt::Arguments<'_>) {
    use std::io::Write;
    if STDOUT_GONE.load(std::sync::atomic::Ordering::Relaxed) {
        return;
    }
    let mut stdout = std::io::stdout().lock();
    if stdout
        .write_fmt(args)
        .and_then(|()| stdout.flush())
        .is_err()
    {
        STDOUT_GONE.store(true, std::sync::atomic::Ordering::Relaxed);
        if ONLY_PRINTS.load(std::sync::atomic::Ordering::Relaxed) {
            metric_learned::exit(0);
        }
    }
}

/// Says whether the command only reads files and prints (see [`out`]).
pub fn set_only_prints(only: bool) {
    ONLY_PRINTS.store(only, std::sync::atomic::Ordering::Relaxed);
}

static STDOUT_GONE: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
static ONLY_PRINTS: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Whether Ctrl-C was pressed (false when [`interrupt`] was never used).
pub fn was_interrupted() -> bool {
    INTERRUPTED.load(std::sync::atomic::Ordering::SeqCst)
}

static INTERRUPTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// A progress bar on stderr (indicatif hides it when stderr is not a
/// terminal).
pub fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{msg:>12} [{bar:40}] {pos}/{len} ({elapsed}, eta {eta})")
            .expect("the template is valid")
            .progress_chars("=> "),
    );
    pb.set_message(what.to_owned());
    pb
}

pub use kspace_study::roadmaps::{AnyMetric, load_roadmap};

/// Reads an image state from JSON: `[[x, y], ...]` or `{"keypoints": [[x, y], ...]}`.
pub fn read_state(path: &Path) -> Result<ImageState> {
    let text =
        kspace_types::input::read_bounded(path, kspace_types::input::limits::SMALL_JSON_BYTES)
            .with_context(|| format!("cannot read {}", path.display()))?;
    ImageState::from_json(&text).with_context(|| {
        format!(
            "{}: expected [[x, y], ...] or {{\"keypoints\": [[x, y], ...]}}",
            path.display()
        )
    })
}

/// A start or goal argument: a node id, or a JSON file with an image state.
pub fn endpoint(arg: &str, rm: &Roadmap<Sample>) -> Result<Endpoint<Sample>> {
    if let Ok(id) = arg.parse::<usize>() {
        if id >= rm.n_nodes() {
            bail!(
                "node {id} does not exist (the roadmap has {} nodes)",
                rm.n_nodes()
            );
        }
        return Ok(Endpoint::Node(id));
    }
    let path = Path::new(arg);
    if !path.exists() {
        bail!("{arg:?} is neither a node id nor an existing JSON file");
    }
    let state = read_state(path)?;
    if state.n_keypoints() != rm.n_keypoints() {
        bail!(
            "{}: the state has {} keypoints, the roadmap's have {}",
            path.display(),
            state.n_keypoints(),
            rm.n_keypoints()
        );
    }
    Ok(Endpoint::State(Sample::from(state)))
}

/// Parses a keypoint count option: 2 to [`kspace_types::MAX_KEYPOINTS`],
/// so a huge count is a usage error before anything is allocated for it.
pub fn parse_keypoints(s: &str) -> std::result::Result<usize, String> {
    let n: usize = s.parse().map_err(|e| format!("{e}"))?;
    if (2..=kspace_types::MAX_KEYPOINTS).contains(&n) {
        Ok(n)
    } else {
        Err(format!(
            "{n} is not in 2..={} keypoints",
            kspace_types::MAX_KEYPOINTS
        ))
    }
}

/// Refuses, before any work, a command whose outputs would replace one of
/// its inputs (compared as files, so `./a.json` and `a.json` or a hard link
/// are the same) or something other than a regular file (a folder, a
/// device, a link); a dataset folder stands for the `dataset.kspd` inside
/// it.
pub fn refuse_overwriting_inputs(
    inputs: &[Option<&Path>],
    outputs: &[Option<&Path>],
) -> Result<()> {
    let resolved = |paths: &[Option<&Path>]| -> Vec<PathBuf> {
        paths
            .iter()
            .flatten()
            .map(|p| sampler_dataset::Dataset::resolve(p))
            .collect()
    };
    let outputs = resolved(outputs);
    kspace_types::container::refuse_overwriting_inputs(&resolved(inputs), &outputs)?;
    for out in &outputs {
        kspace_types::container::refuse_non_regular(out)?;
    }
    Ok(())
}

/// The range a count option must lie in, and what bounds it.
#[derive(Debug, Clone, Copy)]
pub struct Bound {
    /// The least count.
    pub lo: u64,
    /// The largest count.
    pub hi: u64,
    /// Why not more (or fewer): what the machine or the method can hold.
    pub why: &'static str,
}

impl Bound {
    fn check(self, s: &str) -> std::result::Result<u64, String> {
        let n: u64 = s
            .trim()
            .parse()
            .map_err(|e| format!("{s:?} is not a count: {e}"))?;
        if (self.lo..=self.hi).contains(&n) {
            Ok(n)
        } else {
            Err(format!(
                "{n} is not in {}..={}: {}",
                self.lo, self.hi, self.why
            ))
        }
    }
}

/// A parser for a count option that must lie in `b` (for `value_parser =
/// count(..)`): a count the machine cannot hold or finish is a usage error
/// before any work starts.
pub fn count(
    b: Bound,
) -> impl Fn(&str) -> std::result::Result<usize, String> + Clone + Send + Sync + 'static {
    move |s: &str| {
        b.check(s)
            .and_then(|n| usize::try_from(n).map_err(|e| e.to_string()))
    }
}

/// [`count`] for `u64` options.
pub fn count_u64(
    b: Bound,
) -> impl Fn(&str) -> std::result::Result<u64, String> + Clone + Send + Sync + 'static {
    move |s: &str| b.check(s)
}

/// A parser for a thread count: 1 to this machine's logical cores (more
/// threads than cores only slow libtorch down, and a pool of a hundred
/// thousand aborts it).
pub fn threads(s: &str) -> std::result::Result<usize, String> {
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    Bound {
        lo: 1,
        hi: cores as u64,
        why: "more threads than this machine's logical cores only slow the work down",
    }
    .check(s)
    .map(|n| n as usize)
}

/// Bounds of the count options, with their reasons.
pub mod bounds {
    use super::Bound;

    /// Frames of a collection.
    pub const FRAMES: Bound = Bound {
        lo: 2,
        hi: 10_000_000,
        why: "a recorded frame takes about 200 bytes of memory and disk; 10 million are 2 GB, 185 hours at 15 Hz",
    };
    /// Every K-th kept frame a node.
    pub const SUBSAMPLE: Bound = Bound {
        lo: 1,
        hi: 1_000_000,
        why: "a larger step leaves a collection without nodes",
    };
    /// Labelled images rendered or measured.
    pub const IMAGES: Bound = Bound {
        lo: 1,
        hi: 10_000,
        why: "a 640x480 frame takes 0.9 MB of memory while it is used; 10,000 are 9 GB",
    };
    /// Poses rendered for a body width.
    pub const POSES: Bound = Bound {
        lo: 1,
        hi: 100_000,
        why: "each pose is a rendered silhouette; 100,000 take hours",
    };
    /// Training epochs.
    pub const EPOCHS: Bound = Bound {
        lo: 1,
        hi: 100_000,
        why: "the paper trains 400 epochs; 100,000 would take weeks",
    };
    /// Epochs without improvement before training stops.
    pub const PATIENCE: Bound = Bound {
        lo: 1,
        hi: 100_000,
        why: "at most as many epochs as training may run",
    };
    /// A training batch.
    pub const BATCH: Bound = Bound {
        lo: 1,
        hi: 65_536,
        why: "a batch is held in memory at once, with its activations",
    };
    /// Pairs of a learned-distance training set (0: all).
    pub const PAIRS: Bound = Bound {
        lo: 0,
        hi: 20_000_000,
        why: "a pair takes about 160 bytes of memory with its label; 20 million take 3.2 GB",
    };
    /// Chained pairs drawn from each frame.
    pub const CHAINS: Bound = Bound {
        lo: 0,
        hi: 100,
        why: "each frame's chains are held in memory with the pairs",
    };
    /// Frame periods a chained pair may span.
    pub const CHAIN_STEPS: Bound = Bound {
        lo: 1,
        hi: 10_000_000,
        why: "a chain cannot span more frames than a collection holds",
    };
    /// Seeds of a study.
    pub const SEEDS: Bound = Bound {
        lo: 1,
        hi: 1_000,
        why: "each seed is a whole study of about 2 minutes on this machine kind",
    };
    /// Trials or pairs of a study's table, per seed.
    pub const TRIALS: Bound = Bound {
        lo: 1,
        hi: 100_000,
        why: "each trial is a planned (and usually servoed) run",
    };
    /// Worker threads of a study.
    pub const WORKERS: Bound = Bound {
        lo: 1,
        hi: 256,
        why: "each worker holds a simulator and its own copy of the run's state",
    };
    /// Control periods a Jacobian sample spans.
    pub const STRIDE: Bound = Bound {
        lo: 1,
        hi: 100,
        why: "a sample longer than 10 s at 10 Hz no longer describes the arm's motion",
    };
}
