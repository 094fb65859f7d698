//! Golden outputs: a fixed 300-sphere run (`tests/golden/config.toml`: packing, compaction,
//! ejection, 0.6 s of disintegration with the pore analysis) on the CPU engine gives
//! `compaction.csv`, `swelling.csv` and `summary.json` byte for byte as committed beside its
//! config. The CPU engine is deterministic for any thread count (f64, fixed summation
//! orders), so any difference is a change of results: a restructuring must leave them alone;
//! a change meant to change results regenerates them with
//! `TABLETDEM_BLESS=1 cargo test --release --test golden` and says so in its commit
//! (`docs/testing.md`).

use std::path::Path;
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_tabletdem");
const FILES: [&str; 3] = ["compaction.csv", "swelling.csv", "summary.json"];

/// The first line where two texts differ, for the failure message.
fn first_difference(expected: &str, got: &str) -> String {
    for (n, (e, g)) in expected.lines().zip(got.lines()).enumerate() {
        if e != g {
            return format!("line {}:\n  expected {e}\n  got      {g}", n + 1);
        }
    }
    format!(
        "{} lines expected, {} written",
        expected.lines().count(),
        got.lines().count()
    )
}

#[test]
fn a_fixed_small_run_gives_the_committed_outputs_bitwise() {
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden");
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("run");
    let o = Command::new(BIN)
        .arg("run")
        .arg(golden.join("config.toml"))
        .args(["--backend", "cpu", "--threads", "2", "--quiet", "--output"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "the golden run failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let bless = std::env::var_os("TABLETDEM_BLESS").is_some_and(|v| v == "1");
    for file in FILES {
        let got = std::fs::read_to_string(out.join(file)).unwrap();
        if bless {
            std::fs::write(golden.join(file), &got).unwrap();
            eprintln!("blessed tests/golden/{file}");
            continue;
        }
        let expected = std::fs::read_to_string(golden.join(file))
            .unwrap_or_else(|e| panic!("tests/golden/{file}: {e} (TABLETDEM_BLESS=1 writes it)"));
        assert!(
            got == expected,
            "{file} differs from tests/golden/{file} at {}",
            first_difference(&expected, &got)
        );
    }
}
