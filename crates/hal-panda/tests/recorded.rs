//! The recorded camera replays a video and an image folder made here.

#![cfg(feature = "recorded")]
#![allow(clippy::unwrap_used)]

use std::path::Path;

use hal_panda::{RecordedCamera, frame_to_bgr, write_video};
use kspace_types::{DeviceError, Frame, FrameSource};

const W: u32 = 64;
const H: u32 = 48;

/// A dark frame with a bright 8x8 square whose left edge is at `x`.
fn square_at(seq: u64, x: u32) -> Frame {
    let mut rgb = vec![20u8; (W * H * 3) as usize];
    for y in 20..28 {
        for xx in x..x + 8 {
            let i = ((y * W + xx) * 3) as usize;
            rgb[i..i + 3].copy_from_slice(&[250, 200, 30]);
        }
    }
    Frame::new(seq, seq as f64 / 10.0, W, H, rgb).unwrap()
}

/// Mean column of the bright pixels.
fn square_x(f: &Frame) -> f64 {
    let (mut sum, mut n) = (0.0, 0.0);
    for y in 0..H {
        for x in 0..W {
            if f.pixel(x, y).unwrap()[0] > 150 {
                sum += f64::from(x);
                n += 1.0;
            }
        }
    }
    sum / n
}

fn replay(cam: &mut RecordedCamera) -> Vec<Frame> {
    let mut out = Vec::new();
    while let Some(f) = cam.next_frame().unwrap() {
        out.push(f);
    }
    out
}

#[test]
fn a_video_made_here_replays_with_its_frames_and_times() {
    let dir = tempdir("video");
    let path = dir.join("run.avi");
    let frames: Vec<Frame> = (0..12).map(|i| square_at(i, 4 + 4 * i as u32)).collect();
    write_video(&path, 10.0, &frames).unwrap();

    let mut cam = RecordedCamera::open_video(&path).unwrap();
    assert_eq!(cam.info().image_size_px, [W, H]);
    let back = replay(&mut cam);
    assert_eq!(back.len(), frames.len());
    for (i, (a, b)) in frames.iter().zip(&back).enumerate() {
        assert_eq!(b.seq(), i as u64);
        assert!(
            (b.t_secs() - a.t_secs()).abs() < 1e-6,
            "frame {i} at {} s, written at {} s",
            b.t_secs(),
            a.t_secs()
        );
        // MJPEG is lossy; the square stays where it was.
        assert!((square_x(a) - square_x(b)).abs() < 0.5, "frame {i}");
    }
    // Once ended, it stays ended.
    assert!(cam.next_frame().unwrap().is_none());
}

#[test]
fn an_image_folder_replays_in_name_order_with_its_csv_times() {
    let dir = tempdir("frames");
    for i in 0..5u64 {
        let mat = frame_to_bgr(&square_at(i, 10 + 5 * i as u32)).unwrap();
        let name = dir.join(format!("f{i:03}.png"));
        opencv::imgcodecs::imwrite_def(name.to_str().unwrap(), &mat).unwrap();
    }
    let mut cam = RecordedCamera::open_frames(&dir).unwrap();
    let back = replay(&mut cam);
    let ts: Vec<f64> = back.iter().map(Frame::t_secs).collect();
    assert_eq!(
        ts,
        vec![0.0, 1.0 / 30.0, 2.0 / 30.0, 3.0 / 30.0, 4.0 / 30.0]
    );
    assert_eq!(square_x(&back[3]), 28.5);

    // Times from the CSV, passed on as written (out of order included).
    std::fs::write(
        dir.join("timestamps.csv"),
        "file,t_secs\nf000.png,5.0\nf001.png,5.1\nf002.png,5.05\nf003.png,5.2\nf004.png,5.3\n",
    )
    .unwrap();
    let mut cam = RecordedCamera::open_frames(&dir).unwrap();
    let ts: Vec<f64> = replay(&mut cam).iter().map(Frame::t_secs).collect();
    assert_eq!(ts, vec![5.0, 5.1, 5.05, 5.2, 5.3]);

    // A CSV that misses an image is refused by name.
    std::fs::write(dir.join("timestamps.csv"), "f000.png,1\n").unwrap();
    let e = RecordedCamera::open_frames(&dir).err().unwrap().to_string();
    assert!(e.contains("no time for f001.png"), "{e}");
    std::fs::write(dir.join("timestamps.csv"), "f000.png,soon\n").unwrap();
    let e = RecordedCamera::open_frames(&dir).err().unwrap().to_string();
    assert!(e.contains("not a time"), "{e}");
}

#[test]
fn missing_or_corrupt_recordings_fail_cleanly() {
    let dir = tempdir("bad");
    let missing = RecordedCamera::open_video(&dir.join("nope.avi"))
        .err()
        .unwrap();
    assert!(matches!(missing, DeviceError::Unavailable(_)), "{missing}");
    let junk = dir.join("junk.avi");
    std::fs::write(&junk, b"RIFF\x10\0\0\0AVI definitely not a video").unwrap();
    let e = RecordedCamera::open_video(&junk).err().unwrap();
    assert!(matches!(e, DeviceError::Unavailable(_)), "{e}");
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let e = RecordedCamera::open_frames(&empty)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("no .png"), "{e}");
    // An image of another size mid-folder is a fault on that frame.
    let mat = frame_to_bgr(&square_at(0, 0)).unwrap();
    opencv::imgcodecs::imwrite_def(empty.join("a.png").to_str().unwrap(), &mat).unwrap();
    let small = Frame::new(0, 0.0, 8, 8, vec![0; 192]).unwrap();
    let mat = frame_to_bgr(&small).unwrap();
    opencv::imgcodecs::imwrite_def(empty.join("b.png").to_str().unwrap(), &mat).unwrap();
    let mut cam = RecordedCamera::open_frames(&empty).unwrap();
    assert!(cam.next_frame().unwrap().is_some());
    let e = cam.next_frame().err().unwrap().to_string();
    assert!(e.contains("8x8"), "{e}");
}

fn tempdir(name: &str) -> std::path::PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("recorded-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}
