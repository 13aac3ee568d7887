//! How wide the arm is around its keypoint chain, measured from pictures.

use kspace_types::ImageState;

use crate::geometry::point_segment_distance;

/// Each chain segment's radius in one picture, starting from `base` (one
/// radius a segment, or empty for none): every pixel of the arm's
/// silhouette `mask` (row-major, `width` wide, true on the arm) that no
/// segment's capsule of its base radius covers goes to the segment it is
/// least beyond, whose radius grows to reach it (pixel centres, plus half
/// a pixel's diagonal). With the result the chain's capsules cover the
/// silhouette. With no base every pixel goes to its nearest segment. On a
/// real camera the mask can come from the difference to a picture
/// without the arm.
///
/// Segments that got no pixel keep their base (0 without one); a mask
/// whose length is not a multiple of `width` is read up to its last whole
/// row.
pub fn body_radii_from_mask(
    mask: &[bool],
    width: usize,
    chain: &ImageState,
    base: &[f64],
) -> Vec<f64> {
    let pts: Vec<[f64; 2]> = chain.points().collect();
    let n_seg = pts.len().saturating_sub(1);
    let base: Vec<f64> = (0..n_seg)
        .map(|i| base.get(i).copied().unwrap_or(0.0))
        .collect();
    let mut radii = base.clone();
    if n_seg == 0 || width == 0 {
        return radii;
    }
    let rows = mask.len() / width;
    for y in 0..rows {
        for x in 0..width {
            if !mask[y * width + x] {
                continue;
            }
            let p = [x as f64 + 0.5, y as f64 + 0.5];
            let reach = |i: usize| {
                point_segment_distance(p, pts[i], pts[i + 1]) + std::f64::consts::FRAC_1_SQRT_2
            };
            let (best, beyond) = (0..n_seg)
                .map(|i| (i, reach(i) - base[i]))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("at least one segment");
            if beyond > 0.0 {
                radii[best] = radii[best].max(base[best] + beyond);
            }
        }
    }
    radii
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_thick_bar_gives_its_half_width() {
        // A bar 10 px wide around the segment (10, 20)-(50, 20), with a
        // blob of radius 6 around the point (70, 20) on the next segment.
        let (w, h) = (100usize, 40usize);
        let mut mask = vec![false; w * h];
        for y in 0..h {
            for x in 0..w {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let bar = (10.0..50.0).contains(&px) && (py - 20.0).abs() < 5.0;
                let blob = (px - 70.0).hypot(py - 20.0) < 6.0;
                mask[y * w + x] = bar || blob;
            }
        }
        let chain = ImageState::new(&[[10.0, 20.0], [50.0, 20.0], [90.0, 20.0]]).expect("state");
        let r = body_radii_from_mask(&mask, w, &chain, &[]);
        assert_eq!(r.len(), 2);
        assert!((r[0] - 5.0).abs() < 1.0, "{r:?}");
        assert!((r[1] - 6.0).abs() < 1.0, "{r:?}");
        // Nothing seen: zero width.
        assert_eq!(
            body_radii_from_mask(&vec![false; w * h], w, &chain, &[]),
            vec![0.0, 0.0]
        );
        // A base that already covers the bar leaves it; the blob, beyond
        // the second segment's base of 2, grows that one only.
        let r = body_radii_from_mask(&mask, w, &chain, &[8.0, 2.0]);
        assert_eq!(r[0], 8.0);
        assert!((r[1] - 6.0).abs() < 1.0, "{r:?}");
    }
}
