//! Image states: build one from pixels, measure between two, read one from
//! the JSON a user would write.
//!
//! ```sh
//! cargo run -p kspace-types --example image_states
//! ```

use kspace_types::ImageState;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // Three keypoints along an arm, base to tip, in pixels.
    let a = ImageState::new(&[[320.0, 400.0], [360.0, 260.0], [470.0, 210.0]])?;
    let b = ImageState::from_json(br#"{"keypoints": [[320, 400], [380, 270], [500, 240]]}"#)?;
    println!(
        "{} keypoints; image distance {:.1} px; largest keypoint shift {:.1} px",
        a.n_keypoints(),
        a.euclidean_px(&b).ok_or("same keypoint count")?,
        a.max_keypoint_shift_px(&b).ok_or("same keypoint count")?
    );
    // Bad input is an error, never a panic.
    for bad in [
        &b"[[1, 2]]"[..],
        b"[[1, 2], [3, NaN]]",
        b"[[1e300, 2], [3, 4]]",
    ] {
        let e = ImageState::from_json(bad).expect_err("refused");
        println!("refused {}: {e}", String::from_utf8_lossy(bad));
    }
    Ok(())
}
