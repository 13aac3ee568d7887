//! The RealSense backend on a machine without a camera fails cleanly and
//! quickly; with one (`KSPACE_REALSENSE_SERIAL` set), it streams.

#![cfg(feature = "realsense")]

use std::time::{Duration, Instant};

use hal_panda::{RealSenseCamera, RealSenseConfig};
use kspace_types::{DeviceError, FrameSource};

#[test]
fn no_camera_is_a_clear_error_not_a_hang() {
    if std::env::var_os("KSPACE_REALSENSE_SERIAL").is_some() {
        eprintln!("skipped: KSPACE_REALSENSE_SERIAL names a camera");
        return;
    }
    let t = Instant::now();
    let e = RealSenseCamera::open(&RealSenseConfig::default())
        .err()
        .expect("no camera is attached, yet it opened");
    assert!(matches!(e, DeviceError::Unavailable(_)), "{e}");
    assert!(e.to_string().contains("no RealSense device"), "{e}");
    let serial = RealSenseConfig {
        serial: Some("123456789012".into()),
        ..RealSenseConfig::default()
    };
    let e = RealSenseCamera::open(&serial).err().expect("opened");
    assert!(e.to_string().contains("serial 123456789012"), "{e}");
    assert!(
        t.elapsed() < Duration::from_secs(20),
        "took {:?}",
        t.elapsed()
    );
}

#[test]
fn an_attached_camera_streams_frames_with_intrinsics() {
    let Some(serial) = std::env::var_os("KSPACE_REALSENSE_SERIAL") else {
        eprintln!("skipped: no camera here (set KSPACE_REALSENSE_SERIAL to run it)");
        return;
    };
    let cfg = RealSenseConfig {
        serial: Some(serial.to_string_lossy().into_owned()),
        ..RealSenseConfig::default()
    };
    let mut cam = RealSenseCamera::open(&cfg).unwrap();
    let info = cam.info();
    assert_eq!(info.image_size_px, [640, 480]);
    assert!(info.intrinsics.is_some());
    let a = cam.next_frame().unwrap().unwrap();
    let b = cam.next_frame().unwrap().unwrap();
    assert!(b.t_secs() > a.t_secs());
}
