//! SVG plots for run outputs: pore-size histograms, time series, profiles, compaction curves.
//!
//! A [`Plot`] holds a title, axis labels (units go in the label text, e.g.
//! `"pore diameter (µm)"`), optional fixed axis ranges and a list of [`PlotSeries`]: lines,
//! scatter points and histograms (bars, overlaid with transparency). [`Plot::render`] gives a
//! self-contained SVG 1.1 document — no external fonts, CSS or scripts, `font-family="sans-serif"`
//! — and [`Plot::write`] writes it atomically.
//!
//! Rendering never fails: non-finite points are left out (a line breaks there), empty series draw
//! nothing, a single value or an all-equal range is widened, and text is XML-escaped. Axis ticks
//! are "nice" (1, 2 or 5 × 10^k); an automatic range is the smallest span of ticks that holds the
//! data, and a histogram's value axis always includes 0.
//!
//! ```
//! use tabletdem::io::svg::Plot;
//!
//! let svg = Plot::new("Mean pore size", "time (s)", "mean pore diameter (µm)")
//!     .line_with_markers("tablet A", vec![(0.0, 12.0), (10.0, 14.5), (20.0, 15.1)])
//!     .line("tablet B", vec![(0.0, 11.0), (10.0, 13.0), (20.0, 16.2)])
//!     .render();
//! assert!(svg.starts_with("<?xml"));
//! ```

use std::fmt::{self, Write as _};
use std::path::Path;

use crate::error::{Error, Result};

/// Default canvas width (px).
pub const DEFAULT_WIDTH_PX: f64 = 640.0;
/// Default canvas height (px).
pub const DEFAULT_HEIGHT_PX: f64 = 420.0;
/// Smallest canvas [`Plot::validate`] accepts, in px, either way.
pub const MIN_SIZE_PX: f64 = 160.0;

/// Series colours: the Okabe–Ito colour-blind-safe palette (Okabe & Ito 2008, "Color Universal
/// Design"), ordered most distinct first on white; yellow is last because it is faint on white.
/// Series `i` takes colour `i % 8`; lines past the eighth are also dashed.
pub const PALETTE: [&str; 8] = [
    "#0072B2", "#D55E00", "#009E73", "#E69F00", "#CC79A7", "#56B4E9", "#000000", "#F0E442",
];
/// Dash patterns for each further pass through [`PALETTE`] (solid first).
const DASHES: [&str; 4] = ["", "6 3", "2 3", "8 3 2 3"];

const MARGIN_RIGHT_PX: f64 = 18.0;
const MARGIN_TOP_PX: f64 = 38.0;
const MARGIN_BOTTOM_PX: f64 = 52.0;
/// Gap between the canvas edge and the rotated y label, and between labels and tick labels.
const GAP_PX: f64 = 8.0;
const FONT_TITLE_PX: f64 = 15.0;
const FONT_LABEL_PX: f64 = 13.0;
const FONT_TICK_PX: f64 = 11.0;
/// Average advance of a sans-serif glyph as a fraction of the font size; sizes the legend box and
/// the left margin, since the real font is not known when writing the file.
const GLYPH_WIDTH_EM: f64 = 0.6;
/// Drop from a line's middle to the baseline of digits centred on it, as a fraction of the font
/// size (about half the digit height).
const BASELINE_TO_MIDDLE_EM: f64 = 0.35;
const TICK_LENGTH_PX: f64 = 5.0;
/// Gap between a tick mark's end and its label.
const TICK_LABEL_GAP_PX: f64 = 3.0;
/// Baseline of the title, from the canvas top.
const TITLE_BASELINE_PX: f64 = 26.0;
/// About one tick per this many px of axis (5 ticks on the default canvas).
const TICK_SPACING_X_PX: f64 = 110.0;
const TICK_SPACING_Y_PX: f64 = 66.0;
const LINE_WIDTH_PX: f64 = 1.8;
const MARKER_RADIUS_PX: f64 = 3.0;
/// Markers are clipped this far outside the plot area, so a point on the frame shows whole.
const MARKER_CLIP_PAD_PX: f64 = MARKER_RADIUS_PX + 1.0;
const BAR_FILL_OPACITY: f64 = 0.35;
const LEGEND_ROW_PX: f64 = 16.0;
const LEGEND_PAD_PX: f64 = 6.0;
const LEGEND_SWATCH_PX: f64 = 20.0;
/// Width and height of a histogram's legend swatch.
const LEGEND_BAR_SWATCH_PX: (f64, f64) = (14.0, 9.0);
/// The legend box is slightly see-through so data behind it is not wholly lost.
const LEGEND_FILL_OPACITY: f64 = 0.85;
const LEGEND_BORDER_COLOUR: &str = "#bbbbbb";
const BACKGROUND_COLOUR: &str = "#ffffff";
const TEXT_COLOUR: &str = "#222222";
const AXIS_COLOUR: &str = "#444444";
const GRID_COLOUR: &str = "#dddddd";
/// Tick labels switch to `m×10ⁿ` at or above this magnitude…
const SCIENTIFIC_ABOVE: f64 = 1.0e5;
/// …or when fixed notation would need more decimals than this.
const MAX_FIXED_DECIMALS: i32 = 4;
/// Relative tolerance for tick arithmetic (so 0.6/0.2 counts as 3).
const TICK_EPS: f64 = 1.0e-9;
/// A range narrower than this fraction of its magnitude is treated as a single value.
const DEGENERATE_SPAN: f64 = 1.0e-12;
/// Data values are clamped to ±this when finding a range, so the span stays finite.
const DATA_LIMIT: f64 = 1.0e300;
/// Pixel coordinates are clamped to ±this, so a point far outside a fixed range still gives a
/// short number (the clip path hides it).
const COORD_LIMIT_PX: f64 = 1.0e5;
/// At most this many ticks are generated, whatever the range.
const MAX_TICKS: f64 = 1000.0;

/// One data series of a [`Plot`].
#[derive(Debug, Clone, PartialEq)]
pub enum PlotSeries {
    /// Points joined in order; a non-finite point breaks the line. `markers` adds a dot per point.
    Line {
        name: String,
        points: Vec<(f64, f64)>,
        markers: bool,
    },
    /// Unjoined dots.
    Scatter {
        name: String,
        points: Vec<(f64, f64)>,
    },
    /// A histogram: bin `i` spans `edges[i]..edges[i + 1]` with height `heights[i]` (a count or
    /// a density, see [`normalised_density`]). Bars are translucent so several can be overlaid.
    Bars {
        name: String,
        edges: Vec<f64>,
        heights: Vec<f64>,
    },
}

impl PlotSeries {
    /// The name shown in the legend.
    pub fn name(&self) -> &str {
        match self {
            PlotSeries::Line { name, .. }
            | PlotSeries::Scatter { name, .. }
            | PlotSeries::Bars { name, .. } => name,
        }
    }
}

/// Where the legend box sits inside the plot area.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Corner {
    #[default]
    TopRight,
    TopLeft,
    BottomRight,
    BottomLeft,
}

/// A 2-D plot: labels, ranges and series. Build it with [`Plot::new`] and the chained methods,
/// or fill the public fields directly.
#[derive(Debug, Clone, PartialEq)]
pub struct Plot {
    pub title: String,
    /// X-axis label, units included, e.g. `"time (s)"`.
    pub x_label: String,
    /// Y-axis label, units included, e.g. `"PS/PS0 (–)"`.
    pub y_label: String,
    /// Fixed x range `(lo, hi)`; `None` fits the data.
    pub x_range: Option<(f64, f64)>,
    /// Fixed y range `(lo, hi)`; `None` fits the data.
    pub y_range: Option<(f64, f64)>,
    pub width_px: f64,
    pub height_px: f64,
    /// Used when there is more than one series.
    pub legend_corner: Corner,
    pub series: Vec<PlotSeries>,
}

impl Plot {
    /// An empty plot of the default size (640×420 px) with these labels.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Plot {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            x_range: None,
            y_range: None,
            width_px: DEFAULT_WIDTH_PX,
            height_px: DEFAULT_HEIGHT_PX,
            legend_corner: Corner::default(),
            series: Vec::new(),
        }
    }

    /// Fixes the x range (data outside it is clipped).
    pub fn x_range(mut self, lo: f64, hi: f64) -> Self {
        self.x_range = Some((lo, hi));
        self
    }

    /// Fixes the y range (data outside it is clipped).
    pub fn y_range(mut self, lo: f64, hi: f64) -> Self {
        self.y_range = Some((lo, hi));
        self
    }

    /// Sets the canvas size (px).
    pub fn size_px(mut self, width_px: f64, height_px: f64) -> Self {
        self.width_px = width_px;
        self.height_px = height_px;
        self
    }

    /// Moves the legend box.
    pub fn legend_at(mut self, corner: Corner) -> Self {
        self.legend_corner = corner;
        self
    }

    /// Adds a series.
    pub fn with(mut self, series: PlotSeries) -> Self {
        self.series.push(series);
        self
    }

    /// Adds a line without markers.
    pub fn line(
        self,
        name: impl Into<String>,
        points: impl IntoIterator<Item = (f64, f64)>,
    ) -> Self {
        self.with_line(name.into(), points.into_iter().collect(), false)
    }

    /// Adds a line with a marker at each point.
    pub fn line_with_markers(
        self,
        name: impl Into<String>,
        points: impl IntoIterator<Item = (f64, f64)>,
    ) -> Self {
        self.with_line(name.into(), points.into_iter().collect(), true)
    }

    fn with_line(self, name: String, points: Vec<(f64, f64)>, markers: bool) -> Self {
        self.with(PlotSeries::Line {
            name,
            points,
            markers,
        })
    }

    /// Adds scatter points.
    pub fn scatter(
        self,
        name: impl Into<String>,
        points: impl IntoIterator<Item = (f64, f64)>,
    ) -> Self {
        self.with(PlotSeries::Scatter {
            name: name.into(),
            points: points.into_iter().collect(),
        })
    }

    /// Adds a histogram: `edges` has one more entry than `heights`.
    pub fn bars(self, name: impl Into<String>, edges: Vec<f64>, heights: Vec<f64>) -> Self {
        self.with(PlotSeries::Bars {
            name: name.into(),
            edges,
            heights,
        })
    }

    /// Checks what [`Plot::render`] would otherwise quietly work around: a canvas smaller than
    /// [`MIN_SIZE_PX`], a fixed range that is not finite with `lo < hi`, and a histogram whose
    /// edges are not one more than its heights.
    pub fn validate(&self) -> Result<()> {
        for (field, v) in [
            ("plot.width_px", self.width_px),
            ("plot.height_px", self.height_px),
        ] {
            if !(v.is_finite() && v >= MIN_SIZE_PX) {
                return Err(Error::invalid(
                    field,
                    v,
                    format!("finite and ≥ {MIN_SIZE_PX} px"),
                ));
            }
        }
        for (field, range) in [
            ("plot.x_range", self.x_range),
            ("plot.y_range", self.y_range),
        ] {
            if let Some((lo, hi)) = range {
                if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                    return Err(Error::invalid(
                        field,
                        format!("({lo}, {hi})"),
                        "finite (lo, hi) with lo < hi",
                    ));
                }
            }
        }
        for s in &self.series {
            if let PlotSeries::Bars {
                name,
                edges,
                heights,
            } = s
            {
                if edges.len() != heights.len() + 1 {
                    return Err(Error::invalid(
                        format!("plot series \"{name}\" edges"),
                        format!("{} edges", edges.len()),
                        format!("one more than its {} heights", heights.len()),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Writes the SVG atomically, after [`Plot::validate`].
    pub fn write(&self, path: &Path) -> Result<()> {
        self.validate()?;
        super::write_atomic(path, self.render().as_bytes())
    }

    /// The SVG 1.1 document. Never fails; see the module documentation for how odd input is
    /// drawn.
    pub fn render(&self) -> String {
        let width = finite_or(self.width_px, DEFAULT_WIDTH_PX).max(1.0);
        let height = finite_or(self.height_px, DEFAULT_HEIGHT_PX).max(1.0);
        let plot_h = (height - MARGIN_TOP_PX - MARGIN_BOTTOM_PX).max(1.0);
        let (x_bounds, y_bounds) = self.data_bounds();
        let y = Axis::new(
            self.y_range,
            y_bounds,
            target_ticks(plot_h, TICK_SPACING_Y_PX),
        );
        let y_labels = tick_labels(&y.ticks, y.step);
        let widest = y_labels
            .iter()
            .map(|l| l.chars().count())
            .max()
            .unwrap_or(1);
        let left = GAP_PX
            + FONT_LABEL_PX
            + GAP_PX
            + text_width(widest, FONT_TICK_PX)
            + TICK_LENGTH_PX
            + TICK_LABEL_GAP_PX;
        // The last x tick label is centred on the right edge: leave room for its right half.
        let x_axis = |plot_w: f64| {
            let target = target_ticks(plot_w, TICK_SPACING_X_PX);
            Axis::new(self.x_range, x_bounds, target)
        };
        let trial = x_axis((width - left - MARGIN_RIGHT_PX).max(1.0));
        let last_label = tick_labels(&trial.ticks, trial.step)
            .pop()
            .unwrap_or_default();
        let right = MARGIN_RIGHT_PX
            .max(0.5 * text_width(last_label.chars().count(), FONT_TICK_PX) + TICK_LABEL_GAP_PX);
        let plot_w = (width - left - right).max(1.0);
        let x = x_axis(plot_w);
        let frame = Frame {
            left,
            top: MARGIN_TOP_PX,
            width: plot_w,
            height: plot_h,
            x,
            y,
        };

        let mut svg = String::new();
        // Writing into a String cannot fail.
        let _ = self.write_document(&mut svg, width, height, &frame, &y_labels);
        svg
    }

    fn write_document(
        &self,
        s: &mut String,
        width: f64,
        height: f64,
        f: &Frame,
        y_labels: &[String],
    ) -> fmt::Result {
        writeln!(
            s,
            r#"<?xml version="1.0" encoding="UTF-8" standalone="no"?>"#
        )?;
        writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" version="1.1" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="{FONT_TICK_PX}" fill="{TEXT_COLOUR}">"#,
            w = Px(width),
            h = Px(height),
        )?;
        writeln!(s, "<title>{}</title>", escape(&self.title))?;
        writeln!(
            s,
            r#"<defs><clipPath id="plot-area"><rect x="{}" y="{}" width="{}" height="{}"/></clipPath><clipPath id="marker-area"><rect x="{}" y="{}" width="{}" height="{}"/></clipPath></defs>"#,
            Px(f.left),
            Px(f.top),
            Px(f.width),
            Px(f.height),
            Px(f.left - MARKER_CLIP_PAD_PX),
            Px(f.top - MARKER_CLIP_PAD_PX),
            Px(f.width + 2.0 * MARKER_CLIP_PAD_PX),
            Px(f.height + 2.0 * MARKER_CLIP_PAD_PX),
        )?;
        writeln!(
            s,
            r#"<rect x="0" y="0" width="{}" height="{}" fill="{BACKGROUND_COLOUR}"/>"#,
            Px(width),
            Px(height)
        )?;
        self.write_axes(s, f, y_labels)?;
        // Histograms first, so they never hide a line or a point; colours follow series order.
        for bars_pass in [true, false] {
            for (i, series) in self.series.iter().enumerate() {
                if matches!(series, PlotSeries::Bars { .. }) == bars_pass {
                    write_series(s, f, i, series)?;
                }
            }
        }
        writeln!(
            s,
            r#"<rect x="{}" y="{}" width="{}" height="{}" fill="none" stroke="{AXIS_COLOUR}" stroke-width="1" shape-rendering="crispEdges"/>"#,
            Px(f.left),
            Px(f.top),
            Px(f.width),
            Px(f.height)
        )?;
        if self.series.len() > 1 {
            self.write_legend(s, f)?;
        }
        writeln!(s, "</svg>")
    }

    fn write_axes(&self, s: &mut String, f: &Frame, y_labels: &[String]) -> fmt::Result {
        let (bottom, right) = (f.top + f.height, f.left + f.width);
        writeln!(
            s,
            r#"<g class="grid" stroke="{GRID_COLOUR}" stroke-width="1" shape-rendering="crispEdges">"#
        )?;
        for px in f.x.ticks.iter().map(|&t| f.px_x(t)) {
            write_line(s, (px, f.top), (px, bottom))?;
        }
        for py in f.y.ticks.iter().map(|&t| f.px_y(t)) {
            write_line(s, (f.left, py), (right, py))?;
        }
        writeln!(s, "</g>")?;

        writeln!(
            s,
            r#"<g class="ticks" stroke="{AXIS_COLOUR}" stroke-width="1">"#
        )?;
        for px in f.x.ticks.iter().map(|&t| f.px_x(t)) {
            write_line(s, (px, bottom), (px, bottom + TICK_LENGTH_PX))?;
        }
        for py in f.y.ticks.iter().map(|&t| f.px_y(t)) {
            write_line(s, (f.left, py), (f.left - TICK_LENGTH_PX, py))?;
        }
        writeln!(s, "</g>")?;

        writeln!(s, r#"<g class="tick-labels">"#)?;
        let label_y = bottom + TICK_LENGTH_PX + TICK_LABEL_GAP_PX + FONT_TICK_PX;
        for (&t, label) in f.x.ticks.iter().zip(tick_labels(&f.x.ticks, f.x.step)) {
            write_text(s, (f.px_x(t), label_y), r#"text-anchor="middle""#, &label)?;
        }
        let label_x = f.left - TICK_LENGTH_PX - TICK_LABEL_GAP_PX;
        for (&t, label) in f.y.ticks.iter().zip(y_labels) {
            let at = (label_x, f.px_y(t) + BASELINE_TO_MIDDLE_EM * FONT_TICK_PX);
            write_text(s, at, r#"text-anchor="end""#, label)?;
        }
        writeln!(s, "</g>")?;

        let centre = (f.left + 0.5 * f.width, f.top + 0.5 * f.height);
        let title_attrs = format!(
            r#"class="title" text-anchor="middle" font-size="{FONT_TITLE_PX}" font-weight="bold""#
        );
        write_text(s, (centre.0, TITLE_BASELINE_PX), &title_attrs, &self.title)?;
        let label_attrs = format!(r#"text-anchor="middle" font-size="{FONT_LABEL_PX}""#);
        let x_label_at = (centre.0, label_y + GAP_PX + FONT_LABEL_PX);
        write_text(
            s,
            x_label_at,
            &format!(r#"class="x-label" {label_attrs}"#),
            &self.x_label,
        )?;
        let (x, y) = (Px(GAP_PX + FONT_LABEL_PX), Px(centre.1));
        let rotated = format!(r#"class="y-label" transform="rotate(-90 {x} {y})" {label_attrs}"#);
        write_text(
            s,
            (GAP_PX + FONT_LABEL_PX, centre.1),
            &rotated,
            &self.y_label,
        )
    }

    fn write_legend(&self, s: &mut String, f: &Frame) -> fmt::Result {
        let widest = self
            .series
            .iter()
            .map(|x| x.name().chars().count())
            .max()
            .unwrap_or(0);
        let box_w = 3.0 * LEGEND_PAD_PX + LEGEND_SWATCH_PX + text_width(widest, FONT_TICK_PX);
        let box_h = 2.0 * LEGEND_PAD_PX + LEGEND_ROW_PX * self.series.len() as f64;
        let inset = GAP_PX;
        let x0 = match self.legend_corner {
            Corner::TopLeft | Corner::BottomLeft => f.left + inset,
            Corner::TopRight | Corner::BottomRight => f.left + f.width - inset - box_w,
        };
        let y0 = match self.legend_corner {
            Corner::TopLeft | Corner::TopRight => f.top + inset,
            Corner::BottomLeft | Corner::BottomRight => f.top + f.height - inset - box_h,
        };
        writeln!(s, r#"<g class="legend">"#)?;
        writeln!(
            s,
            r#"<rect x="{}" y="{}" width="{}" height="{}" fill="{BACKGROUND_COLOUR}" fill-opacity="{LEGEND_FILL_OPACITY}" stroke="{LEGEND_BORDER_COLOUR}" stroke-width="1"/>"#,
            Px(x0),
            Px(y0),
            Px(box_w),
            Px(box_h)
        )?;
        for (i, series) in self.series.iter().enumerate() {
            let style = Style::of(i);
            let row_mid = y0 + LEGEND_PAD_PX + LEGEND_ROW_PX * (i as f64 + 0.5);
            let sx = x0 + LEGEND_PAD_PX;
            let sx_mid = sx + 0.5 * LEGEND_SWATCH_PX;
            match series {
                PlotSeries::Line { markers, .. } => {
                    writeln!(
                        s,
                        r#"<line x1="{x1}" y1="{y}" x2="{x2}" y2="{y}" stroke="{c}" stroke-width="{LINE_WIDTH_PX}"{dash}/>"#,
                        x1 = Px(sx),
                        x2 = Px(sx + LEGEND_SWATCH_PX),
                        y = Px(row_mid),
                        c = style.colour,
                        dash = style.dash_attr()
                    )?;
                    if *markers {
                        write_marker(s, sx_mid, row_mid, style.colour)?;
                    }
                }
                PlotSeries::Scatter { .. } => write_marker(s, sx_mid, row_mid, style.colour)?,
                PlotSeries::Bars { .. } => {
                    writeln!(
                        s,
                        r#"<rect x="{}" y="{}" width="{}" height="{}" fill="{c}" fill-opacity="{BAR_FILL_OPACITY}" stroke="{c}" stroke-width="1"/>"#,
                        Px(sx_mid - 0.5 * LEGEND_BAR_SWATCH_PX.0),
                        Px(row_mid - 0.5 * LEGEND_BAR_SWATCH_PX.1),
                        Px(LEGEND_BAR_SWATCH_PX.0),
                        Px(LEGEND_BAR_SWATCH_PX.1),
                        c = style.colour
                    )?;
                }
            }
            let text_x = sx + LEGEND_SWATCH_PX + LEGEND_PAD_PX;
            let text_y = row_mid + BASELINE_TO_MIDDLE_EM * FONT_TICK_PX;
            write_text(s, (text_x, text_y), "", series.name())?;
        }
        writeln!(s, "</g>")
    }

    /// The finite data extent on each axis. With a fixed x range, only data inside it counts
    /// towards the y extent.
    fn data_bounds(&self) -> (Bounds, Bounds) {
        let mut xb = Bounds::default();
        let mut yb = Bounds::default();
        let x_window = self
            .x_range
            .filter(|(a, b)| a.is_finite() && b.is_finite())
            .map(|(a, b)| (a.min(b), a.max(b)));
        let in_x = |lo: f64, hi: f64| x_window.is_none_or(|(a, b)| hi >= a && lo <= b);
        for series in &self.series {
            match series {
                PlotSeries::Line { points, .. } | PlotSeries::Scatter { points, .. } => {
                    for &(px, py) in points.iter().filter(|p| p.0.is_finite() && p.1.is_finite()) {
                        xb.include(px);
                        if in_x(px, px) {
                            yb.include(py);
                        }
                    }
                }
                PlotSeries::Bars { edges, heights, .. } => {
                    for (e, &h) in edges.windows(2).zip(heights) {
                        if e[0].is_finite() && e[1].is_finite() && h.is_finite() {
                            xb.include(e[0]);
                            xb.include(e[1]);
                            if in_x(e[0].min(e[1]), e[0].max(e[1])) {
                                yb.include(h);
                                yb.include(0.0);
                            }
                        }
                    }
                }
            }
        }
        (xb, yb)
    }
}

/// Turns histogram counts into a probability density (area 1), so histograms with different
/// numbers of samples can be overlaid: `density[i] = counts[i] / (total · width[i])`. A bin
/// with a non-positive or non-finite width, or any bin when the total is 0, gets 0.
pub fn normalised_density(edges: &[f64], counts: &[f64]) -> Vec<f64> {
    let total: f64 = counts.iter().filter(|c| c.is_finite()).sum();
    edges
        .windows(2)
        .zip(counts)
        .map(|(e, &c)| {
            let width = e[1] - e[0];
            if total != 0.0 && width > 0.0 && width.is_finite() && c.is_finite() {
                c / (total * width)
            } else {
                0.0
            }
        })
        .collect()
}

/// A "nice" tick step for `span` split into about `target` intervals: the 1, 2 or 5 × 10^k
/// nearest to `span / target` on a log scale (the thresholds √2, √10, √50 of d3's `tickStep`).
pub fn nice_step(span: f64, target: usize) -> f64 {
    let raw = span.abs() / target.max(1) as f64;
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let base = 10f64.powi(raw.log10().floor() as i32);
    let mantissa = raw / base;
    let nice = if mantissa >= 50f64.sqrt() {
        10.0
    } else if mantissa >= 10f64.sqrt() {
        5.0
    } else if mantissa >= 2f64.sqrt() {
        2.0
    } else {
        1.0
    };
    nice * base
}

/// Multiples of `step` in `[lo, hi]` (with a small tolerance at both ends), computed as
/// `i · step` so they carry no accumulated rounding; values within rounding of 0 are exactly 0.
pub fn ticks(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let first = (lo / step - TICK_EPS).ceil();
    let last = (hi / step + TICK_EPS).floor();
    if !(first.is_finite() && last.is_finite() && step > 0.0) || last - first > MAX_TICKS {
        return Vec::new();
    }
    (first as i64..=last as i64)
        .map(|i| {
            let v = i as f64 * step;
            if v.abs() < step * TICK_EPS {
                0.0
            } else {
                v
            }
        })
        .collect()
}

/// Compact labels for ticks spaced `step` apart: fixed notation with the decimals the step
/// needs (`0.0, 0.2, …`), or `m×10ⁿ` with one exponent for the axis when values are large or
/// tiny (`1.0×10⁻⁶, 1.5×10⁻⁶, …`). Zero is always `0` in scientific notation.
pub fn tick_labels(ticks: &[f64], step: f64) -> Vec<String> {
    let step_exp = decade(step);
    let max_abs = ticks.iter().fold(0.0f64, |m, t| m.max(t.abs()));
    if max_abs >= SCIENTIFIC_ABOVE || -step_exp > MAX_FIXED_DECIMALS {
        let exp = decade(max_abs);
        let decimals = (exp - step_exp).max(0) as usize;
        let scale = 10f64.powi(exp);
        ticks
            .iter()
            .map(|&t| {
                if t == 0.0 {
                    "0".to_string()
                } else {
                    format!("{}×10{}", fixed(t / scale, decimals), superscript(exp))
                }
            })
            .collect()
    } else {
        let decimals = (-step_exp).max(0) as usize;
        ticks.iter().map(|&t| fixed(t, decimals)).collect()
    }
}

/// `floor(log10(v))`, tolerant of rounding just below a power of ten; 0 for 0 or non-finite.
fn decade(v: f64) -> i32 {
    if v.is_finite() && v > 0.0 {
        (v.log10() + TICK_EPS).floor() as i32
    } else {
        0
    }
}

/// `v` with `decimals` decimals, never `-0`.
fn fixed(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    if s.starts_with('-') && s[1..].chars().all(|c| c == '0' || c == '.') {
        s[1..].to_string()
    } else {
        s
    }
}

/// `n` in Unicode superscript digits, e.g. `-6` → `⁻⁶`.
fn superscript(n: i32) -> String {
    const DIGITS: [char; 10] = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];
    let mut out = String::new();
    if n < 0 {
        out.push('⁻');
    }
    for c in n.unsigned_abs().to_string().chars() {
        out.push(DIGITS[c as usize - '0' as usize]);
    }
    out
}

/// Escapes XML's special characters and drops characters XML 1.0 does not allow.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            '\t' | '\n' | '\r' => out.push(c),
            c if (c as u32) < 0x20 || c == '\u{FFFE}' || c == '\u{FFFF}' => {}
            c => out.push(c),
        }
    }
    out
}

/// One axis in data units: its range, tick step and ticks.
#[derive(Debug, Clone, PartialEq)]
struct Axis {
    lo: f64,
    hi: f64,
    step: f64,
    ticks: Vec<f64>,
}

impl Axis {
    /// A fixed range is kept as given (ends swapped if reversed, widened if equal or not
    /// finite); otherwise the data extent is widened to the nearest ticks. No data gives 0..1.
    fn new(fixed: Option<(f64, f64)>, data: Bounds, target: usize) -> Axis {
        let fixed = fixed.filter(|(a, b)| a.is_finite() && b.is_finite());
        let (lo, hi) = match (fixed, data.range()) {
            (Some((a, b)), _) => widen(a.min(b), a.max(b)),
            (None, Some((a, b))) => widen(a, b),
            (None, None) => (0.0, 1.0),
        };
        let step = nice_step(hi - lo, target);
        let (lo, hi) = if fixed.is_some() {
            (lo, hi)
        } else {
            (
                (lo / step + TICK_EPS).floor() * step,
                (hi / step - TICK_EPS).ceil() * step,
            )
        };
        Axis {
            lo,
            hi,
            step,
            ticks: ticks(lo, hi, step),
        }
    }
}

/// Widens an empty or near-empty range around its value: ±10 % of it, or ±1 around 0.
fn widen(lo: f64, hi: f64) -> (f64, f64) {
    let magnitude = lo.abs().max(hi.abs());
    if hi - lo > DEGENERATE_SPAN * magnitude {
        return (lo, hi);
    }
    let mid = 0.5 * (lo + hi);
    let half = if mid == 0.0 { 1.0 } else { 0.1 * mid.abs() };
    (mid - half, mid + half)
}

/// About one tick per `spacing_px`, between 2 and 10.
fn target_ticks(length_px: f64, spacing_px: f64) -> usize {
    (length_px / spacing_px).round().clamp(2.0, 10.0) as usize
}

fn text_width(chars: usize, font_px: f64) -> f64 {
    chars as f64 * GLYPH_WIDTH_EM * font_px
}

fn finite_or(v: f64, fallback: f64) -> f64 {
    if v.is_finite() {
        v
    } else {
        fallback
    }
}

/// Running min/max of finite values.
#[derive(Debug, Clone, Copy, Default)]
struct Bounds {
    range: Option<(f64, f64)>,
}

impl Bounds {
    fn include(&mut self, v: f64) {
        if v.is_finite() {
            let v = v.clamp(-DATA_LIMIT, DATA_LIMIT);
            self.range = Some(match self.range {
                Some((lo, hi)) => (lo.min(v), hi.max(v)),
                None => (v, v),
            });
        }
    }

    fn range(&self) -> Option<(f64, f64)> {
        self.range
    }
}

/// The plot area in px and the axes that map data into it.
struct Frame {
    left: f64,
    top: f64,
    width: f64,
    height: f64,
    x: Axis,
    y: Axis,
}

impl Frame {
    fn px_x(&self, v: f64) -> f64 {
        self.left + (v - self.x.lo) / (self.x.hi - self.x.lo) * self.width
    }

    fn px_y(&self, v: f64) -> f64 {
        self.top + self.height - (v - self.y.lo) / (self.y.hi - self.y.lo) * self.height
    }
}

/// Colour and dash of series `i`.
struct Style {
    colour: &'static str,
    dash: &'static str,
}

impl Style {
    fn of(i: usize) -> Style {
        Style {
            colour: PALETTE[i % PALETTE.len()],
            dash: DASHES[(i / PALETTE.len()) % DASHES.len()],
        }
    }

    fn dash_attr(&self) -> String {
        if self.dash.is_empty() {
            String::new()
        } else {
            format!(r#" stroke-dasharray="{}""#, self.dash)
        }
    }
}

fn write_series(s: &mut String, f: &Frame, i: usize, series: &PlotSeries) -> fmt::Result {
    let style = Style::of(i);
    let finite = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite();
    match series {
        PlotSeries::Line {
            points, markers, ..
        } => {
            // One path, a new sub-path after each non-finite point; a lone point gets a dot.
            let mut d = String::new();
            let mut dots = Vec::new();
            for run in points.split(|p| !(p.0.is_finite() && p.1.is_finite())) {
                match run {
                    [] => {}
                    [p] => dots.push(*p),
                    [first, rest @ ..] => {
                        let _ = write!(d, "M{} {}", Px(f.px_x(first.0)), Px(f.px_y(first.1)));
                        for p in rest {
                            let _ = write!(d, " L{} {}", Px(f.px_x(p.0)), Px(f.px_y(p.1)));
                        }
                        d.push(' ');
                    }
                }
            }
            if !d.is_empty() {
                writeln!(
                    s,
                    r#"<path class="series line" clip-path="url(#plot-area)" d="{}" fill="none" stroke="{}" stroke-width="{LINE_WIDTH_PX}" stroke-linejoin="round" stroke-linecap="round"{}/>"#,
                    d.trim_end(),
                    style.colour,
                    style.dash_attr()
                )?;
            }
            writeln!(
                s,
                r#"<g class="series markers" clip-path="url(#marker-area)">"#
            )?;
            if *markers {
                for p in points.iter().filter(finite) {
                    write_marker(s, f.px_x(p.0), f.px_y(p.1), style.colour)?;
                }
            } else {
                for p in &dots {
                    writeln!(
                        s,
                        r#"<circle cx="{}" cy="{}" r="{LINE_WIDTH_PX}" fill="{}"/>"#,
                        Px(f.px_x(p.0)),
                        Px(f.px_y(p.1)),
                        style.colour
                    )?;
                }
            }
            writeln!(s, "</g>")?;
        }
        PlotSeries::Scatter { points, .. } => {
            writeln!(
                s,
                r#"<g class="series scatter" clip-path="url(#marker-area)">"#
            )?;
            for p in points.iter().filter(finite) {
                write_marker(s, f.px_x(p.0), f.px_y(p.1), style.colour)?;
            }
            writeln!(s, "</g>")?;
        }
        PlotSeries::Bars { edges, heights, .. } => {
            writeln!(
                s,
                r#"<g class="series bars" clip-path="url(#plot-area)" fill="{c}" fill-opacity="{BAR_FILL_OPACITY}" stroke="{c}" stroke-width="1">"#,
                c = style.colour
            )?;
            let base = f.px_y(0.0);
            for (e, &h) in edges.windows(2).zip(heights) {
                if !(e[0].is_finite() && e[1].is_finite() && h.is_finite()) {
                    continue;
                }
                let (x0, x1) = (f.px_x(e[0]), f.px_x(e[1]));
                let top = f.px_y(h);
                writeln!(
                    s,
                    r#"<rect class="bar" x="{}" y="{}" width="{}" height="{}"/>"#,
                    Px(x0.min(x1)),
                    Px(top.min(base)),
                    Px((x1 - x0).abs()),
                    Px((base - top).abs())
                )?;
            }
            writeln!(s, "</g>")?;
        }
    }
    Ok(())
}

/// A `<line>` from `a` to `b` (px), styled by its group.
fn write_line(s: &mut String, a: (f64, f64), b: (f64, f64)) -> fmt::Result {
    writeln!(
        s,
        r#"<line x1="{}" y1="{}" x2="{}" y2="{}"/>"#,
        Px(a.0),
        Px(a.1),
        Px(b.0),
        Px(b.1)
    )
}

/// A `<text>` at `at` (px) with extra attributes `attrs` (already valid XML) and escaped `text`.
fn write_text(s: &mut String, at: (f64, f64), attrs: &str, text: &str) -> fmt::Result {
    let sep = if attrs.is_empty() { "" } else { " " };
    writeln!(
        s,
        r#"<text x="{}" y="{}"{sep}{attrs}>{}</text>"#,
        Px(at.0),
        Px(at.1),
        escape(text)
    )
}

fn write_marker(s: &mut String, x: f64, y: f64, colour: &str) -> fmt::Result {
    writeln!(
        s,
        r#"<circle cx="{}" cy="{}" r="{MARKER_RADIUS_PX}" fill="{colour}" stroke="{BACKGROUND_COLOUR}" stroke-width="0.8"/>"#,
        Px(x),
        Px(y)
    )
}

/// A pixel coordinate: at most two decimals, no trailing zeros, clamped to ±[`COORD_LIMIT_PX`],
/// and 0 if not finite, so no `NaN` or `inf` ever reaches the SVG.
struct Px(f64);

impl fmt::Display for Px {
    fn fmt(&self, out: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = if self.0.is_finite() {
            self.0.clamp(-COORD_LIMIT_PX, COORD_LIMIT_PX)
        } else {
            0.0
        };
        let s = format!("{v:.2}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        out.write_str(if s == "-0" { "0" } else { s })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small XML well-formedness check: one root element, balanced and properly nested tags,
    /// double-quoted unique attributes, no raw `<` or bad `&` in text or attribute values.
    /// Returns the element names in document order.
    fn check_well_formed(doc: &str) -> std::result::Result<Vec<String>, String> {
        let mut rest = doc;
        if let Some(after) = rest.strip_prefix("<?xml") {
            let end = after.find("?>").ok_or("unterminated XML declaration")?;
            rest = &after[end + 2..];
        }
        let mut stack: Vec<String> = Vec::new();
        let mut names = Vec::new();
        let mut roots = 0;
        while !rest.is_empty() {
            let lt = rest.find('<').unwrap_or(rest.len());
            let text = &rest[..lt];
            check_text(text)?;
            if stack.is_empty() && !text.trim().is_empty() {
                return Err(format!("text outside the root: {text:?}"));
            }
            rest = &rest[lt..];
            if rest.is_empty() {
                break;
            }
            let gt = rest.find('>').ok_or("unterminated tag")?;
            let tag = &rest[1..gt];
            rest = &rest[gt + 1..];
            if let Some(name) = tag.strip_prefix('/') {
                let open = stack
                    .pop()
                    .ok_or(format!("close </{name}> with nothing open"))?;
                if open != name.trim() {
                    return Err(format!("<{open}> closed by </{name}>"));
                }
                continue;
            }
            let self_closing = tag.ends_with('/');
            let body = tag.strip_suffix('/').unwrap_or(tag);
            let name_end = body.find(char::is_whitespace).unwrap_or(body.len());
            let name = &body[..name_end];
            if name.is_empty()
                || !name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_:".contains(c))
            {
                return Err(format!("bad element name {name:?}"));
            }
            check_attributes(&body[name_end..])?;
            if stack.is_empty() {
                roots += 1;
            }
            names.push(name.to_string());
            if !self_closing {
                stack.push(name.to_string());
            }
        }
        match (stack.last(), roots) {
            (Some(open), _) => Err(format!("<{open}> never closed")),
            (None, 1) => Ok(names),
            (None, n) => Err(format!("{n} root elements")),
        }
    }

    fn check_text(text: &str) -> std::result::Result<(), String> {
        if text.contains('<') {
            return Err(format!("raw '<' in {text:?}"));
        }
        for (i, _) in text.match_indices('&') {
            let entity = &text[i..];
            if !["&amp;", "&lt;", "&gt;", "&quot;", "&apos;"]
                .iter()
                .any(|e| entity.starts_with(e))
            {
                return Err(format!("bad entity in {text:?}"));
            }
        }
        Ok(())
    }

    fn check_attributes(mut attrs: &str) -> std::result::Result<(), String> {
        let mut seen = Vec::new();
        loop {
            attrs = attrs.trim_start();
            if attrs.is_empty() {
                return Ok(());
            }
            let eq = attrs
                .find('=')
                .ok_or(format!("attribute without value: {attrs:?}"))?;
            let name = &attrs[..eq];
            if name.is_empty()
                || !name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_:".contains(c))
            {
                return Err(format!("bad attribute name {name:?}"));
            }
            if seen.contains(&name) {
                return Err(format!("duplicate attribute {name}"));
            }
            seen.push(name);
            let value = attrs[eq + 1..]
                .strip_prefix('"')
                .ok_or(format!("unquoted {name}"))?;
            let close = value.find('"').ok_or(format!("unterminated {name}"))?;
            check_text(&value[..close])?;
            let after = &value[close + 1..];
            if !(after.is_empty() || after.starts_with(char::is_whitespace)) {
                return Err(format!("no space after {name}"));
            }
            attrs = after;
        }
    }

    fn count(doc: &str, needle: &str) -> usize {
        doc.matches(needle).count()
    }

    fn assert_close(got: &[f64], want: &[f64]) {
        assert_eq!(got.len(), want.len(), "{got:?} vs {want:?}");
        for (g, w) in got.iter().zip(want) {
            assert!(
                (g - w).abs() <= 1e-12 * w.abs().max(1e-300),
                "{got:?} vs {want:?}"
            );
        }
    }

    fn auto_axis(lo: f64, hi: f64) -> Axis {
        let mut b = Bounds::default();
        b.include(lo);
        b.include(hi);
        Axis::new(None, b, 5)
    }

    #[test]
    fn checker_rejects_malformed_xml() {
        assert!(check_well_formed("<a><b></a></b>").is_err());
        assert!(check_well_formed("<a x=1/>").is_err());
        assert!(check_well_formed("<a>x & y</a>").is_err());
        assert!(check_well_formed("<a/><b/>").is_err());
        assert!(check_well_formed("<a x=\"1\" x=\"2\"/>").is_err());
        assert!(check_well_formed("<a>x &amp; y</a>").is_ok());
    }

    #[test]
    fn ticks_of_unit_range() {
        let axis = auto_axis(0.0, 1.0);
        assert_close(&axis.ticks, &[0.0, 0.2, 0.4, 0.6, 0.8, 1.0]);
        assert_eq!(
            tick_labels(&axis.ticks, axis.step),
            ["0.0", "0.2", "0.4", "0.6", "0.8", "1.0"]
        );
    }

    #[test]
    fn ticks_of_0_to_37() {
        let axis = auto_axis(0.0, 37.0);
        assert_eq!(axis.ticks, [0.0, 10.0, 20.0, 30.0, 40.0]);
        assert_eq!((axis.lo, axis.hi), (0.0, 40.0));
        assert_eq!(
            tick_labels(&axis.ticks, axis.step),
            ["0", "10", "20", "30", "40"]
        );
        // A fixed range keeps its ends and ticks only inside it.
        let fixed = Axis::new(Some((0.0, 37.0)), Bounds::default(), 5);
        assert_eq!(fixed.ticks, [0.0, 10.0, 20.0, 30.0]);
        // The step nearest the target count wins: -1..10 in about 5 steps is 0, 2, …, 10.
        let odd = Axis::new(Some((-1.0, 10.0)), Bounds::default(), 5);
        assert_eq!(odd.ticks, [0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
    }

    #[test]
    fn ticks_of_micro_range() {
        let axis = auto_axis(1e-6, 3e-6);
        assert_close(&axis.ticks, &[1.0e-6, 1.5e-6, 2.0e-6, 2.5e-6, 3.0e-6]);
        assert_eq!(
            tick_labels(&axis.ticks, axis.step),
            ["1.0×10⁻⁶", "1.5×10⁻⁶", "2.0×10⁻⁶", "2.5×10⁻⁶", "3.0×10⁻⁶"]
        );
    }

    #[test]
    fn tick_labels_have_no_rounding_noise() {
        let t = ticks(0.0, 1.0, 0.1);
        assert_eq!(t.len(), 11);
        let labels = tick_labels(&t, 0.1);
        assert_eq!(labels[3], "0.3");
        assert!(labels.iter().all(|l| l.len() <= 3), "{labels:?}");
        assert_eq!(
            tick_labels(&ticks(-1.0, 1.0, 0.5), 0.5),
            ["-1.0", "-0.5", "0.0", "0.5", "1.0"]
        );
        assert_eq!(tick_labels(&[0.0, 1e5, 2e5], 1e5), ["0", "1×10⁵", "2×10⁵"]);
    }

    #[test]
    fn degenerate_ranges_are_widened() {
        let axis = auto_axis(5.0, 5.0);
        assert!(
            axis.lo < 5.0 && axis.hi > 5.0 && axis.ticks.len() >= 2,
            "{axis:?}"
        );
        let zero = auto_axis(0.0, 0.0);
        assert!(zero.lo < 0.0 && zero.hi > 0.0, "{zero:?}");
        let none = Axis::new(None, Bounds::default(), 5);
        assert_eq!((none.lo, none.hi), (0.0, 1.0));
        let huge = auto_axis(-f64::MAX, f64::MAX);
        assert!(
            huge.lo.is_finite() && huge.hi.is_finite() && huge.ticks.len() >= 2,
            "{huge:?}"
        );
    }

    #[test]
    fn line_plot_is_well_formed_and_self_contained() {
        let svg = Plot::new("Mean pore size", "time (s)", "mean pore diameter (µm)")
            .line_with_markers("A", vec![(0.0, 1.0), (1.0, 2.0), (2.0, 1.5)])
            .render();
        check_well_formed(&svg).unwrap();
        assert!(svg.contains(r#"viewBox="0 0 640 420""#));
        assert!(svg.contains(r#"font-family="sans-serif""#));
        assert!(svg.contains("mean pore diameter (µm)"));
        assert_eq!(count(&svg, "<path "), 1);
        assert_eq!(count(&svg, "<circle "), 3);
        for forbidden in ["<style", "<script", "@import", "href", "NaN", "inf"] {
            assert!(!svg.contains(forbidden), "found {forbidden}");
        }
    }

    #[test]
    fn non_finite_points_are_skipped() {
        let svg = Plot::new("t", "x", "y")
            .line_with_markers(
                "gap",
                vec![
                    (0.0, 1.0),
                    (1.0, f64::NAN),
                    (2.0, 3.0),
                    (3.0, 4.0),
                    (f64::INFINITY, 1.0),
                ],
            )
            .scatter("s", vec![(0.5, f64::NEG_INFINITY), (1.5, 2.0)])
            .render();
        check_well_formed(&svg).unwrap();
        assert!(!svg.contains("NaN") && !svg.contains("inf"));
        // 3 finite line markers + 1 finite scatter point + 2 legend markers.
        assert_eq!(count(&svg, "<circle "), 6);
        // The NaN breaks the line: one sub-path of two points; the lone first point is a marker.
        let path = svg.lines().find(|l| l.starts_with("<path ")).unwrap();
        assert_eq!(count(path, "M"), 1);
        assert_eq!(count(path, "L"), 1);
    }

    #[test]
    fn lone_point_without_markers_is_a_dot() {
        let svg = Plot::new("t", "x", "y")
            .line("one", vec![(1.0, 1.0)])
            .render();
        check_well_formed(&svg).unwrap();
        assert_eq!(count(&svg, "<path "), 0);
        assert_eq!(count(&svg, "<circle "), 1);
    }

    #[test]
    fn text_is_escaped() {
        let svg = Plot::new("a < b & \"c\" > d", "x & y", "<y>")
            .line("s1 & s2", vec![(0.0, 0.0), (1.0, 1.0)])
            .line("\u{1}ctrl", vec![])
            .render();
        check_well_formed(&svg).unwrap();
        assert!(svg.contains("a &lt; b &amp; &quot;c&quot; &gt; d"));
        assert!(svg.contains("x &amp; y") && svg.contains("&lt;y&gt;"));
        assert!(svg.contains("s1 &amp; s2"));
        assert!(!svg.contains('\u{1}'));
    }

    #[test]
    fn histogram_emits_one_rect_per_bin() {
        let edges: Vec<f64> = (0..=7).map(|i| i as f64 * 2.5).collect();
        let counts = vec![1.0, 4.0, 9.0, 6.0, 0.0, 2.0, 1.0];
        let plot = Plot::new("PSD", "pore diameter (µm)", "count").bars("t = 0 s", edges, counts);
        let svg = plot.render();
        check_well_formed(&svg).unwrap();
        assert_eq!(count(&svg, r#"class="bar""#), 7);
        assert_eq!(count(&svg, r#"class="legend""#), 0);
        plot.validate().unwrap();
    }

    #[test]
    fn overlaid_histograms_are_translucent_and_share_the_value_axis() {
        let edges = vec![0.0, 1.0, 2.0, 3.0];
        let svg = Plot::new("PSD", "pore diameter (µm)", "density (1/µm)")
            .bars(
                "t = 0 s",
                edges.clone(),
                normalised_density(&edges, &[1.0, 2.0, 1.0]),
            )
            .bars(
                "t = 60 s",
                edges.clone(),
                normalised_density(&edges, &[5.0, 1.0, 0.0]),
            )
            .render();
        check_well_formed(&svg).unwrap();
        // 3 + 3 bars, plus one swatch per legend entry.
        assert_eq!(count(&svg, r#"class="bar""#), 6);
        assert_eq!(
            count(&svg, &format!(r#"fill-opacity="{BAR_FILL_OPACITY}""#)),
            4
        );
        assert!(svg.contains(PALETTE[0]) && svg.contains(PALETTE[1]));
    }

    #[test]
    fn density_integrates_to_one() {
        let edges = [0.0, 1.0, 3.0, 4.0];
        let d = normalised_density(&edges, &[2.0, 4.0, 2.0]);
        let area: f64 = d
            .iter()
            .zip(edges.windows(2))
            .map(|(d, e)| d * (e[1] - e[0]))
            .sum();
        assert!((area - 1.0).abs() < 1e-12);
        assert_eq!(
            normalised_density(&edges, &[0.0, 0.0, 0.0]),
            [0.0, 0.0, 0.0]
        );
    }

    #[test]
    fn legend_only_with_more_than_one_series() {
        let one = Plot::new("t", "x", "y").line("a", vec![(0.0, 0.0), (1.0, 1.0)]);
        assert!(!one.render().contains(r#"class="legend""#));
        let two = one.scatter("b", vec![(0.5, 0.5)]);
        let svg = two.render();
        assert_eq!(count(&svg, r#"class="legend""#), 1);
        assert!(svg.contains(">a</text>") && svg.contains(">b</text>"));
    }

    #[test]
    fn degenerate_plots_still_render() {
        let plots = [
            Plot::new("empty", "x", "y"),
            Plot::new("empty series", "x", "y")
                .line("a", vec![])
                .bars("b", vec![], vec![]),
            Plot::new("one point", "x", "y").scatter("a", vec![(3.0, 3.0)]),
            Plot::new("flat", "x", "y").line("a", vec![(0.0, 2.0), (1.0, 2.0)]),
            Plot::new("all not finite", "x", "y").line("a", vec![(f64::NAN, f64::NAN)]),
            Plot::new("bad ranges", "x", "y")
                .x_range(1.0, 1.0)
                .y_range(f64::NAN, 2.0)
                .line("a", vec![(0.0, 1e300), (1.0, -1e300)]),
            Plot::new("reversed", "x", "y")
                .x_range(10.0, 0.0)
                .line("a", vec![(0.0, 0.0), (5.0, 1.0)]),
            Plot::new("tiny", "x", "y")
                .size_px(1.0, f64::NAN)
                .line("a", vec![(0.0, 0.0), (1.0, 1.0)]),
        ];
        for plot in &plots {
            let svg = plot.render();
            check_well_formed(&svg).unwrap_or_else(|e| panic!("{}: {e}", plot.title));
            assert!(
                !svg.contains("NaN") && !svg.contains("inf"),
                "{}",
                plot.title
            );
            assert!(count(&svg, "<line ") >= 4, "{}: no ticks", plot.title);
        }
    }

    #[test]
    fn many_series_cycle_colours_then_dashes() {
        let mut plot = Plot::new("t", "x", "y");
        for i in 0..9 {
            plot.series.push(PlotSeries::Line {
                name: format!("s{i}"),
                points: vec![(0.0, i as f64), (1.0, i as f64 + 1.0)],
                markers: false,
            });
        }
        let svg = plot.render();
        check_well_formed(&svg).unwrap();
        assert!(svg.contains(r#"stroke-dasharray="6 3""#));
    }

    #[test]
    fn validate_names_the_bad_field() {
        let bad_bins = Plot::new("t", "x", "y").bars("psd", vec![0.0, 1.0], vec![1.0, 2.0]);
        let msg = bad_bins.validate().unwrap_err().to_string();
        assert!(msg.contains("psd") && msg.contains("2 edges"), "{msg}");
        let bad_range = Plot::new("t", "x", "y").y_range(1.0, 1.0);
        assert!(bad_range
            .validate()
            .unwrap_err()
            .to_string()
            .contains("plot.y_range"));
        let bad_size = Plot::new("t", "x", "y").size_px(10.0, 420.0);
        assert!(bad_size
            .validate()
            .unwrap_err()
            .to_string()
            .contains("plot.width_px"));
    }

    #[test]
    fn write_is_atomic_and_checked() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("psd.svg");
        let plot = Plot::new("t", "x", "y").line("a", vec![(0.0, 0.0), (1.0, 1.0)]);
        plot.write(&path).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), plot.render());
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1, "temporary file left behind");
        let bad = plot.bars("b", vec![0.0], vec![1.0]);
        assert!(bad.write(&dir.path().join("bad.svg")).is_err());
        assert!(!dir.path().join("bad.svg").exists());
    }
}
