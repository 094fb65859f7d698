//! `tabletdem calibrate`: bad profiles and missing goals are refused with one line before
//! anything runs or is written; a tiny tablet calibrates end to end and writes outputs that
//! parse; the synthetic-recovery test of issue 6.

mod common;

use std::path::Path;
use std::process::{Command, Output};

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

/// Runs `tabletdem calibrate CONFIG --output OUTPUT --quiet --backend cpu ARGS…`.
fn calibrate_cli(config: &Path, output: &Path, args: &[&str]) -> Output {
    Command::new(BIN)
        .arg("calibrate")
        .arg(config)
        .arg("--output")
        .arg(output)
        .args(["--quiet", "--backend", "cpu"])
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn malformed_profiles_and_missing_goals_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cfg = d.join("c.toml");
    std::fs::write(&cfg, CONFIG).unwrap();
    let out = d.join("out");
    let run = |args: &[&str]| {
        let o = calibrate_cli(&cfg, &out, args);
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
}

/// A tablet small and coarse enough for a whole calibration in well under a minute: 100
/// spheres in a 0.25 mm die (fewer, or a narrower die, leave no tablet to measure after
/// ejection), a 0.2 µs step with mass scaling 100 and at most 0.5 ms of relaxation after
/// ejection. Its own stiffnesses are the ones the targets below are made with.
const TINY: &str = r#"
name = "tiny"
[formulation]
components = [{ material = "PH101", count = 100 }]
[die]
radius_m = 0.25e-3
[contact]
k1_n_per_m = 8000
kp_n_per_m = 110000
[compaction]
mean_speed_m_per_s = 0.25
target_pressure_mpa = 100
ejection_max_time_s = 5e-4
[numerics]
dt_s = 2e-7
mass_scaling = 100
output_interval_s = 2e-5
[analysis]
enabled = false
"#;

/// The final porosity of the tiny tablet with its own k1 and kp at each pressure, on the
/// packing of its seed: targets that its stiffnesses meet exactly (the CPU engine is
/// deterministic).
fn tiny_truth(pressures: &[f64]) -> Vec<f64> {
    use tabletdem::config::Config;
    use tabletdem::engine::Device;
    use tabletdem::protocol::calibrate::with_stiffness;
    use tabletdem::protocol::compaction::compact;
    use tabletdem::protocol::packing::generate_packing;
    let config = Config::from_toml(TINY, "tiny").unwrap();
    let (packing, _) = generate_packing(&config.validate().unwrap(), &Device::Cpu, false).unwrap();
    pressures
        .iter()
        .map(|&p| {
            let mut c = config.clone();
            c.compaction.target_pressure_mpa = p;
            let truth = with_stiffness(&c, 8_000.0, 110_000.0).unwrap();
            compact(&truth, packing.clone(), &Device::Cpu, false)
                .unwrap()
                .summary
                .after_ejection
                .porosity
        })
        .collect()
}

/// The rows of a `candidates.csv` as numbers by column name, and its `#` lines.
fn read_candidates(
    path: &std::path::Path,
) -> (Vec<String>, Vec<std::collections::HashMap<String, f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let comments: Vec<String> = text
        .lines()
        .filter_map(|l| l.strip_prefix("# ").map(str::to_string))
        .collect();
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let columns: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows = lines
        .map(|l| {
            let values: Vec<f64> = l.split(',').map(|v| v.parse().unwrap()).collect();
            assert_eq!(values.len(), columns.len(), "{l}");
            columns.iter().map(|c| c.to_string()).zip(values).collect()
        })
        .collect();
    (comments, rows)
}

/// Two targets made with the config's own stiffnesses: the search meets both in its first
/// round (6 candidates) and stops there.
#[test]
fn several_targets_calibrate_end_to_end_and_every_output_parses() {
    let pressures = [60.0, 100.0];
    let porosities = tiny_truth(&pressures);
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("tiny.toml");
    std::fs::write(&cfg, TINY).unwrap();
    let out = dir.path().join("out");
    let targets: Vec<String> = pressures
        .iter()
        .zip(&porosities)
        .map(|(p, e)| format!("{p}:{e}"))
        .collect();
    let o = calibrate_cli(
        &cfg,
        &out,
        &["--target", &targets[0], "--target", &targets[1]],
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.starts_with("calibrated: k1 = "), "{stdout}");
    assert!(
        stdout.contains("at 60 MPa") && stdout.contains("at 100 MPa"),
        "{stdout}"
    );

    // Every candidate with its target: one round, the point and its two neighbours for
    // each target.
    let (comments, rows) = read_candidates(&out.join("candidates.csv"));
    assert_eq!(rows.len(), 6);
    assert_eq!(comments.len(), 3 + rows.len(), "{comments:?}");
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r["round"], 0.0);
        let j = i % 2;
        assert_eq!(r["target_pressure_mpa"], pressures[j]);
        assert_eq!(r["target_porosity"], porosities[j]);
        let stage = ["joint", "joint_dk1", "joint_dkp"][(i % 6) / 2];
        assert!(
            comments[3 + i].ends_with(&format!(": {stage}")),
            "{}",
            comments[3 + i]
        );
    }

    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("calibration.json")).unwrap())
            .unwrap();
    assert_eq!(json["candidates"].as_array().unwrap().len(), rows.len());
    assert_eq!(json["targets"].as_array().unwrap().len(), 2);
    assert_eq!(json["targets"][1]["pressure_mpa"], 100.0);
    assert_eq!(json["targets"][1]["final_porosity"], porosities[1]);
    assert_eq!(json["sensitivities"].as_array().unwrap().len(), 2);
    assert_eq!(json["converged"], true, "{}", json["note"]);
    let (k1, kp) = (8_000.0, 110_000.0);
    assert_eq!(json["k1_n_per_m"], k1);
    assert_eq!(json["kp_n_per_m"], kp);

    let fitted = tabletdem::config::Config::from_toml(
        &std::fs::read_to_string(out.join("calibrated.toml")).unwrap(),
        "calibrated.toml",
    )
    .unwrap();
    assert_eq!(
        (fitted.contact.k1_n_per_m, fitted.contact.kp_n_per_m),
        (k1, kp)
    );
    let svg = std::fs::read_to_string(out.join("porosity_vs_pressure.svg")).unwrap();
    assert!(
        svg.contains("<svg") && svg.contains("targets"),
        "{svg:.200}"
    );
}

#[test]
fn a_profile_calibrates_end_to_end_and_every_output_parses() {
    use tabletdem::config::Config;
    use tabletdem::engine::{Backend, Device};
    use tabletdem::io::profile::{MeasuredProfile, ProfileAxis};
    use tabletdem::protocol::calibrate::{
        loading_curve, run_calibration, with_stiffness, CalibrateOptions, Goal,
    };
    use tabletdem::protocol::compaction::compact;
    use tabletdem::protocol::packing::generate_packing;

    let config = Config::from_toml(TINY, "tiny").unwrap();
    let setup = config.validate().unwrap();
    let (packing, _) = generate_packing(&setup, &Device::Cpu, false).unwrap();
    let truth = with_stiffness(&config, 8_000.0, 110_000.0).unwrap();
    let measured = compact(&truth, packing, &Device::Cpu, false).unwrap();
    let curve = loading_curve(&measured.series, ProfileAxis::Displacement);
    let goal = Goal::Profile {
        profile: MeasuredProfile {
            axis: ProfileAxis::Displacement,
            x: curve.iter().map(|p| p.0).collect(),
            porosity: curve.iter().map(|p| p.1).collect(),
        },
        final_porosity: measured.summary.after_ejection.porosity,
    };
    let dir = tempfile::tempdir().unwrap();
    let opts = CalibrateOptions {
        output: dir.path().join("out"),
        force: false,
        progress: false,
        backend: Backend::Cpu,
    };
    let cal = run_calibration(&setup, &goal, &opts).unwrap();
    let (comments, rows) = read_candidates(&opts.output.join("candidates.csv"));
    assert_eq!(rows.len(), cal.candidates.len());
    let stage_count = |stage: &str| {
        comments
            .iter()
            .filter(|c| {
                c.starts_with("candidate")
                    && c.split(": ").nth(1).is_some_and(|s| s.starts_with(stage))
            })
            .count()
    };
    assert_eq!(stage_count("k1_grid"), 8);
    assert_eq!(stage_count("k1_refine"), 5);
    assert!(stage_count("kp") >= 2);
    // k1 candidates aim at no porosity; kp candidates at the profile's final porosity.
    for (r, c) in rows.iter().zip(&cal.candidates) {
        assert_eq!(
            r["target_porosity"].is_nan(),
            c.stage.starts_with("k1"),
            "{c:?}"
        );
        assert_eq!(r["target_pressure_mpa"], 100.0);
    }
    assert_eq!(cal.targets.len(), 1);
    assert!(cal.rmse.is_finite() && cal.rmse < 0.1, "{}", cal.describe());
    assert!(cal.note.contains("k1"), "{}", cal.note);
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(opts.output.join("calibration.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(json["k1_n_per_m"].as_f64(), Some(cal.k1_n_per_m));
    for svg in ["profile_fit.svg", "rmse_vs_k1.svg", "final_porosity.svg"] {
        let text = std::fs::read_to_string(opts.output.join(svg)).unwrap();
        assert!(text.contains("<svg"), "{svg}");
    }
}

/// Issue 6's synthetic recovery on `count` PH101 spheres in a die of `radius_mm` at 100 MPa
/// (`common::small_tablet`: quasi-static, punch 0.25 m/s with mass scaling 100, dt 1e-7 s):
/// a profile made with k1 = 8,000 and kp = 110,000 N/m is calibrated from the defaults
/// (10,000 and 140,000) on the same packing. Prints every candidate; returns the fitted
/// (k1, kp).
fn recover(count: u64, radius_mm: f64, device: &tabletdem::engine::Device) -> (f64, f64) {
    use tabletdem::io::profile::{MeasuredProfile, ProfileAxis};
    use tabletdem::protocol::calibrate::{calibrate, loading_curve, with_stiffness, Goal};
    use tabletdem::protocol::compaction::compact;
    use tabletdem::protocol::packing::generate_packing;

    let setup = common::small_tablet(count, radius_mm, 100.0);
    let config = setup.config.clone();
    let (packing, _) = generate_packing(&setup, device, false).unwrap();
    let truth = with_stiffness(&config, 8_000.0, 110_000.0).unwrap();
    let measured = compact(&truth, packing.clone(), device, false).unwrap();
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
    let cal = calibrate(&config, &packing, device, &goal).unwrap();
    eprintln!(
        "recovered from {} candidates: {}",
        cal.candidates.len(),
        cal.describe()
    );
    for c in &cal.candidates {
        eprintln!(
            "  {:9} k1 {:8.1} kp {:9.1} rmse {:.5} final porosity {:.4}",
            c.stage, c.k1_n_per_m, c.kp_n_per_m, c.rmse, c.final_porosity
        );
    }
    (cal.k1_n_per_m, cal.kp_n_per_m)
}

/// Issue 6's test: the recovery within 10% (k1) and 5% (kp), on the article's reduced
/// tablet (10,000 spheres in its 1 mm die: SPEC §13), on the GPU, batched.
///
/// Why this size (docs/calibration.md, "Recovering known parameters"): in the 0.3 mm die
/// (300 spheres) the final porosity hardly depends on kp (the die-wall layer dominates)
/// and scatters by 0.005–0.008 between tablets that differ in the last bit of k1. Wider
/// dies at the same 0.4 mm thickness make kp matter 1.2–2.7 times as much, but one tablet
/// still scatters by up to 0.009, mostly, it seems, through its measured top surface: kp
/// came back +0.0%, −9.6%, +2.5% (1,200 spheres, seeds 1–3) and +4.6%, −2.8% (2,400,
/// seeds 1–2), and +7.4% on a twice-as-thick 2,400-sphere tablet (k1 +3.1% moved it). A
/// pass that depends on the seed is no test. The article's tablet is three times as thick
/// with four times the spheres; whether that is enough is what this test will show. It is
/// hours on 2 CPU cores, a day on lavapipe, minutes batched on a GPU: `bash
/// scripts/device-check.sh recovery` runs it.
#[test]
#[ignore = "issue 6, a GPU job: 10,000 spheres, a few minutes on a GPU, a day on lavapipe; \
            `bash scripts/device-check.sh recovery` runs it"]
fn a_profile_made_with_known_stiffnesses_gives_them_back() {
    let Some(gpu) = common::gpu_device() else {
        return;
    };
    let (k1, kp) = recover(10_000, 1.0, &gpu);
    assert!((k1 / 8_000.0 - 1.0).abs() <= 0.10, "k1 = {k1}");
    assert!((kp / 110_000.0 - 1.0).abs() <= 0.05, "kp = {kp}");
}
