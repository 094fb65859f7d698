//! The scaled loading curve of SPEC §8: the loading part of a compaction, scaled to [0, 1]
//! on both axes, and the RMSE between two such curves.

use crate::io::profile::ProfileAxis;
use crate::io::series::Series;

/// The loading part of a compaction series as (abscissa, porosity): from the first contact
/// of the upper punch to the turn, the abscissa time or the punch's travel since contact.
pub fn loading_curve(series: &Series, axis: ProfileAxis) -> Vec<(f64, f64)> {
    let col = |name: &str| {
        crate::protocol::compaction::COLUMNS
            .iter()
            .position(|&c| c == name)
            .expect("a compaction column")
    };
    let (t, phase, z, eps, contacts) = (
        col("t_s"),
        col("phase"),
        col("upper_punch_z_m"),
        col("porosity"),
        col("upper_punch_contacts"),
    );
    let rows: Vec<&Vec<f64>> = series
        .rows
        .iter()
        .take_while(|r| r[phase] == 0.0)
        .skip_while(|r| r[contacts] == 0.0)
        .collect();
    let Some(first) = rows.first() else {
        return Vec::new();
    };
    let (t0, z0) = (first[t], first[z]);
    rows.iter()
        .map(|r| {
            let x = match axis {
                ProfileAxis::Time => r[t] - t0,
                ProfileAxis::Displacement => z0 - r[z],
            };
            (x, r[eps])
        })
        .collect()
}

/// A curve with abscissa and ordinate each scaled to [0, 1] by its own minimum and maximum
/// (SPEC §8: removes the initial-packing offset; the abscissa too, since a reduced run's
/// punch is faster than the press's).
pub fn scaled(curve: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let range = |v: &mut dyn Iterator<Item = f64>| {
        v.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
            (lo.min(x), hi.max(x))
        })
    };
    let (x0, x1) = range(&mut curve.iter().map(|p| p.0));
    let (y0, y1) = range(&mut curve.iter().map(|p| p.1));
    let s = |v: f64, lo: f64, hi: f64| if hi > lo { (v - lo) / (hi - lo) } else { 0.0 };
    curve
        .iter()
        .map(|&(x, y)| (s(x, x0, x1), s(y, y0, y1)))
        .collect()
}

/// Linear interpolation of a curve with increasing abscissa at `x` (clamped to its ends).
fn interpolate(curve: &[(f64, f64)], x: f64) -> f64 {
    match curve.iter().position(|p| p.0 >= x) {
        None => curve.last().map_or(f64::NAN, |p| p.1),
        Some(0) => curve[0].1,
        Some(k) => {
            let ((xa, ya), (xb, yb)) = (curve[k - 1], curve[k]);
            if xb > xa {
                ya + (yb - ya) * (x - xa) / (xb - xa)
            } else {
                yb
            }
        }
    }
}

/// RMSE between two scaled curves, at the measured abscissae.
pub fn scaled_rmse(measured: &[(f64, f64)], simulated: &[(f64, f64)]) -> f64 {
    if measured.is_empty() || simulated.len() < 2 {
        return f64::NAN;
    }
    let sum: f64 = measured
        .iter()
        .map(|&(x, y)| (interpolate(simulated, x) - y).powi(2))
        .sum();
    (sum / measured.len() as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::compaction::COLUMNS;
    #[test]
    fn scaling_removes_offsets_and_the_rmse_compares_shapes() {
        // The same curve with another offset, amplitude and duration scales to itself.
        let a: Vec<(f64, f64)> = (0..=20)
            .map(|i| (i as f64, 0.5 - 0.02 * i as f64))
            .collect();
        let b: Vec<(f64, f64)> = (0..=40)
            .map(|i| (0.1 * i as f64, 0.9 - 0.03 * i as f64))
            .collect();
        let (sa, sb) = (scaled(&a), scaled(&b));
        assert_eq!(sa.first(), Some(&(0.0, 1.0)));
        assert_eq!(sa.last(), Some(&(1.0, 0.0)));
        assert!(scaled_rmse(&sa, &sb) < 1e-12);
        // A curve bent the other way differs by a known amount: y = x² against y = x on
        // [0, 1] at 11 points: RMSE of x − x².
        let line: Vec<(f64, f64)> = (0..=10)
            .map(|i| (i as f64 / 10.0, i as f64 / 10.0))
            .collect();
        let bent: Vec<(f64, f64)> = (0..=100)
            .map(|i| (i as f64 / 100.0, (i as f64 / 100.0).powi(2)))
            .collect();
        let want = ((0..=10)
            .map(|i| {
                let x = i as f64 / 10.0;
                (x - x * x).powi(2)
            })
            .sum::<f64>()
            / 11.0)
            .sqrt();
        assert!((scaled_rmse(&line, &bent) - want).abs() < 1e-12);
        assert!(scaled_rmse(&[], &bent).is_nan());
    }

    #[test]
    fn the_loading_curve_starts_at_the_first_punch_contact_and_ends_at_the_turn() {
        let mut s = Series::new(&COLUMNS);
        let col = |n: &str| COLUMNS.iter().position(|&c| c == n).unwrap();
        for k in 0..10 {
            let mut row = vec![0.0; COLUMNS.len()];
            row[col("t_s")] = k as f64 * 1e-4;
            row[col("phase")] = if k < 7 { 0.0 } else { 1.0 };
            row[col("upper_punch_z_m")] = 1e-3 - k as f64 * 1e-5;
            row[col("porosity")] = 0.5 - 0.01 * k as f64;
            row[col("upper_punch_contacts")] = if k >= 2 { 5.0 } else { 0.0 };
            s.push(row);
        }
        let t = loading_curve(&s, ProfileAxis::Time);
        assert_eq!(t.len(), 5);
        assert_eq!(t[0], (0.0, 0.48));
        assert!((t[4].0 - 4e-4).abs() < 1e-15 && (t[4].1 - 0.44).abs() < 1e-15);
        let d = loading_curve(&s, ProfileAxis::Displacement);
        assert!((d[4].0 - 4e-5).abs() < 1e-15);
    }
}
