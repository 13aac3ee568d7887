//! `planner-app run --robot softarm`: the simulated soft arm placed at
//! `--start`'s true inputs, the path planned (or read), servoed on its
//! marker camera by the adaptive controller, judged from its ground truth
//! (its true tube against the obstacle bodies at every physics step), the
//! outputs written.

use std::path::Path;

use anyhow::{Context, Result, bail};

use kspace_sim::softarm::SoftArmSimConfig;
use kspace_study::sim_run::write_csv;
use kspace_study::softarm_run::{SoftArmRunOutcome, SoftArmVision, servo_config, simulate_seen};

use crate::plan_cmd::Query;
use crate::run_cmd::{ControllerArg, RunArgs};
use crate::run_output::write_plot;
use crate::run_sim::start_and_path;

/// Runs `a` on the soft arm to its verdict (the exit code), the outputs
/// written either way.
pub fn run(a: &RunArgs) -> Result<()> {
    if a.controller != ControllerArg::Servo {
        bail!("the soft arm runs the adaptive servo alone: leave out --controller");
    }
    if a.dry_run {
        bail!("--dry-run rehearses a real arm: the simulated soft arm moves nothing real");
    }
    if a.png.is_some() {
        bail!("--png draws the Panda's runs: use --plot, --log or --json for the soft arm");
    }
    let (start, Query { rm, scene, .. }, path) = start_and_path(a)?;
    let sim = SoftArmSimConfig {
        noise_px: a.noise_px,
        seed: a.seed,
        ..SoftArmSimConfig::default()
    };
    if rm.n_keypoints() != sim.arm.n_markers() {
        bail!(
            "the roadmap's states have {} keypoints, the soft arm shows {} markers: build it from a soft-arm dataset",
            rm.n_keypoints(),
            sim.arm.n_markers()
        );
    }
    let vision = soft_arm_vision(a, &rm, &sim)?;
    if vision.is_some() {
        outln!(
            "seeing through the rendered camera: detector {}",
            a.devices
                .detector
                .as_deref()
                .unwrap_or(Path::new("?"))
                .display()
        );
    }
    let outcome = simulate_seen(
        &rm.nodes()[start],
        &path,
        &scene,
        sim,
        &servo_config(),
        Some(crate::common::interrupt()),
        vision,
    )?;
    if crate::common::was_interrupted() {
        bail!(
            "interrupted by Ctrl-C at t = {:.1} s; the arm was stopped",
            outcome.log.steps.last().map_or(0.0, |s| s.t_secs)
        );
    }
    print_outcome(&outcome);
    write_outputs(a, rm.metric_name(), &outcome)?;
    match &outcome.failure {
        Some(f) => bail!("the run failed: {f}"),
        None if outcome.collided => bail!("the run failed: the tube touched an obstacle"),
        None => Ok(()),
    }
}

/// With `--camera sim-rgb`, the rendered camera and the detector that
/// `--detector` names (the marker settings of
/// `fixtures/softarm/markers.json`, or a heatmap model), tracked against
/// the roadmap's states unless `--no-track`.
fn soft_arm_vision(
    a: &RunArgs,
    rm: &lazy_prm::Roadmap<kspace_types::Sample>,
    sim: &SoftArmSimConfig,
) -> Result<Option<SoftArmVision>> {
    if a.devices.camera != hal_panda::CameraSpec::SimRgb {
        if let Some(d) = &a.devices.detector {
            bail!(
                "--detector {} reads pictures, and --camera sim gives the soft arm's exact markers: add --camera sim-rgb",
                d.display()
            );
        }
        return Ok(None);
    }
    a.devices.check_min_confidence()?;
    let Some(path) = &a.devices.detector else {
        bail!(
            "--camera sim-rgb gives pictures of the soft arm: pass its marker settings with --detector fixtures/softarm/markers.json (or a heatmap model)"
        );
    };
    let i = sim.camera.intrinsics();
    let detector = crate::devices::open_detector(path, sim.arm.n_markers(), [i.width, i.height])?;
    Ok(Some(SoftArmVision {
        look: kspace_sim::softarm::SoftArmLook {
            seed: a.seed,
            ..kspace_sim::softarm::SoftArmLook::default()
        },
        detector,
        min_confidence: a.devices.min_confidence,
        track_states: (!a.no_track).then(|| rm.nodes().iter().map(|n| n.image.clone()).collect()),
        tracker: kspace_vision::TrackerConfig {
            alpha: a.track_alpha,
            min_seen: a.min_seen.min(rm.n_keypoints()),
            ..kspace_vision::TrackerConfig::default()
        },
    }))
}

/// What the run did, on standard output.
fn print_outcome(o: &SoftArmRunOutcome) {
    match &o.failure {
        None => outln!(
            "success: reached the goal ({} waypoints), final error {:.1} px seen, {:.1} px true",
            o.waypoints,
            o.final_error_px,
            o.true_final_error_px
        ),
        Some(f) => outln!(
            "failure: {f} (reached {}/{} waypoints)",
            o.waypoints_reached,
            o.waypoints
        ),
    }
    outln!(
        "execution {:.1} s; input motion {:.1} mm; camera delay {:.0} ms",
        o.metrics.execution_secs,
        1000.0 * o.executed_input_m,
        1000.0 * o.log.camera_delay_secs
    );
    outln!(
        "least 3-D clearance of the true tube {} ({}), judged at {} physics steps",
        if o.min_clearance_m.is_finite() {
            format!("{:.0} mm", 1000.0 * o.min_clearance_m)
        } else {
            "n/a".into()
        },
        if o.min_clearance_m.is_finite() {
            o.nearest.as_str()
        } else {
            "nothing near"
        },
        o.judged_steps
    );
}

/// `--log`, `--json` and `--plot`.
fn write_outputs(a: &RunArgs, metric: &str, o: &SoftArmRunOutcome) -> Result<()> {
    if let Some(p) = &a.log {
        write_csv(p, &o.log, Some(&o.true_inputs_m))?;
        outln!(
            "wrote {} (true_q columns: the simulator's true inputs, m)",
            p.display()
        );
    }
    if let Some(p) = &a.json {
        kspace_types::container::write_atomic(p, serde_json::to_string_pretty(o)?.as_bytes())
            .with_context(|| format!("cannot write {}", p.display()))?;
        outln!("wrote {}", p.display());
    }
    if let Some(p) = &a.plot {
        write_plot(p, &o.log, &format!("{metric} roadmap, soft arm run"))?;
    }
    Ok(())
}
