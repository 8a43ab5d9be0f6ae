//! A heat map of one layer of a map (like the paper's Fig. 6(d)): the interpolated score
//! over x and y at a height z in the base frame, a viridis colour bar from 0 to 1, and
//! axes in metres. Text is drawn with a small built-in 5×7 pixel font (digits and the few
//! letters the labels use), so no font or plotting crate is needed.

use std::io::BufWriter;
use std::path::Path;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use serde::Serialize;

use crate::ReachError;
use crate::map::ReachabilityMap;

/// Which score a layer shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LayerScore {
    /// `V(p)`.
    Position,
    /// `V(p, R)` for one tip orientation `R` (base frame), with the map's default kernel.
    Pose(UnitQuaternion<f64>),
}

/// What was drawn.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LayerSummary {
    pub width_px: u32,
    pub height_px: u32,
    pub z_m: f64,
    /// Over the cells of the layer nearest to z (for `V(p)`) or the plotted pixels.
    pub min: f64,
    pub max: f64,
    pub mean: f64,
}

const SCALE: usize = 2; // font pixels per glyph pixel
const GLYPH_W: usize = 6 * SCALE; // advance, with one column of spacing
const MARGIN_LEFT: usize = 70;
const MARGIN_TOP: usize = 40;
const MARGIN_BOTTOM: usize = 60;
const BAR_GAP: usize = 24;
const BAR_W: usize = 22;
const MARGIN_RIGHT: usize = 70;

/// An RGB image.
pub struct Canvas {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

impl Canvas {
    pub fn new(width: usize, height: usize, background: [u8; 3]) -> Self {
        let mut rgb = Vec::with_capacity(width * height * 3);
        for _ in 0..width * height {
            rgb.extend_from_slice(&background);
        }
        Self { width, height, rgb }
    }

    pub fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        let i = (y * self.width + x) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    pub fn set(&mut self, x: usize, y: usize, c: [u8; 3]) {
        if x < self.width && y < self.height {
            let i = (y * self.width + x) * 3;
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    fn rect(&mut self, x0: usize, y0: usize, w: usize, h: usize, c: [u8; 3]) {
        for y in y0..y0 + h {
            for x in x0..x0 + w {
                self.set(x, y, c);
            }
        }
    }

    /// Text with its top-left corner at (x, y).
    pub fn text(&mut self, x: usize, y: usize, s: &str, c: [u8; 3]) {
        for (i, ch) in s.chars().enumerate() {
            let rows = glyph(ch);
            for (r, bits) in rows.iter().enumerate() {
                for col in 0..5 {
                    if bits >> (4 - col) & 1 == 1 {
                        self.rect(
                            x + i * GLYPH_W + col * SCALE,
                            y + r * SCALE,
                            SCALE,
                            SCALE,
                            c,
                        );
                    }
                }
            }
        }
    }

    pub fn text_width(s: &str) -> usize {
        s.chars().count() * GLYPH_W
    }

    pub fn write_png(&self, path: &Path) -> Result<(), ReachError> {
        let file = std::fs::File::create(path).map_err(|source| ReachError::Io {
            path: path.to_owned(),
            source,
        })?;
        let mut encoder =
            png::Encoder::new(BufWriter::new(file), self.width as u32, self.height as u32);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder
            .write_header()
            .map_err(|e| ReachError::Png(e.to_string()))?;
        writer
            .write_image_data(&self.rgb)
            .map_err(|e| ReachError::Png(e.to_string()))?;
        writer.finish().map_err(|e| ReachError::Png(e.to_string()))
    }
}

/// Viridis, from nine stops, linearly interpolated; `v` clamped to [0, 1].
pub fn viridis(v: f64) -> [u8; 3] {
    const STOPS: [[f64; 3]; 9] = [
        [68.0, 1.0, 84.0],
        [71.0, 44.0, 122.0],
        [59.0, 82.0, 139.0],
        [44.0, 114.0, 142.0],
        [33.0, 145.0, 140.0],
        [39.0, 173.0, 129.0],
        [94.0, 201.0, 98.0],
        [170.0, 220.0, 50.0],
        [253.0, 231.0, 37.0],
    ];
    let v = if v.is_finite() {
        v.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = v * 8.0;
    let i = (x.floor() as usize).min(7);
    let f = x - i as f64;
    let mut out = [0u8; 3];
    for (c, o) in out.iter_mut().enumerate() {
        *o = (STOPS[i][c] * (1.0 - f) + STOPS[i + 1][c] * f).round() as u8;
    }
    out
}

/// A tick step of 1, 2 or 5 × 10ⁿ giving about `target` ticks over `span`.
fn tick_step(span: f64, target: f64) -> f64 {
    let raw = span / target;
    let mag = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag)
}

/// Renders the layer at height `z_m` (base frame) of `map` into a canvas.
pub fn render_layer(map: &ReachabilityMap, z_m: f64, score: LayerScore) -> (Canvas, LayerSummary) {
    let grid = map.grid();
    let lo = grid.min_corner_in_base;
    let hi = grid.max_corner_in_base();
    let px_per_cell = (480 / grid.dims[0].max(grid.dims[1])).clamp(2, 24);
    let plot_w = grid.dims[0] * px_per_cell;
    let plot_h = grid.dims[1] * px_per_cell;
    let width = MARGIN_LEFT + plot_w + BAR_GAP + BAR_W + MARGIN_RIGHT;
    let height = MARGIN_TOP + plot_h + MARGIN_BOTTOM;
    let mut canvas = Canvas::new(width, height, [255, 255, 255]);
    let metres_per_px = grid.resolution_m / px_per_cell as f64;
    let kernel = map.orientations().default_kernel();
    let (mut min, mut max, mut sum) = (f64::INFINITY, f64::NEG_INFINITY, 0.0);
    for row in 0..plot_h {
        let y = hi.y - (row as f64 + 0.5) * metres_per_px;
        for col in 0..plot_w {
            let x = lo.x + (col as f64 + 0.5) * metres_per_px;
            let p = Point3::new(x, y, z_m);
            let v = match score {
                LayerScore::Position => map.value(&p),
                LayerScore::Pose(r) => map.pose_value(
                    &Isometry3::from_parts(Translation3::from(p.coords), r),
                    &kernel,
                ),
            };
            min = min.min(v);
            max = max.max(v);
            sum += v;
            canvas.set(MARGIN_LEFT + col, MARGIN_TOP + row, viridis(v));
        }
    }
    let black = [0, 0, 0];
    // Frame.
    for x in MARGIN_LEFT - 1..=MARGIN_LEFT + plot_w {
        canvas.set(x, MARGIN_TOP - 1, black);
        canvas.set(x, MARGIN_TOP + plot_h, black);
    }
    for y in MARGIN_TOP - 1..=MARGIN_TOP + plot_h {
        canvas.set(MARGIN_LEFT - 1, y, black);
        canvas.set(MARGIN_LEFT + plot_w, y, black);
    }
    // The base's z axis, if it crosses the layer: a small white cross.
    if lo.x < 0.0 && hi.x > 0.0 && lo.y < 0.0 && hi.y > 0.0 {
        let cx = MARGIN_LEFT + ((0.0 - lo.x) / metres_per_px) as usize;
        let cy = MARGIN_TOP + ((hi.y - 0.0) / metres_per_px) as usize;
        for d in 0..9 {
            canvas.set(cx + d - 4, cy, [255, 255, 255]);
            canvas.set(cx, cy + d - 4, [255, 255, 255]);
        }
    }
    // Ticks in metres.
    let step = tick_step(hi.x - lo.x, 5.0);
    let mut t = (lo.x / step).ceil() * step;
    while t <= hi.x + 1e-9 {
        let x = MARGIN_LEFT + ((t - lo.x) / metres_per_px).round() as usize;
        for d in 0..6 {
            canvas.set(x, MARGIN_TOP + plot_h + d, black);
        }
        let label = format_tick(t, step);
        let w = Canvas::text_width(&label);
        canvas.text(
            x.saturating_sub(w / 2),
            MARGIN_TOP + plot_h + 10,
            &label,
            black,
        );
        t += step;
    }
    let step = tick_step(hi.y - lo.y, 5.0);
    let mut t = (lo.y / step).ceil() * step;
    while t <= hi.y + 1e-9 {
        let y = MARGIN_TOP + ((hi.y - t) / metres_per_px).round() as usize;
        for d in 0..6 {
            canvas.set(MARGIN_LEFT - 1 - d, y, black);
        }
        let label = format_tick(t, step);
        let w = Canvas::text_width(&label);
        canvas.text(
            MARGIN_LEFT.saturating_sub(w + 10),
            y.saturating_sub(7),
            &label,
            black,
        );
        t += step;
    }
    let xl = "x [m]";
    canvas.text(
        MARGIN_LEFT + plot_w / 2 - Canvas::text_width(xl) / 2,
        MARGIN_TOP + plot_h + 34,
        xl,
        black,
    );
    canvas.text(10, MARGIN_TOP.saturating_sub(22), "y [m]", black);
    let title = match score {
        LayerScore::Position => format!("V(p)   z = {z_m:.2} m"),
        LayerScore::Pose(_) => format!("V(p,R)   z = {z_m:.2} m"),
    };
    canvas.text(
        MARGIN_LEFT + plot_w / 2 - Canvas::text_width(&title) / 2,
        8,
        &title,
        black,
    );
    // Colour bar.
    let bx = MARGIN_LEFT + plot_w + BAR_GAP;
    for row in 0..plot_h {
        let v = 1.0 - (row as f64 + 0.5) / plot_h as f64;
        for col in 0..BAR_W {
            canvas.set(bx + col, MARGIN_TOP + row, viridis(v));
        }
    }
    for (v, label) in [
        (0.0, "0"),
        (0.25, "0.25"),
        (0.5, "0.5"),
        (0.75, "0.75"),
        (1.0, "1"),
    ] {
        let y = MARGIN_TOP + ((1.0 - v) * (plot_h - 1) as f64).round() as usize;
        for d in 0..5 {
            canvas.set(bx + BAR_W + d, y, black);
        }
        canvas.text(bx + BAR_W + 8, y.saturating_sub(7), label, black);
    }
    let n = (plot_w * plot_h) as f64;
    let summary = LayerSummary {
        width_px: width as u32,
        height_px: height as u32,
        z_m,
        min: if min.is_finite() { min } else { 0.0 },
        max: if max.is_finite() { max } else { 0.0 },
        mean: sum / n.max(1.0),
    };
    (canvas, summary)
}

/// Renders the layer and writes it as a PNG.
pub fn write_layer_png(
    map: &ReachabilityMap,
    z_m: f64,
    score: LayerScore,
    path: &Path,
) -> Result<LayerSummary, ReachError> {
    let (canvas, summary) = render_layer(map, z_m, score);
    canvas.write_png(path)?;
    Ok(summary)
}

fn format_tick(t: f64, step: f64) -> String {
    let t = if t.abs() < 1e-6 * step { 0.0 } else { t };
    if step >= 1.0 {
        format!("{t:.0}")
    } else if step >= 0.1 {
        format!("{t:.1}")
    } else {
        format!("{t:.2}")
    }
}

/// 5×7 glyphs, rows top to bottom, the five low bits of each row left to right. Unknown
/// characters draw as a box.
fn glyph(c: char) -> [u8; 7] {
    match c {
        '0' => [0x0e, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0e],
        '1' => [0x04, 0x0c, 0x04, 0x04, 0x04, 0x04, 0x0e],
        '2' => [0x0e, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1f],
        '3' => [0x1f, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0e],
        '4' => [0x02, 0x06, 0x0a, 0x12, 0x1f, 0x02, 0x02],
        '5' => [0x1f, 0x10, 0x1e, 0x01, 0x01, 0x11, 0x0e],
        '6' => [0x06, 0x08, 0x10, 0x1e, 0x11, 0x11, 0x0e],
        '7' => [0x1f, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0e, 0x11, 0x11, 0x0e, 0x11, 0x11, 0x0e],
        '9' => [0x0e, 0x11, 0x11, 0x0f, 0x01, 0x02, 0x0c],
        '.' => [0x00, 0x00, 0x00, 0x00, 0x00, 0x0c, 0x0c],
        '-' => [0x00, 0x00, 0x00, 0x1f, 0x00, 0x00, 0x00],
        '=' => [0x00, 0x00, 0x1f, 0x00, 0x1f, 0x00, 0x00],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        ',' => [0x00, 0x00, 0x00, 0x00, 0x0c, 0x04, 0x08],
        '[' => [0x0e, 0x08, 0x08, 0x08, 0x08, 0x08, 0x0e],
        ']' => [0x0e, 0x02, 0x02, 0x02, 0x02, 0x02, 0x0e],
        ' ' => [0; 7],
        'a' => [0x00, 0x00, 0x0e, 0x01, 0x0f, 0x11, 0x0f],
        'm' => [0x00, 0x00, 0x1a, 0x15, 0x15, 0x11, 0x11],
        'p' => [0x00, 0x00, 0x1e, 0x11, 0x1e, 0x10, 0x10],
        'x' => [0x00, 0x00, 0x11, 0x0a, 0x04, 0x0a, 0x11],
        'y' => [0x00, 0x00, 0x11, 0x11, 0x0f, 0x01, 0x0e],
        'z' => [0x00, 0x00, 0x1f, 0x02, 0x04, 0x08, 0x1f],
        'R' => [0x1e, 0x11, 0x11, 0x1e, 0x14, 0x12, 0x11],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0a, 0x04],
        _ => [0x1f, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1f],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::synthetic_map;

    #[test]
    fn layer_png_has_the_plot_the_bar_and_reads_back() {
        let map = synthetic_map(0.1, 64, 2);
        let dir =
            std::env::temp_dir().join(format!("sightline-reach-render-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("layer.png");
        let summary = write_layer_png(&map, 0.36, LayerScore::Position, &path).unwrap();
        assert!(summary.max > 0.5 && summary.min == 0.0);
        let decoder =
            png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&path).unwrap()));
        let reader = decoder.read_info().unwrap();
        let info = reader.info();
        assert_eq!(
            (info.width, info.height),
            (summary.width_px, summary.height_px)
        );
        let (canvas, _) = render_layer(&map, 0.36, LayerScore::Position);
        // Plot corner: V = 0 → the colour map's 0; the colour bar's top: its 1.
        assert_eq!(canvas.pixel(MARGIN_LEFT + 1, MARGIN_TOP + 1), viridis(0.0));
        let plot_w = map.grid().dims[0] * (480 / map.grid().dims[0]);
        let bar_x = MARGIN_LEFT + plot_w + BAR_GAP + 2;
        assert_eq!(
            canvas.pixel(bar_x, MARGIN_TOP),
            viridis(1.0 - 0.5 / plot_w as f64)
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn tick_steps_are_round() {
        assert_eq!(tick_step(2.4, 5.0), 0.5);
        assert_eq!(tick_step(1.0, 5.0), 0.2);
        assert_eq!(format_tick(-0.0000001, 0.5), "0.0");
    }
}
