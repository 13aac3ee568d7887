//! `planner-app run` on the simulator: the arm placed at `--start`, the
//! path planned (or read), servoed on the simulator's own camera or its
//! rendered one, judged from its ground truth, the outputs written.

use anyhow::{Context, Result, bail};

use collision_polygon::Scene;
use kspace_study::sim_run::{Controller, SimRunOptions, simulate_with, write_csv};
use kspace_types::ImageState;
use lazy_prm::Endpoint;
use servo_adaptive::ServoConfig;

use crate::plan_cmd::Query;
use crate::run_cmd::RunArgs;
use crate::run_output::{dry_run_verdict, read_path, run_png, write_plot};

/// Runs `a` (its devices the simulator's) to its verdict, the outputs
/// written either way.
pub fn run(a: &RunArgs) -> Result<()> {
    let (start, Query { rm, scene, checker }, path) = start_and_path(a)?;
    let cfg = ServoConfig::default();
    let vision = vision(a, &rm)?;
    if let Some(v) = &vision {
        outln!(
            "seeing through the rendered camera: detector {}, tracking {}",
            v.detector.display(),
            if v.track_states.is_some() {
                "on"
            } else {
                "off"
            }
        );
    }
    let outcome = simulate_with(
        &rm.nodes()[start],
        &path,
        &checker,
        a.controller.into(),
        a.noise_px,
        a.seed,
        &cfg,
        &SimRunOptions {
            dry_run_secs: a.dry_run.then_some(a.dry_run_secs),
            interrupt: Some(crate::common::interrupt()),
            vision,
            profile: a.sim_profile,
            track_exact: None,
            judge: Some(std::sync::Arc::new(kspace_study::sim_run::judge_of(
                &scene,
            )?)),
            observer: None,
        },
    )?;
    if crate::common::was_interrupted() {
        bail!(
            "interrupted by Ctrl-C at t = {:.1} s; the arm was stopped",
            outcome.log.steps.last().map_or(0.0, |s| s.t_secs)
        );
    }
    let verdict = if a.dry_run {
        dry_run_verdict(
            &outcome.log,
            outcome.failure.as_ref(),
            outcome.executed_joint_rad,
        )
    } else {
        print_sim_outcome(&outcome);
        match outcome.failure_reason() {
            // The exit code says the job failed; the outputs are written.
            Some(f) => Err(anyhow::anyhow!("the run failed: {f}")),
            None => Ok(()),
        }
    };
    write_sim_outputs(a, &rm, &scene, &path, &outcome)?;
    verdict
}

/// The start node (`--start`, required on a simulator: it places the arm
/// there), the loaded query, and the path: read from `--path` (which must
/// end at the goal) or planned from the start node to the goal.
pub(crate) fn start_and_path(a: &RunArgs) -> Result<(usize, Query, Vec<ImageState>)> {
    let Some(start) = a.start else {
        bail!("--start NODE is required on the simulator (it places the arm at that node)");
    };
    let Query { rm, scene, checker } = a.query.load()?;
    for id in [start, a.goal] {
        if id >= rm.n_nodes() {
            bail!(
                "node {id} does not exist (the roadmap has {} nodes)",
                rm.n_nodes()
            );
        }
    }
    let path: Vec<ImageState> = match &a.path {
        Some(p) => {
            // A path file has at least one waypoint (PathFile checks it).
            let path = read_path(p)?;
            let goal = &rm.nodes()[a.goal].image;
            let ends_at_goal = path
                .last()
                .and_then(|last| last.euclidean_px(goal))
                .is_some_and(|d| d <= 1e-6);
            if !ends_at_goal {
                bail!(
                    "{} does not end at goal node {}: its last state is not that node's (plan it with --goal {1}, or give the goal the path ends at)",
                    p.display(),
                    a.goal
                );
            }
            path
        }
        None => {
            let metric = a.query.metric(&rm)?;
            let planned = rm.query(
                &Endpoint::Node(start),
                &Endpoint::Node(a.goal),
                metric.as_dyn(),
                &checker,
                &mut rm.edge_cache(),
            )?;
            planned.states.into_iter().map(|s| s.image).collect()
        }
    };
    Ok((start, Query { rm, scene, checker }, path))
}

/// What a simulated run did, on standard output.
fn print_sim_outcome(outcome: &kspace_study::sim_run::RunOutcome) {
    let m = &outcome.metrics;
    let fmt = |v: Option<f64>| v.map_or_else(|| "n/a".to_owned(), |s| format!("{s:.1} s"));
    match outcome.failure_reason() {
        None => outln!(
            "success: reached the goal ({} waypoints), final error {:.1} px",
            outcome.waypoints,
            outcome.final_error_px
        ),
        Some(f) => outln!(
            "failure: {f} (reached {}/{} waypoints)",
            outcome.waypoints_reached,
            outcome.waypoints
        ),
    }
    outln!(
        "system rise {} settling {}; end effector rise {} settling {}; overshoot {:.2} %; execution {:.1} s; joint motion {:.2} rad",
        fmt(m.system.rise_secs),
        fmt(m.system.settling_secs),
        fmt(m.end_effector.rise_secs),
        fmt(m.end_effector.settling_secs),
        m.system.overshoot_pct,
        m.execution_secs,
        outcome.executed_joint_rad
    );
    outln!(
        "as the authors' script scores it: system rise {} settling {}; end effector rise {} settling {}; overshoot {:.2} %",
        fmt(m.authors.system.rise_secs),
        fmt(m.authors.system.settling_secs),
        fmt(m.authors.end_effector.rise_secs),
        fmt(m.authors.end_effector.settling_secs),
        m.authors.system.overshoot_pct,
    );
    outln!(
        "camera delay {:.0} ms (frame age the servo compensated); least 3-D clearance {} ({})",
        1000.0 * outcome.log.camera_delay_secs,
        if outcome.min_clearance_m.is_finite() {
            format!("{:.0} mm", 1000.0 * outcome.min_clearance_m)
        } else {
            "n/a".into()
        },
        if outcome.nearest.is_empty() {
            "nothing near"
        } else {
            &outcome.nearest
        }
    );
    if outcome.log.held_frames > 0 {
        outln!(
            "held the arm still for {} control periods (keypoints missing or stale frames)",
            outcome.log.held_frames
        );
    }
}

/// `--log`, `--json`, `--png` and `--plot` of a simulated run, a dry run
/// included.
fn write_sim_outputs(
    a: &RunArgs,
    rm: &lazy_prm::Roadmap<kspace_types::Sample>,
    scene: &Scene,
    path: &[ImageState],
    outcome: &kspace_study::sim_run::RunOutcome,
) -> Result<()> {
    if let Some(p) = &a.log {
        write_csv(p, &outcome.log, Some(&outcome.true_joints_rad))?;
        outln!(
            "wrote {} ({}true_q columns: the simulator's ground truth)",
            p.display(),
            if a.dry_run {
                "the commands held back; "
            } else {
                ""
            }
        );
    }
    if let Some(p) = &a.json {
        kspace_types::container::write_atomic(p, serde_json::to_string_pretty(outcome)?.as_bytes())
            .with_context(|| format!("cannot write {}", p.display()))?;
        outln!("wrote {}", p.display());
    }
    if let Some(p) = &a.png {
        let verdict = if a.dry_run {
            "dry run (commands held back)"
        } else if outcome.success {
            "success"
        } else {
            "failure"
        };
        let title = format!(
            "{:?} on the {} roadmap: {verdict}",
            Controller::from(a.controller),
            rm.metric_name(),
        );
        run_png(p, scene, path, &outcome.executed, &title, "black: executed")?;
    }
    if let Some(p) = &a.plot {
        write_plot(
            p,
            &outcome.log,
            &format!("{} roadmap, simulated run", rm.metric_name()),
        )?;
    }
    Ok(())
}

/// The rendered camera's pixel path, when `--camera sim-rgb` asks for it.
fn vision(
    a: &RunArgs,
    rm: &lazy_prm::Roadmap<kspace_types::Sample>,
) -> Result<Option<kspace_study::sim_run::Vision>> {
    a.devices.sim_vision(
        (!a.no_track).then(|| rm.nodes().iter().map(|n| n.image.clone()).collect()),
        kspace_vision::TrackerConfig {
            alpha: a.track_alpha,
            min_seen: a.min_seen.min(rm.n_keypoints()),
            ..kspace_vision::TrackerConfig::default()
        },
        kspace_sim::panda::render::RenderConfig {
            seed: a.seed,
            ..kspace_sim::panda::render::RenderConfig::default()
        },
    )
}
