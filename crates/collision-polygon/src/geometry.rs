//! Exact 2-D predicates on points, segments and polygons, in pixels.

/// A point or vector in pixels.
pub type P2 = [f64; 2];

/// `a - b`.
pub fn sub(a: P2, b: P2) -> P2 {
    [a[0] - b[0], a[1] - b[1]]
}

pub(crate) fn cross(a: P2, b: P2) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

fn dot(a: P2, b: P2) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// Signed area of the triangle (a, b, c), times two (positive when
/// counter-clockwise in a y-up frame).
pub fn orient(a: P2, b: P2, c: P2) -> f64 {
    cross(sub(b, a), sub(c, a))
}

/// Distance from `p` to the segment `a`-`b` (a point when `a == b`).
pub fn point_segment_distance(p: P2, a: P2, b: P2) -> f64 {
    let d = sub(p, closest_point_on_segment(p, a, b));
    dot(d, d).sqrt()
}

fn on_segment(p: P2, a: P2, b: P2) -> bool {
    p[0] >= a[0].min(b[0])
        && p[0] <= a[0].max(b[0])
        && p[1] >= a[1].min(b[1])
        && p[1] <= a[1].max(b[1])
}

/// The point of segment `a`-`b` nearest to `p`.
pub fn closest_point_on_segment(p: P2, a: P2, b: P2) -> P2 {
    let ab = sub(b, a);
    let len2 = dot(ab, ab);
    let t = if len2 > 0.0 {
        (dot(sub(p, a), ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    [a[0] + t * ab[0], a[1] + t * ab[1]]
}

/// Whether segments `a`-`b` and `c`-`d` share a point (touching counts).
pub fn segments_intersect(a: P2, b: P2, c: P2, d: P2) -> bool {
    let (d1, d2) = (orient(c, d, a), orient(c, d, b));
    let (d3, d4) = (orient(a, b, c), orient(a, b, d));
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    (d1 == 0.0 && on_segment(a, c, d))
        || (d2 == 0.0 && on_segment(b, c, d))
        || (d3 == 0.0 && on_segment(c, a, b))
        || (d4 == 0.0 && on_segment(d, a, b))
}

/// Distance between segments `a`-`b` and `c`-`d` (0 when they meet).
pub fn segment_segment_distance(a: P2, b: P2, c: P2, d: P2) -> f64 {
    if segments_intersect(a, b, c, d) {
        return 0.0;
    }
    point_segment_distance(a, c, d)
        .min(point_segment_distance(b, c, d))
        .min(point_segment_distance(c, a, b))
        .min(point_segment_distance(d, a, b))
}

/// Whether `p` lies inside or on the closed polygon `poly` (any simple
/// polygon, concave too; even-odd rule).
pub fn point_in_polygon(p: P2, poly: &[P2]) -> bool {
    let n = poly.len();
    if n < 3 {
        return false;
    }
    let mut inside = false;
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        if point_segment_distance(p, a, b) == 0.0 {
            return true;
        }
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
    }
    inside
}

/// The edges of a closed polygon (or of a segment / point, for fewer than
/// three vertices).
pub(crate) fn edges(poly: &[P2]) -> impl Iterator<Item = (P2, P2)> + '_ {
    let n = poly.len();
    let count = match n {
        0 => 0,
        1 | 2 => 1,
        _ => n,
    };
    (0..count).map(move |i| (poly[i], poly[(i + 1) % n]))
}

/// Distance between two regions given by their boundaries, each a simple
/// polygon (>= 3 vertices, filled), a segment (2) or a point (1). Zero when
/// they overlap.
pub fn region_distance(a: &[P2], b: &[P2]) -> f64 {
    if a.len() >= 3 && b.iter().any(|&p| point_in_polygon(p, a)) {
        return 0.0;
    }
    if b.len() >= 3 && a.iter().any(|&p| point_in_polygon(p, b)) {
        return 0.0;
    }
    let mut best = f64::INFINITY;
    for (p, q) in edges(a) {
        for (r, s) in edges(b) {
            best = best.min(segment_segment_distance(p, q, r, s));
            if best == 0.0 {
                return 0.0;
            }
        }
    }
    best
}

/// Distance from `p` to a region (as [`region_distance`]).
pub fn point_region_distance(p: P2, region: &[P2]) -> f64 {
    region_distance(&[p], region)
}

/// The convex hull of up to a few points, counter-clockwise in a y-up
/// frame (Andrew's monotone chain). Collinear and repeated points are
/// dropped, so the result has 1, 2 or >= 3 vertices.
pub fn convex_hull(points: &[P2]) -> Vec<P2> {
    let mut pts: Vec<P2> = points.to_vec();
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() <= 2 {
        return pts;
    }
    let mut hull: Vec<P2> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &P2>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && orient(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    if hull.len() < 2 {
        // Every point collinear and the chain collapsed: keep the extremes.
        return vec![pts[0], pts[pts.len() - 1]];
    }
    hull
}

/// Twice the signed area of a polygon.
pub(crate) fn signed_area2(poly: &[P2]) -> f64 {
    (0..poly.len())
        .map(|i| cross(poly[i], poly[(i + 1) % poly.len()]))
        .sum()
}

/// Whether a polygon's edges meet only at shared vertices of neighbours.
pub(crate) fn is_simple(poly: &[P2]) -> bool {
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        for j in (i + 1)..n {
            let adjacent = j == i + 1 || (i == 0 && j == n - 1);
            let (c, d) = (poly[j], poly[(j + 1) % n]);
            if adjacent {
                // Neighbours share one vertex; they must not fold back
                // onto each other.
                let (prev, shared, next) = if j == i + 1 { (a, b, d) } else { (c, a, b) };
                if orient(prev, shared, next) == 0.0
                    && dot(sub(shared, prev), sub(next, shared)) < 0.0
                {
                    return false;
                }
            } else if segments_intersect(a, b, c, d) {
                return false;
            }
        }
    }
    true
}

/// Whether a polygon (either orientation) is convex: every turn the
/// same way, collinear corners allowed.
pub fn is_convex(poly: &[P2]) -> bool {
    let n = poly.len();
    let (mut pos, mut neg) = (false, false);
    for i in 0..n {
        let o = orient(poly[i], poly[(i + 1) % n], poly[(i + 2) % n]);
        pos |= o > 0.0;
        neg |= o < 0.0;
    }
    !(pos && neg)
}

/// Splits a simple polygon (either orientation, concave too) into
/// triangles by ear clipping: `n - 2` of them for `n` corners, covering
/// exactly the polygon. Collinear corners are dropped first.
pub fn triangulate(poly: &[P2]) -> Vec<[P2; 3]> {
    let ccw = signed_area2(poly) > 0.0;
    let mut idx: Vec<usize> = (0..poly.len()).collect();
    let turn = |a: P2, b: P2, c: P2| {
        let o = orient(a, b, c);
        if ccw { o } else { -o }
    };
    let mut out = Vec::new();
    let mut guard = 0;
    while idx.len() > 3 && guard < 4 * poly.len() * poly.len() {
        guard += 1;
        let n = idx.len();
        let mut clipped = false;
        for k in 0..n {
            let (ia, ib, ic) = (idx[(k + n - 1) % n], idx[k], idx[(k + 1) % n]);
            let (a, b, c) = (poly[ia], poly[ib], poly[ic]);
            let t = turn(a, b, c);
            if t == 0.0 {
                // A collinear corner adds no area.
                idx.remove(k);
                clipped = true;
                break;
            }
            if t < 0.0 {
                continue;
            }
            let inside = idx.iter().any(|&j| {
                j != ia
                    && j != ib
                    && j != ic
                    && turn(a, b, poly[j]) >= 0.0
                    && turn(b, c, poly[j]) >= 0.0
                    && turn(c, a, poly[j]) >= 0.0
            });
            if !inside {
                out.push([a, b, c]);
                idx.remove(k);
                clipped = true;
                break;
            }
        }
        if !clipped {
            break;
        }
    }
    if idx.len() == 3 {
        let (a, b, c) = (poly[idx[0]], poly[idx[1]], poly[idx[2]]);
        if orient(a, b, c) != 0.0 {
            out.push([a, b, c]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_distances() {
        assert_eq!(
            point_segment_distance([0.0, 1.0], [-1.0, 0.0], [1.0, 0.0]),
            1.0
        );
        assert_eq!(
            point_segment_distance([3.0, 4.0], [0.0, 0.0], [0.0, 0.0]),
            5.0
        );
        assert!(segments_intersect(
            [0.0, 0.0],
            [2.0, 2.0],
            [0.0, 2.0],
            [2.0, 0.0]
        ));
        assert!(
            segments_intersect([0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 5.0]),
            "touching counts"
        );
        assert!(!segments_intersect(
            [0.0, 0.0],
            [1.0, 0.0],
            [0.0, 1.0],
            [1.0, 1.0]
        ));
        assert_eq!(
            segment_segment_distance([0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]),
            1.0
        );
    }

    #[test]
    fn concave_point_in_polygon() {
        // A "U": the notch between the arms is outside.
        let u = [
            [0.0, 0.0],
            [3.0, 0.0],
            [3.0, 3.0],
            [2.0, 3.0],
            [2.0, 1.0],
            [1.0, 1.0],
            [1.0, 3.0],
            [0.0, 3.0],
        ];
        assert!(point_in_polygon([0.5, 2.0], &u));
        assert!(!point_in_polygon([1.5, 2.0], &u));
        assert!(point_in_polygon([3.0, 1.5], &u), "boundary counts");
    }

    #[test]
    fn hull_of_square_and_degenerate_sets() {
        let h = convex_hull(&[[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0], [0.5, 0.5]]);
        assert_eq!(h.len(), 4);
        assert_eq!(convex_hull(&[[1.0, 1.0], [1.0, 1.0]]).len(), 1);
        assert_eq!(
            convex_hull(&[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]),
            vec![[0.0, 0.0], [2.0, 2.0]]
        );
    }

    #[test]
    fn region_distance_cases() {
        let sq = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]];
        assert_eq!(region_distance(&[[1.0, 1.0]], &sq), 0.0, "point inside");
        assert_eq!(region_distance(&[[5.0, 1.0]], &sq), 3.0);
        let big = [[-10.0, -10.0], [10.0, -10.0], [10.0, 10.0], [-10.0, 10.0]];
        assert_eq!(region_distance(&big, &sq), 0.0, "containment");
    }

    #[test]
    fn simplicity() {
        assert!(is_simple(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]));
        assert!(
            !is_simple(&[[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]),
            "bow tie"
        );
    }

    #[test]
    fn triangles_cover_a_concave_polygon_exactly() {
        // The shelf's outline: a back panel and three boards (a comb).
        let shelf: Vec<P2> = vec![
            [430.0, 60.0],
            [510.0, 60.0],
            [510.0, 360.0],
            [430.0, 360.0],
            [430.0, 350.0],
            [500.0, 350.0],
            [500.0, 250.0],
            [430.0, 250.0],
            [430.0, 240.0],
            [500.0, 240.0],
            [500.0, 160.0],
            [430.0, 160.0],
            [430.0, 150.0],
            [500.0, 150.0],
            [500.0, 70.0],
            [430.0, 70.0],
        ];
        assert!(!is_convex(&shelf));
        for poly in [shelf.clone(), shelf.iter().rev().copied().collect()] {
            let tris = triangulate(&poly);
            let area: f64 = tris
                .iter()
                .map(|t| orient(t[0], t[1], t[2]).abs() / 2.0)
                .sum();
            assert!(
                (area - signed_area2(&poly).abs() / 2.0).abs() < 1e-6,
                "area {area}"
            );
            // Every triangle's centroid lies in the polygon.
            for t in &tris {
                let c = [
                    (t[0][0] + t[1][0] + t[2][0]) / 3.0,
                    (t[0][1] + t[1][1] + t[2][1]) / 3.0,
                ];
                assert!(point_in_polygon(c, &poly), "{t:?}");
            }
        }
        let square = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        assert!(is_convex(&square));
        assert_eq!(triangulate(&square).len(), 2);
    }
}
