//! `planner-app dataset ...`: collect, info, export, import.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};

use kspace_sim::panda::SimCollect;
use sampler_dataset::{Dataset, DatasetSummary, PairConfig, json, kpdg, training_pairs};

use crate::common::bar;
use crate::devices::DeviceArgs;

#[derive(Debug, Subcommand)]
pub enum DatasetCommand {
    /// Collect a dataset (the paper's eq. 1 sweep of joints 2, 4, 6): on the
    /// simulated Panda, or a real arm watched by a camera and a detector.
    Collect(CollectArgs),
    /// Print a dataset's one-screen summary.
    Info {
        /// Dataset folder (or its dataset.kspd).
        data: PathBuf,
    },
    /// Export a dataset as JSON (camera, keypoint links and offsets, frames).
    Export {
        /// Dataset folder (or file).
        data: PathBuf,
        /// The JSON file to write.
        #[arg(long)]
        json: PathBuf,
    },
    /// Import a dataset from our JSON export or a KPDataGenerator folder.
    Import(ImportArgs),
    /// Measure the arm's radius around each segment of its keypoint chain
    /// from silhouettes of the dataset's poses, rendered by the simulator
    /// (a simulated dataset, with recorded joint angles), for `plan` and
    /// `run --body-radii-px`.
    BodyWidth {
        /// Dataset folder (or file).
        data: PathBuf,
        /// Poses to render (evenly spread over the nodes).
        #[arg(long, default_value_t = 200, value_parser = crate::common::count(crate::common::bounds::POSES))]
        frames: usize,
    },
}

#[derive(Debug, Args)]
pub struct CollectArgs {
    /// Output folder (gets dataset.kspd and summary.txt).
    #[arg(long, default_value = "data/dataset")]
    out: PathBuf,
    /// A small dataset (about 3,000 frames) for quick looks and tests.
    #[arg(long)]
    small: bool,
    /// Frames to record (default: 40,000, 2,954 roadmap nodes).
    #[arg(long, value_parser = crate::common::count(crate::common::bounds::FRAMES))]
    frames: Option<usize>,
    /// Every K-th kept frame becomes a roadmap node.
    #[arg(long, value_parser = crate::common::count(crate::common::bounds::SUBSAMPLE))]
    subsample: Option<usize>,
    /// Gaussian keypoint noise, pixels (standard deviation); `--sim-profile
    /// paper` sets its own.
    #[arg(long, default_value_t = 0.0)]
    noise_px: f64,
    /// How faithfully the simulated arm and camera lag and err while
    /// collecting: `limits` (Franka's rate limits, exact frames), `paper`
    /// (a lagging, drifting arm and a late, noisy camera: the labels carry
    /// the label noise a real collection has; the summary measures it) or
    /// `ideal`.
    #[arg(long, default_value = "limits")]
    sim_profile: kspace_sim::panda::SimProfile,
    /// Seed of the keypoint noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also write a JSON export next to the dataset.
    #[arg(long)]
    json: bool,
    /// Sweep range of each commanded joint, rad, as `lo:hi,lo:hi,lo:hi`.
    /// Required on a real arm (start it inside them; keep the swept space
    /// clear); the simulator's default is each joint's range less 0.3 rad.
    /// For the soft arm: each tendon input's range, m (default -0.027:0.027).
    #[arg(long, allow_hyphen_values = true)]
    sweep_ranges: Option<String>,
    /// Robot, camera and keypoint detector.
    #[command(flatten)]
    devices: DeviceArgs,
}

#[derive(Debug, Args)]
pub struct ImportArgs {
    /// Our JSON export to import.
    #[arg(long, conflicts_with = "kpdg")]
    json: Option<PathBuf>,
    /// A KPDataGenerator folder of per-image keypoint JSON files.
    #[arg(long)]
    kpdg: Option<PathBuf>,
    /// Time between consecutive KPDataGenerator ids, seconds.
    #[arg(long, default_value_t = 1.0 / 15.0)]
    frame_period_secs: f64,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

impl CollectArgs {
    /// The defaults, writing to `out`.
    pub fn defaults(out: PathBuf) -> Self {
        Self {
            out,
            small: false,
            frames: None,
            subsample: None,
            noise_px: 0.0,
            sim_profile: kspace_sim::panda::SimProfile::Limits,
            seed: 0,
            json: false,
            sweep_ranges: None,
            devices: DeviceArgs::default(),
        }
    }

    /// The soft arm's default sweep, writing to `out`.
    pub fn soft_arm(out: PathBuf) -> Self {
        Self {
            devices: DeviceArgs {
                robot: hal_panda::RobotSpec::SoftArm,
                ..DeviceArgs::default()
            },
            ..Self::defaults(out)
        }
    }
}

pub fn run(cmd: DatasetCommand) -> Result<()> {
    match cmd {
        DatasetCommand::Collect(a) => collect_cmd(&a),
        DatasetCommand::BodyWidth { data, frames } => {
            let ds = Dataset::load(&data)?;
            let nodes = ds.node_samples();
            if nodes.iter().any(|n| n.joints_rad.is_none()) {
                bail!(
                    "{}: measuring the arm's width renders its poses, which needs recorded joint angles (a simulated dataset); on a real camera, measure the silhouettes with collision_polygon::body_radii_from_mask",
                    data.display()
                );
            }
            let radii = kspace_study::body::measure_body_radii(&nodes, frames)?;
            let list: Vec<String> = radii.iter().map(|r| format!("{r:.0}")).collect();
            outln!(
                "the arm's radius around each of its {} chain segments, from {} pictures: {} px",
                radii.len(),
                frames.min(nodes.len()),
                list.join(", ")
            );
            outln!("--body-radii-px {}", list.join(","));
            Ok(())
        }
        DatasetCommand::Info { data } => {
            let ds = Dataset::load(&data)?;
            print_summary(&ds);
            Ok(())
        }
        DatasetCommand::Export { data, json: out } => {
            crate::common::refuse_overwriting_inputs(&[Some(&data)], &[Some(&out)])?;
            let ds = Dataset::load(&data)?;
            json::export(&ds, &out)?;
            outln!("wrote {} ({} frames)", out.display(), ds.frames().len());
            Ok(())
        }
        DatasetCommand::Import(a) => {
            crate::common::refuse_overwriting_inputs(
                &[a.json.as_deref()],
                &[Some(&a.out), Some(&a.out.join("summary.txt"))],
            )?;
            let ds = match (&a.json, &a.kpdg) {
                (Some(j), None) => json::import(j)?,
                (None, Some(dir)) => {
                    let (ds, report) = kpdg::import(dir, a.frame_period_secs, &[1, 3, 5])?;
                    outln!(
                        "read {} keypoint files: {} skipped for invisible keypoints, {} with velocities",
                        report.files,
                        report.skipped_invisible,
                        report.with_velocities
                    );
                    ds
                }
                _ => bail!("give exactly one of --json FILE or --kpdg DIR"),
            };
            let file = ds.save(&a.out)?;
            outln!("wrote {}", file.display());
            print_summary(&ds);
            Ok(())
        }
    }
}

/// Parses `lo:hi,lo:hi,...`.
fn parse_ranges(s: &str) -> Result<Vec<[f64; 2]>> {
    s.split(',')
        .map(|r| {
            let (lo, hi) = r
                .split_once(':')
                .with_context(|| format!("sweep range {r:?} is not `lo:hi`"))?;
            let lo: f64 = lo
                .trim()
                .parse()
                .with_context(|| format!("{lo:?} is not a number"))?;
            let hi: f64 = hi
                .trim()
                .parse()
                .with_context(|| format!("{hi:?} is not a number"))?;
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                bail!("sweep range {r:?} needs finite lo < hi");
            }
            Ok([lo, hi])
        })
        .collect()
}

pub fn collect_cmd(a: &CollectArgs) -> Result<()> {
    let ranges = a.sweep_ranges.as_deref().map(parse_ranges).transpose()?;
    a.devices.check_pairing(false)?;
    if a.devices.robot == hal_panda::RobotSpec::SoftArm {
        return collect_soft_arm(a, ranges);
    }
    if !a.devices.is_sim() {
        if a.sim_profile != kspace_sim::panda::SimProfile::Limits {
            bail!(
                "--sim-profile {} sets the simulator's fidelity: a real arm and camera lag and err by themselves",
                a.sim_profile
            );
        }
        let Some(ranges) = ranges else {
            bail!(
                "--sweep-ranges lo:hi,lo:hi,lo:hi is required on a real arm: choose ranges whose sweep stays clear of the table and the surroundings"
            );
        };
        return collect_on_devices(a, ranges);
    }
    let mut sim = if a.small {
        SimCollect::small()
    } else {
        SimCollect::default()
    };
    sim.sim.noise_px = a.noise_px;
    sim.sim.seed = a.seed;
    sim.sim = a.sim_profile.apply(sim.sim.clone());
    override_sweep(a, &mut sim.collect, ranges);
    collect_and_write(a, sim.collect.n_frames, "collecting", |p| sim.run(p))
}

/// The sweep with the command line's `--frames`, `--subsample` and
/// `--sweep-ranges`.
fn override_sweep(
    a: &CollectArgs,
    cfg: &mut sampler_dataset::CollectConfig,
    ranges: Option<Vec<[f64; 2]>>,
) {
    if let Some(f) = a.frames {
        cfg.n_frames = f;
    }
    if let Some(s) = a.subsample {
        cfg.subsample = s;
    }
    if let Some(r) = ranges {
        cfg.sweep_ranges_rad = r;
    }
}

/// Runs a simulated collection of `n_frames` under a progress bar and
/// writes what it collected.
fn collect_and_write(
    a: &CollectArgs,
    n_frames: usize,
    label: &'static str,
    run: impl FnOnce(
        &mut dyn FnMut(usize, usize),
    ) -> std::result::Result<
        (Dataset, sampler_dataset::DropCounts),
        sampler_dataset::DatasetError,
    >,
) -> Result<()> {
    let pb = bar(n_frames as u64, label);
    let t = std::time::Instant::now();
    let (ds, drops) = run(&mut |done, _| pb.set_position(done as u64))?;
    pb.finish_and_clear();
    write_collected(a, &ds, &drops, n_frames, t.elapsed().as_secs_f64())
}

/// Collection on a real arm: joint turnarounds from its encoders (the
/// paper's collection may read them; runs never do), keypoints from the
/// camera's detector. Ctrl-C stops the arm and writes nothing.
#[cfg(feature = "franka")]
fn collect_on_devices(a: &CollectArgs, ranges: Vec<[f64; 2]>) -> Result<()> {
    use kspace_types::{FrameSource, Interruptible, Rig, VelocityRobot};
    use sampler_dataset::{CollectConfig, RigRecord, collect_with_readout};
    let hal_panda::RobotSpec::Franka(host) = &a.devices.robot else {
        bail!("collection moves the arm: name it with --robot franka:HOST");
    };
    let mut cfg = if a.small {
        CollectConfig::small(ranges)
    } else {
        CollectConfig::paper(ranges)
    };
    if let Some(f) = a.frames {
        cfg.n_frames = f;
    }
    if let Some(s) = a.subsample {
        cfg.subsample = s;
    }
    let n_keypoints = hal_panda::default_keypoints().len();
    let camera = a.devices.keypoint_camera(n_keypoints)?;
    let robot = hal_panda::FrankaRobot::connect(hal_panda::FrankaConfig::new(host))?;
    let record = RigRecord {
        description: format!(
            "Franka arm at {host} (FCI v{}); camera {} ({}); detector {}",
            robot.server_version(),
            a.devices.camera,
            camera.source().info().description,
            a.devices
                .detector
                .as_ref()
                .map_or_else(String::new, |p| p.display().to_string())
        ),
        camera: None,
        keypoints: Vec::new(),
    };
    let mut rig = Interruptible::new(Rig { robot, camera }, crate::common::interrupt());
    outln!(
        "collecting {} frames at {} Hz on {host}: the arm sweeps joints {:?} over {:?} rad (Ctrl-C stops it)",
        cfg.n_frames,
        cfg.frame_hz,
        rig.joint_ids().iter().map(|j| j + 1).collect::<Vec<_>>(),
        cfg.sweep_ranges_rad
    );
    let pb = bar(cfg.n_frames as u64, "collecting");
    let t = std::time::Instant::now();
    let result = collect_with_readout(&mut rig, &cfg, &record, |done, _| {
        pb.set_position(done as u64);
    });
    pb.finish_and_clear();
    if crate::common::was_interrupted() {
        bail!("interrupted by Ctrl-C; the arm was stopped and nothing was written");
    }
    let (ds, drops) = result?;
    write_collected(a, &ds, &drops, cfg.n_frames, t.elapsed().as_secs_f64())
}

#[cfg(not(feature = "franka"))]
fn collect_on_devices(a: &CollectArgs, _: Vec<[f64; 2]>) -> Result<()> {
    match &a.devices.robot {
        hal_panda::RobotSpec::Sim => bail!(
            "collection moves the arm the camera watches: with --camera {} name that arm (--robot franka:HOST)",
            a.devices.camera
        ),
        hal_panda::RobotSpec::Franka(host) => bail!(
            "this planner-app was built without the Franka backend; rebuild with `--features franka` to reach {host}"
        ),
        hal_panda::RobotSpec::SoftArm => bail!("the soft arm collects through its own sweep"),
    }
}

/// Collection on the simulated soft arm: the eq. 1 sweep of its tendon
/// inputs (`--sweep-ranges` in m), turned around by dead reckoning (it
/// has no encoders), its markers as keypoints.
#[cfg(feature = "softarm")]
fn collect_soft_arm(a: &CollectArgs, ranges: Option<Vec<[f64; 2]>>) -> Result<()> {
    use kspace_sim::softarm::SoftArmCollect;
    if a.devices.camera != hal_panda::CameraSpec::Sim {
        bail!(
            "the soft arm collects through its exact markers (--camera sim): its rendered camera (sim-rgb) is for `run` and `robot check` so far"
        );
    }
    if a.sim_profile != kspace_sim::panda::SimProfile::Limits {
        bail!(
            "--sim-profile sets the simulated Panda's fidelity; the soft arm lags and errs by its physics"
        );
    }
    let mut sim = if a.small {
        SoftArmCollect::small()
    } else {
        SoftArmCollect::default()
    };
    sim.sim.noise_px = a.noise_px;
    sim.sim.seed = a.seed;
    override_sweep(a, &mut sim.collect, ranges);
    collect_and_write(a, sim.collect.n_frames, "collecting on the soft arm", |p| {
        sim.run(p)
    })
}

#[cfg(not(feature = "softarm"))]
fn collect_soft_arm(_: &CollectArgs, _: Option<Vec<[f64; 2]>>) -> Result<()> {
    bail!("this planner-app was built without the soft arm; rebuild with `--features softarm`")
}

fn write_collected(
    a: &CollectArgs,
    ds: &Dataset,
    drops: &sampler_dataset::DropCounts,
    n_frames: usize,
    secs: f64,
) -> Result<()> {
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let file = ds.save(&a.out)?;
    let summary = DatasetSummary::of(ds);
    let n_pairs = training_pairs(ds, &PairConfig::default()).map_or(0, |p| p.len());
    let text = format!(
        "collected {} frames in {:.2} s: kept {}, dropped {} (out of view {}, below the table line {})\n\
         training pairs (consecutive + chained, both directions): {n_pairs}\n{summary}",
        n_frames,
        secs,
        ds.frames().len(),
        drops.out_of_view + drops.below_table,
        drops.out_of_view,
        drops.below_table,
    );
    kspace_types::container::write_atomic(&a.out.join("summary.txt"), text.as_bytes())
        .with_context(|| format!("cannot write {}/summary.txt", a.out.display()))?;
    out!("{text}");
    outln!("wrote {}", file.display());
    if a.json {
        let path = a.out.join("dataset.json");
        json::export(ds, &path)?;
        outln!("wrote {}", path.display());
    }
    Ok(())
}

fn print_summary(ds: &Dataset) {
    out!("{}", DatasetSummary::of(ds));
    let n_pairs = training_pairs(ds, &PairConfig::default()).map_or(0, |p| p.len());
    outln!("training pairs (default config): {n_pairs}");
    match &ds.meta().camera {
        Some(c) => {
            let i = c.intrinsics();
            outln!(
                "camera {}x{} fx {:.1} fy {:.1} cx {:.1} cy {:.1}",
                i.width,
                i.height,
                i.fx,
                i.fy,
                i.cx,
                i.cy
            );
        }
        None => outln!("camera: unknown"),
    }
}
