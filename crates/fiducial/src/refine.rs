//! Sub-pixel refinement of a tag's corners: each border edge is re-found along its normal
//! in the full-resolution image (from the area under the intensity profile across it,
//! normalised by the dark and light levels fitted along the whole edge), a line is fitted
//! through those edge points, and neighbouring lines meet at the corners.

use nalgebra::{Matrix2, Vector2};

use crate::GrayImage;

/// Steps along an edge's normal, in pixels. The profile's start is dithered from one
/// sample to the next so that the steps' phase against the pixel grid averages out along
/// an edge (an edge along a pixel axis would otherwise keep one phase and a bias).
const PROFILE_STEP_PX: f64 = 0.25;

/// Edge points per edge: two a pixel of edge, at most this many.
const MAX_EDGE_SAMPLES: usize = 64;

/// Refines `corners` (any consistent winding) in place; leaves them as they were if the
/// image does not support a fit (a corner too near the border, too little contrast).
pub(crate) fn refine_corners(image: &GrayImage, corners: &mut [[f64; 2]; 4], rounds: u32) {
    let mut current = corners.map(Vector2::from);
    for _ in 0..rounds {
        let Some(next) = refine_once(image, &current) else {
            return;
        };
        // A refinement that moves a corner by more than a pixel found something else.
        if next.iter().zip(&current).any(|(a, b)| (a - b).norm() > 1.5) {
            return;
        }
        current = next;
    }
    for (out, c) in corners.iter_mut().zip(&current) {
        *out = [c.x, c.y];
    }
}

fn refine_once(image: &GrayImage, corners: &[Vector2<f64>; 4]) -> Option<[Vector2<f64>; 4]> {
    let centre = corners.iter().sum::<Vector2<f64>>() / 4.0;
    let mut lines = [(Vector2::zeros(), Vector2::zeros()); 4];
    for k in 0..4 {
        let a = corners[k];
        let b = corners[(k + 1) % 4];
        let along = b - a;
        let length = along.norm();
        if length < 4.0 {
            return None;
        }
        let dir = along / length;
        let mut normal = Vector2::new(-dir.y, dir.x);
        // Point the normal outwards (towards the white quiet zone).
        if normal.dot(&(a - centre)) < 0.0 {
            normal = -normal;
        }
        // Half a cell of the black border and of the quiet zone lies either side: the tag
        // is 8 cells across its border, measured to the opposite edge.
        let opposite = 0.5 * (corners[(k + 2) % 4] + corners[(k + 3) % 4]);
        let across = (opposite - 0.5 * (a + b)).dot(&normal).abs();
        let reach = (0.45 * across / 8.0).clamp(0.75, 2.0);
        let n_samples = ((2.0 * length) as usize).clamp(6, MAX_EDGE_SAMPLES);
        let steps = (reach / PROFILE_STEP_PX).round().max(2.0) as usize;
        let width = 2 * steps + 1;
        // Profiles across the edge, from inside (-reach) to outside (+reach).
        let mut profiles: Vec<(Vector2<f64>, f64, Vec<f64>)> = Vec::with_capacity(n_samples);
        for s in 0..n_samples {
            let t = 0.08 + 0.84 * (s as f64 + 0.5) / n_samples as f64;
            let dither = ((s as f64 * 0.618_033_988_749_895).fract() - 0.5) * PROFILE_STEP_PX;
            let base = a + along * t + normal * dither;
            let values: Option<Vec<f64>> = (0..width)
                .map(|i| {
                    let x = (i as f64 - steps as f64) * PROFILE_STEP_PX;
                    sample(image, &(base + normal * x))
                })
                .collect();
            if let Some(values) = values {
                profiles.push((base, t, values));
            }
        }
        if profiles.len() < 4 {
            return None;
        }
        // The dark (border) and light (quiet zone) levels along the edge: straight-line
        // fits in t of each profile's ends, which average the noise over the whole edge
        // and follow uneven lighting.
        let ends = 3.min(steps);
        let dark = fit_level(profiles.iter().map(|(_, t, v)| (*t, mean(&v[..ends]))));
        let light = fit_level(
            profiles
                .iter()
                .map(|(_, t, v)| (*t, mean(&v[width - ends..]))),
        );
        let mut points = Vec::with_capacity(profiles.len());
        for (base, t, values) in &profiles {
            let (lo, hi) = (dark.0 + dark.1 * t, light.0 + light.1 * t);
            let contrast = hi - lo;
            if contrast < 8.0 {
                continue;
            }
            // The area under the normalised profile is the distance from the edge to the
            // window's outer end (exact for any symmetric blur of a step).
            let area: f64 = values
                .windows(2)
                .map(|w| (0.5 * (w[0] + w[1]) - lo) / contrast)
                .sum::<f64>()
                * PROFILE_STEP_PX;
            let offset = steps as f64 * PROFILE_STEP_PX - area;
            if offset.abs() < reach {
                points.push((base + normal * offset, contrast));
            }
        }
        if points.len() < 4 {
            return None;
        }
        lines[k] = fit_line(&points)?;
    }
    let mut out = [Vector2::zeros(); 4];
    for k in 0..4 {
        // Corner k lies between edge k-1 (from corner k-1 to k) and edge k.
        out[k] = intersect(&lines[(k + 3) % 4], &lines[k])?;
    }
    out.iter()
        .all(|c| c.x.is_finite() && c.y.is_finite())
        .then_some(out)
}

fn mean(values: &[f64]) -> f64 {
    values.iter().sum::<f64>() / values.len().max(1) as f64
}

/// Least-squares line `level = a + b t` through `(t, level)` pairs.
fn fit_level(pairs: impl Iterator<Item = (f64, f64)>) -> (f64, f64) {
    let (mut n, mut st, mut sl, mut stt, mut stl) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (t, l) in pairs {
        n += 1.0;
        st += t;
        sl += l;
        stt += t * t;
        stl += t * l;
    }
    let det = n * stt - st * st;
    if n < 2.0 || det.abs() < 1e-12 {
        return (sl / n.max(1.0), 0.0);
    }
    let b = (n * stl - st * sl) / det;
    ((sl - b * st) / n, b)
}

/// Bilinear sample, pixel centres at integer coordinates; `None` outside the image.
#[inline]
fn sample(image: &GrayImage, p: &Vector2<f64>) -> Option<f64> {
    let (w, h) = (image.width() as usize, image.height() as usize);
    if !(p.x >= 0.0 && p.y >= 0.0 && p.x < (w - 1) as f64 && p.y < (h - 1) as f64) {
        return None;
    }
    let (x0, y0) = (p.x.floor(), p.y.floor());
    let (fx, fy) = (p.x - x0, p.y - y0);
    let i = y0 as usize * w + x0 as usize;
    let px = image.pixels();
    let (a, b) = (f64::from(px[i]), f64::from(px[i + 1]));
    let (c, d) = (f64::from(px[i + w]), f64::from(px[i + w + 1]));
    let top = a + (b - a) * fx;
    let bottom = c + (d - c) * fx;
    Some(top + (bottom - top) * fy)
}

/// Weighted total-least-squares line: a point on it and its unit direction.
fn fit_line(points: &[(Vector2<f64>, f64)]) -> Option<(Vector2<f64>, Vector2<f64>)> {
    let total: f64 = points.iter().map(|(_, w)| w).sum();
    if total <= 0.0 {
        return None;
    }
    let mean = points.iter().map(|(p, w)| p * *w).sum::<Vector2<f64>>() / total;
    let mut scatter = Matrix2::zeros();
    for (p, w) in points {
        let d = p - mean;
        scatter += d * d.transpose() * *w;
    }
    let eigen = scatter.symmetric_eigen();
    let k = if eigen.eigenvalues[0] > eigen.eigenvalues[1] {
        0
    } else {
        1
    };
    let dir = eigen.eigenvectors.column(k).into_owned();
    Some((mean, dir))
}

fn intersect(
    l1: &(Vector2<f64>, Vector2<f64>),
    l2: &(Vector2<f64>, Vector2<f64>),
) -> Option<Vector2<f64>> {
    // p1 + s d1 = p2 + t d2
    let m = Matrix2::from_columns(&[l1.1, -l2.1]);
    let st = m.try_inverse()? * (l2.0 - l1.0);
    Some(l1.0 + l1.1 * st[0])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_blurred_square_edge_is_found_to_a_hundredth_of_a_pixel() {
        // A dark square from 20.3 to 60.7 (pixel-centre coordinates) on white, antialiased
        // by area coverage.
        let (lo, hi) = (20.3, 60.7);
        let coverage = |a: f64| -> f64 {
            // Fraction of pixel [a-0.5, a+0.5] inside [lo, hi].
            ((a + 0.5).min(hi) - (a - 0.5).max(lo)).clamp(0.0, 1.0)
        };
        let mut pixels = Vec::new();
        for y in 0..80 {
            for x in 0..80 {
                let inside = coverage(f64::from(x)) * coverage(f64::from(y));
                pixels.push((230.0 - 200.0 * inside).round() as u8);
            }
        }
        let image = GrayImage::from_pixels(80, 80, pixels).unwrap();
        let mut corners = [[20.0, 20.0], [61.0, 20.5], [61.0, 61.0], [20.5, 60.0]];
        refine_corners(&image, &mut corners, 3);
        let truth = [[lo, lo], [hi, lo], [hi, hi], [lo, hi]];
        for (c, t) in corners.iter().zip(&truth) {
            assert!(
                (c[0] - t[0]).abs() < 0.02 && (c[1] - t[1]).abs() < 0.02,
                "{c:?} vs {t:?}"
            );
        }
    }
}
