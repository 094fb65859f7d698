//! Measured compaction profiles for calibration (SPEC §8): a CSV of porosity against time or
//! punch displacement during loading. The header names the abscissa — `t_s` (or `time_s`)
//! for time in seconds, `displacement_m` for the upper punch's travel in metres — and
//! `porosity` (a fraction, 0 ≤ ε < 1). Lines starting with `#` are comments. The abscissa
//! must increase strictly.

use std::path::Path;

use crate::error::{Error, Result};

/// What a profile's first column measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ProfileAxis {
    Time,
    Displacement,
}

/// A measured loading profile.
#[derive(Debug, Clone, PartialEq)]
pub struct MeasuredProfile {
    pub axis: ProfileAxis,
    /// Abscissa (s or m), strictly increasing.
    pub x: Vec<f64>,
    pub porosity: Vec<f64>,
}

/// Accepted names of the abscissa column.
const TIME_NAMES: [&str; 2] = ["t_s", "time_s"];
const DISPLACEMENT_NAMES: [&str; 1] = ["displacement_m"];

/// Parses profile CSV text (the `csv` crate: quoted fields allowed, fields trimmed, `#`
/// lines and blank lines skipped); `origin` names it in errors, with the line.
pub fn parse_profile(text: &str, origin: &str) -> Result<MeasuredProfile> {
    let err = |message: String| Error::Packing {
        path: origin.to_string(),
        message,
    };
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(text.as_bytes());
    let mut records = reader.records().filter(|r| match r {
        Ok(r) => !r.iter().all(str::is_empty),
        Err(_) => true,
    });
    let record = |r: std::result::Result<csv::StringRecord, csv::Error>| {
        r.map_err(|e| err(format!("not CSV: {e}")))
    };
    let Some(header) = records.next() else {
        return Err(err(
            "empty file: expected a header `t_s,porosity` or `displacement_m,porosity`".into(),
        ));
    };
    let header = record(header)?;
    let names: Vec<&str> = header.iter().collect();
    if names.len() != 2 {
        return Err(err(format!(
            "header {:?} has {} column(s): expected two, `t_s,porosity` or \
             `displacement_m,porosity`",
            names.join(","),
            names.len()
        )));
    }
    let axis = if TIME_NAMES.contains(&names[0]) {
        ProfileAxis::Time
    } else if DISPLACEMENT_NAMES.contains(&names[0]) {
        ProfileAxis::Displacement
    } else {
        return Err(err(format!(
            "first column {:?}: must be t_s, time_s or displacement_m",
            names[0]
        )));
    };
    if names[1] != "porosity" {
        return Err(err(format!(
            "second column {:?}: must be porosity",
            names[1]
        )));
    }
    let (mut x, mut porosity) = (Vec::new(), Vec::new());
    for r in records {
        let fields = record(r)?;
        let n = fields.position().map_or(0, |p| p.line());
        if fields.len() != 2 {
            return Err(err(format!(
                "line {n}: {} field(s), expected 2",
                fields.len()
            )));
        }
        let num = |i: usize| -> Result<f64> {
            fields[i]
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    err(format!(
                        "line {n}: {} = {:?}: must be a finite number",
                        names[i], &fields[i]
                    ))
                })
        };
        let (xv, pv) = (num(0)?, num(1)?);
        if !(0.0..1.0).contains(&pv) {
            return Err(err(format!(
                "line {n}: porosity = {pv}: must be a fraction in [0, 1)"
            )));
        }
        if let Some(&last) = x.last() {
            if xv <= last {
                return Err(err(format!(
                    "line {n}: {} = {xv} after {last}: must increase strictly",
                    names[0]
                )));
            }
        }
        x.push(xv);
        porosity.push(pv);
    }
    if x.len() < 3 {
        return Err(err(format!(
            "{} data line(s): a profile needs at least 3",
            x.len()
        )));
    }
    Ok(MeasuredProfile { axis, x, porosity })
}

/// Reads a profile CSV file.
pub fn read_profile(path: &Path) -> Result<MeasuredProfile> {
    let text = super::read_text(path, "read profile")?;
    parse_profile(&text, &path.display().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profiles_in_time_or_displacement_parse() {
        let p =
            parse_profile("# measured\nt_s,porosity\n0,0.5\n1e-3,0.4\n2e-3,0.3\n", "p").unwrap();
        assert_eq!(p.axis, ProfileAxis::Time);
        assert_eq!(p.x, vec![0.0, 1e-3, 2e-3]);
        assert_eq!(p.porosity, vec![0.5, 0.4, 0.3]);
        let d = parse_profile(
            "displacement_m, porosity\n0,0.5\n1e-4,0.4\n2e-4,0.35\n",
            "p",
        );
        assert_eq!(d.unwrap().axis, ProfileAxis::Displacement);
        // A real CSV reader: quoted fields, blank lines and comments between rows.
        let q = parse_profile(
            "\"t_s\",\"porosity\"\n\n0,\"0.5\"\n# a note\n1,0.4\n\n2,0.3\n",
            "p",
        )
        .unwrap();
        assert_eq!(q.porosity, vec![0.5, 0.4, 0.3]);
    }

    #[test]
    fn malformed_profiles_are_refused_with_the_reason() {
        let cases = [
            ("", "empty file"),
            ("# only a comment\n", "empty file"),
            ("t_s\n0\n1\n2\n", "1 column(s)"),
            ("t_s,porosity,x\n", "3 column(s)"),
            ("speed,porosity\n", "first column \"speed\""),
            ("t_s,eps\n", "second column \"eps\""),
            (
                "t_s,porosity\n0,0.5\n1,abc\n2,0.3\n",
                "line 3: porosity = \"abc\"",
            ),
            ("t_s,porosity\n0,0.5\nx,0.4\n2,0.3\n", "line 3: t_s = \"x\""),
            ("t_s,porosity\n0,0.5\n1,0.4,9\n", "line 3: 3 field(s)"),
            (
                "t_s,porosity\n0,0.5\n2,0.4\n1,0.3\n",
                "line 4: t_s = 1 after 2",
            ),
            (
                "t_s,porosity\n0,0.5\n0,0.4\n1,0.3\n",
                "must increase strictly",
            ),
            ("t_s,porosity\n0,0.5\n1,1.2\n2,0.3\n", "porosity = 1.2"),
            (
                "t_s,porosity\n0,0.5\n1,NaN\n2,0.3\n",
                "must be a finite number",
            ),
            ("t_s,porosity\n0,0.5\n1,0.4\n", "2 data line(s)"),
            // The line counts the blank and comment lines before it.
            (
                "t_s,porosity\n\n# c\n0,0.5\n1,x\n",
                "line 5: porosity = \"x\"",
            ),
        ];
        for (text, want) in cases {
            let e = parse_profile(text, "m.csv").unwrap_err().to_string();
            assert!(e.contains(want), "{text:?}: {e}");
        }
    }
}
