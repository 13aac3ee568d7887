//! Auto-labelled frames: labels from the kinematics, hidden keypoints
//! marked, and the on-disk layout read back as written (or refused).

#![allow(clippy::unwrap_used)]

use hal_panda::labels::{LABELS_FILE, read_labelled, write_labelled};
use kspace_sim::panda::render::{LabelConfig, RenderConfig, labelled_frames};
use kspace_sim::panda::{SimConfig, SimPanda, label_ranges};

fn cfg(n: usize, occluders: f64) -> LabelConfig {
    LabelConfig {
        n_frames: n,
        ranges_rad: label_ranges(&[1, 3, 5]),
        occluder_prob: occluders,
        visibility_tolerance_m: 0.2,
        seed: 5,
    }
}

#[test]
fn labels_are_the_projections_of_the_pose_and_round_trip() {
    let sim = SimConfig::default();
    let items = labelled_frames(&sim, &RenderConfig::default(), &cfg(6, 0.0), |_, _| {}).unwrap();
    assert_eq!(items.len(), 6);
    // Without occluders every keypoint is seen, inside the picture, on a
    // pixel of the arm (not the background's grey-blue); the tool tip is a
    // point between the fingers, so it may show the background.
    for it in &items {
        for p in &it.keypoints[..8] {
            let p = p.unwrap();
            let c = it.frame.pixel(p[0] as u32, p[1] as u32).unwrap();
            let blueish = c[2] > c[0] + 12;
            assert!(!blueish, "a label at {p:?} on background {c:?}");
        }
    }
    let _ = SimPanda::new(sim).unwrap();
    let dir = std::env::temp_dir().join(format!("kspace-labels-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let names: Vec<String> = (0..9).map(|k| format!("k{k}")).collect();
    write_labelled(&dir, &items, &names).unwrap();
    let (back, back_names) = read_labelled(&dir).unwrap();
    assert_eq!(back_names, names);
    for (a, b) in items.iter().zip(&back) {
        assert_eq!(a.frame.rgb(), b.frame.rgb(), "PNG is lossless");
        assert_eq!(a.keypoints, b.keypoints);
    }

    // Malformed indexes are refused with the reason.
    let index = dir.join(LABELS_FILE);
    let good = std::fs::read_to_string(&index).unwrap();
    std::fs::write(&index, good.replacen("\"images\"", "\"imagez\"", 1)).unwrap();
    assert!(read_labelled(&dir).is_err());
    std::fs::write(
        &index,
        good.replacen("images/000001.png", "../../etc/passwd", 1),
    )
    .unwrap();
    let e = read_labelled(&dir).err().unwrap().to_string();
    assert!(e.contains("leaves the folder"), "{e}");
    let v: serde_json::Value = serde_json::from_str(&good).unwrap();
    let mut short = v.clone();
    short["images"][0]["keypoints"]
        .as_array_mut()
        .unwrap()
        .pop();
    std::fs::write(&index, serde_json::to_string(&short).unwrap()).unwrap();
    let e = read_labelled(&dir).err().unwrap().to_string();
    assert!(e.contains("8 labels for 9 keypoints"), "{e}");
    std::fs::remove_file(dir.join("images/000002.png")).unwrap();
    std::fs::write(&index, &good).unwrap();
    assert!(read_labelled(&dir).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn occluders_hide_keypoints_in_the_labels() {
    let items = labelled_frames(
        &SimConfig::default(),
        &RenderConfig::default(),
        &cfg(40, 1.0),
        |_, _| {},
    )
    .unwrap();
    let hidden: usize = items
        .iter()
        .map(|i| i.keypoints.iter().filter(|k| k.is_none()).count())
        .sum();
    assert!(hidden > 0, "40 frames with boxes in front hid no keypoint");
    assert!(hidden < 40 * 9 / 2, "{hidden} of 360 hidden");
}

#[test]
fn kpdatagenerator_images_import_into_the_layout() {
    use hal_panda::labels::import_kpdg;
    let items = labelled_frames(
        &SimConfig::default(),
        &RenderConfig::default(),
        &cfg(3, 0.0),
        |_, _| {},
    )
    .unwrap();
    let root = std::env::temp_dir().join(format!("kspace-kpdg-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let src = root.join("kpdg");
    std::fs::create_dir_all(&src).unwrap();
    // KPDataGenerator's layout: `<id>.json` beside `<id>.rgb.jpg`; ids out
    // of name order; the second image hides keypoint 4.
    for (k, it) in items.iter().enumerate() {
        let id = 10 - k;
        let image = format!("{id:06}.rgb.jpg");
        let mat = hal_panda::frame_to_bgr(&it.frame).unwrap();
        hal_panda::write_image(&src.join(&image), &mat).unwrap();
        let kps: Vec<serde_json::Value> = it
            .keypoints
            .iter()
            .enumerate()
            .map(|(j, p)| {
                let p = p.unwrap();
                let v = if k == 1 && j == 4 { 0 } else { 2 };
                serde_json::json!([[p[0], p[1], v]])
            })
            .collect();
        let json =
            serde_json::json!({"id": id, "image_rgb": image, "bboxes": [], "keypoints": kps});
        std::fs::write(src.join(format!("{id:06}.json")), json.to_string()).unwrap();
    }
    let out = root.join("labelled");
    let r = import_kpdg(&src, &out).unwrap();
    assert_eq!((r.images, r.keypoints, r.hidden), (3, 9, 1));
    let (back, names) = read_labelled(&out).unwrap();
    assert_eq!(names[0], "kp0");
    // In id order: the last item written (id 8) comes first.
    for (b, it) in back.iter().zip(items.iter().rev()) {
        let (w, h) = (it.frame.width(), it.frame.height());
        assert_eq!((b.frame.width(), b.frame.height()), (w, h));
        // JPEG: close, not equal.
        let diff: f64 = b
            .frame
            .rgb()
            .iter()
            .zip(it.frame.rgb())
            .map(|(x, y)| f64::from(x.abs_diff(*y)))
            .sum::<f64>()
            / f64::from(w * h * 3);
        assert!(diff < 4.0, "mean difference {diff}");
    }
    assert_eq!(back[1].keypoints[4], None);
    assert_eq!(back[1].keypoints[3], items[1].keypoints[3]);
    assert_eq!(back[0].keypoints, items[2].keypoints);

    // A missing image and a label outside the picture are refused by name.
    std::fs::remove_file(src.join("000009.rgb.jpg")).unwrap();
    let e = import_kpdg(&src, &root.join("x")).unwrap_err().to_string();
    assert!(
        e.contains("000009.json") && e.contains("image is missing"),
        "{e}"
    );
    let mat = hal_panda::frame_to_bgr(&items[1].frame).unwrap();
    hal_panda::write_image(&src.join("000009.rgb.jpg"), &mat).unwrap();
    let bad = serde_json::json!({"id": 9, "image_rgb": "000009.rgb.jpg", "keypoints": vec![serde_json::json!([700.0, 10.0, 2]); 9]});
    std::fs::write(src.join("000009.json"), bad.to_string()).unwrap();
    let e = import_kpdg(&src, &root.join("y")).unwrap_err().to_string();
    assert!(e.contains("outside"), "{e}");
    let _ = std::fs::remove_dir_all(&root);
}
