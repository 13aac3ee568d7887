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

/// For commands that only print: when the reader of standard output goes
/// away (`planner-app dataset info D | head -1`), end quietly with status
/// 0, as `ripgrep` does, instead of a panic. (Rust ignores SIGPIPE, so the
/// write fails and `println!` panics; the hook catches that panic.)
pub fn die_quietly_on_closed_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let msg = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or("");
        if msg.contains("Broken pipe") {
            std::process::exit(0);
        }
        default(info);
    }));
}

/// An error and its causes on one line, each cause once: a library error
/// whose message already ends with its source's (`"{path}: {source}"`) is
/// not followed by that source again.
pub fn error_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if line.ends_with(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line
}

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
    let text = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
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
