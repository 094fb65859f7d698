//! Tablet snapshots for `tabletdem analyze`: a packing CSV (`id,x,y,z,r,material`, SPEC §6)
//! preceded by `# key = value` lines with the process time, the tablet's base, top and
//! radius, and the liquid front. A plain packing file reads as a snapshot at t = 0 without a
//! front, its dimensions measured from the spheres.

use std::fmt::Write as _;
use std::path::Path;

use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

use crate::analysis::height::{radial_extent_quantile, top_surface_height};
use crate::analysis::study::TabletState;
use crate::error::{Error, Result};
use crate::io::packing::{parse_packing, to_csv, PackedSphere};

/// A tablet state kept for `tabletdem analyze` (written under `snapshots/`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Snapshot {
    pub time_s: f64,
    pub pos: Vec<DVec3>,
    pub radius: Vec<f64>,
    pub material: Vec<u32>,
    pub base_z_m: f64,
    pub top_z_m: f64,
    pub radius_m: f64,
    pub front_z_m: Option<f64>,
    pub front_depth_m: f64,
}

impl Snapshot {
    /// The state as the pore study sees it.
    pub fn state(&self) -> TabletState<'_> {
        TabletState {
            time_s: self.time_s,
            centres: &self.pos,
            radii: &self.radius,
            base_z_m: self.base_z_m,
            top_z_m: self.top_z_m,
            radius_m: self.radius_m,
            front_z_m: self.front_z_m,
            front_depth_m: self.front_depth_m,
            ids: &[],
        }
    }
}

/// First line of a snapshot file.
pub const MAGIC: &str = "# tabletdem snapshot 1";

/// Largest tablet radius and height a snapshot may give (m): far beyond any tablet, small
/// enough that the voxel regions of the analysis stay finite.
pub const MAX_EXTENT_M: f64 = 0.1;

/// The metadata keys, in file order.
const KEYS: [&str; 6] = [
    "time_s",
    "base_z_m",
    "top_z_m",
    "radius_m",
    "front_z_m",
    "front_depth_m",
];

/// Formats a snapshot; `material_names` maps material indices to names.
pub fn snapshot_csv(s: &Snapshot, material_names: &[String]) -> String {
    let mut text = String::new();
    let _ = writeln!(text, "{MAGIC}");
    let front = s.front_z_m.map_or("none".to_string(), |f| format!("{f:e}"));
    let values = [
        format!("{:e}", s.time_s),
        format!("{:e}", s.base_z_m),
        format!("{:e}", s.top_z_m),
        format!("{:e}", s.radius_m),
        front,
        format!("{:e}", s.front_depth_m),
    ];
    for (k, v) in KEYS.iter().zip(values) {
        let _ = writeln!(text, "# {k} = {v}");
    }
    let spheres: Vec<PackedSphere> = (0..s.pos.len())
        .map(|i| PackedSphere {
            id: i as u32,
            pos: s.pos[i],
            radius_m: s.radius[i],
            material: material_names
                .get(s.material[i] as usize)
                .cloned()
                .unwrap_or_else(|| format!("material{}", s.material[i])),
        })
        .collect();
    text.push_str(&to_csv(&spheres));
    text
}

/// Writes a snapshot atomically.
pub fn write_snapshot(path: &Path, s: &Snapshot, material_names: &[String]) -> Result<()> {
    super::write_atomic(path, snapshot_csv(s, material_names).as_bytes())
}

/// Parses a snapshot or a plain packing; `origin` names it in errors. Ids must run 0..n.
pub fn parse_snapshot(text: &str, origin: &str) -> Result<Snapshot> {
    parse_snapshot_checked(text, origin).map(|(s, _)| s)
}

/// [`parse_snapshot`], with the spheres as read (ids, material names) for the checks a run
/// makes of an imported packing.
pub fn parse_snapshot_checked(text: &str, origin: &str) -> Result<(Snapshot, Vec<PackedSphere>)> {
    let err = |message: String| Error::Packing {
        path: origin.to_string(),
        message,
    };
    let mut meta: Vec<Option<f64>> = vec![None; KEYS.len()];
    let mut front_given = false;
    let mut body = String::with_capacity(text.len());
    let is_snapshot = text.lines().next().is_some_and(|l| l.trim() == MAGIC);
    for (n, line) in text.lines().enumerate() {
        let Some(rest) = line.trim().strip_prefix('#') else {
            body.push_str(line);
            body.push('\n');
            continue;
        };
        if n == 0 {
            continue;
        }
        let Some((k, v)) = rest.split_once('=') else {
            return Err(err(format!(
                "line {}: {line:?}: expected `# key = value`",
                n + 1
            )));
        };
        let (k, v) = (k.trim(), v.trim());
        let Some(slot) = KEYS.iter().position(|&key| key == k) else {
            return Err(err(format!(
                "line {}: unknown key {k:?}: allowed are {}",
                n + 1,
                KEYS.join(", ")
            )));
        };
        if k == "front_z_m" && v == "none" {
            front_given = true;
            continue;
        }
        let value: f64 = v
            .parse()
            .ok()
            .filter(|x: &f64| x.is_finite())
            .ok_or_else(|| {
                err(format!(
                    "line {}: {k} = {v:?}: must be a finite number",
                    n + 1
                ))
            })?;
        front_given |= k == "front_z_m";
        meta[slot] = Some(value);
    }
    let spheres = parse_packing(&body, origin)?;
    if let Some((k, s)) = spheres.iter().enumerate().find(|(k, s)| s.id != *k as u32) {
        return Err(err(format!(
            "id {} where {k} was expected: a snapshot's ids run 0..{} without gaps",
            s.id,
            spheres.len()
        )));
    }
    let pos: Vec<_> = spheres.iter().map(|s| s.pos).collect();
    let radius: Vec<f64> = spheres.iter().map(|s| s.radius_m).collect();
    let mut names: Vec<&str> = Vec::new();
    let material = spheres
        .iter()
        .map(|s| match names.iter().position(|&n| n == s.material) {
            Some(k) => k as u32,
            None => {
                names.push(&s.material);
                (names.len() - 1) as u32
            }
        })
        .collect();
    if is_snapshot {
        if let Some(k) = (0..KEYS.len()).find(|&k| meta[k].is_none() && !(k == 4 && front_given)) {
            return Err(err(format!("missing `# {} = …` line", KEYS[k])));
        }
    }
    // A plain packing: its dimensions from the spheres (SPEC §9's top surface).
    let base = meta[1].unwrap_or_else(|| {
        pos.iter()
            .zip(&radius)
            .map(|(p, r)| p.z - r)
            .fold(f64::INFINITY, f64::min)
    });
    let radius_m =
        meta[3].unwrap_or_else(|| radial_extent_quantile(&pos, &radius, DVec2::ZERO, 0.99));
    let top = meta[2].unwrap_or_else(|| {
        let mean_d = 2.0 * radius.iter().sum::<f64>() / radius.len() as f64;
        let highest = pos
            .iter()
            .zip(&radius)
            .map(|(p, r)| p.z + r)
            .fold(f64::NEG_INFINITY, f64::max);
        // Too few spheres for a grid cell near the axis: the highest sphere top.
        top_surface_height(
            &pos,
            &radius,
            DVec2::ZERO,
            0.5 * radius_m,
            2.0 * mean_d,
            base,
        )
        .map_or(highest, |h| base + h)
    });
    if top.is_nan() || top <= base {
        return Err(err(format!(
            "top_z_m = {top:e} must be above base_z_m = {base:e}"
        )));
    }
    if !(radius_m > 0.0 && radius_m <= MAX_EXTENT_M && top - base <= MAX_EXTENT_M) {
        return Err(err(format!(
            "radius_m = {radius_m:e}, height {:e} m: the tablet must have a radius > 0 and \
             both at most {MAX_EXTENT_M} m",
            top - base
        )));
    }
    Ok((
        Snapshot {
            time_s: meta[0].unwrap_or(0.0),
            pos,
            radius,
            material,
            base_z_m: base,
            top_z_m: top,
            radius_m,
            front_z_m: meta[4],
            front_depth_m: meta[5].unwrap_or(0.0),
        },
        spheres,
    ))
}

/// Reads a snapshot or packing file.
pub fn read_snapshot(path: &Path) -> Result<Snapshot> {
    read_snapshot_checked(path).map(|(s, _)| s)
}

/// Reads a snapshot or packing file with its spheres as read ([`parse_snapshot_checked`]).
pub fn read_snapshot_checked(path: &Path) -> Result<(Snapshot, Vec<PackedSphere>)> {
    let text = super::read_text(path, "read snapshot")?;
    parse_snapshot_checked(&text, &path.display().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    fn snap(front: Option<f64>) -> Snapshot {
        Snapshot {
            time_s: 1.5,
            pos: vec![DVec3::new(1e-5, 2e-5, 3e-5), DVec3::new(-1e-5, 0.0, 5e-5)],
            radius: vec![2e-5, 3e-5],
            material: vec![0, 1],
            base_z_m: 0.0,
            top_z_m: 8e-5,
            radius_m: 4e-5,
            front_z_m: front,
            front_depth_m: 1e-5,
        }
    }

    #[test]
    fn snapshots_round_trip_exactly() {
        let names = vec!["PH101".to_string(), "CCS".to_string()];
        for front in [Some(7e-5), None] {
            let s = snap(front);
            let back = parse_snapshot(&snapshot_csv(&s, &names), "s.csv").unwrap();
            assert_eq!(back.pos, s.pos);
            assert_eq!(back.radius, s.radius);
            assert_eq!(back.material, s.material);
            assert_eq!(back.front_z_m, s.front_z_m);
            assert_eq!(
                (
                    back.time_s,
                    back.base_z_m,
                    back.top_z_m,
                    back.radius_m,
                    back.front_depth_m
                ),
                (1.5, 0.0, 8e-5, 4e-5, 1e-5)
            );
        }
    }

    #[test]
    fn bad_snapshots_are_refused_with_the_reason() {
        let good = snapshot_csv(&snap(Some(7e-5)), &["A".into(), "B".into()]);
        let cases = [
            (good.replace("# time_s = 1.5e0\n", ""), "missing `# time_s"),
            (
                good.replace("# top_z_m", "# top_z"),
                "unknown key \"top_z\"",
            ),
            (
                good.replace("# radius_m = 4e-5", "# radius_m = inf"),
                "radius_m = \"inf\"",
            ),
            (
                good.replace("# base_z_m = 0e0", "# base_z_m"),
                "expected `# key = value`",
            ),
            (good.replace("\n1,", "\n5,"), "id 5 where 1 was expected"),
            (
                good.replace("# top_z_m = 8e-5", "# top_z_m = -1e-5"),
                "must be above base_z_m",
            ),
            (
                good.replace("# radius_m = 4e-5", "# radius_m = 0e0"),
                "radius > 0",
            ),
        ];
        for (text, want) in cases {
            let e = parse_snapshot(&text, "s.csv").unwrap_err().to_string();
            assert!(e.contains(want), "{want}: {e}");
        }
        // A plain packing reads with measured dimensions and no front.
        let plain = "id,x,y,z,r,material\n0,0,0,1e-5,1e-5,A\n1,2e-5,0,1e-5,1e-5,A\n";
        let s = parse_snapshot(plain, "p.csv").unwrap();
        assert_eq!((s.time_s, s.front_z_m, s.base_z_m), (0.0, None, 0.0));
        assert!(s.top_z_m > 0.0 && s.radius_m > 0.0);
    }
}
