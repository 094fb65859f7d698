//! Output files of a pore study (SPEC §10): `pores/` with the per-time series, the
//! pore-size distributions and the PS/PS0 profiles as CSV and SVG, and `maps/` with the
//! cumulative porosity maps as CSV and PNG. Every file is written atomically.

use std::fmt::Write as _;
use std::path::Path;

use crate::analysis::study::PoreStudy;
use crate::error::{Error, Result};
use crate::io::image::{map_csv, write_map_png};
use crate::io::series::Series;
use crate::io::svg::{normalised_density, Corner, Plot};
use crate::io::write_atomic;

/// Columns of `pores/pore_series.csv`.
pub const PORE_COLUMNS: [&str; 17] = [
    "time_s",
    "front_depth_mm",
    "units",
    "open",
    "closed",
    "hull",
    "flat",
    "overlapped",
    "outside",
    "mean_diameter_um",
    "mean_diameter_wetted_um",
    "mean_diameter_dry_um",
    "porosity",
    "porosity_wetted",
    "porosity_dry",
    "ps_ratio_behind_front",
    "behind_front_units",
];

/// The PSD plot's x axis ends where this fraction of each distribution lies below.
const PSD_PLOT_QUANTILE: f64 = 0.999;
/// The pore-size distribution plot takes a logarithmic size axis when its largest plotted
/// size is more than this many times its small sizes (two decades; see `psd_axis`)…
const PSD_LOG_AXIS_SPAN: f64 = 100.0;
/// …the small sizes being those below which this fraction of a distribution lies.
const PSD_LOG_LOW_QUANTILE: f64 = 0.01;

/// A labelled time at which a pore-size distribution is shown.
#[derive(Debug, Clone)]
pub struct PsdTime {
    pub label: String,
    pub time_s: f64,
}

/// Empties (or creates) an output subdirectory of ours, so that files of an earlier run
/// written with `--force` do not mix with this one's.
pub fn clear_dir(dir: &Path) -> Result<()> {
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(|e| Error::io("clear", dir, e))?;
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io("create", dir, e))
}

/// Writes `pores/` and `maps/` under `dir` (both emptied first). `psd_times` picks the distributions (the record
/// nearest each time is used); `notes` go into each CSV's comment header.
pub fn write_pore_study(
    dir: &Path,
    study: &PoreStudy,
    psd_times: &[PsdTime],
    notes: &[String],
) -> Result<()> {
    let pores = dir.join("pores");
    clear_dir(&pores)?;
    clear_dir(&dir.join("maps"))?;
    let spec = &study.spec;
    let size_name = match spec.pore_size {
        crate::analysis::units::PoreSize::PoreBody => "pore-body diameter",
        crate::analysis::units::PoreSize::Inradius => "tetrahedron in-diameter",
    };
    let mut comment = notes.to_vec();
    comment.push(format!(
        "pore size: {size_name} (µm); open units only; units on the hull, flat, closed or \
         overlapping a fifth sphere are counted separately"
    ));

    // The series.
    let mut series = Series::new(&PORE_COLUMNS);
    for r in &study.records {
        series.push(vec![
            r.time_s,
            r.front_depth_m * 1e3,
            r.units as f64,
            r.open as f64,
            r.closed as f64,
            r.hull as f64,
            r.flat as f64,
            r.overlapped as f64,
            r.outside as f64,
            r.mean_diameter_um,
            r.mean_diameter_wetted_um,
            r.mean_diameter_dry_um,
            r.porosity,
            r.porosity_wetted,
            r.porosity_dry,
            r.ps_ratio_behind_front,
            r.behind_front_units as f64,
        ]);
    }
    series.write(&pores.join("pore_series.csv"), &comment)?;
    let line = |name: &str| -> Vec<(f64, f64)> {
        let k = PORE_COLUMNS
            .iter()
            .position(|&c| c == name)
            .expect("a column");
        series.rows.iter().map(|row| (row[0], row[k])).collect()
    };
    Plot::new(
        "Mean pore size of the wetted and dry domains",
        "time (s)",
        format!("mean {size_name} (µm)"),
    )
    .legend_at(Corner::BottomRight)
    .line_with_markers("whole tablet", line("mean_diameter_um"))
    .line_with_markers("wetted (behind the front)", line("mean_diameter_wetted_um"))
    .line_with_markers("dry (ahead of the front)", line("mean_diameter_dry_um"))
    .write(&pores.join("mean_pore_size.svg"))?;

    // Pore-size distributions.
    let chosen: Vec<(&PsdTime, &crate::analysis::study::PoreRecord)> = psd_times
        .iter()
        .filter_map(|p| study.record_near(p.time_s).map(|r| (p, r)))
        .collect();
    let bins = chosen
        .iter()
        .map(|(_, r)| r.histogram.len())
        .max()
        .unwrap_or(0);
    let edges: Vec<f64> = (0..=bins).map(|b| b as f64 * spec.psd_bin_um).collect();
    let mut csv = String::new();
    for c in &comment {
        let _ = writeln!(csv, "# {c}");
    }
    let _ = write!(csv, "bin_lo_um,bin_hi_um");
    for (p, r) in &chosen {
        let _ = write!(csv, ",count_{}_t{:.3}s", p.label, r.time_s);
    }
    csv.push('\n');
    for b in 0..bins {
        let _ = write!(csv, "{},{}", edges[b], edges[b + 1]);
        for (_, r) in &chosen {
            let _ = write!(csv, ",{}", r.histogram.get(b).copied().unwrap_or(0));
        }
        csv.push('\n');
    }
    write_atomic(&pores.join("psd.csv"), csv.as_bytes())?;
    let mut plot = Plot::new(
        "Pore-size distribution",
        format!("{size_name} (µm)"),
        "probability density (1/µm)",
    );
    for (p, r) in &chosen {
        let counts: Vec<f64> = (0..bins)
            .map(|b| r.histogram.get(b).copied().unwrap_or(0) as f64)
            .collect();
        plot = plot.bars(
            format!("{} (t = {:.2} s)", p.label, r.time_s),
            edges.clone(),
            normalised_density(&edges, &counts),
        );
    }
    if let Some(axis) = psd_axis(
        &edges,
        chosen
            .iter()
            .map(|(p, r)| (p.label.as_str(), &r.histogram[..])),
    ) {
        plot = plot.x_range(axis.lo_um, axis.hi_um);
        if axis.log {
            plot = plot.log_x();
        }
        if let Some(note) = axis.note {
            plot = plot.note(note);
        }
        plot.write(&pores.join("psd.svg"))?;
    }

    // PS/PS0 height profiles.
    if !study.profiles.is_empty() {
        let mut csv = String::new();
        for c in &comment {
            let _ = writeln!(csv, "# {c}");
        }
        let _ = writeln!(
            csv,
            "# PS/PS0 of the t = 0 units with PS0 < {} µm, by the height of their pore centre; \
             closed pores count as 0",
            spec.ps0_max_um
        );
        let _ = writeln!(
            csv,
            "requested_time_s,time_s,height_mm,mean_ps_ratio,units,closed_in_profile"
        );
        let mut plot = Plot::new(
            format!(
                "Pore-size ratio over the tablet height (PS0 < {} µm)",
                spec.ps0_max_um
            ),
            "PS/PS0 (–)",
            "height above the base (mm)",
        )
        .legend_at(Corner::TopLeft);
        for p in &study.profiles {
            for k in 0..p.height_mm.len() {
                let _ = writeln!(
                    csv,
                    "{},{},{},{},{},{}",
                    p.requested_s, p.time_s, p.height_mm[k], p.mean_ratio[k], p.units[k], p.closed
                );
            }
            plot = plot.line_with_markers(
                format!("t = {:.2} s", p.time_s),
                p.mean_ratio
                    .iter()
                    .zip(&p.height_mm)
                    .map(|(&r, &h)| (r, h))
                    .collect::<Vec<_>>(),
            );
        }
        write_atomic(&pores.join("ps_ratio_profile.csv"), csv.as_bytes())?;
        plot.write(&pores.join("ps_ratio_profile.svg"))?;
    }
    let behind: Vec<(f64, f64)> = study
        .records
        .iter()
        .filter(|r| r.behind_front_units > 0)
        .map(|r| (r.front_depth_m * 1e3, r.ps_ratio_behind_front))
        .collect();
    if !behind.is_empty() {
        Plot::new(
            format!(
                "Pore-size ratio within {} mm behind the front",
                spec.behind_front_mm
            ),
            "front depth (mm)",
            "PS/PS0 (–)",
        )
        .line_with_markers("mean PS/PS0", behind)
        .write(&pores.join("ps_ratio_front.svg"))?;
    }

    // Cumulative porosity maps.
    if !study.maps.is_empty() {
        let maps_dir = dir.join("maps");
        for (_, t, m) in &study.maps {
            for (axis, map) in [("x", &m.along_x), ("y", &m.along_y), ("z", &m.along_z)] {
                let stem = format!("t{t:07.3}s_along_{axis}");
                write_atomic(
                    &maps_dir.join(format!("{stem}.csv")),
                    map_csv(map).as_bytes(),
                )?;
                write_map_png(
                    &maps_dir.join(format!("{stem}.png")),
                    map,
                    0.0,
                    1.0,
                    &format!("void fraction along {axis}"),
                )?;
            }
        }
    }
    Ok(())
}

/// The x axis of the pore-size distribution plot: from the data, not the largest pore.
#[derive(Debug, Clone, PartialEq)]
struct PsdAxis {
    lo_um: f64,
    hi_um: f64,
    /// A logarithmic axis: the distributions span more than [`PSD_LOG_AXIS_SPAN`].
    log: bool,
    /// The pore bodies beyond `hi_um`, counted per distribution (None when there are none).
    note: Option<String>,
}

/// The x axis of the distributions `hists` (label, counts per bin of `edges`): up to the
/// diameter below which [`PSD_PLOT_QUANTILE`] of each distribution lies, so a few very large
/// pores do not squeeze the plot, with the pore bodies past it counted in a note. The axis is
/// logarithmic when that diameter is more than [`PSD_LOG_AXIS_SPAN`] times the upper edge of
/// the bin that holds the lowest [`PSD_LOG_LOW_QUANTILE`] of a distribution (the upper edge:
/// bins of a fixed width do not make a distribution span decades), and then starts at the
/// lowest non-empty bin's lower edge (half its upper edge when that is 0). None without data.
fn psd_axis<'a>(
    edges: &[f64],
    hists: impl Iterator<Item = (&'a str, &'a [u64])>,
) -> Option<PsdAxis> {
    let bins = edges.len().checked_sub(1)?;
    let hists: Vec<(&str, &[u64])> = hists.collect();
    // The first bin at which a distribution's running count reaches `q` of its total.
    let quantile_bin = |h: &[u64], q: f64| {
        let total: u64 = h.iter().sum();
        let mut acc = 0;
        h.iter()
            .position(|&c| {
                acc += c;
                acc as f64 >= q * total as f64
            })
            .unwrap_or(0)
    };
    let filled: Vec<&[u64]> = hists
        .iter()
        .map(|(_, h)| &h[..h.len().min(bins)])
        .filter(|h| h.iter().any(|&c| c > 0))
        .collect();
    let reach = filled
        .iter()
        .map(|h| quantile_bin(h, PSD_PLOT_QUANTILE) + 1)
        .max()?;
    let small = filled
        .iter()
        .map(|h| edges[quantile_bin(h, PSD_LOG_LOW_QUANTILE) + 1])
        .fold(f64::INFINITY, f64::min);
    let first = filled
        .iter()
        .filter_map(|h| h.iter().position(|&c| c > 0))
        .min()?;
    let hi_um = edges[reach];
    let log = small > 0.0 && hi_um / small > PSD_LOG_AXIS_SPAN;
    let lo_log = if edges[first] > 0.0 {
        edges[first]
    } else {
        0.5 * edges[first + 1]
    };
    let beyond: Vec<String> = hists
        .iter()
        .filter_map(|(label, h)| {
            let total: u64 = h.iter().sum();
            let out: u64 = h.iter().skip(reach).sum();
            (out > 0).then(|| format!("{out} of {total} at {label}"))
        })
        .collect();
    let note = (!beyond.is_empty()).then(|| {
        format!(
            "not shown: the pore bodies beyond {hi_um} µm ({})",
            beyond.join(", ")
        )
    });
    Some(PsdAxis {
        lo_um: if log { lo_log } else { 0.0 },
        hi_um,
        log,
        note,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn edges(bins: usize, width: f64) -> Vec<f64> {
        (0..=bins).map(|b| b as f64 * width).collect()
    }

    #[test]
    fn psd_axis_ends_at_the_quantile_and_counts_what_lies_beyond() {
        // 1,000 pore bodies between 6 and 22 µm and one at 98 µm: the axis ends at 22 µm
        // (99.9% of 1,001 is 999.999, reached by the 1,000th), linear from 0.
        let e = edges(50, 2.0);
        let mut h = vec![0u64; 50];
        h[3..11].fill(125);
        h[49] = 1;
        assert_eq!(h.iter().sum::<u64>(), 1001);
        let axis = psd_axis(&e, [("t0", &h[..])].into_iter()).unwrap();
        // Linear: 1% of the pores lie below 8 µm, the upper edge of their bin.
        assert_eq!(
            axis,
            PsdAxis {
                lo_um: 0.0,
                hi_um: 22.0,
                log: false,
                note: Some("not shown: the pore bodies beyond 22 µm (1 of 1001 at t0)".into()),
            }
        );
    }

    #[test]
    fn psd_axis_is_logarithmic_over_decades() {
        // Equal numbers at 1, 500 and 1,500 µm: the whole range is shown, on a log axis from
        // the lowest non-empty bin; a distribution that starts in the first bin (lower edge 0)
        // starts the axis at half that bin's upper edge.
        let e = edges(2000, 1.0);
        let mut h = vec![0u64; 2000];
        h[1] = 100;
        h[500] = 100;
        h[1500] = 100;
        let axis = psd_axis(&e, [("t0", &h[..])].into_iter()).unwrap();
        assert_eq!((axis.lo_um, axis.hi_um, axis.log), (1.0, 1501.0, true));
        assert_eq!(axis.note, None);
        let mut g = h.clone();
        g[0] = 100;
        let axis = psd_axis(&e, [("t0", &h[..]), ("t1", &g[..])].into_iter()).unwrap();
        assert_eq!((axis.lo_um, axis.log), (0.5, true));
    }

    #[test]
    fn psd_axis_needs_data() {
        let e = edges(4, 2.0);
        assert_eq!(psd_axis(&e, [("t0", &[0u64; 4][..])].into_iter()), None);
        assert_eq!(psd_axis(&[], std::iter::empty()), None);
    }
}
