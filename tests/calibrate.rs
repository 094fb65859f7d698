//! `tabletdem calibrate`: bad profiles and missing goals are refused with one line before
//! anything runs or is written.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_tabletdem");

const CONFIG: &str = r#"
name = "c"
[formulation]
components = [{ material = "PH101", count = 50 }]
[die]
radius_m = 0.3e-3
[compaction]
target_pressure_mpa = 50
"#;

#[test]
fn malformed_profiles_and_missing_goals_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cfg = d.join("c.toml");
    std::fs::write(&cfg, CONFIG).unwrap();
    let out = d.join("out");
    let run = |args: &[&str]| {
        let o = Command::new(BIN)
            .arg("calibrate")
            .arg(&cfg)
            .args([
                "--output",
                out.to_str().unwrap(),
                "--quiet",
                "--backend",
                "cpu",
            ])
            .args(args)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(!out.exists(), "{args:?}: nothing is written");
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let profiles = [
        ("", "empty file"),
        ("t_s\n0\n1\n2\n", "1 column(s)"),
        ("t_s,porosity\n0,0.5\n1,abc\n2,0.3\n", "porosity = \"abc\""),
        (
            "t_s,porosity\n0,0.5\n2,0.4\n1,0.3\n",
            "must increase strictly",
        ),
    ];
    for (k, (text, want)) in profiles.iter().enumerate() {
        let p = d.join(format!("p{k}.csv"));
        std::fs::write(&p, text).unwrap();
        let err = run(&["--profile", p.to_str().unwrap(), "--final-porosity", "0.2"]);
        assert!(
            err.contains(want) && err.lines().count() == 1,
            "{text:?}: {err}"
        );
    }
    let good = d.join("good.csv");
    std::fs::write(&good, "t_s,porosity\n0,0.5\n1,0.4\n2,0.3\n").unwrap();
    assert!(run(&["--profile", good.to_str().unwrap()]).contains("--final-porosity"));
    assert!(run(&[]).contains("--profile/--target"));
    assert!(run(&["--target", "170"]).contains("PRESSURE_MPA:POROSITY"));
    assert!(run(&["--target", "170:0.15", "--target", "100:0.2"]).contains("one target"));
}

/// A profile made by tabletdem itself with k1 = 8,000 and kp = 110,000 N/m (300 PH101
/// spheres, quasi-static: punch 0.25 m/s with mass scaling 100) is calibrated from the
/// defaults (10,000 and 140,000) on the same packing: k1 within 10%, kp within 5% (issue 6).
/// The CPU engine is deterministic, so this is one fixed outcome, not a sample.
///
/// Ignored while it fails: today it gives k1 = 8,491 (+6%) and kp = 127,920 N/m (+16%) in 27
/// candidates (about 7 CPU-minutes); see docs/calibration.md. Issue 6 stays open on it.
#[test]
#[ignore = "issue 6: kp is recovered to +16% only (docs/calibration.md); run with --ignored"]
fn a_profile_made_with_known_stiffnesses_gives_them_back() {
    use tabletdem::config::Config;
    use tabletdem::engine::Device;
    use tabletdem::io::profile::{MeasuredProfile, ProfileAxis};
    use tabletdem::protocol::calibrate::{calibrate, loading_curve, with_stiffness, Goal};
    use tabletdem::protocol::compaction::compact;
    use tabletdem::protocol::packing::generate_packing;

    let config = Config::from_toml(
        r#"
        name = "recovery"
        [formulation]
        components = [{ material = "PH101", count = 300 }]
        [die]
        radius_m = 0.3e-3
        [compaction]
        mean_speed_m_per_s = 0.25
        target_pressure_mpa = 100
        [numerics]
        dt_s = 1e-7
        mass_scaling = 100
        output_interval_s = 2e-5
        [analysis]
        enabled = false
        "#,
        "recovery",
    )
    .unwrap();
    let setup = config.validate().unwrap();
    let (packing, _) = generate_packing(&setup, &Device::Cpu, false).unwrap();
    let truth = with_stiffness(&config, 8_000.0, 110_000.0).unwrap();
    let measured = compact(&truth, packing.clone(), &Device::Cpu, false).unwrap();
    let curve = loading_curve(&measured.series, ProfileAxis::Time);
    let profile = MeasuredProfile {
        axis: ProfileAxis::Time,
        x: curve.iter().map(|p| p.0).collect(),
        porosity: curve.iter().map(|p| p.1).collect(),
    };
    let goal = Goal::Profile {
        profile,
        final_porosity: measured.summary.after_ejection.porosity,
    };
    let cal = calibrate(&config, &packing, &Device::Cpu, &goal).unwrap();
    eprintln!(
        "recovered k1 = {:.0} N/m, kp = {:.0} N/m from {} candidates",
        cal.k1_n_per_m,
        cal.kp_n_per_m,
        cal.candidates.len()
    );
    assert!(
        (cal.k1_n_per_m / 8_000.0 - 1.0).abs() <= 0.10,
        "k1 = {}",
        cal.k1_n_per_m
    );
    assert!(
        (cal.kp_n_per_m / 110_000.0 - 1.0).abs() <= 0.05,
        "kp = {}",
        cal.kp_n_per_m
    );
}
