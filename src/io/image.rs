//! Colour images of 2-D maps (the cumulative porosity maps of SPEC §10.3): PNG with the map
//! (row 0 at the bottom, so +y or +z points up), a vertical colour bar on the right running
//! from the lower bound (bottom) to the upper bound (top) with tick marks and their values
//! (the same "nice" ticks and labels as the SVG plots, drawn in a 5×7 pixel digit font: the
//! PNG needs no font), and the bounds and the quantity in text chunks; and the same map as
//! CSV.

use std::fmt::Write as _;
use std::path::Path;

use crate::analysis::maps::Map;
use crate::error::{Error, Result};
use crate::io::svg;

/// Viridis, sampled at nine points (matplotlib's, rounded to 8 bits) and interpolated.
const VIRIDIS: [[u8; 3]; 9] = [
    [68, 1, 84],
    [71, 44, 122],
    [59, 81, 139],
    [44, 113, 142],
    [33, 144, 141],
    [39, 173, 129],
    [92, 200, 99],
    [170, 220, 50],
    [253, 231, 37],
];

/// Colour of `t` in [0, 1] (clamped).
pub fn colour(t: f64) -> [u8; 3] {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (VIRIDIS.len() - 1) as f64;
    let k = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let f = x - k as f64;
    let (a, b) = (VIRIDIS[k], VIRIDIS[k + 1]);
    [0, 1, 2].map(|c| (a[c] as f64 + f * (b[c] as f64 - a[c] as f64)).round() as u8)
}

/// Pixels per map cell, gap and colour-bar width (pixels), and the size of a pixel of the
/// colour bar's digits (0: no tick marks or values).
#[derive(Debug, Clone, Copy)]
pub struct Layout {
    pub cell_px: usize,
    pub gap_px: usize,
    pub bar_px: usize,
    pub digit_px: usize,
}

impl Default for Layout {
    fn default() -> Self {
        Layout {
            cell_px: 1,
            gap_px: 8,
            bar_px: 16,
            digit_px: 2,
        }
    }
}

/// The colour bar's tick marks: about this many intervals.
const BAR_TICKS: usize = 4;
/// Tick-mark length right of the bar, and the gap from its end to the value, in digit pixels.
const BAR_TICK_DIGIT_PX: usize = 3;
/// Room right of the widest value, in digit pixels.
const BAR_MARGIN_DIGIT_PX: usize = 2;
/// Colour of the tick marks and values.
const INK: [u8; 3] = [34, 34, 34];

/// The digit font: 5×7 glyphs, one row per byte (bit 4 = left column), for the characters
/// a colour-bar value needs.
const GLYPHS: [(char, [u8; 7]); 12] = [
    ('0', [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E]),
    ('1', [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E]),
    ('2', [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F]),
    ('3', [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E]),
    ('4', [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02]),
    ('5', [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E]),
    ('6', [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E]),
    ('7', [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08]),
    ('8', [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E]),
    ('9', [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C]),
    ('.', [0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x0C]),
    ('-', [0x00, 0x00, 0x00, 0x1F, 0x00, 0x00, 0x00]),
];
/// Glyph width and height, and the advance from one glyph to the next, in digit pixels.
const GLYPH_W: usize = 5;
const GLYPH_H: usize = 7;
const GLYPH_ADVANCE: usize = GLYPH_W + 1;

/// The colour bar's ticks over [`lo`, `hi`] and their labels, as the SVG plots label an axis;
/// labels the digit font cannot draw (scientific notation) give no ticks.
fn bar_ticks(lo: f64, hi: f64) -> Vec<(f64, String)> {
    let step = svg::nice_step(hi - lo, BAR_TICKS);
    let ticks = svg::ticks(lo, hi, step);
    let labels = svg::tick_labels(&ticks, step);
    let drawable = |l: &String| l.chars().all(|c| GLYPHS.iter().any(|g| g.0 == c));
    if !labels.iter().all(drawable) {
        return Vec::new();
    }
    ticks.into_iter().zip(labels).collect()
}

/// An RGB image being drawn.
struct Canvas {
    width: usize,
    height: usize,
    rgb: Vec<u8>,
}

impl Canvas {
    fn set(&mut self, x: usize, y: usize, c: [u8; 3]) {
        if x < self.width && y < self.height {
            self.rgb[(y * self.width + x) * 3..][..3].copy_from_slice(&c);
        }
    }

    /// Fills the `w`×`h` block at (`x`, `y`).
    fn block(&mut self, x: usize, y: usize, w: usize, h: usize, c: [u8; 3]) {
        for yy in y..y + h {
            for xx in x..x + w {
                self.set(xx, yy, c);
            }
        }
    }

    /// Draws `text` in the digit font, `px` image pixels a font pixel, top left at (`x`, `y`).
    fn text(&mut self, x: usize, y: usize, text: &str, px: usize, c: [u8; 3]) {
        for (k, ch) in text.chars().enumerate() {
            let Some((_, rows)) = GLYPHS.iter().find(|g| g.0 == ch) else {
                continue;
            };
            let gx = x + k * GLYPH_ADVANCE * px;
            for (r, bits) in rows.iter().enumerate() {
                for col in 0..GLYPH_W {
                    if bits & (0x10 >> col) != 0 {
                        self.block(gx + col * px, y + r * px, px, px, c);
                    }
                }
            }
        }
    }
}

/// PNG bytes of `map` coloured over [`lo`, `hi`] with a colour bar; `quantity` names the
/// values (stored as text, with the bounds).
pub fn map_png(map: &Map, lo: f64, hi: f64, quantity: &str, layout: Layout) -> Result<Vec<u8>> {
    let s = layout.cell_px.max(1);
    let (w_map, h) = (map.cols * s, map.rows * s);
    let bar_x = w_map + layout.gap_px;
    let bar_end = bar_x + layout.bar_px;
    let d = layout.digit_px;
    let ticks = if d > 0 { bar_ticks(lo, hi) } else { Vec::new() };
    let widest = ticks
        .iter()
        .map(|(_, l)| l.chars().count())
        .max()
        .unwrap_or(0);
    let label_w = if ticks.is_empty() {
        0
    } else {
        d * (2 * BAR_TICK_DIGIT_PX + widest * GLYPH_ADVANCE + BAR_MARGIN_DIGIT_PX)
    };
    let width = bar_end + label_w;
    let mut canvas = Canvas {
        width,
        height: h,
        rgb: vec![255u8; width * h * 3],
    };
    let span = if hi > lo { hi - lo } else { 1.0 };
    for py in 0..h {
        // Image row 0 is the top: the map's last row.
        let row = map.rows - 1 - py / s;
        for px in 0..w_map {
            canvas.set(px, py, colour((map.at(row, px / s) - lo) / span));
        }
        let t = if h > 1 {
            1.0 - py as f64 / (h - 1) as f64
        } else {
            1.0
        };
        canvas.block(bar_x, py, layout.bar_px, 1, colour(t));
    }
    // Tick marks at the rows whose colour is the tick's value, values centred on them (kept
    // inside the image).
    for (value, label) in &ticks {
        let t = (value - lo) / span;
        let row = ((1.0 - t) * h.saturating_sub(1) as f64).round() as usize;
        let half = d / 2;
        canvas.block(
            bar_end,
            row.saturating_sub(half),
            BAR_TICK_DIGIT_PX * d,
            d.max(1),
            INK,
        );
        let top = row
            .saturating_sub(GLYPH_H * d / 2)
            .min(h.saturating_sub(GLYPH_H * d));
        canvas.text(bar_end + 2 * BAR_TICK_DIGIT_PX * d, top, label, d, INK);
    }
    let rgb = canvas.rgb;
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width as u32, h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let png_err = |e: png::EncodingError| Error::Run(format!("PNG encoding failed: {e}"));
        enc.add_text_chunk("quantity".into(), quantity.into())
            .map_err(png_err)?;
        enc.add_text_chunk("colour bar lower bound".into(), format!("{lo:e}"))
            .map_err(png_err)?;
        enc.add_text_chunk("colour bar upper bound".into(), format!("{hi:e}"))
            .map_err(png_err)?;
        let mut writer = enc.write_header().map_err(png_err)?;
        writer.write_image_data(&rgb).map_err(png_err)?;
    }
    Ok(out)
}

/// Writes [`map_png`] atomically.
pub fn write_map_png(path: &Path, map: &Map, lo: f64, hi: f64, quantity: &str) -> Result<()> {
    super::write_atomic(path, &map_png(map, lo, hi, quantity, Layout::default())?)
}

/// CSV of `map`: one line per row (row 0 first), `cols` values each.
pub fn map_csv(map: &Map) -> String {
    let mut s = String::new();
    for r in 0..map.rows {
        let line: Vec<String> = (0..map.cols)
            .map(|c| format!("{:e}", map.at(r, c)))
            .collect();
        let _ = writeln!(s, "{}", line.join(","));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_map_ends_and_clamps() {
        assert_eq!(colour(0.0), VIRIDIS[0]);
        assert_eq!(colour(1.0), VIRIDIS[8]);
        assert_eq!(colour(-3.0), VIRIDIS[0]);
        assert_eq!(colour(0.5), VIRIDIS[4]);
        assert_eq!(colour(f64::NAN), VIRIDIS[0]);
    }

    #[test]
    fn png_holds_the_map_upright_with_a_colour_bar_and_its_bounds() {
        let map = Map {
            rows: 2,
            cols: 3,
            values: vec![0.0, 0.5, 1.0, 1.0, 1.0, 0.25],
        };
        let layout = Layout {
            cell_px: 2,
            gap_px: 1,
            bar_px: 2,
            digit_px: 0,
        };
        let bytes = map_png(&map, 0.0, 1.0, "void fraction along z", layout).unwrap();
        let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut reader = decoder.read_info().unwrap();
        let texts: Vec<(String, String)> = reader
            .info()
            .uncompressed_latin1_text
            .iter()
            .map(|t| (t.keyword.clone(), t.text.clone()))
            .collect();
        assert!(texts.contains(&("colour bar upper bound".into(), "1e0".into())));
        assert!(texts.contains(&("quantity".into(), "void fraction along z".into())));
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let frame = reader.next_frame(&mut buf).unwrap();
        assert_eq!((frame.width, frame.height), (9, 4));
        let px = |x: usize, y: usize| {
            let k = (y * 9 + x) * 3;
            [buf[k], buf[k + 1], buf[k + 2]]
        };
        // Map row 1 is at the top, row 0 at the bottom.
        assert_eq!(px(0, 0), colour(1.0));
        assert_eq!(px(5, 0), colour(0.25));
        assert_eq!(px(0, 3), colour(0.0));
        assert_eq!(px(2, 3), colour(0.5));
        // The gap is white; the bar runs from the upper bound (top) to the lower (bottom).
        assert_eq!(px(6, 0), [255, 255, 255]);
        assert_eq!(px(7, 0), colour(1.0));
        assert_eq!(px(8, 3), colour(0.0));
        assert_eq!(map_csv(&map), "0e0,5e-1,1e0\n1e0,1e0,2.5e-1\n");
    }

    /// The decoded RGB pixels and width of a PNG.
    fn decode(bytes: Vec<u8>) -> (Vec<u8>, usize, usize) {
        let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
            .read_info()
            .unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let frame = reader.next_frame(&mut buf).unwrap();
        (buf, frame.width as usize, frame.height as usize)
    }

    #[test]
    fn colour_bar_values_are_the_plots_tick_labels() {
        let ticks = bar_ticks(0.0, 1.0);
        let labels: Vec<&str> = ticks.iter().map(|(_, l)| l.as_str()).collect();
        assert_eq!(labels, ["0.0", "0.2", "0.4", "0.6", "0.8", "1.0"]);
        assert_eq!(ticks[1].0, 0.2);
        // Scientific notation is beyond the digit font: no values rather than wrong ones.
        assert!(bar_ticks(0.0, 3e-6).is_empty());
    }

    #[test]
    fn digits_are_drawn_in_the_font() {
        let mut c = Canvas {
            width: 20,
            height: 9,
            rgb: vec![255; 20 * 9 * 3],
        };
        c.text(1, 1, "1.", 1, INK);
        let ink = |x: usize, y: usize| c.rgb[(y * 20 + x) * 3] == INK[0];
        // "1": its stem (column 2 of the glyph) on all rows, its foot the width of three.
        assert!((1..8).all(|y| ink(1 + 2, y)));
        assert!(ink(2, 7) && ink(4, 7) && !ink(1, 7) && !ink(5, 7));
        // ".": the 2×2 block in the last two rows of the next glyph (advance 6).
        assert!(ink(7 + 1, 6) && ink(7 + 2, 7) && !ink(7 + 1, 5));
        let inked = c.rgb.chunks(3).filter(|p| p[0] == INK[0]).count();
        assert_eq!(inked, 10 + 4);
    }

    #[test]
    fn colour_bar_has_tick_marks_and_values() {
        let map = Map {
            rows: 100,
            cols: 4,
            values: vec![0.5; 400],
        };
        let layout = Layout::default();
        let (buf, width, height) =
            decode(map_png(&map, 0.0, 1.0, "void fraction", layout).unwrap());
        let d = layout.digit_px;
        let bar_end = 4 + layout.gap_px + layout.bar_px;
        // Room for the widest value, "0.0": 3 glyphs.
        let label_w = d * (2 * BAR_TICK_DIGIT_PX + 3 * GLYPH_ADVANCE + BAR_MARGIN_DIGIT_PX);
        assert_eq!((width, height), (bar_end + label_w, 100));
        let px = |x: usize, y: usize| {
            [
                buf[(y * width + x) * 3],
                buf[(y * width + x) * 3 + 1],
                buf[(y * width + x) * 3 + 2],
            ]
        };
        // A tick mark at the top (1.0), the bottom (0.0) and 0.2 (row 79 of 0..99), none
        // between.
        for row in [0, 79, 99] {
            assert_eq!(px(bar_end, row), INK, "row {row}");
        }
        assert_eq!(px(bar_end, 50), [255, 255, 255]);
        // Ink in the value column near each end, for "1.0" and "0.0".
        let inked = |rows: std::ops::Range<usize>| {
            rows.clone()
                .any(|y| (bar_end + 2 * BAR_TICK_DIGIT_PX * d..width).any(|x| px(x, y) == INK))
        };
        assert!(inked(0..14) && inked(86..100));
    }
}
