//! `tabletdem reproduce` at the tiny scale: both report files with every section, and the
//! comparison table holding the article's numbers exactly as SPEC §2 gives them. The
//! calibrated set is given (`--calibrated`) so that the test runs both sets without the
//! calibration's candidates, which `tests/calibrate.rs` covers.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_tabletdem");

/// SPEC §2: formulation, peak pressure (MPa), Table 8 DEM and experimental porosity (%).
const ARTICLE: [(&str, &str, &str, &str); 6] = [
    ("PH101 ε0=10%", "387", "8.2", "9.5"),
    ("PH101 ε0=15%", "170", "15.3", "14.6"),
    ("PH101 ε0=22%", "105", "22.2", "22.0"),
    ("PH101/CCS 2%", "162", "16.7", "15.1"),
    ("PH101/CCS 5%", "162", "16.9", "15.5"),
    ("PH101/CCS 8%", "158", "17.4", "15.5"),
];

#[test]
fn a_tiny_reproduction_writes_both_reports_with_every_section_and_the_articles_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rep");
    let o = Command::new(BIN)
        .args([
            "reproduce",
            "--scale",
            "tiny",
            "--formulations",
            "ph101_eps22",
            "--calibrated",
            "9000:126000",
            "--backend",
            "cpu",
            "--quiet",
            "--output",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(out.join("reproduction.md")).unwrap();
    for section in [
        "# Reproduction of the article's study",
        "## Calibration",
        "## Porosity against Table 8",
        "## Tablet thickness",
        "## Swelling order (Fig. 6)",
        "## Pore closure behind the front (CCS tablets)",
        "## What matches and what does not",
    ] {
        assert!(md.contains(section), "{section} missing");
    }
    for (label, pressure, dem, exp) in ARTICLE {
        for set in ["published", "calibrated"] {
            let row = md
                .lines()
                .find(|l| l.starts_with(&format!("| {label} | {set} |")))
                .unwrap_or_else(|| panic!("no row {label} {set}"));
            let cells: Vec<&str> = row.split('|').map(str::trim).collect();
            // | formulation | set | peak (article) | peak | at peak | unloaded | ejected |
            // DEM | exp. | Δ DEM | Δ exp. |
            assert_eq!(
                (cells[3], cells[8], cells[9]),
                (pressure, dem, exp),
                "{row}"
            );
        }
    }
    // The tablet that was run has its numbers in both sets; the others are marked not run.
    for set in ["published", "calibrated"] {
        let ran = md
            .lines()
            .find(|l| l.starts_with(&format!("| PH101 ε0=22% | {set} |")))
            .unwrap();
        assert!(!ran.contains("| — | — | — | — |"), "{ran}");
        assert!(out.join(set).join("ph101_eps22/report.html").is_file());
    }
    let other = md
        .lines()
        .find(|l| l.starts_with("| PH101 ε0=10% | published |"))
        .unwrap();
    let cells: Vec<&str> = other.split('|').map(str::trim).collect();
    assert!(cells[4..8].iter().all(|c| *c == "—"), "{other}");
    assert!(md.contains("k1 = 9000 N/m, kp = 126000 N/m"));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("reproduction.json")).unwrap())
            .unwrap();
    let rows = json["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 6);
    assert_eq!(rows[0]["article"]["peak_pressure_mpa"], 387.0);
    assert_eq!(rows[2]["article"]["dem_porosity_pct"], 22.2);
    assert!(rows[2]["published"]["porosity_ejected_pct"].is_number());
    assert!(
        json["calibrated"].is_object(),
        "the calibration result or its failure"
    );
}
