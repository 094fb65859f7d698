//! SVG plots for run outputs: pore-size histograms, time series, profiles, compaction curves,
//! drawn by `plotters` through its SVG backend.
//!
//! A [`Plot`] holds a title, axis labels (units go in the label text, e.g.
//! `"pore diameter (µm)"`), an optional note under the title, optional fixed axis ranges, a
//! linear or logarithmic [`Scale`] per axis and a list of [`PlotSeries`]: lines, scatter points
//! and histograms (bars, overlaid with transparency). [`Plot::render`] gives a self-contained
//! SVG document and [`Plot::write`] writes it atomically. Text is plain SVG `<text>` in the
//! viewer's `sans-serif` (plotters is built without a font feature: no font files, no system
//! font library), so the report that inlines the plots stays one self-contained page.
//!
//! plotters draws the frame, grid, tick marks, labels, series and legend; this module chooses
//! what it is given. Ticks are "nice" (1, 2 or 5 × 10^k) and labelled without rounding noise;
//! an automatic range is the smallest span of ticks that holds the data, and a histogram's
//! value axis always includes 0. A logarithmic axis runs over whole decades (ticks at 1, 2
//! and 5 × 10^k when it spans at most two) and leaves out values ≤ 0.
//!
//! Rendering draws whatever it is given: non-finite points (and points outside a fixed range)
//! are left out, breaking a line there; empty series draw nothing; a single value or an
//! all-equal range is widened; text is XML-escaped.
//!
//! ```
//! use tabletdem::io::svg::Plot;
//!
//! let svg = Plot::new("Mean pore size", "time (s)", "mean pore diameter (µm)")
//!     .line_with_markers("tablet A", vec![(0.0, 12.0), (10.0, 14.5), (20.0, 15.1)])
//!     .line("tablet B", vec![(0.0, 11.0), (10.0, 13.0), (20.0, 16.2)])
//!     .render()
//!     .unwrap();
//! assert!(svg.contains("<svg"));
//! ```

use std::ops::Range;
use std::path::Path;

use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::coord::Shift;
use plotters::prelude::{
    Cartesian2d, ChartBuilder, ChartContext, Circle, Color, DashedLineSeries, DrawingArea,
    EmptyElement, FontDesc, FontStyle, IntoDrawingArea, IntoFont, PathElement, RGBColor, Rectangle,
    SVGBackend, SeriesLabelPosition, ShapeStyle, Text,
};
use plotters::style::text_anchor::{HPos, Pos, VPos};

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
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(0x00, 0x72, 0xB2),
    RGBColor(0xD5, 0x5E, 0x00),
    RGBColor(0x00, 0x9E, 0x73),
    RGBColor(0xE6, 0x9F, 0x00),
    RGBColor(0xCC, 0x79, 0xA7),
    RGBColor(0x56, 0xB4, 0xE9),
    RGBColor(0x00, 0x00, 0x00),
    RGBColor(0xF0, 0xE4, 0x42),
];
/// Dash and gap lengths (px) of lines on the second pass through [`PALETTE`].
const DASH_PX: (u32, u32) = (6, 3);

/// Room on the right of the plot area (px), at least.
const MARGIN_RIGHT_PX: f64 = 18.0;
/// Room above the title (px).
const MARGIN_TOP_PX: f64 = 10.0;
/// Gap between the canvas edge and the axis labels, and between labels and tick labels.
const GAP_PX: f64 = 8.0;
const FONT_TITLE_PX: f64 = 15.0;
const FONT_LABEL_PX: f64 = 13.0;
const FONT_TICK_PX: f64 = 11.0;
const FONT_NOTE_PX: f64 = 11.0;
/// plotters' SVG backend writes `font-size` as the style's size over this factor (its
/// convention for the glyph box): sizes are multiplied by it so the SVG says the size meant.
const PLOTTERS_FONT_FACTOR: f64 = 1.24;
/// Average advance of a sans-serif glyph as a fraction of the font size; sizes the left and
/// right margins, since the real font is not known when writing the file.
const GLYPH_WIDTH_EM: f64 = 0.6;
const TICK_LENGTH_PX: f64 = 5.0;
/// Gap between a tick mark's end and its label.
const TICK_LABEL_GAP_PX: f64 = 3.0;
/// About one tick per this many px of axis (5 ticks on the default canvas).
const TICK_SPACING_X_PX: f64 = 110.0;
const TICK_SPACING_Y_PX: f64 = 66.0;
const LINE_WIDTH_PX: u32 = 2;
const MARKER_RADIUS_PX: i32 = 3;
const BAR_FILL_OPACITY: f64 = 0.35;
/// Length of a line's legend swatch (px).
const LEGEND_SWATCH_PX: i32 = 20;
/// The legend box is slightly see-through so data behind it is not wholly lost.
const LEGEND_FILL_OPACITY: f64 = 0.85;
const LEGEND_BORDER_COLOUR: RGBColor = RGBColor(0xbb, 0xbb, 0xbb);
const BACKGROUND_COLOUR: RGBColor = RGBColor(0xff, 0xff, 0xff);
const TEXT_COLOUR: RGBColor = RGBColor(0x22, 0x22, 0x22);
const AXIS_COLOUR: RGBColor = RGBColor(0x44, 0x44, 0x44);
const GRID_COLOUR: RGBColor = RGBColor(0xdd, 0xdd, 0xdd);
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
/// Pixel coordinates are clamped to ±this, so a far-off value still gives a short number.
const COORD_LIMIT_PX: f64 = 1.0e5;
/// At most this many ticks are generated, whatever the range.
const MAX_TICKS: f64 = 1000.0;
/// A logarithmic axis of at most this many decades also has ticks at 2 and 5 × 10^k.
const LOG_FINE_TICK_DECADES: f64 = 2.0;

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

/// How an axis maps values to positions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Scale {
    #[default]
    Linear,
    /// Base-10 logarithmic; values ≤ 0 are not drawn.
    Log,
}

impl Scale {
    /// Where `v` sits along an axis of this scale (log10 for [`Scale::Log`]; −∞ for v ≤ 0).
    fn to_axis(self, v: f64) -> f64 {
        match self {
            Scale::Linear => v,
            Scale::Log if v > 0.0 => v.log10(),
            Scale::Log => f64::NEG_INFINITY,
        }
    }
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
    /// A line under the title (e.g. how many values lie outside the plotted range).
    pub note: Option<String>,
    /// Fixed x range `(lo, hi)` in data units; `None` fits the data.
    pub x_range: Option<(f64, f64)>,
    /// Fixed y range `(lo, hi)` in data units; `None` fits the data.
    pub y_range: Option<(f64, f64)>,
    pub x_scale: Scale,
    pub y_scale: Scale,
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
            note: None,
            x_range: None,
            y_range: None,
            x_scale: Scale::Linear,
            y_scale: Scale::Linear,
            width_px: DEFAULT_WIDTH_PX,
            height_px: DEFAULT_HEIGHT_PX,
            legend_corner: Corner::default(),
            series: Vec::new(),
        }
    }

    /// Fixes the x range (data outside it is left out).
    pub fn x_range(mut self, lo: f64, hi: f64) -> Self {
        self.x_range = Some((lo, hi));
        self
    }

    /// Fixes the y range (data outside it is left out).
    pub fn y_range(mut self, lo: f64, hi: f64) -> Self {
        self.y_range = Some((lo, hi));
        self
    }

    /// A logarithmic x axis.
    pub fn log_x(mut self) -> Self {
        self.x_scale = Scale::Log;
        self
    }

    /// A logarithmic y axis.
    pub fn log_y(mut self) -> Self {
        self.y_scale = Scale::Log;
        self
    }

    /// A line of text under the title.
    pub fn note(mut self, note: impl Into<String>) -> Self {
        self.note = Some(note.into());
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
    /// [`MIN_SIZE_PX`], a fixed range that is not finite with `lo < hi` (and `lo > 0` on a
    /// logarithmic axis), and a histogram whose edges are not one more than its heights.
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
        for (field, range, scale) in [
            ("plot.x_range", self.x_range, self.x_scale),
            ("plot.y_range", self.y_range, self.y_scale),
        ] {
            if let Some((lo, hi)) = range {
                let positive = scale == Scale::Linear || lo > 0.0;
                if !(lo.is_finite() && hi.is_finite() && lo < hi && positive) {
                    let allowed = match scale {
                        Scale::Linear => "finite (lo, hi) with lo < hi",
                        Scale::Log => "finite (lo, hi) with 0 < lo < hi (logarithmic axis)",
                    };
                    return Err(Error::invalid(field, format!("({lo}, {hi})"), allowed));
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
        super::write_atomic(path, self.render()?.as_bytes())
    }

    /// The SVG document. Odd input is drawn as the module documentation says; the error is
    /// plotters' own (it has none to give on an in-memory SVG, but its API can).
    pub fn render(&self) -> Result<String> {
        let width = finite_or(self.width_px, DEFAULT_WIDTH_PX).clamp(1.0, COORD_LIMIT_PX);
        let height = finite_or(self.height_px, DEFAULT_HEIGHT_PX).clamp(1.0, COORD_LIMIT_PX);
        let title_h = MARGIN_TOP_PX + FONT_TITLE_PX + GAP_PX;
        let note_h = if self.note.is_some() {
            FONT_NOTE_PX + GAP_PX
        } else {
            0.0
        };
        let bottom_h =
            TICK_LENGTH_PX + TICK_LABEL_GAP_PX + FONT_TICK_PX + GAP_PX + FONT_LABEL_PX + GAP_PX;
        let plot_h = (height - title_h - note_h - bottom_h).max(1.0);
        let (x_bounds, y_bounds) = self.data_bounds();
        let y = Axis::new(
            self.y_scale,
            self.y_range,
            y_bounds,
            target_ticks(plot_h, TICK_SPACING_Y_PX),
        );
        let widest = y
            .labels
            .iter()
            .map(|l| l.chars().count())
            .max()
            .unwrap_or(1);
        let left = GAP_PX
            + FONT_LABEL_PX
            + GAP_PX
            + text_width(widest, FONT_TICK_PX)
            + TICK_LABEL_GAP_PX
            + TICK_LENGTH_PX;
        // The last x tick label is centred on the right edge: leave room for its right half.
        let x_axis = |plot_w: f64| {
            let target = target_ticks(plot_w, TICK_SPACING_X_PX);
            Axis::new(self.x_scale, self.x_range, x_bounds, target)
        };
        let trial = x_axis((width - left - MARGIN_RIGHT_PX).max(1.0));
        let last = trial.labels.last().map_or(0, |l| l.chars().count());
        let right = MARGIN_RIGHT_PX.max(0.5 * text_width(last, FONT_TICK_PX) + TICK_LABEL_GAP_PX);
        let x = x_axis((width - left - right).max(1.0));

        let mut svg = String::new();
        {
            let size = (width.round() as u32, height.round() as u32);
            let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
            self.draw(&root, x, y, [title_h, note_h, bottom_h, left, right])
                .map_err(|e| Error::Run(format!("plot \"{}\": {e}", self.title)))?;
        }
        Ok(svg)
    }

    /// Draws the plot on `root`; `margins` = title, note, bottom, left, right heights/widths.
    fn draw(
        &self,
        root: &DrawingArea<SVGBackend<'_>, Shift>,
        x: Axis,
        y: Axis,
        margins: [f64; 5],
    ) -> std::result::Result<(), Box<dyn std::error::Error>> {
        let [title_h, note_h, bottom_h, left, right] = margins.map(|m| m.round() as u32);
        root.fill(&BACKGROUND_COLOUR)?;
        let (width, _) = root.dim_in_pixel();
        let centre = |y: u32| (width as i32 / 2, y as i32);
        let title_font = font(FONT_TITLE_PX)
            .style(FontStyle::Bold)
            .color(&TEXT_COLOUR);
        root.draw(&Text::new(
            xml_text(&self.title),
            centre(MARGIN_TOP_PX as u32),
            title_font.pos(Pos::new(HPos::Center, VPos::Top)),
        ))?;
        if let Some(note) = &self.note {
            root.draw(&Text::new(
                xml_text(note),
                centre(title_h),
                font(FONT_NOTE_PX)
                    .color(&TEXT_COLOUR)
                    .pos(Pos::new(HPos::Center, VPos::Top)),
            ))?;
        }
        let mut chart = ChartBuilder::on(root)
            .margin_top(title_h + note_h)
            .margin_right(right)
            .x_label_area_size(bottom_h)
            .y_label_area_size(left)
            .build_cartesian_2d(x.clone(), y.clone())?;
        chart
            .configure_mesh()
            .x_desc(xml_text(&self.x_label))
            .y_desc(xml_text(&self.y_label))
            .x_label_formatter(&|v| x.label(*v))
            .y_label_formatter(&|v| y.label(*v))
            .label_style(font(FONT_TICK_PX).color(&TEXT_COLOUR))
            .axis_desc_style(font(FONT_LABEL_PX).color(&TEXT_COLOUR))
            .bold_line_style(GRID_COLOUR.stroke_width(1))
            .light_line_style(BACKGROUND_COLOUR.mix(0.0))
            .axis_style(AXIS_COLOUR.stroke_width(1))
            .set_all_tick_mark_size(TICK_LENGTH_PX as u32)
            .draw()?;
        // Histograms first, so they never hide a line or a point; colours follow series order.
        for bars_pass in [true, false] {
            for (i, series) in self.series.iter().enumerate() {
                if matches!(series, PlotSeries::Bars { .. }) == bars_pass {
                    self.draw_series(&mut chart, &x, &y, i, series)?;
                }
            }
        }
        chart.plotting_area().draw(&Rectangle::new(
            [(x.lo, y.lo), (x.hi, y.hi)],
            AXIS_COLOUR.stroke_width(1),
        ))?;
        if self.series.len() > 1 {
            for (i, series) in self.series.iter().enumerate() {
                Self::add_legend(&mut chart, i, series)?;
            }
            let position = match self.legend_corner {
                Corner::TopRight => SeriesLabelPosition::UpperRight,
                Corner::TopLeft => SeriesLabelPosition::UpperLeft,
                Corner::BottomRight => SeriesLabelPosition::LowerRight,
                Corner::BottomLeft => SeriesLabelPosition::LowerLeft,
            };
            chart
                .configure_series_labels()
                .position(position)
                .margin(GAP_PX as u32)
                .legend_area_size(LEGEND_SWATCH_PX + 6)
                .label_font(font(FONT_TICK_PX).color(&TEXT_COLOUR))
                .background_style(BACKGROUND_COLOUR.mix(LEGEND_FILL_OPACITY))
                .border_style(LEGEND_BORDER_COLOUR)
                .draw()?;
        }
        root.present()?;
        Ok(())
    }

    /// Draws series `i` in the colour (and, past the palette, the dashes) of its place.
    fn draw_series<'a, 'b: 'a>(
        &self,
        chart: &mut Chart<'a, 'b>,
        x: &Axis,
        y: &Axis,
        i: usize,
        series: &PlotSeries,
    ) -> std::result::Result<(), Box<dyn std::error::Error>> {
        let SeriesStyle {
            colour,
            dashed,
            line,
            dot,
            bar_fill,
        } = SeriesStyle::of(i);
        // Data in axis units, with the points a line cannot show (not finite, outside the
        // window) as None.
        let place = |&(px, py): &(f64, f64)| {
            let (ax, ay) = (self.x_scale.to_axis(px), self.y_scale.to_axis(py));
            (x.holds(ax) && y.holds(ay)).then_some((ax, ay))
        };
        match series {
            PlotSeries::Line {
                points, markers, ..
            } => {
                let placed: Vec<Option<(f64, f64)>> = points.iter().map(place).collect();
                for run in placed.split(|p| p.is_none()) {
                    let run: Vec<(f64, f64)> = run.iter().flatten().copied().collect();
                    match run.len() {
                        0 => {}
                        // A lone point: its marker, or a dot the line's width.
                        1 if *markers => {}
                        1 => {
                            chart.draw_series([Circle::new(run[0], LINE_WIDTH_PX as i32, dot)])?;
                        }
                        _ if dashed => {
                            chart.draw_series(DashedLineSeries::new(
                                run.clone(),
                                DASH_PX.0,
                                DASH_PX.1,
                                line,
                            ))?;
                        }
                        _ => {
                            chart.draw_series([PathElement::new(run.clone(), line)])?;
                        }
                    }
                    if *markers {
                        chart.draw_series(
                            run.iter().map(|&p| Circle::new(p, MARKER_RADIUS_PX, dot)),
                        )?;
                    }
                }
            }
            PlotSeries::Scatter { points, .. } => {
                let placed = points.iter().filter_map(place);
                chart.draw_series(placed.map(|p| Circle::new(p, MARKER_RADIUS_PX, dot)))?;
            }
            PlotSeries::Bars { edges, heights, .. } => {
                let base = match self.y_scale {
                    Scale::Linear => 0.0f64.clamp(y.lo, y.hi),
                    Scale::Log => y.lo,
                };
                let mut rects = Vec::new();
                for (e, &h) in edges.windows(2).zip(heights) {
                    let (a, b) = (self.x_scale.to_axis(e[0]), self.x_scale.to_axis(e[1]));
                    let top = self.y_scale.to_axis(h);
                    if a.is_nan()
                        || b.is_nan()
                        || !top.is_finite()
                        || !(a.is_finite() || b.is_finite())
                    {
                        continue;
                    }
                    let (a, b) = (a.min(b).max(x.lo), a.max(b).min(x.hi));
                    let top = top.clamp(y.lo, y.hi);
                    if a < b && top != base {
                        rects.push([(a, base), (b, top)]);
                    }
                }
                chart.draw_series(rects.iter().map(|&r| Rectangle::new(r, bar_fill)))?;
                chart.draw_series(
                    rects
                        .iter()
                        .map(|&r| Rectangle::new(r, colour.stroke_width(1))),
                )?;
            }
        }
        Ok(())
    }

    /// Registers the legend entry of series `i`, on an empty series of its own (a line drawn
    /// in runs has several parts), so the legend lists the series in their order.
    fn add_legend<'a, 'b: 'a>(
        chart: &mut Chart<'a, 'b>,
        i: usize,
        series: &PlotSeries,
    ) -> std::result::Result<(), Box<dyn std::error::Error>> {
        let SeriesStyle {
            colour,
            line,
            dot,
            bar_fill,
            ..
        } = SeriesStyle::of(i);
        let anno = chart.draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?;
        anno.label(xml_text(series.name()));
        let half = LEGEND_SWATCH_PX / 2;
        let swatch = move |(px, py): (i32, i32)| {
            EmptyElement::at((px + half, py)) + PathElement::new(vec![(-half, 0), (half, 0)], line)
        };
        match series {
            PlotSeries::Line { markers: false, .. } => {
                anno.legend(swatch);
            }
            PlotSeries::Line { markers: true, .. } => {
                anno.legend(move |p| swatch(p) + Circle::new((0, 0), MARKER_RADIUS_PX, dot));
            }
            PlotSeries::Scatter { .. } => {
                anno.legend(move |(px, py)| {
                    EmptyElement::at((px + half, py)) + Circle::new((0, 0), MARKER_RADIUS_PX, dot)
                });
            }
            PlotSeries::Bars { .. } => {
                let corners = [(-7, -4), (7, 5)];
                anno.legend(move |(px, py)| {
                    EmptyElement::at((px + half, py))
                        + Rectangle::new(corners, bar_fill)
                        + Rectangle::new(corners, colour.stroke_width(1))
                });
            }
        }
        Ok(())
    }

    /// The finite data extent on each axis, in axis units (log10 for a logarithmic axis).
    /// With a fixed x range, only data inside it counts towards the y extent.
    fn data_bounds(&self) -> (Bounds, Bounds) {
        let mut xb = Bounds::default();
        let mut yb = Bounds::default();
        let (xs, ys) = (self.x_scale, self.y_scale);
        let x_window = self
            .x_range
            .map(|(a, b)| (xs.to_axis(a), xs.to_axis(b)))
            .filter(|(a, b)| a.is_finite() && b.is_finite())
            .map(|(a, b)| (a.min(b), a.max(b)));
        let in_x = |lo: f64, hi: f64| x_window.is_none_or(|(a, b)| hi >= a && lo <= b);
        for series in &self.series {
            match series {
                PlotSeries::Line { points, .. } | PlotSeries::Scatter { points, .. } => {
                    for &(px, py) in points {
                        let (ax, ay) = (xs.to_axis(px), ys.to_axis(py));
                        if ax.is_finite() && ay.is_finite() {
                            xb.include(ax);
                            if in_x(ax, ax) {
                                yb.include(ay);
                            }
                        }
                    }
                }
                PlotSeries::Bars { edges, heights, .. } => {
                    for (e, &h) in edges.windows(2).zip(heights) {
                        let (a, b) = (xs.to_axis(e[0]), xs.to_axis(e[1]));
                        let ah = ys.to_axis(h);
                        if a.is_nan() || b.is_nan() || !ah.is_finite() {
                            continue;
                        }
                        xb.include(a);
                        xb.include(b);
                        if in_x(a.min(b), a.max(b)) {
                            yb.include(ah);
                            if ys == Scale::Linear {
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

/// The look of series `i`: its palette colour (dashed lines once the palette is used up),
/// shared by the series and its legend entry.
#[derive(Debug, Clone, Copy)]
struct SeriesStyle {
    colour: RGBColor,
    dashed: bool,
    line: ShapeStyle,
    dot: ShapeStyle,
    bar_fill: ShapeStyle,
}

impl SeriesStyle {
    fn of(i: usize) -> SeriesStyle {
        let colour = PALETTE[i % PALETTE.len()];
        SeriesStyle {
            colour,
            dashed: i >= PALETTE.len(),
            line: colour.stroke_width(LINE_WIDTH_PX),
            dot: colour.filled(),
            bar_fill: colour.mix(BAR_FILL_OPACITY).filled(),
        }
    }
}

/// The chart this module draws on.
type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<Axis, Axis>>;

/// A sans-serif font of `px` pixels as plotters' SVG backend writes it.
fn font(px: f64) -> FontDesc<'static> {
    ("sans-serif", px * PLOTTERS_FONT_FACTOR).into_font()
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

/// `text` without the characters XML 1.0 does not allow (plotters escapes the rest).
fn xml_text(text: &str) -> String {
    text.chars()
        .filter(|&c| {
            matches!(c, '\t' | '\n' | '\r')
                || !((c as u32) < 0x20 || c == '\u{FFFE}' || c == '\u{FFFF}')
        })
        .collect()
}

/// One axis in axis units (log10 of the value on a logarithmic axis): its range, tick step,
/// ticks and their labels. plotters maps through it ([`Ranged`]) and draws its ticks.
#[derive(Debug, Clone, PartialEq)]
struct Axis {
    lo: f64,
    hi: f64,
    step: f64,
    ticks: Vec<f64>,
    labels: Vec<String>,
}

impl Axis {
    /// A fixed range (in data units) is kept as given (ends swapped if reversed, widened if
    /// equal; ignored if not finite or, on a logarithmic axis, not positive); otherwise the
    /// data extent (in axis units) is widened to the nearest ticks, or whole decades on a
    /// logarithmic axis. No data gives 0..1 (1..10 on a logarithmic axis).
    fn new(scale: Scale, fixed: Option<(f64, f64)>, data: Bounds, target: usize) -> Axis {
        let fixed = fixed
            .map(|(a, b)| (scale.to_axis(a), scale.to_axis(b)))
            .filter(|(a, b)| a.is_finite() && b.is_finite());
        let (lo, hi) = match (fixed, data.range()) {
            (Some((a, b)), _) => widen(a.min(b), a.max(b)),
            (None, Some((a, b))) => widen(a, b),
            (None, None) => (0.0, 1.0),
        };
        match scale {
            Scale::Linear => {
                let step = nice_step(hi - lo, target);
                let (lo, hi) = if fixed.is_some() {
                    (lo, hi)
                } else {
                    (
                        (lo / step + TICK_EPS).floor() * step,
                        (hi / step - TICK_EPS).ceil() * step,
                    )
                };
                let ticks = ticks(lo, hi, step);
                let labels = tick_labels(&ticks, step);
                Axis {
                    lo,
                    hi,
                    step,
                    ticks,
                    labels,
                }
            }
            Scale::Log => {
                let (lo, hi) = if fixed.is_some() {
                    (lo, hi)
                } else {
                    (
                        (lo + TICK_EPS).floor(),
                        (hi - TICK_EPS).ceil().max(lo.floor() + 1.0),
                    )
                };
                let step = nice_step(hi - lo, target).max(1.0).round();
                let mut ticks = ticks(lo, hi, step);
                if hi - lo <= LOG_FINE_TICK_DECADES + TICK_EPS {
                    let decades = (lo.floor() as i64)..=(hi.ceil() as i64);
                    ticks = decades
                        .flat_map(|k| [1.0, 2.0, 5.0].map(|m| k as f64 + f64::log10(m)))
                        .filter(|t| *t >= lo - TICK_EPS && *t <= hi + TICK_EPS)
                        .collect();
                }
                let labels = ticks.iter().map(|&t| log_tick_label(t)).collect();
                Axis {
                    lo,
                    hi,
                    step,
                    ticks,
                    labels,
                }
            }
        }
    }

    /// Whether `v` (axis units) lies on the axis.
    fn holds(&self, v: f64) -> bool {
        v.is_finite() && v >= self.lo - TICK_EPS * self.step && v <= self.hi + TICK_EPS * self.step
    }

    /// The label of the tick nearest to `v`.
    fn label(&self, v: f64) -> String {
        self.ticks
            .iter()
            .zip(&self.labels)
            .min_by(|a, b| (a.0 - v).abs().total_cmp(&(b.0 - v).abs()))
            .map(|(_, l)| l.clone())
            .unwrap_or_default()
    }
}

impl Ranged for Axis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        let t = (v - self.lo) / (self.hi - self.lo);
        let px = f64::from(limit.0) + t * f64::from(limit.1 - limit.0);
        // NaN becomes 0 under `as`; far-off values are clamped.
        px.clamp(-COORD_LIMIT_PX, COORD_LIMIT_PX).round() as i32
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        // Grid lines and labels at the ticks only; no light grid.
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.ticks.clone()
        }
    }

    fn range(&self) -> Range<f64> {
        self.lo..self.hi
    }
}

/// The label of a logarithmic axis's tick at log10 value `t`: the value in fixed notation
/// (`0.01`, `2`, `500`) between 10⁻⁴ and 10⁵, else `m×10ⁿ` (`10ⁿ` for a whole decade).
fn log_tick_label(t: f64) -> String {
    let k = (t + TICK_EPS).floor() as i32;
    let mantissa = (10f64.powf(t - f64::from(k)) * 1e6).round() / 1e6;
    let v = mantissa * 10f64.powi(k);
    if (-MAX_FIXED_DECIMALS..5).contains(&k) {
        let decimals = (-k).max(0) as usize;
        fixed(v, decimals)
    } else if (mantissa - 1.0).abs() < 1e-6 {
        format!("10{}", superscript(k))
    } else {
        format!("{}×10{}", fixed(mantissa, 0), superscript(k))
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
#[cfg(test)]
mod tests {
    use super::*;

    /// The document parsed as XML (a panic names the error), its `<text>` contents trimmed.
    fn texts(svg: &str) -> Vec<String> {
        let doc = roxmltree::Document::parse(svg).unwrap_or_else(|e| panic!("not XML: {e}"));
        doc.descendants()
            .filter(|n| n.has_tag_name("text"))
            .map(|n| n.text().unwrap_or("").trim().to_string())
            .collect()
    }

    /// Panics naming the first of `labels` that is not among `texts`.
    fn assert_has_texts(texts: &[String], labels: &[&str]) {
        for label in labels {
            assert!(
                texts.iter().any(|t| t == label),
                "{label:?} not in {texts:?}"
            );
        }
    }

    fn count(doc: &str, needle: &str) -> usize {
        doc.matches(needle).count()
    }

    /// Polylines drawn in the series' width: the series' lines and their legend swatches
    /// (axes and tick marks are polylines too, 1 px wide).
    fn series_lines(doc: &str) -> usize {
        let width = format!(r#"stroke-width="{LINE_WIDTH_PX}""#);
        doc.lines()
            .filter(|l| l.starts_with("<polyline") && l.contains(&width))
            .count()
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
        Axis::new(Scale::Linear, None, b, 5)
    }

    fn log_axis(lo: f64, hi: f64) -> Axis {
        let mut b = Bounds::default();
        b.include(lo.log10());
        b.include(hi.log10());
        Axis::new(Scale::Log, None, b, 5)
    }

    fn hex(c: RGBColor) -> String {
        format!("#{:02X}{:02X}{:02X}", c.0, c.1, c.2)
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
        let fixed = Axis::new(Scale::Linear, Some((0.0, 37.0)), Bounds::default(), 5);
        assert_eq!(fixed.ticks, [0.0, 10.0, 20.0, 30.0]);
        // The step nearest the target count wins: -1..10 in about 5 steps is 0, 2, …, 10.
        let odd = Axis::new(Scale::Linear, Some((-1.0, 10.0)), Bounds::default(), 5);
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
        let none = Axis::new(Scale::Linear, None, Bounds::default(), 5);
        assert_eq!((none.lo, none.hi), (0.0, 1.0));
        let huge = auto_axis(-f64::MAX, f64::MAX);
        assert!(
            huge.lo.is_finite() && huge.hi.is_finite() && huge.ticks.len() >= 2,
            "{huge:?}"
        );
    }

    #[test]
    fn log_axes_run_over_whole_decades() {
        let wide = log_axis(3.0, 2.0e4);
        assert_eq!((wide.lo, wide.hi), (0.0, 5.0));
        assert_eq!(wide.labels, ["1", "10", "100", "1000", "10000", "10⁵"]);
        let narrow = log_axis(12.0, 800.0);
        assert_eq!((narrow.lo, narrow.hi), (1.0, 3.0));
        assert_eq!(
            narrow.labels,
            ["10", "20", "50", "100", "200", "500", "1000"]
        );
        let tiny = log_axis(2e-7, 3e-6);
        assert_eq!(tiny.labels[0], "10⁻⁷");
        assert_eq!(tiny.labels[1], "2×10⁻⁷");
        assert_eq!(log_tick_label(2.0f64.log10() - 2.0), "0.02");
        // Values ≤ 0 have no place on the axis: they are left out, not drawn at an edge.
        let svg = Plot::new("t", "diameter (µm)", "count")
            .log_x()
            .scatter(
                "a",
                vec![(0.0, 1.0), (-1.0, 2.0), (10.0, 3.0), (1000.0, 4.0)],
            )
            .render()
            .unwrap();
        let t = texts(&svg);
        assert_has_texts(&t, &["10", "1000"]);
        assert_eq!(count(&svg, "<circle"), 2);
    }

    #[test]
    fn line_plot_is_well_formed_and_self_contained() {
        let svg = Plot::new("Mean pore size", "time (s)", "mean pore diameter (µm)")
            .line_with_markers("a", vec![(0.0, 12.0), (10.0, 14.5), (20.0, 15.1)])
            .render()
            .unwrap();
        let t = texts(&svg);
        assert_has_texts(
            &t,
            &[
                "Mean pore size",
                "time (s)",
                "mean pore diameter (µm)",
                "0",
                "20",
            ],
        );
        assert!(svg.contains(r#"viewBox="0 0 640 420""#));
        assert!(svg.contains(r#"font-family="sans-serif""#));
        // One line of three points with a marker each; one series has no legend.
        assert_eq!(series_lines(&svg), 1);
        assert_eq!(count(&svg, "<circle"), 3);
        assert!(!t.contains(&"a".to_string()), "{t:?}");
        for forbidden in ["<image", "<script", "href", "@import", "url("] {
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
            .render()
            .unwrap();
        texts(&svg);
        assert!(!svg.contains("NaN") && !svg.contains("inf"));
        // 3 finite line markers + 1 finite scatter point + 2 legend markers.
        assert_eq!(count(&svg, "<circle"), 6);
        // The NaN breaks the line: one line of two points (the lone first point is a marker),
        // and the legend's swatch.
        assert_eq!(series_lines(&svg), 2);
    }

    #[test]
    fn lone_point_without_markers_is_a_dot() {
        let svg = Plot::new("t", "x", "y")
            .line("one", vec![(1.0, 1.0)])
            .render()
            .unwrap();
        texts(&svg);
        assert_eq!(series_lines(&svg), 0);
        assert_eq!(count(&svg, "<circle"), 1);
    }

    #[test]
    fn text_is_escaped() {
        let svg = Plot::new("a < b & \"c\" > d", "x & y", "<y>")
            .note("n & m")
            .line("s1 & s2", vec![(0.0, 0.0), (1.0, 1.0)])
            .line("\u{1}ctrl", vec![])
            .render()
            .unwrap();
        let t = texts(&svg);
        assert_has_texts(
            &t,
            &[
                "a < b & \"c\" > d",
                "x & y",
                "<y>",
                "n & m",
                "s1 & s2",
                "ctrl",
            ],
        );
        assert!(!svg.contains('\u{1}'));
    }

    #[test]
    fn histogram_emits_one_bar_per_bin() {
        let edges: Vec<f64> = (0..=7).map(|i| i as f64 * 2.5).collect();
        let counts = vec![1.0, 4.0, 9.0, 6.0, 0.0, 2.0, 1.0];
        let plot = Plot::new("PSD", "pore diameter (µm)", "count").bars("t = 0 s", edges, counts);
        let svg = plot.render().unwrap();
        texts(&svg);
        // A translucent fill per bin with a height (the empty bin has none to draw).
        assert_eq!(count(&svg, &format!(r#"opacity="{BAR_FILL_OPACITY}""#)), 6);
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
            .render()
            .unwrap();
        let t = texts(&svg);
        // 3 + 2 bars with a height, plus one swatch per legend entry.
        assert_eq!(count(&svg, &format!(r#"opacity="{BAR_FILL_OPACITY}""#)), 7);
        assert_has_texts(&t, &["t = 0 s", "t = 60 s"]);
        assert!(svg.contains(&hex(PALETTE[0])) && svg.contains(&hex(PALETTE[1])));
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
        let one = Plot::new("t", "x", "y").line("alpha", vec![(0.0, 0.0), (1.0, 1.0)]);
        assert!(!texts(&one.render().unwrap()).contains(&"alpha".to_string()));
        let two = one.scatter("beta", vec![(0.5, 0.5)]);
        let t = texts(&two.render().unwrap());
        assert_has_texts(&t, &["alpha", "beta"]);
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
            Plot::new("log of nothing positive", "x", "y")
                .log_y()
                .y_range(-1.0, 0.0)
                .line("a", vec![(0.0, 0.0), (5.0, -1.0)]),
            Plot::new("tiny", "x", "y")
                .size_px(1.0, f64::NAN)
                .line("a", vec![(0.0, 0.0), (1.0, 1.0)]),
        ];
        for plot in &plots {
            let svg = plot.render().unwrap();
            let t = texts(&svg);
            assert!(t.contains(&plot.title), "{}: no title", plot.title);
            assert!(
                !svg.contains("NaN") && !svg.contains("inf"),
                "{}",
                plot.title
            );
            assert!(count(&svg, "<line") >= 4, "{}: no ticks", plot.title);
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
        let svg = plot.render().unwrap();
        texts(&svg);
        // Eight solid lines, nine legend swatches, and the ninth line in dashes (a polyline
        // each).
        assert!(series_lines(&svg) > 8 + 9 + 2, "{}", series_lines(&svg));
        for c in PALETTE {
            assert!(svg.contains(&hex(c)), "{} unused", hex(c));
        }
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
        let bad_log = Plot::new("t", "x", "y").log_x().x_range(0.0, 10.0);
        let msg = bad_log.validate().unwrap_err().to_string();
        assert!(
            msg.contains("plot.x_range") && msg.contains("0 < lo"),
            "{msg}"
        );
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
        assert_eq!(
            std::fs::read_to_string(&path).unwrap(),
            plot.render().unwrap()
        );
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1, "temporary file left behind");
        let bad = plot.bars("b", vec![0.0], vec![1.0]);
        assert!(bad.write(&dir.path().join("bad.svg")).is_err());
        assert!(!dir.path().join("bad.svg").exists());
    }
}
