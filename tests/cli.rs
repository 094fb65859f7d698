//! The command line: bad input gives one clear line naming the field and a non-zero exit,
//! and leaves no output behind.

mod common;

use std::path::Path;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_tabletdem");

const GOOD: &str = r#"
name = "t"
[formulation]
components = [{ material = "PH101", count = 50 }]
[die]
radius_m = 0.3e-3
[compaction]
target_pressure_mpa = 50
"#;

/// Runs `compact` on `config` with extra args; returns (exit code, stderr).
fn compact(dir: &Path, config: &str, extra: &[&str]) -> (i32, String) {
    let cfg = dir.join("c.toml");
    std::fs::write(&cfg, config).unwrap();
    let out = dir.join("out");
    let o = Command::new(BIN)
        .arg("compact")
        .arg(&cfg)
        .arg("--output")
        .arg(&out)
        .arg("--quiet")
        .args(extra)
        .output()
        .unwrap();
    assert!(!out.exists(), "bad input must leave no output directory");
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn malformed_configs_and_inputs_are_refused_with_one_line_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    let bad_packing = dir.path().join("bad.csv");
    std::fs::write(
        &bad_packing,
        "id,x,y,z,r,material\n0,0,0,1e-4,-4e-5,PH101\n",
    )
    .unwrap();
    let bad_packing = bad_packing.display().to_string();
    let cases: Vec<(String, Vec<&str>, &str)> = vec![
        (
            // More spheres than this machine's memory holds (the estimate is ~3.6 kB a
            // sphere; 10⁸ would need ~340 GiB): refused before anything is allocated.
            GOOD.replace("count = 50", "count = 100000000")
                .replace("radius_m = 0.3e-3", "radius_m = 0.02\nheight_m = 0.2"),
            vec![],
            "particles, the CPU has",
        ),
        (
            GOOD.replace("radius_m = 0.3e-3", "radius_m = 0.3e-3\nbogus = 1"),
            vec![],
            "unknown field `bogus`",
        ),
        (
            format!("{GOOD}[contact]\nk1_n_per_m = 2e5\n"),
            vec![],
            "contact.kp_n_per_m",
        ),
        (
            GOOD.replace("radius_m = 0.3e-3", "radius_m = -0.3e-3"),
            vec![],
            "die.radius_m = -0.0003",
        ),
        (
            GOOD.replace("\"PH101\"", "\"X\"")
                + "[[materials]]\nname = \"X\"\npreset = \"PH101\"\nd10_um = 90\n",
            vec![],
            "materials[X].d10_um = 90",
        ),
        (
            format!("{GOOD}[numerics]\ndt_s = 1e-6\n"),
            vec![],
            "numerics.dt_s = 0.000001",
        ),
        (
            GOOD.replace("\"PH101\"", "\"Lactose\""),
            vec![],
            "formulation.components[0].material = \"Lactose\"",
        ),
        (
            GOOD.replace("[{ material = \"PH101\", count = 50 }]", "[]"),
            vec![],
            "formulation.components = []",
        ),
        (
            GOOD.to_string(),
            vec!["--packing", "/nonexistent/packing.csv"],
            "cannot read packing /nonexistent/packing.csv",
        ),
        (
            GOOD.to_string(),
            vec!["--packing", bad_packing.as_str()],
            "r = -0.00004",
        ),
        (
            format!("{GOOD}[packing]\nfile = \"/nonexistent.csv\"\n"),
            vec![],
            "packing.file",
        ),
        (
            GOOD.replace("[compaction]\ntarget_pressure_mpa = 50\n", ""),
            vec![],
            "missing field `compaction`",
        ),
        (
            GOOD.replace("count = 50", "count = -5"),
            vec![],
            "field `count` in [formulation]",
        ),
        (
            format!("{GOOD}[contact]\nwall_law = \"plastic\"\n"),
            vec![],
            "unknown variant `plastic`",
        ),
        (
            format!("{GOOD}[swelling]\nfront = {{ preset = \"ph101_eps22\" }}\ndt_s = 1e-6\n"),
            vec![],
            "swelling.dt_s = 0.000001: is",
        ),
        (
            // Not a whole multiple of the default update interval (0.00625 s).
            format!("{GOOD}[swelling]\nfront = {{ preset = \"ph101_eps22\" }}\noutput_interval_s = 0.01\n"),
            vec![],
            "swelling.output_interval_s = 0.01",
        ),
    ];
    assert!(cases.len() >= 8);
    for (config, extra, want) in &cases {
        let (code, err) = compact(dir.path(), config, extra);
        assert_ne!(code, 0, "{want}: must fail");
        assert!(err.contains(want), "expected {want:?} in {err:?}");
        assert_eq!(err.trim().lines().count(), 1, "one line: {err:?}");
        assert!(err.starts_with("error: "), "{err:?}");
    }
}

#[test]
fn validate_accepts_every_shipped_config_and_help_lists_commands() {
    let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let full_size = std::fs::read_dir(configs.join("full-size")).unwrap();
    let paths: Vec<_> = std::fs::read_dir(&configs)
        .unwrap()
        .chain(full_size)
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    assert_eq!(paths.len(), 13, "{paths:?}");
    for path in paths {
        let o = Command::new(BIN)
            .arg("validate")
            .arg(&path)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "{}: {}",
            path.display(),
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(String::from_utf8_lossy(&o.stdout).contains("valid"));
    }
    let o = Command::new(BIN).arg("--help").output().unwrap();
    let help = String::from_utf8_lossy(&o.stdout);
    for cmd in ["run", "compact", "pack", "validate", "bench"] {
        assert!(help.contains(cmd), "{help}");
    }
    let o = Command::new(BIN)
        .args(["compact", "--no-such-flag"])
        .output()
        .unwrap();
    assert!(!o.status.success());
}

#[test]
fn existing_output_directory_is_not_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("keep.txt"), "mine").unwrap();
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, GOOD).unwrap();
    let o = Command::new(BIN)
        .args([
            "compact",
            cfg.to_str().unwrap(),
            "--output",
            out.to_str().unwrap(),
            "--quiet",
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--force"));
    assert_eq!(
        std::fs::read_to_string(out.join("keep.txt")).unwrap(),
        "mine"
    );
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), 1);
}

#[test]
fn an_existing_output_file_and_a_path_that_is_no_file_are_named_for_what_they_are() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, GOOD).unwrap();
    let file = dir.path().join("existing.csv");
    std::fs::write(&file, "mine").unwrap();
    let o = Command::new(BIN)
        .args([
            "pack",
            cfg.to_str().unwrap(),
            "--output",
            file.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("output file") && err.contains("--force") && !err.contains("directory"),
        "{err}"
    );
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "mine");
    // A device file is something, but neither a checkpoint file nor a directory.
    let o = Command::new(BIN)
        .args(["resume", "/dev/null"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("neither a file nor a directory"), "{err}");
    let gone = dir.path().join("gone");
    let o = Command::new(BIN)
        .args(["resume", gone.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("nothing at that path"));
}

#[test]
fn backend_flag_selects_the_engine_and_refuses_unknown_names() {
    let dir = tempfile::tempdir().unwrap();
    // Coarse numerics: this test is about the flag, not the physics.
    let quick =
        format!("{GOOD}[numerics]\ndt_s = 1e-6\nmass_scaling = 1e4\noutput_interval_s = 1e-4\n");
    let (code, err) = compact(dir.path(), &quick, &["--backend", "quantum"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("invalid value 'quantum' for '--backend") && err.contains("auto, gpu, cpu"),
        "{err}"
    );
    let cfg = dir.path().join("c.toml");
    let out = dir.path().join("cpu");
    let o = Command::new(BIN)
        .args([
            "compact",
            cfg.to_str().unwrap(),
            "--quiet",
            "--backend",
            "cpu",
            "--output",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    assert!(summary.contains("\"backend\": \"cpu\""), "{summary}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("engine: CPU"));
}

#[test]
fn swelling_commands_need_a_front_and_a_readable_tablet() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, GOOD).unwrap();
    let out = dir.path().join("out");
    let run = |args: &[&str]| {
        let o = Command::new(BIN)
            .args(args)
            .arg(&cfg)
            .arg("--output")
            .arg(&out)
            .arg("--quiet")
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    // The run name "t" is not a Table 6 formulation and no front is given.
    let (code, err) = run(&["run"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("swelling.front is unset"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    std::fs::write(
        &cfg,
        format!("{GOOD}[swelling]\nfront = {{ preset = \"ph101_eps22\" }}\n"),
    )
    .unwrap();
    let (code, err) = run(&["swell", "--from", "/nonexistent/tablet.csv"]);
    assert_eq!(code, Some(2));
    assert!(
        err.contains("cannot read packing /nonexistent/tablet.csv"),
        "{err}"
    );
    std::fs::write(
        &cfg,
        format!("{GOOD}[swelling]\nfront = {{ preset = \"ph101_eps99\" }}\n"),
    )
    .unwrap();
    let (code, err) = run(&["swell", "--from", "/nonexistent/tablet.csv"]);
    assert_eq!(code, Some(2));
    assert!(
        err.contains("swelling.front.preset = \"ph101_eps99\""),
        "{err}"
    );
    assert!(!out.exists(), "bad input leaves no output");
}

#[test]
fn swell_from_an_ejected_tablet_file_swells_it_without_bursting() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("c.toml");
    std::fs::write(
        &cfg,
        common::fast_tablet_toml(
            r#"{ material = "PH101", count = 200 }"#,
            0.3e-3,
            "time_scaling = 1e3",
            "[swelling]\ncoupling = \"time_scaled\"\nfront = { preset = \"ph101_eps22\" }\nupdate_interval_s = 0.1\n\
             output_interval_s = 0.5\nend_time_s = 3",
        ),
    )
    .unwrap();
    let run = |args: &[&str], out: &str| {
        let o = Command::new(BIN)
            .args(args)
            .arg(&cfg)
            .args(["--quiet", "--backend", "cpu", "--output"])
            .arg(dir.path().join(out))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    run(&["compact"], "c");
    let ejected = dir.path().join("c/ejected.csv");
    assert!(ejected.exists());
    assert!(
        !dir.path().join("c/swelling.csv").exists(),
        "compact does not swell"
    );
    run(&["swell", "--from", ejected.to_str().unwrap()], "s");
    let csv = std::fs::read_to_string(dir.path().join("s/swelling.csv")).unwrap();
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .filter(|l| !l.starts_with('#'))
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 6, "outputs at 0.5, 1, …, 3 s");
    let last = rows.last().unwrap();
    // Columns: swelling (5), eroded_fraction (13).
    assert!(last[5] > 0.02, "the tablet swells: ΔH/H0 = {}", last[5]);
    assert!(last[13] < 0.05, "it does not burst: eroded {}", last[13]);
    let summary = std::fs::read_to_string(dir.path().join("s/summary.json")).unwrap();
    assert!(summary.contains("\"swelling\"") && !summary.contains("\"compaction\""));
    // ParaView frames: four of the compaction; the swelling's at 0, 1 and 3 s (the default
    // times up to the end, 3 s being the last output).
    let vtu = |run: &str, name: &str| {
        let pvd = std::fs::read_to_string(dir.path().join(run).join("vtu").join(name)).unwrap();
        pvd.matches("<DataSet ").count()
    };
    assert_eq!(vtu("c", "compaction.pvd"), 4);
    assert_eq!(vtu("s", "disintegration.pvd"), 3);
    assert!(dir.path().join("s/vtu/disintegration_002.vtu").exists());
}

#[test]
fn a_tablet_too_big_for_the_gpu_bindings_is_refused_before_anything_is_allocated() {
    let Some(gpu) = common::gpu() else { return };
    use tabletdem::engine::memory::{available_system_memory, check_fits, gpu_unsplit_bytes};
    let limit = gpu.limits.max_storage_buffer_binding_size;
    drop(gpu);
    // A tenth more particles than the wall histories (the largest buffer not split) of the
    // largest binding hold.
    let n = limit / gpu_unsplit_bytes(1) * 11 / 10;
    // `run` checks the host's memory first (both engines keep the state there): under a
    // large binding (NVIDIA: 4 GiB, ~32 M particles, ~150 GiB of host state) that refusal
    // comes first, and is the one to expect.
    let host_refuses = available_system_memory()
        .is_some_and(|available| check_fits(n as usize, available, "CPU").is_err());
    if host_refuses {
        eprintln!(
            "note: {n} particles exceed this host's memory before the GPU's binding limit: \
             checking the host's refusal instead"
        );
    }
    let dir = tempfile::tempdir().unwrap();
    let config = GOOD
        .replace("count = 50", &format!("count = {n}"))
        .replace("radius_m = 0.3e-3", "radius_m = 0.02\nheight_m = 0.2");
    let (code, stderr) = compact(dir.path(), &config, &["--backend", "gpu"]);
    assert_eq!(code, 2, "{stderr}");
    let refused = if host_refuses {
        stderr.contains("particles, the CPU has")
    } else {
        stderr.contains("formulation particle count") && stderr.contains("largest storage binding")
    };
    assert!(refused, "{stderr}");
}

#[test]
fn bench_writes_its_ladder_and_refuses_bad_sizes() {
    let dir = tempfile::tempdir().unwrap();
    for (args, field) in [
        (&["--particles", "0"][..], "--particles"),
        (&["--budget", "NaN"][..], "--budget"),
        (&["--order", "sorted"][..], "--order"),
    ] {
        let o = Command::new(BIN)
            .args(["bench", "--engines", "cpu"])
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_ne!(o.status.code(), Some(0), "{args:?}");
        assert!(err.contains(field), "{args:?}: {err}");
    }
    let out = dir.path().join("ladder");
    let o = Command::new(BIN)
        .args([
            "bench",
            "--engines",
            "cpu",
            "--particles",
            "100,400",
            "--order",
            "shuffled,lattice",
            "--budget",
            "2000",
            "--output",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let table = String::from_utf8_lossy(&o.stdout);
    for row in ["cpu | Shuffled | 100 |", "cpu | Lattice | 400 |"] {
        assert!(table.contains(row), "{row} in {table}");
    }
    let csv = std::fs::read_to_string(out.join("bench.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5, "{csv}");
    assert!(std::fs::read_to_string(out.join("bench.svg"))
        .unwrap()
        .contains("<svg"));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("bench.json")).unwrap()).unwrap();
    assert_eq!(json.as_array().map(|a| a.len()), Some(4));
}

#[test]
fn a_packing_of_another_tablet_and_a_fill_above_the_die_are_refused_writing_nothing() {
    let dir = tempfile::tempdir().unwrap();
    // Three spheres under a config of 50: the file is of another tablet.
    let three = dir.path().join("three.csv");
    std::fs::write(
        &three,
        "id,x,y,z,r,material\n0,0,0,5e-5,4e-5,PH101\n1,1e-4,0,5e-5,4e-5,PH101\n\
         2,-1e-4,0,5e-5,4e-5,PH101\n",
    )
    .unwrap();
    let (code, err) = compact(dir.path(), GOOD, &["--packing", three.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("3 spheres of \"PH101\"") && err.contains("has 50"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    // A die too short for any fill is refused by validate, naming the least height...
    let (code, err) = compact(
        dir.path(),
        &GOOD.replace("radius_m = 0.3e-3", "radius_m = 0.3e-3\nheight_m = 1e-5"),
        &[],
    );
    assert_eq!(code, 2, "{err}");
    let least: f64 = err
        .split("fill at least ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|x| x.parse().ok())
        .unwrap_or_else(|| panic!("{err}"));
    // ... and one that passes that bound but is lower than the fill made is refused once
    // the fill is made, before anything is written (`compact` checks that no output
    // directory is left).
    let (code, err) = compact(
        dir.path(),
        &GOOD.replace(
            "radius_m = 0.3e-3",
            &format!("radius_m = 0.3e-3\nheight_m = {:e}", 1.001 * least),
        ),
        &[],
    );
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("die.height_m") && err.contains("below the loose fill"),
        "{err}"
    );
}

#[test]
fn an_output_directory_that_cannot_be_made_is_refused_before_the_packing() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, GOOD).unwrap();
    let file = dir.path().join("a-file");
    std::fs::write(&file, "x").unwrap();
    let dangling = dir.path().join("dangling");
    std::os::unix::fs::symlink(dir.path().join("nothing/here"), &dangling).unwrap();
    let read_only = dir.path().join("read-only");
    std::fs::create_dir(&read_only).unwrap();
    let mut perms = std::fs::metadata(&read_only).unwrap().permissions();
    std::os::unix::fs::PermissionsExt::set_mode(&mut perms, 0o555);
    std::fs::set_permissions(&read_only, perms).unwrap();
    // Root writes into a read-only directory anyway: that case is checked only where the
    // permission holds.
    let enforced = std::fs::File::create(read_only.join("probe")).is_err();
    let mut cases = vec![
        (file.join("run"), "a-file is not a directory"),
        (file.clone(), "is a file, not a directory"),
        (dangling.clone(), "dangling symlink"),
    ];
    if enforced {
        cases.push((read_only.join("run"), "cannot be written"));
    }
    for (out, want) in cases {
        let o = Command::new(BIN)
            .args(["compact", cfg.to_str().unwrap(), "--output"])
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{}: {err}", out.display());
        assert!(err.contains(want) && err.contains("--output"), "{err}");
        // Refused up front: the one line is the error, no packing progress came first.
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "x");
}

/// Runs `command` (`run`, `compact`) on `config` into `out` on the CPU, which must succeed;
/// returns its `summary.json`.
fn run_to_summary(command: &str, config: &Path, out: &Path) -> serde_json::Value {
    let o = Command::new(BIN)
        .arg(command)
        .arg(config)
        .args(["--quiet", "--backend", "cpu", "--output"])
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

/// The stages end on their own criteria, which outputs only sample: three output intervals
/// (the default 2e-5 s, 7e-5 s, and 5e-3 s, past the ejection's longest time) give the same
/// tablet at the peak, after unloading and after ejection, bit for bit on the CPU.
#[test]
fn the_output_interval_changes_no_stage_of_the_compaction() {
    let dir = tempfile::tempdir().unwrap();
    let mut stages = Vec::new();
    for interval in ["2e-5", "7e-5", "5e-3"] {
        let cfg = dir.path().join(format!("c{interval}.toml"));
        std::fs::write(
            &cfg,
            format!(
                "name = \"t\"\n[formulation]\ncomponents = [{{ material = \"PH101\", count = 80 }}]\n\
                 [die]\nradius_m = 0.3e-3\n[compaction]\nmean_speed_m_per_s = 0.25\n\
                 target_pressure_mpa = 80\n[numerics]\ndt_s = 1e-7\nmass_scaling = 100\n\
                 output_interval_s = {interval}\n"
            ),
        )
        .unwrap();
        let out = dir.path().join(format!("out{interval}"));
        let summary = run_to_summary("compact", &cfg, &out);
        let c = &summary["compaction"];
        let rows = std::fs::read_to_string(out.join("compaction.csv"))
            .unwrap()
            .lines()
            .count();
        stages.push((
            [
                c["at_peak"].to_string(),
                c["after_unloading"].to_string(),
                c["after_ejection"].to_string(),
                c["steps"].to_string(),
                c["tablet_height_m"].to_string(),
                c["ejection_settled"].to_string(),
            ],
            rows,
        ));
    }
    for (k, (s, rows)) in stages.iter().enumerate().skip(1) {
        assert_eq!(s, &stages[0].0, "output interval {k} changed a stage");
        assert!(*rows < stages[0].1, "fewer rows with a longer interval");
    }
}

/// The hostile-config corpus (`tests/hostile/`, one expected text a file in `expect.txt`):
/// `validate` and `compact` refuse each with exit 2 and one line naming the field, never
/// panic, and write nothing.
#[test]
fn the_hostile_corpus_is_refused_by_validate_and_compact_writing_nothing() {
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/hostile");
    let expect = std::fs::read_to_string(corpus.join("expect.txt")).unwrap();
    let cases: Vec<(&str, &str)> = expect
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| l.split_once('\t').expect("FILE<TAB>expected"))
        .collect();
    assert!(cases.len() >= 60, "{} files", cases.len());
    let listed: std::collections::BTreeSet<&str> = cases.iter().map(|c| c.0).collect();
    for e in std::fs::read_dir(&corpus).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(
            name == "expect.txt" || listed.contains(name.as_str()),
            "{name} has no line in expect.txt"
        );
    }
    let dir = tempfile::tempdir().unwrap();
    for (file, want) in cases {
        let path = corpus.join(file);
        let out = dir.path().join("out");
        for args in [
            vec!["validate", path.to_str().unwrap()],
            vec![
                "compact",
                path.to_str().unwrap(),
                "--quiet",
                "--output",
                out.to_str().unwrap(),
            ],
        ] {
            let o = Command::new(BIN).args(&args).output().unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{file} ({}): {err}", args[0]);
            assert!(
                err.starts_with("error: ") && err.contains(want),
                "{file} ({}): expected {want:?} in {err:?}",
                args[0]
            );
            assert_eq!(err.trim().lines().count(), 1, "{file}: {err}");
            assert!(!out.exists(), "{file}: nothing written");
        }
    }
}

/// The disintegration steps the same way whatever its output interval, and ends at the
/// first update at which every particle is fully swollen (checked at every update): two
/// output intervals end at the same update with the same final tablet.
#[test]
fn the_output_interval_changes_neither_the_disintegration_nor_its_end() {
    let dir = tempfile::tempdir().unwrap();
    let mut ends = Vec::new();
    for interval in ["0.5", "0.3"] {
        let cfg = dir.path().join(format!("s{interval}.toml"));
        std::fs::write(
            &cfg,
            format!(
                "name = \"t\"\n[formulation]\ncomponents = [{{ material = \"PH101\", count = 150 }}]\n\
                 [die]\nradius_m = 0.2925e-3\n[compaction]\nmean_speed_m_per_s = 0.25\n\
                 target_pressure_mpa = 105\n[numerics]\ndt_s = 1e-7\nmass_scaling = 100\n\
                 time_scaling = 1000\noutput_interval_s = 2e-5\n[swelling]\n\
                 coupling = \"time_scaled\"\nfront = {{ preset = \"ph101_eps22\" }}\ndt_s = 1e-6\n\
                 mass_scaling = 1e4\nupdate_interval_s = 0.1\noutput_interval_s = {interval}\n\
                 end_time_s = 60\n[analysis]\nenabled = false\n"
            ),
        )
        .unwrap();
        let out = dir.path().join(format!("out{interval}"));
        let summary = run_to_summary("run", &cfg, &out);
        let s = &summary["swelling"];
        assert!(
            s["end_reason"].as_str().unwrap().contains("swollen"),
            "ends swollen before 60 s: {s}"
        );
        let text = std::fs::read_to_string(out.join("swelling.csv")).unwrap();
        let mut lines = text.lines().filter(|l| !l.starts_with('#'));
        let head: Vec<&str> = lines.next().unwrap().split(',').collect();
        let last: Vec<&str> = lines.next_back().unwrap().split(',').collect();
        // The last row but what counts since the previous output or divides by the
        // largest swelling recorded (both sampled at outputs).
        let state: Vec<String> = head
            .iter()
            .zip(&last)
            .filter(|(h, _)| !h.starts_with("relax_") && **h != "normalised_swelling")
            .map(|(h, v)| format!("{h}={v}"))
            .collect();
        ends.push((
            s["process_time_s"].to_string(),
            s["steps"].to_string(),
            state,
        ));
    }
    assert_eq!(ends[0], ends[1]);
}
