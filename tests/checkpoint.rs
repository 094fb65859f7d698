//! Runs that survive (issue 8): a run killed (SIGKILL) or stopped (SIGTERM) at several
//! points and resumed writes exactly the outputs of the uninterrupted run; corrupted,
//! truncated and foreign checkpoints are refused with their message and touch nothing; the
//! checkpoint reader never panics; a blow-up is caught at the first output with the
//! offending particle.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use proptest::prelude::*;
use tabletdem::config::Config;
use tabletdem::engine::Device;
use tabletdem::io::checkpoint::{decode, encode, fnv1a64, HEADER_BYTES};
use tabletdem::protocol::resume::{RunCheckpoint, Stage};

const BIN: &str = env!("CARGO_BIN_EXE_tabletdem");

/// A 150-sphere PH101 tablet pressed to 105 MPa and swollen for 1.5 s, a checkpoint every
/// second output: about 60 checkpoints over a run of a few seconds.
const CONFIG: &str = r#"
name = "survivor"
[formulation]
components = [{ material = "PH101", count = 150 }]
[die]
radius_m = 0.2925e-3
height_m = 3e-3
[compaction]
profile = "sinusoidal"
mean_speed_m_per_s = 0.25
target_pressure_mpa = 105
[numerics]
dt_s = 1e-7
mass_scaling = 100
time_scaling = 1000
output_interval_s = 2e-5
seed = 1
[swelling]
coupling = "time_scaled"
front = { preset = "ph101_eps22" }
dt_s = 1e-6
mass_scaling = 1e4
update_interval_s = 0.1
output_interval_s = 0.5
end_time_s = 1.5
[analysis]
map_voxel_um = 4.0
[output]
checkpoint_every_outputs = 2
checkpoint_interval_s = 0
"#;

/// A fresh scratch directory for one test under cargo's integration-test tmpdir.
fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("checkpoint")
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("survivor.toml"), CONFIG).unwrap();
    dir
}

fn start(dir: &Path) -> Child {
    Command::new(BIN)
        .arg("run")
        .arg(dir.join("survivor.toml"))
        .args(["--quiet", "--backend", "cpu", "--output"])
        .arg(dir.join("run"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Runs the survivor into `dir/run` to its end with one test hook set (`key` = `value`)
/// and `extra` arguments; returns its output (stderr captured).
fn run_hooked(dir: &Path, key: &str, value: &str, extra: &[&str]) -> Output {
    Command::new(BIN)
        .arg("run")
        .arg(dir.join("survivor.toml"))
        .args(["--quiet", "--backend", "cpu", "--output"])
        .arg(dir.join("run"))
        .args(extra)
        .env(key, value)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .unwrap()
}

fn resume(target: &Path) -> Child {
    Command::new(BIN)
        .arg("resume")
        .arg(target)
        .args(["--quiet", "--backend", "cpu"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn finish(child: Child) -> Output {
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Waits until `ready` holds (polling), panicking after two minutes or if the process
/// ended first.
fn wait_until(child: &mut Child, what: &str, ready: impl Fn() -> bool) {
    let t0 = Instant::now();
    while !ready() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the run ended ({status}) before {what}");
        }
        assert!(t0.elapsed() < Duration::from_secs(120), "no {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Checkpoint numbers in a run directory.
fn checkpoints(run: &Path) -> Vec<u64> {
    tabletdem::io::checkpoint::list(&run.join("checkpoints"))
        .unwrap()
        .iter()
        .map(|c| c.0)
        .collect()
}

/// Every file of a run directory but its checkpoints, by relative path.
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let path = e.unwrap().path();
            let rel = path.strip_prefix(root).unwrap().display().to_string();
            if path.is_dir() {
                if rel != "checkpoints" {
                    walk(root, &path, out);
                }
            } else {
                out.insert(rel, std::fs::read(&path).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

fn assert_same_outputs(reference: &Path, resumed: &Path) {
    let (a, b) = (files(reference), files(resumed));
    let names = |m: &BTreeMap<String, Vec<u8>>| m.keys().cloned().collect::<Vec<_>>();
    assert_eq!(names(&a), names(&b), "the same files");
    for (name, bytes) in &a {
        assert!(
            &b[name] == bytes,
            "{name} differs between the uninterrupted and the resumed run"
        );
    }
    assert!(
        !resumed.join("checkpoints").exists(),
        "a finished run deletes its checkpoints"
    );
}

/// The uninterrupted run.
fn reference() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = scratch("reference");
        finish(start(&dir));
        dir.join("run")
    })
}

/// A run stopped by SIGTERM after its third checkpoint: the checkpoint's bytes, the run's
/// exit output and its directory (not resumed).
fn stopped() -> &'static (Vec<u8>, Output, PathBuf) {
    static STOPPED: OnceLock<(Vec<u8>, Output, PathBuf)> = OnceLock::new();
    STOPPED.get_or_init(|| {
        let dir = scratch("sigterm");
        let run = dir.join("run");
        let mut child = start(&dir);
        wait_until(&mut child, "a third checkpoint", || {
            checkpoints(&run).first().is_some_and(|&s| s >= 3)
        });
        let status = Command::new("kill")
            .args(["-TERM", &child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
        let out = child.wait_with_output().unwrap();
        let newest = tabletdem::io::checkpoint::list(&run.join("checkpoints")).unwrap();
        let bytes = std::fs::read(&newest[0].1).unwrap();
        (bytes, out, run)
    })
}

/// Whether a run (its directory) has reached the point to kill it at.
type KillPoint = fn(&Path) -> bool;

#[test]
fn a_run_killed_at_several_points_and_resumed_writes_the_uninterrupted_outputs() {
    let reference = reference();
    // Early in the loading, late in the compaction (after ~20 checkpoints: unloading or
    // ejection), and in the disintegration (its first checkpoint writes swelling.csv).
    let points: [(&str, KillPoint); 3] = [
        ("first checkpoint", |run| !checkpoints(run).is_empty()),
        ("checkpoint 20", |run| {
            checkpoints(run).first().is_some_and(|&s| s >= 20)
        }),
        ("disintegration", |run| run.join("swelling.csv").exists()),
    ];
    for (k, (what, ready)) in points.iter().enumerate() {
        let dir = scratch(&format!("kill-{k}"));
        let run = dir.join("run");
        let mut child = start(&dir);
        wait_until(&mut child, what, || ready(&run));
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        assert!(
            !checkpoints(&run).is_empty(),
            "{what}: a checkpoint to resume"
        );
        if k == 1 {
            // Killed again in the disintegration while resuming, then resumed again.
            let mut again = resume(&run);
            wait_until(&mut again, "the resumed run's disintegration", || {
                run.join("swelling.csv").exists()
            });
            again.kill().unwrap();
            again.wait().unwrap();
        }
        finish(resume(&run));
        assert_same_outputs(reference, &run);
    }
}

#[test]
fn sigterm_writes_a_checkpoint_and_stops_and_resume_finishes_the_run() {
    let (_, out, run) = stopped();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(143), "{stderr}");
    assert!(
        stderr.contains("checkpoint written to") && stderr.contains("tabletdem resume"),
        "{stderr}"
    );
    // Resume from a copy, the original is the corruption tests' source.
    let copy = run.with_file_name("resumed");
    let _ = std::fs::remove_dir_all(&copy);
    let status = Command::new("cp")
        .arg("-r")
        .arg(run)
        .arg(&copy)
        .status()
        .unwrap();
    assert!(status.success());
    finish(resume(&copy.join("checkpoints")));
    assert_same_outputs(reference(), &copy);
}

/// The checkpoint with its payload changed by `change` and the checksum recomputed.
fn resealed(bytes: &[u8], change: impl FnOnce(&mut RunCheckpoint)) -> Vec<u8> {
    let mut ck: RunCheckpoint = decode(bytes, "fixture").unwrap();
    change(&mut ck);
    encode(&ck).unwrap()
}

fn with_payload(bytes: &[u8], payload: &[u8]) -> Vec<u8> {
    let mut out = bytes[..HEADER_BYTES].to_vec();
    out[12..20].copy_from_slice(&(payload.len() as u64).to_le_bytes());
    out[20..28].copy_from_slice(&fnv1a64(payload).to_le_bytes());
    out.extend_from_slice(payload);
    out
}

fn sim_of(ck: &mut RunCheckpoint) -> &mut tabletdem::engine::SimState {
    match &mut ck.stage {
        Stage::Compaction(c) => &mut c.sim,
        Stage::Disintegration(d) => &mut d.sim,
    }
}

#[test]
fn corrupted_truncated_and_foreign_checkpoints_are_refused_with_their_message() {
    let (good, _, _) = stopped();
    let n = good.len();
    let flip = |at: usize| {
        let mut b = good.clone();
        b[at] ^= 0x5a;
        b
    };
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("empty", Vec::new(), "shorter than the 28-byte header"),
        (
            "truncated-10",
            good[..10].to_vec(),
            "shorter than the 28-byte header",
        ),
        (
            "header-only",
            good[..HEADER_BYTES].to_vec(),
            "truncated or corrupted",
        ),
        (
            "truncated-half",
            good[..n / 2].to_vec(),
            "truncated or corrupted",
        ),
        (
            "truncated-1",
            good[..n - 1].to_vec(),
            "truncated or corrupted",
        ),
        (
            "appended",
            [good.as_slice(), b"xx"].concat(),
            "truncated or corrupted",
        ),
        (
            "flip-middle",
            flip(HEADER_BYTES + (n - HEADER_BYTES) / 2),
            "checksum",
        ),
        ("flip-last", flip(n - 1), "checksum"),
        ("flip-checksum", flip(22), "checksum"),
        ("flip-length", flip(13), "truncated or corrupted"),
        ("magic", flip(0), "not a tabletdem checkpoint"),
        (
            "version",
            {
                let mut b = good.clone();
                b[8..12].copy_from_slice(&1u32.to_le_bytes());
                b
            },
            "format version 1",
        ),
        (
            "garbage-payload",
            with_payload(good, &[0xff; 64]),
            "does not decode",
        ),
        (
            "short-payload",
            with_payload(good, &good[HEADER_BYTES..n - 100]),
            "does not decode",
        ),
        (
            "another-version",
            resealed(good, |ck| ck.tabletdem_version = "0.0.1".into()),
            "written by tabletdem 0.0.1",
        ),
        (
            "particle-count",
            resealed(good, |ck| ck.packing.particles += 1),
            "the run's packing has 151",
        ),
        (
            "array-length",
            resealed(good, |ck| {
                sim_of(ck).particles.vel.pop();
            }),
            "vel has 149 entries for 150 particles",
        ),
        (
            "partner",
            resealed(good, |ck| {
                sim_of(ck).neighbours.entries[0].partner = 9999;
            }),
            "names particle 9999",
        ),
        (
            "material",
            resealed(good, |ck| {
                sim_of(ck).particles.material[3] = 7;
            }),
            "particle 3 has material 7",
        ),
        (
            "nan-position",
            resealed(good, |ck| {
                sim_of(ck).particles.pos[5].x = f64::NAN;
            }),
            "particle 5 has a non-finite",
        ),
        (
            "bad-config",
            resealed(good, |ck| {
                ck.config_toml = ck.config_toml.replace("[die]", "[die]\nbogus = 1");
            }),
            "bogus",
        ),
    ];
    assert!(cases.len() >= 12);
    let dir = scratch("corrupt");
    for (name, bytes, message) in cases {
        let file = dir.join(format!("{name}.tdck"));
        std::fs::write(&file, &bytes).unwrap();
        let before = files(&dir);
        let out = finish_err(resume(&file));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains(message) && stderr.lines().count() == 1,
            "{name}: expected one line with {message:?}, got {stderr}"
        );
        assert_eq!(files(&dir), before, "{name}: nothing written");
    }
    // Nothing to resume.
    let out = finish_err(resume(&dir.join("absent")));
    assert!(String::from_utf8_lossy(&out.stderr).contains("nothing at that path"));
    let out = finish_err(resume(&dir));
    assert!(String::from_utf8_lossy(&out.stderr).contains("has none"));
}

fn finish_err(child: Child) -> Output {
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

#[test]
fn a_corrupted_newest_checkpoint_falls_back_to_the_one_before() {
    let (_, _, run) = stopped();
    let copy = run.with_file_name("fallback");
    let _ = std::fs::remove_dir_all(&copy);
    assert!(Command::new("cp")
        .arg("-r")
        .arg(run)
        .arg(&copy)
        .status()
        .unwrap()
        .success());
    let list = tabletdem::io::checkpoint::list(&copy.join("checkpoints")).unwrap();
    assert_eq!(list.len(), 2, "the last two are kept");
    let mut bytes = std::fs::read(&list[0].1).unwrap();
    let at = bytes.len() / 2;
    bytes[at] ^= 1;
    std::fs::write(&list[0].1, bytes).unwrap();
    let out = finish(resume(&copy));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("checksum") && stderr.contains("using the older"),
        "{stderr}"
    );
    assert_same_outputs(reference(), &copy);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    /// Random bytes, and a real checkpoint with bytes changed, cut or inserted (its
    /// checksum recomputed half the time, so the payload decoder and the state check see
    /// them): an error or a checked state, never a panic.
    #[test]
    fn the_checkpoint_reader_never_panics(
        random in proptest::collection::vec(any::<u8>(), 0..256),
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>(), 0u8..3), 1..6),
        reseal in any::<bool>(),
    ) {
        let _ = decode::<RunCheckpoint>(&random, "random");
        let (good, _, _) = stopped();
        let mut payload = good[HEADER_BYTES..].to_vec();
        for (at, byte, kind) in edits {
            let i = at.index(payload.len().max(1));
            match kind {
                0 if i < payload.len() => payload[i] = byte,
                1 => payload.truncate(i),
                _ => payload.insert(i.min(payload.len()), byte),
            }
        }
        let bytes = if reseal {
            with_payload(good, &payload)
        } else {
            [&good[..HEADER_BYTES], payload.as_slice()].concat()
        };
        if let Ok(ck) = decode::<RunCheckpoint>(&bytes, "mutated") {
            if let Ok(setup) = Config::from_toml(&ck.config_toml, "mutated").and_then(|c| c.validate()) {
                let _ = ck.check(&setup, "mutated");
            }
        }
    }
}

#[test]
fn a_blow_up_is_caught_at_the_first_output_with_the_offending_particle() {
    let mut setup = common::small_tablet(60, 0.2, 100.0);
    let (packing, _) =
        tabletdem::protocol::packing::generate_packing(&setup, &Device::Cpu, false).unwrap();
    // Past the time-step check (which refuses this dt): 20 critical time steps per step.
    setup.config.numerics.dt_s = 20.0 * setup.tc_s;
    setup.config.numerics.output_interval_s = 50.0 * setup.config.numerics.dt_s;
    let err = tabletdem::protocol::compaction::compact(&setup, packing, &Device::Cpu, false)
        .err()
        .expect("an unstable step blows up");
    let text = err.to_string();
    let every = (setup.config.numerics.output_interval_s / setup.config.numerics.dt_s).round();
    assert!(
        text.contains("blow-up") && text.contains("particle "),
        "{text}"
    );
    // "(step N, compaction PHASE)": caught by the first output (or the first event before it).
    let step: f64 = text
        .split("(step ")
        .nth(1)
        .and_then(|s| s.split(',').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("a step in {text}"));
    assert!(
        step <= every,
        "caught by the first output (step {every}): {text}"
    );
}

#[test]
fn a_gpu_compaction_killed_and_resumed_on_the_gpu_writes_the_uninterrupted_outputs() {
    if common::gpu().is_none() {
        return;
    }
    let compact = |dir: &Path| {
        Command::new(BIN)
            .arg("compact")
            .arg(dir.join("survivor.toml"))
            .args(["--quiet", "--backend", "gpu", "--output"])
            .arg(dir.join("run"))
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let reference = scratch("gpu-reference");
    finish(compact(&reference));
    let dir = scratch("gpu-killed");
    let run = dir.join("run");
    let mut child = compact(&dir);
    wait_until(&mut child, "checkpoint 8", || {
        checkpoints(&run).first().is_some_and(|&s| s >= 8)
    });
    child.kill().unwrap();
    child.wait().unwrap();
    finish(
        Command::new(BIN)
            .arg("resume")
            .arg(&run)
            .args(["--quiet", "--backend", "gpu"])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    // The GPU engine is deterministic and a resumed state is uploaded exactly as it was
    // downloaded: bit for bit here too.
    assert_same_outputs(&reference.join("run"), &run);
}

#[test]
fn a_lost_gpu_stops_the_run_cleanly_or_goes_on_on_the_cpu() {
    if common::gpu().is_none() {
        return;
    }
    // The reference run's packing, so that no GPU packing stage runs before the loss.
    let packing = reference().join("packing.csv");
    let compact = |dir: &Path, extra: &[&str]| {
        Command::new(BIN)
            .arg("compact")
            .arg(dir.join("survivor.toml"))
            .arg("--packing")
            .arg(&packing)
            .args(["--quiet", "--backend", "gpu", "--output"])
            .arg(dir.join("run"))
            .args(extra)
            // The device is destroyed at step 3000, after the checkpoints at outputs 2
            // and 4 (steps 400 and 800, …).
            .env("TABLETDEM_TEST_LOSE_GPU_AT_STEP", "3000")
            .output()
            .unwrap()
    };
    let dir = scratch("gpu-lost-stop");
    let out = compact(&dir, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("GPU device failed: device lost") && stderr.contains("--backend cpu"),
        "{stderr}"
    );
    assert!(
        !checkpoints(&dir.join("run")).is_empty(),
        "the last good checkpoints are kept"
    );
    let dir = scratch("gpu-lost-cpu");
    let out = compact(&dir, &["--gpu-loss", "cpu"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("going on from the last checkpoint on the CPU"),
        "{stderr}"
    );
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("run/summary.json")).unwrap()).unwrap();
    assert!(summary["compaction"]["after_ejection"]["porosity"].is_number());
}

#[test]
fn a_checkpoint_of_another_run_is_refused_naming_what_differs() {
    let (good, _, run) = stopped();
    let dir = scratch("foreign");
    // Another run's directory: its identity and config differ from the checkpoint's run.
    let other = dir.join("other");
    std::fs::create_dir_all(other.join("checkpoints")).unwrap();
    let id = std::fs::read_to_string(run.join("run.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&id).unwrap();
    assert_eq!(v["particles"], 150, "{id}");
    v["seed"] = 7.into();
    v["particles"] = 200.into();
    v["config_hash"] = "0000000000000000".into();
    std::fs::write(other.join("run.json"), v.to_string()).unwrap();
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(config.contains("target_pressure_mpa = 105"), "{config}");
    std::fs::write(
        other.join("config.toml"),
        config.replace("target_pressure_mpa = 105", "target_pressure_mpa = 90"),
    )
    .unwrap();
    std::fs::write(other.join("checkpoints/checkpoint-000003.tdck"), good).unwrap();
    let before = files(&other);
    let out = finish_err(resume(&other));
    let stderr = String::from_utf8_lossy(&out.stderr);
    for want in [
        "is of another run",
        "150 particles (the run directory's: 200)",
        "seed 1 (the run directory's: 7)",
        "compaction.target_pressure_mpa",
    ] {
        assert!(stderr.contains(want), "{want:?} in {stderr}");
    }
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert_eq!(files(&other), before, "nothing written");
    // A run directory that says nothing of its run is no place to resume in.
    std::fs::remove_file(other.join("run.json")).unwrap();
    let out = finish_err(resume(&other));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("run.json") && stderr.contains("the run directory that wrote it"),
        "{stderr}"
    );
    // Every checkpoint damaged: each one is named.
    let damaged = dir.join("damaged/checkpoints");
    std::fs::create_dir_all(&damaged).unwrap();
    std::fs::write(damaged.join("checkpoint-000001.tdck"), b"short").unwrap();
    std::fs::write(
        damaged.join("checkpoint-000002.tdck"),
        &good[..good.len() / 2],
    )
    .unwrap();
    let out = finish_err(resume(&dir.join("damaged")));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("none of its 2 checkpoints reads")
            && stderr.contains("checkpoint-000001.tdck")
            && stderr.contains("checkpoint-000002.tdck"),
        "{stderr}"
    );
}

/// Seconds between the signal and the end, as the stopped process reports them.
fn seconds_after_the_signal(stderr: &str) -> f64 {
    stderr
        .split(" s after the signal")
        .next()
        .and_then(|head| head.rsplit('(').next())
        .and_then(|x| x.parse().ok())
        .unwrap_or_else(|| panic!("no delay reported: {stderr}"))
}

/// SIGTERM in each stage — the process sends it to itself as the stage starts
/// (`TABLETDEM_TEST_SIGNAL_AT`) — ends the process with 143 within 2 s of the signal; a
/// stage that reaches an output within the grace checkpoints there, and `resume` then
/// gives the uninterrupted run's outputs; the packing (no output directory yet) and the
/// analysis leave nothing behind.
#[test]
fn sigterm_in_every_stage_stops_within_two_seconds_and_resumes_to_the_same_outputs() {
    for stage in ["packing", "compaction", "ejection", "disintegration"] {
        let dir = scratch(&format!("signal-{stage}"));
        let run = dir.join("run");
        let out = run_hooked(&dir, "TABLETDEM_TEST_SIGNAL_AT", stage, &[]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(143), "{stage}: {stderr}");
        let after = seconds_after_the_signal(&stderr);
        assert!(after < 2.0, "{stage}: {after} s: {stderr}");
        if stage == "packing" {
            assert!(!run.exists(), "{stage}: nothing written");
            assert!(
                stderr.contains("no checkpoint to continue from"),
                "{stderr}"
            );
            continue;
        }
        assert!(
            stderr.contains("checkpoint written to"),
            "{stage}: {stderr}"
        );
        finish(resume(&run));
        assert_same_outputs(reference(), &run);
    }
    // The pore analysis of a finished run: stopped, no analysis directory written.
    let dir = scratch("signal-analysis");
    let out = Command::new(BIN)
        .arg("analyze")
        .arg(reference())
        .args(["--backend", "cpu", "--output"])
        .arg(dir.join("analysis"))
        .env("TABLETDEM_TEST_SIGNAL_AT", "analysis")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(143), "analysis: {stderr}");
    assert!(seconds_after_the_signal(&stderr) < 2.0, "{stderr}");
    assert!(!dir.join("analysis").exists(), "nothing written");
}

/// SIGINT exits with 130, the shells' 128 + 2 (SIGTERM: 143, above).
#[test]
fn sigint_exits_with_130() {
    let dir = scratch("sigint");
    let run = dir.join("run");
    let mut child = start(&dir);
    wait_until(&mut child, "a checkpoint", || !checkpoints(&run).is_empty());
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    assert!(stderr.contains("SIGINT"), "{stderr}");
}

/// Temporary files under `dir` (`.NAME.tmp-PID`), by path.
fn temps(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries {
            let path = e.unwrap().path();
            if path.is_dir() {
                out.extend(temps(&path));
            } else if path.display().to_string().contains(".tmp-") {
                out.push(path.display().to_string());
            }
        }
    }
    out
}

/// A full disk (the writer hook `TABLETDEM_TEST_DISK_BYTES`: the process gets that many
/// bytes in all) at every point of a run — the packing file, the first compaction
/// checkpoint, later outputs — fails the run naming the file, and leaves no temporary file.
#[test]
fn a_full_disk_fails_the_run_and_leaves_no_temporary_file() {
    for bytes in [100u64, 30_000, 300_000, 3_000_000] {
        let dir = scratch(&format!("disk-{bytes}"));
        let run = dir.join("run");
        let out = run_hooked(&dir, "TABLETDEM_TEST_DISK_BYTES", &bytes.to_string(), &[]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bytes} bytes: {stderr}");
        assert!(stderr.contains("No space left"), "{bytes} bytes: {stderr}");
        assert!(temps(&run).is_empty(), "{bytes} bytes: {:?}", temps(&run));
    }
}

/// A run started with `--force` over a stopped run's directory starts its checkpoints
/// afresh (the old ones would outnumber its own and be resumed instead), and `resume .`
/// from inside `checkpoints/` finds the run directory above.
#[test]
fn a_forced_run_over_a_stopped_one_resumes_its_own_checkpoint() {
    let dir = scratch("forced");
    let run = dir.join("run");
    let stopped_in = |stage: &str, force: bool| {
        let extra: &[&str] = if force { &["--force"] } else { &[] };
        let out = run_hooked(&dir, "TABLETDEM_TEST_SIGNAL_AT", stage, extra);
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        assert_eq!(out.status.code(), Some(143), "{stage}: {stderr}");
        stderr
    };
    // Stopped late: its checkpoints are numbered high.
    stopped_in("disintegration", false);
    let late = checkpoints(&run);
    assert!(late.first().is_some_and(|&s| s > 2), "{late:?}");
    // Run again over it, stopped early: only its own first checkpoint is there.
    let stderr = stopped_in("compaction", true);
    assert_eq!(checkpoints(&run), vec![1], "{stderr}");
    finish(
        Command::new(BIN)
            .args(["resume", ".", "--quiet", "--backend", "cpu"])
            .current_dir(run.join("checkpoints"))
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    assert_same_outputs(reference(), &run);
}
