//! Colour images of 2-D maps (the cumulative porosity maps of SPEC §10.3): PNG with the map
//! (row 0 at the bottom, so +y or +z points up), a vertical colour bar on the right running
//! from the lower bound (bottom) to the upper bound (top), and the bounds and the quantity
//! in text chunks; and the same map as CSV.

use std::fmt::Write as _;
use std::path::Path;

use crate::analysis::maps::Map;
use crate::error::{Error, Result};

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

/// Pixels per map cell, gap and colour-bar width (pixels).
#[derive(Debug, Clone, Copy)]
pub struct Layout {
    pub cell_px: usize,
    pub gap_px: usize,
    pub bar_px: usize,
}

impl Default for Layout {
    fn default() -> Self {
        Layout {
            cell_px: 1,
            gap_px: 8,
            bar_px: 16,
        }
    }
}

/// PNG bytes of `map` coloured over [`lo`, `hi`] with a colour bar; `quantity` names the
/// values (stored as text, with the bounds).
pub fn map_png(map: &Map, lo: f64, hi: f64, quantity: &str, layout: Layout) -> Result<Vec<u8>> {
    let s = layout.cell_px.max(1);
    let (w_map, h) = (map.cols * s, map.rows * s);
    let width = w_map + layout.gap_px + layout.bar_px;
    let mut rgb = vec![255u8; width * h * 3];
    let span = if hi > lo { hi - lo } else { 1.0 };
    for py in 0..h {
        // Image row 0 is the top: the map's last row.
        let row = map.rows - 1 - py / s;
        for px in 0..w_map {
            let c = colour((map.at(row, px / s) - lo) / span);
            rgb[(py * width + px) * 3..][..3].copy_from_slice(&c);
        }
        let t = if h > 1 {
            1.0 - py as f64 / (h - 1) as f64
        } else {
            1.0
        };
        let c = colour(t);
        for px in w_map + layout.gap_px..width {
            rgb[(py * width + px) * 3..][..3].copy_from_slice(&c);
        }
    }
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
}
