//! `reproduction.md`: the study's comparison with the article, rendered as Markdown.

use std::fmt::Write as _;

use crate::protocol::reproduce::types::calibration_target;
use crate::protocol::reproduce::types::{Article, Reproduction, Row, TabletResult, NOT_RUN};

/// The swelling-order verdict when two tablets have the same time (the same output).
pub const TIED: &str = "not determined: two or more tablets have the same time (the same output; \
                    e.g. all still swelling at the end of the run)";

/// A group of tablets whose swelling order the article gives: its name, the
/// formulations, whether an order (fastest first) matches the article's, and the words
/// for a match.
type OrderGroup = (
    &'static str,
    [&'static str; 3],
    fn(&[&str]) -> bool,
    &'static str,
);

/// How fast a tablet swells: the measure's name and its value (process s).
type Measure = (&'static str, fn(&TabletResult) -> Option<f64>);

/// The two swelling-speed measures the order is judged by: the article's (time to the
/// maximum normalised swelling) and the time to 90% of the maximum.
const MEASURES: [Measure; 2] = [
    ("time to the maximum", |t| t.time_to_max_swelling_s),
    ("time to 90% of the maximum", |t| {
        t.time_to_90_percent_swelling_s
    }),
];

/// A row's tablet of one parameter set.
type SetOf = fn(&Row) -> Option<&TabletResult>;

/// The two parameter sets of a row, by name.
const SETS: [(&str, SetOf); 2] = [
    ("published", |r| r.published.as_ref()),
    ("calibrated", |r| r.calibrated.as_ref()),
];

/// A number with `digits` decimals, or "—".
fn num(v: Option<f64>, digits: usize) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:.digits$}"),
        _ => "—".into(),
    }
}

/// Signed difference in percentage points.
fn pp(v: Option<f64>, reference: f64) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{:+.1}", x - reference),
        _ => "—".into(),
    }
}

/// The names of `rows` in increasing `measure` (those with one), and whether two of the
/// times are equal (then there is no order to compare: typically every tablet is still
/// swelling at the end of the run).
fn swelling_order(rows: &[&Row], set: SetOf, measure: Measure) -> (Vec<&'static str>, bool) {
    let mut timed: Vec<(f64, &'static str)> = rows
        .iter()
        .filter_map(|r| {
            set(r)
                .and_then(measure.1)
                .map(|t| (t, r.article.label.as_str()))
        })
        .collect();
    timed.sort_by(|a, b| a.0.total_cmp(&b.0));
    let tied = timed.windows(2).any(|w| w[0].0 == w[1].0);
    (timed.into_iter().map(|x| x.1).collect(), tied)
}

/// The text of `reproduction.md`.
pub fn markdown(r: &Reproduction) -> String {
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Reproduction of the article's study\n\ntabletdem {}, scale `{:?}`. Two parameter \
         sets side by side: **published** (k1 = {} N/m, kp = {} N/m, Table 5) and \
         **calibrated** by tabletdem on the PH101 ε0 = 15% tablet ({} MPa → {:.1}%, kp/k1 \
         held at the published ratio). Nothing was tuned to make a row match. Porosities \
         are given at every stage with the volume they refer to (SPEC §13: in the article's \
         own code the published set gives the 105 MPa tablet 6% at the peak, 13% after \
         unloading and 15–20% after die release against Table 8's 22.2%).\n",
        r.tabletdem_version,
        r.scale,
        r.published_k1_n_per_m,
        r.published_kp_n_per_m,
        calibration_target().pressure_mpa,
        100.0 * calibration_target().porosity
    );
    match &r.calibrated {
        Ok(c) if c.given => {
            let _ = writeln!(
                md,
                "## Calibration\n\nGiven (`--calibrated`, from an earlier calibration): \
                 k1 = {:.0} N/m, kp = {:.0} N/m.\n",
                c.k1_n_per_m, c.kp_n_per_m
            );
        }
        Ok(c) => {
            let _ = writeln!(
                md,
                "## Calibration\n\nk1 = {:.0} N/m, kp = {:.0} N/m ({} candidates, {}): the \
                 PH101 ε0 = 15% tablet then gives {:.2}% after ejection at {} MPa against \
                 the target {:.1}%. The search: {}. Files: `calibration/`.\n",
                c.k1_n_per_m,
                c.kp_n_per_m,
                c.candidates,
                if c.converged {
                    "converged"
                } else {
                    "NOT converged"
                },
                100.0 * c.final_porosity,
                c.target_pressure_mpa,
                100.0 * c.target_porosity,
                c.note
            );
        }
        Err(why) if why == NOT_RUN => {
            let _ = writeln!(
                md,
                "## Calibration\n\nNot run (`--published-only`): the calibrated columns are \
                 empty.\n"
            );
        }
        Err(why) => {
            let _ = writeln!(
                md,
                "## Calibration\n\n**Failed**: {why}. No calibrated set, so the calibrated \
                 columns are empty.\n"
            );
        }
    }
    md.push_str(
        "## Porosity against Table 8\n\nPorosity (%) at the peak (between the punches), \
         after unloading (in the die, up to the measured top surface) and after ejection \
         (out of the die: the 99th-percentile radius cylinder up to the measured top); \
         Δ columns: ejected minus Table 8's DEM and experimental values (percentage \
         points). The article's columns are SPEC §2's numbers as given.\n\n\
         | formulation | set | peak MPa (article) | peak MPa | at peak | unloaded | ejected | \
         Table 8 DEM | Table 8 exp. | Δ DEM | Δ exp. |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for row in &r.rows {
        let a = &row.article;
        for (set, t) in [
            ("published", &row.published),
            ("calibrated", &row.calibrated),
        ] {
            let t = t.as_ref();
            let _ = writeln!(
                md,
                "| {} | {set} | {} | {} | {} | {} | {} | {:.1} | {:.1} | {} | {} |",
                a.label,
                a.peak_pressure_mpa,
                num(t.map(|t| t.peak_pressure_mpa), 1),
                num(t.map(|t| t.porosity_at_peak_pct), 1),
                num(t.map(|t| t.porosity_unloaded_pct), 1),
                num(t.map(|t| t.porosity_ejected_pct), 1),
                a.dem_porosity_pct,
                a.experiment_porosity_pct,
                pp(t.map(|t| t.porosity_ejected_pct), a.dem_porosity_pct),
                pp(t.map(|t| t.porosity_ejected_pct), a.experiment_porosity_pct),
            );
        }
    }
    md.push_str("\n## Tablet thickness\n\n| formulation | published (mm) | calibrated (mm) |\n|---|---|---|\n");
    for row in &r.rows {
        let _ = writeln!(
            md,
            "| {} | {} | {} |",
            row.article.label,
            num(row.published.as_ref().map(|t| t.thickness_mm), 3),
            num(row.calibrated.as_ref().map(|t| t.thickness_mm), 3)
        );
    }
    md.push_str(
        "\nThe article's DEM tablets are 0.8–1.0 mm thick (die radius 1 mm); reduced scales \
         are smaller tablets of the same aspect.\n",
    );

    md.push_str("\n## Swelling order (Fig. 6)\n\n");
    md.push_str(
        "The article: the 22% tablet swells fastest, then 15%, then 10%; CCS 8% is the \
         slowest of the CCS tablets. Its measure is the time to the maximum normalised \
         swelling; a tablet still swelling at the end of the run reaches its maximum at the \
         last output, so the time to 90% of the maximum is given too (process s):\n\n\
         | formulation | published: to max | to 90% | calibrated: to max | to 90% |\n\
         |---|---|---|---|---|\n",
    );
    for row in &r.rows {
        let cell = |t: Option<&TabletResult>, m: Measure| num(t.and_then(m.1), 1);
        let (p, c) = (row.published.as_ref(), row.calibrated.as_ref());
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} |",
            row.article.label,
            cell(p, MEASURES[0]),
            cell(p, MEASURES[1]),
            cell(c, MEASURES[0]),
            cell(c, MEASURES[1])
        );
    }
    // The article's orders: the PH101 tablets fastest to slowest, and CCS 8% the slowest.
    let groups: [OrderGroup; 2] = [
        (
            "PH101",
            ["ph101_eps22", "ph101_eps15", "ph101_eps10"],
            |o| o == ["PH101 ε0=22%", "PH101 ε0=15%", "PH101 ε0=10%"],
            "matches (22% < 15% < 10%)",
        ),
        (
            "CCS",
            ["ph101_ccs2", "ph101_ccs5", "ph101_ccs8"],
            |o| o.last() == Some(&"PH101/CCS 8%"),
            "matches (CCS 8% slowest)",
        ),
    ];
    let mut verdicts: Vec<String> = Vec::new();
    for (set, get) in SETS {
        md.push('\n');
        for (group, names, matches, yes) in groups {
            let rows: Vec<&Row> = names
                .iter()
                .filter_map(|n| r.rows.iter().find(|row| row.article.name == *n))
                .collect();
            for measure in MEASURES {
                let (order, tied) = swelling_order(&rows, get, measure);
                let verdict = if order.len() < 3 {
                    format!("not all three {group} tablets were run")
                } else if tied {
                    TIED.to_string()
                } else if matches(&order) {
                    format!("{yes}: {}", order.join(" < "))
                } else {
                    format!("does not match: {}", order.join(" < "))
                };
                let _ = writeln!(md, "- {set}, {group} order by {}: {verdict}.", measure.0);
                verdicts.push(format!(
                    "{set} {group} swelling order by {} {verdict}",
                    measure.0
                ));
            }
        }
    }

    md.push_str(
        "\n## Pore closure behind the front (CCS tablets)\n\nThe article: the largest \
         closure, more than 30%, for CCS 8%. Smallest PS/PS0 of the pores behind the front \
         over the run (closure = 1 − PS/PS0):\n\n| formulation | published | calibrated |\n|---|---|---|\n",
    );
    for row in r.rows.iter().filter(|row| row.article.name.contains("ccs")) {
        let closure = |t: Option<&TabletResult>| {
            t.and_then(|t| t.ps_ratio_behind_front_min)
                .map_or("—".to_string(), |v| {
                    format!("{v:.2} (closure {:.0}%)", 100.0 * (1.0 - v))
                })
        };
        let _ = writeln!(
            md,
            "| {} | {} | {} |",
            row.article.label,
            closure(row.published.as_ref()),
            closure(row.calibrated.as_ref())
        );
    }

    md.push_str("\n## What matches and what does not\n\n");
    for (set, get) in SETS {
        let run: Vec<(&Row, &TabletResult)> = r
            .rows
            .iter()
            .filter_map(|row| get(row).map(|t| (row, t)))
            .collect();
        let within = |tol: f64, reference: fn(&Article) -> f64| {
            run.iter()
                .filter(|(row, t)| (t.porosity_ejected_pct - reference(row.article)).abs() <= tol)
                .count()
        };
        let _ = writeln!(
            md,
            "- {set}: ejected porosity within 2 pp of Table 8's DEM value in {} of {} \
             tablets, of the experimental value in {} of {}; peak pressure within 1% of the \
             article's in {} of {}.",
            within(2.0, |a| a.dem_porosity_pct),
            run.len(),
            within(2.0, |a| a.experiment_porosity_pct),
            run.len(),
            run.iter()
                .filter(
                    |(row, t)| (t.peak_pressure_mpa / row.article.peak_pressure_mpa - 1.0).abs()
                        <= 0.01
                )
                .count(),
            run.len()
        );
    }
    for v in verdicts {
        let _ = writeln!(md, "- {v}.");
    }
    for row in &r.rows {
        for why in &row.failed {
            let _ = writeln!(
                md,
                "- {}, {why} (no numbers for this run).",
                row.article.label
            );
        }
    }
    md.push_str(
        "\nEach tablet's own run directory (with its `report.html`) is under `published/` \
         and `calibrated/`.\n",
    );
    md
}
