//! The Franka backend end to end against a real FCI server on the loopback
//! interface: franka-sim (MuJoCo physics, the FR3's protocol v10, the real
//! robot's motion-limit checks enforced, so a command over Franka's
//! velocity, acceleration or jerk limits aborts the motion with a reflex).
//!
//! Needs feature `franka` and `KSPACE_FRANKA_SIM_PYTHON` naming a Python
//! with `franka-sim` installed (`cargo xtask test` makes one); without it
//! each server test says it was skipped and why.

#![cfg(feature = "franka")]

use std::net::TcpListener;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use hal_panda::{FrankaConfig, FrankaRobot, FrankaSim};
use kspace_types::{DeviceError, JointReadout, VelocityRobot};

/// franka-sim for `test`, its log in `target/franka-sim-TEST.log`, or
/// `None` when the test is skipped.
fn server(test: &str) -> Option<FrankaSim> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let log = root.join(format!("target/franka-sim-{test}.log"));
    FrankaSim::from_env(test, &root, &log)
}

#[test]
fn an_unreachable_arm_fails_fast_and_cleanly() {
    let port = TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let t = Instant::now();
    let err = FrankaRobot::connect(FrankaConfig::new(&format!("127.0.0.1:{port}")))
        .expect_err("nothing listens there");
    assert!(matches!(err, DeviceError::Unavailable(_)), "{err}");
    assert!(err.to_string().contains("cannot connect"), "{err}");
    assert!(
        t.elapsed() < Duration::from_secs(5),
        "took {:?}",
        t.elapsed()
    );
}

/// Regression (hostile input round 2): a host that accepts the TCP
/// connection on the FCI port and never answers hung `robot check` for
/// good (franka-rs waits for the handshake without a deadline). Now the
/// connect gives up after its timeout, naming the host.
#[test]
fn a_host_that_accepts_but_never_answers_fails_after_the_connect_timeout() {
    let listener = TcpListener::bind("127.0.0.1:0").expect("a free port");
    let port = listener.local_addr().expect("bound").port();
    // Accept and hold every connection, saying nothing.
    std::thread::spawn(move || {
        let mut held = Vec::new();
        for stream in listener.incoming().flatten() {
            held.push(stream);
        }
    });
    let host = format!("127.0.0.1:{port}");
    let t = Instant::now();
    let err = FrankaRobot::connect(FrankaConfig {
        connect_timeout_secs: 2.0,
        ..FrankaConfig::new(&host)
    })
    .expect_err("the host never answers");
    let waited = t.elapsed();
    assert!(matches!(err, DeviceError::Unavailable(_)), "{err}");
    assert!(
        err.to_string().contains(&host) && err.to_string().contains("handshake"),
        "{err}"
    );
    assert!(
        waited >= Duration::from_secs(2) && waited < Duration::from_secs(10),
        "took {waited:?}"
    );
}

#[test]
fn a_streamed_motion_moves_the_arm_within_the_limits_and_ends_at_rest() {
    let Some(server) = server("a_streamed_motion") else {
        return;
    };
    let mut robot = server.connect().expect("connect to franka-sim");
    assert_eq!(
        robot.server_version(),
        10,
        "franka-sim speaks the FR3's protocol"
    );
    let q0 = robot.read_joints_rad().expect("state");
    assert_eq!(q0.len(), 7);
    // 2 s of targets at 20 Hz: joints 2, 4 and 6 out and back, with steps
    // the rate limiter must smooth (the server aborts any command over
    // Franka's limits).
    let dt = 0.05;
    for k in 0..40 {
        let s = if k < 20 { 1.0 } else { -1.0 };
        robot
            .command_velocity(&[0.2 * s, -0.3 * s, 0.4 * s], dt)
            .unwrap_or_else(|e| panic!("step {k}: {e}"));
    }
    robot.stop().expect("stops cleanly");
    let dq = robot.joint_velocities_rad_s();
    // stop() returns once every measured velocity settled under 0.01 rad/s.
    assert!(dq.iter().all(|v| v.abs() < 0.01), "not at rest: {dq:?}");
    let q1 = robot.read_joints_rad().expect("state");
    let moved: f64 = [1, 3, 5].iter().map(|&j| (q1[j] - q0[j]).abs()).sum();
    let peak = robot.peak_velocity_rad_s();
    assert!(peak[1] > 0.2, "the arm barely moved: peak {peak:?}");
    assert!(
        moved < 0.2,
        "out and back should return near the start: {moved}"
    );
    for (p, l) in peak.iter().zip(robot.velocity_limits_rad_s()) {
        assert!(*p <= l, "peak {p} over the limit {l}");
    }
    assert_eq!(robot.watchdog_trips(), 0);
    // A second motion starts and ends as cleanly.
    robot.command_velocity(&[0.0, 0.1, 0.0], dt).expect("moves");
    robot.stop().expect("stops");
}

#[test]
fn the_watchdog_brings_a_quiet_controllers_arm_to_rest() {
    let Some(server) = server("the_watchdog") else {
        return;
    };
    let mut robot = server.connect().expect("connect to franka-sim");
    robot
        .command_velocity(&[0.0, 0.3, 0.0], 0.05)
        .expect("moves");
    // The controller goes quiet (a hung vision pipeline): the watchdog
    // trips and the arm comes to rest, within 5 s.
    let deadline = Instant::now() + Duration::from_secs(5);
    while !(robot.watchdog_trips() == 1 && robot.joint_velocities_rad_s()[3].abs() < 0.02) {
        assert!(
            Instant::now() < deadline,
            "after 5 s without targets: {} watchdog trips, velocities {:?}",
            robot.watchdog_trips(),
            robot.joint_velocities_rad_s()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(robot.watchdog_trips(), 1);
    robot.stop().expect("stops");
    assert_eq!(robot.watchdog_trips(), 1, "the count outlives the motion");
}

#[test]
fn a_connection_lost_mid_motion_is_a_clear_error_not_a_hang() {
    let Some(mut server) = server("a_connection_lost") else {
        return;
    };
    let mut robot = server.connect().expect("connect to franka-sim");
    robot
        .command_velocity(&[0.0, 0.2, 0.0], 0.05)
        .expect("moves");
    server.kill().expect("kill the server");
    let t = Instant::now();
    let mut err = None;
    while t.elapsed() < Duration::from_secs(5) {
        if let Err(e) = robot.command_velocity(&[0.0, 0.2, 0.0], 0.05) {
            err = Some(e);
            break;
        }
    }
    let err = err.expect("the lost connection must surface within 5 s");
    assert!(matches!(err, DeviceError::Fault(_)), "{err}");
    eprintln!("reported: {err}");
    let t = Instant::now();
    drop(robot);
    assert!(t.elapsed() < Duration::from_secs(5), "drop hung");
}
