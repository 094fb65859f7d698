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
