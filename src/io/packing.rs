//! Packing files: CSV `id,x,y,z,r,material` in metres (SPEC §6); material by name.

use std::fmt::Write as _;
use std::path::Path;

use glam::DVec3;

use crate::error::{Error, Result};

/// The required header line.
pub const HEADER: &str = "id,x,y,z,r,material";

/// One sphere of a packing.
#[derive(Debug, Clone, PartialEq)]
pub struct PackedSphere {
    pub id: u32,
    pub pos: DVec3,
    pub radius_m: f64,
    pub material: String,
}

/// Formats spheres as packing CSV (full f64 precision: a written packing reads back
/// bit for bit).
pub fn to_csv(spheres: &[PackedSphere]) -> String {
    let mut s = String::with_capacity(64 * spheres.len() + 32);
    s.push_str(HEADER);
    s.push('\n');
    for p in spheres {
        let _ = writeln!(
            s,
            "{},{:e},{:e},{:e},{:e},{}",
            p.id, p.pos.x, p.pos.y, p.pos.z, p.radius_m, p.material
        );
    }
    s
}

/// Writes a packing CSV atomically.
pub fn write_packing(path: &Path, spheres: &[PackedSphere]) -> Result<()> {
    super::write_atomic(path, to_csv(spheres).as_bytes())
}

/// Parses packing CSV text; `origin` names it in errors. Ids must be unique; the spheres
/// come back sorted by id.
pub fn parse_packing(text: &str, origin: &str) -> Result<Vec<PackedSphere>> {
    let err = |message: String| Error::Packing {
        path: origin.to_string(),
        message,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    match lines.next() {
        Some((_, h)) if h.trim() == HEADER => {}
        Some((_, h)) => {
            return Err(err(format!(
                "line 1: header {:?} must be {HEADER:?}",
                h.chars().take(80).collect::<String>()
            )))
        }
        None => return Err(err(format!("empty file: expected the header {HEADER:?}"))),
    }
    let mut out = Vec::new();
    for (k, line) in lines {
        let n = k + 1;
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != 6 {
            return Err(err(format!(
                "line {n}: {} fields, expected 6 ({HEADER})",
                fields.len()
            )));
        }
        let id: u32 = fields[0].parse().map_err(|_| {
            err(format!(
                "line {n}: id = {:?}: must be an integer 0..2³²",
                fields[0]
            ))
        })?;
        let num = |i: usize, name: &str| -> Result<f64> {
            let v: f64 = fields[i].parse().map_err(|_| {
                err(format!(
                    "line {n}: {name} = {:?}: must be a number (m)",
                    fields[i]
                ))
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(err(format!("line {n}: {name} = {v}: must be finite")))
            }
        };
        let pos = DVec3::new(num(1, "x")?, num(2, "y")?, num(3, "z")?);
        let r = num(4, "r")?;
        if r <= 0.0 {
            return Err(err(format!("line {n}: r = {r}: must be greater than 0")));
        }
        if fields[5].is_empty() {
            return Err(err(format!(
                "line {n}: material is empty: must name a material"
            )));
        }
        out.push(PackedSphere {
            id,
            pos,
            radius_m: r,
            material: fields[5].to_string(),
        });
    }
    if out.is_empty() {
        return Err(err("no spheres after the header".into()));
    }
    out.sort_by_key(|p| p.id);
    if let Some(w) = out.windows(2).find(|w| w[0].id == w[1].id) {
        return Err(err(format!(
            "id {} appears twice: ids must be unique",
            w[0].id
        )));
    }
    Ok(out)
}

/// Reads a packing CSV file.
pub fn read_packing(path: &Path) -> Result<Vec<PackedSphere>> {
    let text = super::read_text(path, "read packing")?;
    parse_packing(&text, &path.display().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_exact() {
        let s = vec![
            PackedSphere {
                id: 1,
                pos: DVec3::new(1.0 / 3.0 * 1e-3, -2e-4, 7.123456789012345e-4),
                radius_m: 3.9e-5,
                material: "PH101".into(),
            },
            PackedSphere {
                id: 0,
                pos: DVec3::new(0.0, 1e-4, 5e-5),
                radius_m: 2.7e-5,
                material: "CCS".into(),
            },
        ];
        let back = parse_packing(&to_csv(&s), "t").unwrap();
        assert_eq!(back[0], s[1]);
        assert_eq!(back[1], s[0]);
    }

    #[test]
    fn malformed_packings_are_refused_with_the_line() {
        let cases = [
            ("", "empty file"),
            ("id,x,y,z\n", "header"),
            ("id,x,y,z,r,material\n0,1,2,3\n", "line 2: 4 fields"),
            ("id,x,y,z,r,material\n0,1,2,3,-1,A\n", "r = -1"),
            ("id,x,y,z,r,material\n0,1,2,nan,1,A\n", "z = NaN"),
            ("id,x,y,z,r,material\nx,1,2,3,1,A\n", "id = \"x\""),
            (
                "id,x,y,z,r,material\n0,1,2,3,1,A\n0,1,2,3,1,A\n",
                "appears twice",
            ),
            ("id,x,y,z,r,material\n", "no spheres"),
        ];
        for (text, want) in cases {
            let e = parse_packing(text, "p.csv").unwrap_err().to_string();
            assert!(e.contains(want), "{text:?}: {e}");
        }
    }
}
