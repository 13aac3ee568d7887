//! What every `planner-app run` shares, on the simulator or a rig: the
//! path file it may follow, the dry run's verdict, and the pictures it
//! draws.

use anyhow::{Result, bail};

use collision_polygon::Scene;
use kspace_study::RunFailure;
use kspace_types::ImageState;

use crate::draw::{Canvas, ramp};

/// The waypoints of a path file (`plan --out`), validated.
pub fn read_path(path: &std::path::Path) -> Result<Vec<ImageState>> {
    Ok(lazy_prm::PathFile::read(path)?.states())
}

/// `--png`: the scene, the planned path's chains and tool-tip track
/// (green) and the executed tool-tip track (black) with the last chain.
pub fn run_png(
    p: &std::path::Path,
    scene: &Scene,
    path: &[ImageState],
    executed: &[ImageState],
    title: &str,
    executed_note: &str,
) -> Result<()> {
    let mut c = Canvas::new(scene.image_size[0], scene.image_size[1])?;
    c.scene(scene)?;
    let n = path.len().max(2) - 1;
    for (i, s) in path.iter().enumerate() {
        c.chain(s, ramp(i as f64 / n as f64), 1)?;
    }
    let planned: Vec<[f64; 2]> = path.iter().filter_map(|s| s.points().last()).collect();
    c.polyline(&planned, (30, 150, 30), 2)?;
    let tips: Vec<[f64; 2]> = executed.iter().filter_map(|s| s.points().last()).collect();
    c.polyline(&tips, (20, 20, 20), 1)?;
    if let Some(last) = executed.last() {
        c.chain(last, (20, 20, 20), 2)?;
    }
    c.label(title, 0)?;
    c.label(&format!("green: planned tool-tip path; {executed_note}"), 1)?;
    c.save(p)?;
    outln!("wrote {}", p.display());
    Ok(())
}

/// `--plot`: the run's error over time.
pub fn write_plot(path: &std::path::Path, log: &servo_adaptive::RunLog, title: &str) -> Result<()> {
    let chart = kspace_study::charts::run_error(log, title, 720, 420)?;
    crate::draw::save_chart(path, &chart)?;
    outln!("wrote {}", path.display());
    Ok(())
}

/// Prints what a dry run did; fails when a device failed (the camera or
/// the robot: a recording with an unreadable frame) or no command was
/// computed. The controller's own stops (divergence, with an arm that does
/// not move) are what a rehearsal expects.
pub fn dry_run_verdict(
    log: &servo_adaptive::RunLog,
    failure: Option<&RunFailure>,
    moved_rad: f64,
) -> Result<()> {
    let n = log.steps.len();
    let peak = log
        .steps
        .iter()
        .flat_map(|s| s.qdot_rad_s.iter())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    outln!(
        "dry run: {n} commands computed and held back over {:.1} s (largest |qdot| {peak:.3} rad/s); the arm moved {moved_rad:.4} rad",
        log.steps.last().map_or(0.0, |s| s.t_secs)
    );
    match failure {
        Some(RunFailure::RehearsalEnded { .. }) => {}
        Some(RunFailure::Servo(servo_adaptive::ServoError::RecordingEnded)) => {
            outln!("the recording ended before the rehearsal's time");
        }
        Some(f) if f.is_device() => bail!("the dry run stopped on a device fault: {f}"),
        Some(f) => outln!(
            "the controller stopped: {f} (expected without motion: it learns its Jacobian from the arm's response)"
        ),
        None => outln!("the controller finished"),
    }
    if n == 0 {
        bail!("the dry run computed no command");
    }
    Ok(())
}
