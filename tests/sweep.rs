//! `tabletdem sweep` (issue 20): a sweep's runs are the runs made alone (bitwise on the
//! CPU), its table has one row per run, bad keys and values are refused with one line before
//! anything runs, and a Slurm array run task by task then collected gives the same table.

mod common;

use std::path::Path;
use std::process::{Command, Output};

use tabletdem::io::table::Table;

const BIN: &str = env!("CARGO_BIN_EXE_tabletdem");
const KEY: &str = "swelling.relax_unbalanced_force";

fn run(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(BIN);
    c.args(args);
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().unwrap()
}

fn ok(o: &Output) {
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A 100-sphere tablet compacted quickly, then 1 s of disintegration updated every 0.1 s
/// (no pore study: the sweep's plumbing, not a converged run).
fn config(extra_swelling: &str) -> String {
    common::fast_tablet_toml(
        r#"{ material = "PH101", count = 100 }"#,
        0.25e-3,
        "",
        &format!(
            "[swelling]\nfront = {{ preset = \"ph101_eps22\" }}\nupdate_interval_s = 0.1\n\
             output_interval_s = 0.5\nend_time_s = 1\n{extra_swelling}\n[analysis]\nenabled = false\n[output]\nvtu = false"
        ),
    )
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The table without its wall-time column (the one thing two runs of a sweep may differ in).
fn without_wall_time(t: &Table) -> Vec<Vec<String>> {
    let k = t.header.iter().position(|c| c == "wall_s").unwrap();
    t.rows
        .iter()
        .map(|r| {
            let mut r = r.clone();
            r.remove(k);
            r
        })
        .collect()
}

#[test]
fn a_sweep_is_its_runs_made_alone_and_a_slurm_array_gives_the_same_table() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cfg = d.join("base.toml");
    std::fs::write(&cfg, config("")).unwrap();
    let cfg = cfg.to_str().unwrap();
    let set = format!("{KEY}=0.01,0.003");
    let local = d.join("local");
    let o = run(
        &[
            "sweep",
            cfg,
            "--set",
            &set,
            "--backend",
            "cpu",
            "--output",
            local.to_str().unwrap(),
        ],
        &[],
    );
    ok(&o);
    let table = Table::read(&local.join("sweep.csv")).unwrap();
    assert_eq!(table.rows.len(), 2, "one row per run");
    assert_eq!(table.header[..2], ["run".to_string(), KEY.to_string()]);
    assert_eq!(table.rows[1][1], "0.003");
    assert!(read(&local.join("sweep.md")).contains(&format!("| run | {KEY} |")));
    assert!(local.join("plots/swelling.svg").is_file());
    assert!(local.join("plots/compaction_pressure.svg").is_file());
    // The second run made alone, with the value written into its config.
    let alone_cfg = d.join("alone.toml");
    std::fs::write(&alone_cfg, config("relax_unbalanced_force = 0.003")).unwrap();
    let alone = d.join("alone");
    ok(&run(
        &[
            "run",
            alone_cfg.to_str().unwrap(),
            "--backend",
            "cpu",
            "--quiet",
            "--output",
            alone.to_str().unwrap(),
        ],
        &[],
    ));
    let swept = local.join("runs").join(&table.rows[1][0]);
    for file in [
        "compaction.csv",
        "swelling.csv",
        "ejected.csv",
        "packing.csv",
    ] {
        assert_eq!(
            read(&swept.join(file)),
            read(&alone.join(file)),
            "{file}: the sweep's run differs from the run made alone"
        );
    }
    // The same sweep as a Slurm array, its tasks run one by one, then collected.
    let array = d.join("array");
    let o = run(
        &[
            "sweep",
            cfg,
            "--set",
            &set,
            "--slurm",
            "--output",
            array.to_str().unwrap(),
        ],
        &[],
    );
    ok(&o);
    let script = read(&array.join("sweep.sbatch"));
    assert!(script.contains("#SBATCH --array=0-1"), "{script}");
    assert!(script.contains("sweep --task"), "{script}");
    assert!(
        !array.join("sweep.csv").exists(),
        "nothing runs with --slurm"
    );
    for task in ["0", "1"] {
        ok(&run(
            &[
                "sweep",
                "--task",
                array.to_str().unwrap(),
                "--backend",
                "cpu",
            ],
            &[("SLURM_ARRAY_TASK_ID", task)],
        ));
    }
    ok(&run(&["sweep", "--collect", array.to_str().unwrap()], &[]));
    let collected = Table::read(&array.join("sweep.csv")).unwrap();
    assert_eq!(collected.header, table.header);
    assert_eq!(without_wall_time(&collected), without_wall_time(&table));
}

#[test]
fn collect_takes_the_runs_that_have_finished() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cfg = d.join("base.toml");
    std::fs::write(&cfg, config("")).unwrap();
    let array = d.join("array");
    ok(&run(
        &[
            "sweep",
            cfg.to_str().unwrap(),
            "--set",
            &format!("{KEY}=0.01,0.003,0.001"),
            "--slurm",
            "--output",
            array.to_str().unwrap(),
        ],
        &[],
    ));
    ok(&run(
        &[
            "sweep",
            "--task",
            array.to_str().unwrap(),
            "--index",
            "2",
            "--backend",
            "cpu",
        ],
        &[],
    ));
    let o = run(&["sweep", "--collect", array.to_str().unwrap()], &[]);
    ok(&o);
    let t = Table::read(&array.join("sweep.csv")).unwrap();
    assert_eq!(t.rows.len(), 1);
    assert_eq!(t.rows[0][1], "0.001");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("not finished: 000_"), "{out}");
    // A task index outside the plan is refused.
    let o = run(
        &["sweep", "--task", array.to_str().unwrap(), "--index", "3"],
        &[],
    );
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("sweep task = 3") && err.contains("0 to 2"),
        "{err}"
    );
}

#[test]
fn bad_keys_and_values_are_refused_with_one_line_before_anything_runs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cfg = d.join("base.toml");
    std::fs::write(&cfg, config("")).unwrap();
    let cfg = cfg.to_str().unwrap();
    for (set, names) in [
        ("swelling.no_such_key=1,2", "swelling.no_such_key"),
        (
            "swelling.relax_unbalanced_force=0.01,-1",
            "swelling.relax_unbalanced_force",
        ),
        ("swelling.relax_unbalanced_force=0.01,", "--set"),
        ("relax_unbalanced_force", "--set"),
    ] {
        let out = d.join("out");
        let o = run(
            &[
                "sweep",
                cfg,
                "--set",
                set,
                "--output",
                out.to_str().unwrap(),
            ],
            &[],
        );
        assert!(!o.status.success(), "{set} was accepted");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(names), "{set}: {err}");
        // One line (clap adds its usual pointer to --help under a flag it refused).
        let lines = err
            .lines()
            .filter(|l| !l.trim().is_empty() && !l.starts_with("For more information"))
            .count();
        assert_eq!(lines, 1, "{set}: {err}");
        assert!(!out.exists(), "{set}: output written before refusing");
    }
}
