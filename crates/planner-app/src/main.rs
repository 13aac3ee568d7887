//! `planner-app`: the command-line front end of the vision-only planner.
//!
//! A thin layer over the library crates: it parses arguments, reads and
//! writes files, draws progress bars and pictures, and prints summaries.
//! Every command runs on the embedded simulator by default.

/// `println!` for standard output that a reader going away cannot break
/// (see [`common::out`]).
macro_rules! outln {
    () => {
        $crate::common::out(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::common::out(format_args!("{}\n", format_args!($($arg)*)))
    };
}

/// `print!` for standard output, as [`outln!`].
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::common::out(format_args!($($arg)*))
    };
}

mod common;
mod dataset_cmd;
mod demo_cmd;
mod detector_cmd;
mod devices;
mod draw;
mod experiment_cmd;
mod model_cmd;
mod plan_cmd;
mod rig_run;
mod roadmap_cmd;
mod robot_cmd;
mod run_cmd;
mod run_output;
mod run_sim;
#[cfg(feature = "softarm")]
mod run_softarm;
mod scene_cmd;
mod ui_cmd;

use clap::{Parser, Subcommand};

/// Vision-only motion planning for robot manipulators: image-space
/// roadmaps, lazy PRM queries, learned distances.
#[derive(Debug, Parser)]
#[command(name = "planner-app", version, about)]
struct Cli {
    /// What to log on standard error: `error`, `warn` (the default),
    /// `info` (each pipeline stage's span and time), `debug`, `trace`, or
    /// a filter such as `lazy_prm=debug,warn`. `RUST_LOG` sets it too; this
    /// option wins over it.
    #[arg(long, global = true, value_name = "LEVEL")]
    log_level: Option<String>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Collect, inspect, export and import image-state datasets.
    #[command(subcommand)]
    Dataset(dataset_cmd::DatasetCommand),
    /// Auto-labelled images, the keypoint detector's training, detection.
    #[command(subcommand)]
    Detector(detector_cmd::DetectorCommand),
    /// Train and inspect the learned distance.
    #[command(subcommand)]
    Model(model_cmd::ModelCommand),
    /// Build, inspect and export roadmaps.
    #[command(subcommand)]
    Roadmap(roadmap_cmd::RoadmapCommand),
    /// Check the robot and camera (`robot check [--robot franka:HOST] [--motion]`).
    #[command(subcommand)]
    Robot(robot_cmd::RobotCommand),
    /// Obstacles from camera frames (`scene detect --frame F --empty E --out SCENE.json`).
    #[command(subcommand)]
    Scene(scene_cmd::SceneCommand),
    /// Plan a collision-free path in image space.
    Plan(plan_cmd::PlanArgs),
    /// Plan and servo the simulated Panda along the path.
    Run(Box<run_cmd::RunArgs>),
    /// Reproduce the paper's study on the simulator (`experiment paper --out DIR`).
    Experiment(experiment_cmd::ExperimentArgs),
    /// The whole pipeline on the simulator: collect, train, roadmaps, experiments, report.
    Demo(demo_cmd::DemoArgs),
    /// A local web page: draw scenes on the camera image, plan, watch runs
    /// live (`ui --roadmap RM.kspr [--scene SCENE.json] [--port 8080]`).
    Ui(ui_cmd::UiArgs),
}

impl Command {
    /// Whether the command only reads files and prints (so a closed
    /// output pipe, as in `dataset info D | head -1`, may end it at once).
    /// Commands that can move a robot never qualify: they must reach their
    /// zero-velocity stop whatever happens to their output.
    fn only_prints(&self) -> bool {
        matches!(
            self,
            Self::Dataset(dataset_cmd::DatasetCommand::Info { .. })
                | Self::Roadmap(
                    roadmap_cmd::RoadmapCommand::Info { .. }
                        | roadmap_cmd::RoadmapCommand::Export { .. }
                )
                | Self::Model(model_cmd::ModelCommand::Info { .. })
        )
    }
}

/// Logs to standard error, filtered by `--log-level`, else `RUST_LOG`,
/// else `warn`; a span's end is logged with its time, so `info` times each
/// pipeline stage.
fn init_logging(level: Option<&str>) -> Result<(), String> {
    use tracing_subscriber::EnvFilter;
    const LEVELS: [&str; 6] = ["off", "error", "warn", "info", "debug", "trace"];
    let filter = match level {
        Some(l) => {
            let bad = |why: String| {
                format!(
                    "--log-level {l:?}: {why}; give one of {LEVELS:?} or a filter such as lazy_prm=debug,warn"
                )
            };
            // A bare word would name a target (the logs of a crate of that
            // name), so a misspelt level would silently log nothing.
            if !l.contains(['=', ',']) && !LEVELS.contains(&l.to_ascii_lowercase().as_str()) {
                return Err(bad("not a level".into()));
            }
            EnvFilter::try_new(l).map_err(|e| bad(e.to_string()))?
        }
        None => EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("warn")),
    };
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_span_events(tracing_subscriber::fmt::format::FmtSpan::CLOSE)
        .with_writer(std::io::stderr)
        .init();
    Ok(())
}

fn main() {
    // Before anything else runs (no thread yet, libtorch untouched): the
    // same model from the same training on any x86-64 machine.
    let pinned = metric_learned::pin_cpu_kernels();
    let cli = Cli::parse();
    if let Err(e) = init_logging(cli.log_level.as_deref()) {
        eprintln!("error: {e}");
        std::process::exit(2);
    }
    tracing::debug!(?pinned, "CPU kernels pinned (the variables set)");
    common::set_only_prints(cli.command.only_prints());
    let result = match cli.command {
        Command::Dataset(c) => dataset_cmd::run(c),
        Command::Detector(c) => detector_cmd::run(c),
        Command::Model(c) => model_cmd::run(c),
        Command::Roadmap(c) => roadmap_cmd::run(c),
        Command::Robot(c) => robot_cmd::run(c),
        Command::Plan(a) => plan_cmd::run(&a),
        Command::Scene(c) => scene_cmd::run(c),
        Command::Run(a) => run_cmd::run(&a),
        Command::Experiment(a) => experiment_cmd::run(&a),
        Command::Demo(a) => demo_cmd::run(&a),
        Command::Ui(a) => ui_cmd::run(&a),
    };
    if let Err(e) = result {
        // Each error says its own part once; `{:#}` joins the chain.
        eprintln!("error: {e:#}");
        metric_learned::exit(if common::was_interrupted() { 130 } else { 1 });
    }
    // After a model that never answered (refused, its probe thread still
    // inside libtorch), a normal return could crash in libtorch's teardown.
    if metric_learned::stuck_probes() > 0 {
        metric_learned::exit(0);
    }
}
