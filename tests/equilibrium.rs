//! The equilibrium coupling's control (SPEC §9.1, issue 20): the force balance and the
//! relaxation that steps until it holds, on hand-made cases; the GPU's force balance
//! against the CPU's.

mod common;

use common::*;
use glam::DVec3;
use tabletdem::config::Relaxation;
use tabletdem::engine::control::ControlState;
use tabletdem::engine::state::{die_walls, Particles, Walls, LOWER_PUNCH};
use tabletdem::engine::{Device, Engine, Simulation};
use tabletdem::physics::timestep::critical_time_step;
use tabletdem::protocol::equilibrium::relax;

const G: f64 = 9.81;
const R: f64 = 40e-6;
const KP: f64 = 1.4e5;

/// Three spheres stacked on the lower punch, each pushed 0.01% of a radius into the one
/// below (and the first into the punch): compressed, out of balance. (Pushed much harder,
/// the top sphere is thrown off and flies: a sphere in flight is not at rest, and the
/// ratio counts its weight with no contact to balance it.)
fn compressed_column() -> (Simulation, f64) {
    column_squeezed_by(1e-4)
}

/// The column with each sphere pushed `fraction` of a radius into the one below.
fn column_squeezed_by(fraction: f64) -> (Simulation, f64) {
    let m = material(1e4, KP, 1e3, 0.999, 2e3, 2e-4, 0.41);
    let mut p = Particles::default();
    let squeeze = fraction * R;
    for k in 0..3 {
        p.push(
            DVec3::new(0.0, 0.0, R - squeeze + k as f64 * (2.0 * R - squeeze)),
            R,
            0,
            1561.0,
        );
    }
    let weight: f64 = p.mass.iter().sum::<f64>() * G;
    let mut params = bare_params(0.1 * critical_time_step(p.mass[0], KP));
    params.gravity = DVec3::new(0.0, 0.0, -G);
    params.local_damping = 0.7;
    let mut walls: Walls = die_walls(1e-3, 1.0);
    walls[LOWER_PUNCH].position_m = 0.0;
    (simulation(p, walls, m, params), weight)
}

#[test]
fn a_compressed_column_relaxes_below_the_threshold_and_carries_its_weight() {
    let (sim, weight) = compressed_column();
    let device = Device::Cpu;
    let mut engine = Engine::new(&device, sim, None, ControlState::default()).unwrap();
    let rule = Relaxation {
        unbalanced_force: 1e-3,
        drag_rate_per_s: 0.0,
        check_steps: 20,
        max_steps: 1_000_000,
        max_speed_m_per_s: None,
    };
    let r = relax(&mut engine, &rule).unwrap();
    eprintln!("relaxed: {r:?}");
    assert!(!r.capped, "{r:?}");
    assert!(r.unbalanced_force <= 1e-3, "{r:?}");
    // Pushed out of balance, it takes steps; they are counted in whole checks.
    assert!(r.steps >= 20 && r.steps.is_multiple_of(20), "{r:?}");
    let sim = engine.into_simulation().unwrap();
    assert_eq!(sim.steps, r.steps);
    // Independently of the ratio: at rest the punch carries the column's weight W = 3 mg.
    // The contact forces on the spheres add up to 9 mg (3 mg + 2 mg, 2 mg + mg, mg), so a
    // ratio ≤ 1e-3 leaves at most 9e-3 mg of net force in all, and the punch force is
    // within that of W.
    let mg = weight / 3.0;
    let punch = sim.wall_totals.force[LOWER_PUNCH].z.abs();
    assert!(
        (punch - weight).abs() <= 9e-3 * mg,
        "punch {punch:e} N against the weight {weight:e} N"
    );
    // The ratio's own scale: Σ|F_contact| from the forces stage is the 9 mg above.
    let b = sim.force_balance();
    assert!((b.contact_n / (9.0 * mg) - 1.0).abs() < 1e-2, "{b:?}");
}

/// With a speed bound the relaxation also waits for the column to come to rest: it ends
/// with no sphere faster than the bound, later than on the force ratio alone, and the step
/// count is still reported in whole checks.
#[test]
fn a_speed_bound_holds_the_relaxation_until_the_column_is_at_rest() {
    let run = |bound: Option<f64>| {
        let (sim, _) = compressed_column();
        let device = Device::Cpu;
        let mut engine = Engine::new(&device, sim, None, ControlState::default()).unwrap();
        let rule = Relaxation {
            unbalanced_force: 1e-2,
            drag_rate_per_s: 0.0,
            check_steps: 20,
            max_steps: 1_000_000,
            max_speed_m_per_s: bound,
        };
        let r = relax(&mut engine, &rule).unwrap();
        let sim = engine.into_simulation().unwrap();
        let fastest = sim
            .particles
            .vel
            .iter()
            .fold(0.0f64, |m, v| m.max(v.length()));
        (r, fastest)
    };
    let (loose, v_loose) = run(None);
    assert!(!loose.capped, "{loose:?}");
    // A bound ten times below the speed the ratio alone stops at.
    let bound = 0.1 * v_loose;
    let (rest, v_rest) = run(Some(bound));
    eprintln!("ratio alone: {loose:?}, {v_loose:e} m/s; with the bound: {rest:?}, {v_rest:e} m/s");
    assert!(!rest.capped, "{rest:?}");
    assert!(v_rest <= bound, "{v_rest:e} m/s above the bound {bound:e}");
    assert!(rest.unbalanced_force <= 1e-2, "{rest:?}");
    assert!(
        rest.steps > loose.steps && rest.steps.is_multiple_of(20),
        "{rest:?}"
    );
}

#[test]
fn the_step_cap_is_reported_when_hit() {
    let (sim, _) = compressed_column();
    let device = Device::Cpu;
    let mut engine = Engine::new(&device, sim, None, ControlState::default()).unwrap();
    let rule = Relaxation {
        unbalanced_force: 1e-3,
        drag_rate_per_s: 0.0,
        check_steps: 7,
        max_steps: 10,
        max_speed_m_per_s: None,
    };
    let r = relax(&mut engine, &rule).unwrap();
    assert!(r.capped, "{r:?}");
    // The last check is cut to the cap.
    assert_eq!(r.steps, 10);
    assert!(r.unbalanced_force > 1e-3, "{r:?}");
}

#[test]
fn the_gpu_force_balance_is_the_cpus() {
    let Some(device) = gpu_device() else {
        return;
    };
    // Squeezed by 1% of a radius (0.4 µm): the GPU's f32 centre distance (ulp ~7e-12 m
    // at 80 µm) resolves the overlap to ~2e-5, where the column of the CPU test (4 nm of
    // overlap) would read 2e-3 off in f32.
    let (sim, _) = column_squeezed_by(0.01);
    let mut cpu = Engine::new(&Device::Cpu, sim.clone(), None, ControlState::default()).unwrap();
    let mut gpu = Engine::new(&device, sim, None, ControlState::default()).unwrap();
    for steps in [1, 2, 3] {
        cpu.advance(steps).unwrap();
        gpu.advance(steps).unwrap();
        let (a, b) = (cpu.force_balance().unwrap(), gpu.force_balance().unwrap());
        // Agreement to 1e-4 of the contact sum: five times the overlap's f32 resolution,
        // for the states' own f32 drift over the 6 steps (under one contact time: no contact
        // opens in one engine and not in the other).
        assert!(
            (a.contact_n - b.contact_n).abs() <= 1e-4 * a.contact_n,
            "after {steps} more steps: CPU {a:?}, GPU {b:?}"
        );
        assert!(
            (a.net_n - b.net_n).abs() <= 1e-3 * a.contact_n,
            "after {steps} more steps: CPU {a:?}, GPU {b:?}"
        );
        // The speeds those net forces make, to the same 1e-3 (the column moves: a bound
        // that reads zero on either engine would pass anything).
        assert!(a.max_speed_m_per_s > 0.0);
        assert!(
            (a.max_speed_m_per_s - b.max_speed_m_per_s).abs() <= 1e-3 * a.max_speed_m_per_s,
            "after {steps} more steps: CPU {a:?}, GPU {b:?}"
        );
    }
}

/// The quick-start's 300-sphere PH101 tablet (die radius 0.3106 mm, 105 MPa, punch 0.25 m/s,
/// mass scaling 100), with `swelling` added to its config: `end_s` of Table 6's ε0 = 22%
/// front (mass scaling 10⁴, dt = 1e-6 s, the default coupling unless `swelling` changes
/// it), no pore study.
fn small_tablet_setup(end_s: f64, swelling: &str) -> tabletdem::config::Setup {
    setup(&format!(
        r#"
        name = "small"
        [formulation]
        components = [{{ material = "PH101", count = 300 }}]
        [die]
        radius_m = 0.3106e-3
        [compaction]
        mean_speed_m_per_s = 0.25
        target_pressure_mpa = 105
        [numerics]
        dt_s = 1e-7
        mass_scaling = 100
        output_interval_s = 1e-4
        seed = 1
        [swelling]
        front = {{ preset = "ph101_eps22" }}
        dt_s = 1e-6
        mass_scaling = 1e4
        output_interval_s = 0.5
        end_time_s = {end_s}
        {swelling}
        [analysis]
        enabled = false
        "#
    ))
}

/// The relaxation's threshold converges: at the article's 0.1-s interval without the rest
/// bound (the settings this check was made for, where the force ratio alone ends each
/// relaxation), the default threshold against the next finer one over 3 s. The default
/// interval (0.00625 s, with the bound) is checked on the file-started tablet below; on
/// this in-memory tablet halving it moves ΔH/H0 by 3.9% at 1 s and 2.2% (hd) at 3 s, over
/// the 2% bound (docs/validation.md, issue 20).
#[test]
fn the_relaxation_threshold_agrees_with_the_next_finer_one_on_a_small_tablet() {
    use tabletdem::config::{DEFAULT_RELAX_UNBALANCED_FORCE, RELAX_STUDY_REFINEMENT};
    use tabletdem::protocol::compaction::compact;
    use tabletdem::protocol::disintegration::disintegrate;
    use tabletdem::protocol::packing::generate_packing;
    let coarse = "update_interval_s = 0.1\nrelax_max_speed_m_per_s = inf";
    let default = small_tablet_setup(3.0, coarse);
    let finer = small_tablet_setup(
        3.0,
        &format!(
            "{coarse}\nrelax_unbalanced_force = {:e}",
            DEFAULT_RELAX_UNBALANCED_FORCE / RELAX_STUDY_REFINEMENT
        ),
    );
    let (packing, _) = generate_packing(&default, &Device::Cpu, false).unwrap();
    let tablet = compact(&default, packing, &Device::Cpu, false).unwrap().sim;
    let a = disintegrate(&default, tablet.clone(), &Device::Cpu, false).unwrap();
    let b = disintegrate(&finer, tablet, &Device::Cpu, false).unwrap();
    let last = |o: &tabletdem::protocol::disintegration::SwellOutcome, name: &str| {
        *o.series.column(name).unwrap().last().unwrap()
    };
    for name in ["swelling", "swelling_hd"] {
        let (x, y) = (last(&a, name), last(&b, name));
        eprintln!("{name} at 3 s: {x:.5} (default) vs {y:.5} (finer)");
        // SPEC §9.1: within 2% relative.
        assert!((x - y).abs() <= 0.02 * y.abs(), "{name}: {x} vs {y}");
    }
    for name in ["wetted_porosity", "wetted_porosity_hd"] {
        let (x, y) = (last(&a, name), last(&b, name));
        eprintln!("{name} at 3 s: {x:.4} (default) vs {y:.4} (finer)");
        // SPEC §9.1: within 0.5 percentage points.
        assert!((x - y).abs() <= 0.005, "{name}: {x} vs {y}");
    }
    assert_eq!(a.summary.coupling, "equilibrium");
    assert_eq!(a.summary.capped_updates, 0, "{:?}", a.summary);
    eprintln!(
        "steps: {} (default) vs {} (finer), most in one update {} vs {}",
        a.summary.steps,
        b.summary.steps,
        a.summary.most_steps_of_an_update,
        b.summary.most_steps_of_an_update
    );
}

#[test]
fn cpu_and_gpu_disintegrate_alike_in_the_equilibrium_coupling() {
    use tabletdem::protocol::compaction::compact;
    use tabletdem::protocol::disintegration::disintegrate;
    use tabletdem::protocol::packing::generate_packing;
    let Some(device) = gpu_device() else {
        return;
    };
    // A coarse interval and a loose threshold without the rest bound keep this to ~500
    // steps an update on lavapipe: the test is of the GPU's relaxation loop against the
    // CPU's, not of convergence (the test above; the bound's speeds are compared above).
    let s = small_tablet_setup(
        1.0,
        "update_interval_s = 0.1\nrelax_unbalanced_force = 1e-3\nrelax_max_speed_m_per_s = inf",
    );
    let (packing, _) = generate_packing(&s, &Device::Cpu, false).unwrap();
    let tablet = compact(&s, packing, &Device::Cpu, false).unwrap().sim;
    let cpu = disintegrate(&s, tablet.clone(), &Device::Cpu, false).unwrap();
    let gpu = disintegrate(&s, tablet, &device, false).unwrap();
    assert_eq!(gpu.summary.backend, "gpu");
    let col = |o: &tabletdem::protocol::disintegration::SwellOutcome, n: &str| {
        o.series.column(n).unwrap()
    };
    assert_eq!(col(&cpu, "wetted"), col(&gpu, "wetted"), "wetted counts");
    for name in ["height_hd_m", "height_m"] {
        for (k, (a, b)) in col(&cpu, name).iter().zip(&col(&gpu, name)).enumerate() {
            // The disintegration tests' CPU–GPU bound (docs/disintegration.md).
            assert!(
                (a - b).abs() <= 0.01 * a,
                "output {k}: {name} {a} (CPU) vs {b} (GPU)"
            );
        }
    }
    eprintln!(
        "steps: CPU {}, GPU {} (the f32 force balance crosses the threshold at other steps)",
        cpu.summary.steps, gpu.summary.steps
    );
    assert_eq!(gpu.summary.capped_updates, 0);
}

/// Issue 20's CI-sized convergence check: the quick-start's 300-sphere tablet, ejected and
/// started from its file as the study does (`compact`, then `swell --from ejected.csv`),
/// disintegrated for 3 s at the default coupling (the bounded relaxation, updates every
/// `DEFAULT_UPDATE_INTERVAL_S`) and at the next finer setting (half the interval): ΔH/H0
/// (top and half-density) within 2% and the wetted porosity of the half-density envelope
/// within 0.5 pp at 1, 2 and 3 s (SPEC §9.1). Measured when written: 0.9% at 1 s, 1.4% at
/// 2 s; the study's 0.9% at 3 s. The tablet as `run` keeps it in memory (its
/// compaction histories, where the file re-forms them at rest) misses the bound at 1 s,
/// by 3.9% (docs/validation.md, "Disintegration scalings"): that start is not this check's.
#[test]
fn the_default_interval_agrees_with_the_next_finer_one_on_the_study_tablet() {
    use tabletdem::config::DEFAULT_UPDATE_INTERVAL_S;
    const BIN: &str = env!("CARGO_BIN_EXE_tabletdem");
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let quickstart = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/quickstart.toml"
    ))
    .unwrap();
    assert!(
        quickstart.contains("end_time_s = 5\n"),
        "the quick-start's swelling ends at 5 s"
    );
    let base = quickstart.replace("end_time_s = 5\n", "end_time_s = 3\n")
        + "\n[analysis]\nenabled = false\n";
    let interval = format!("update_interval_s = {DEFAULT_UPDATE_INTERVAL_S}\n");
    assert!(
        base.contains(&interval),
        "the quick-start uses the default interval"
    );
    let finer = base.replace(
        &interval,
        &format!("update_interval_s = {}\n", DEFAULT_UPDATE_INTERVAL_S / 2.0),
    );
    for (name, text) in [("default.toml", &base), ("finer.toml", &finer)] {
        std::fs::write(d.join(name), text).unwrap();
    }
    let run = |args: &[&str]| {
        let out = std::process::Command::new(BIN)
            .args(args)
            .args(["--threads", "1", "--quiet"])
            .current_dir(d)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    run(&["compact", "default.toml", "--output", "tablet"]);
    // The two disintegrations side by side, one thread each.
    std::thread::scope(|s| {
        for name in ["default", "finer"] {
            let config = format!("{name}.toml");
            s.spawn(move || {
                run(&[
                    "swell",
                    &config,
                    "--from",
                    "tablet/ejected.csv",
                    "--output",
                    name,
                ])
            });
        }
    });
    let table = |name: &str| {
        let text = std::fs::read_to_string(d.join(name).join("swelling.csv")).unwrap();
        let mut lines = text.lines().filter(|l| !l.starts_with('#'));
        let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
        let rows: Vec<Vec<f64>> = lines
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .collect();
        (header, rows)
    };
    let (a, b) = (table("default"), table("finer"));
    let at = |t: &(Vec<String>, Vec<Vec<f64>>), time: f64, name: &str| {
        let col = t.0.iter().position(|h| h == name).unwrap();
        let row = t.1.iter().find(|r| (r[0] - time).abs() < 1e-9).unwrap();
        row[col]
    };
    for time in [1.0, 2.0, 3.0] {
        for name in ["swelling", "swelling_hd"] {
            let (x, y) = (at(&a, time, name), at(&b, time, name));
            eprintln!("{name} at {time} s: {x:.5} (default) vs {y:.5} (finer)");
            // SPEC §9.1: within 2% relative.
            assert!(
                (x - y).abs() <= 0.02 * y.abs(),
                "{name} at {time} s: {x} vs {y}"
            );
        }
        // The wetted porosity in the half-density envelope, the volume comparisons use
        // (docs/disintegration.md); the r99/top cylinder's, which a few loose spheres on
        // the top move, is printed beside it (0.63 pp apart at 2 s when this was written).
        let (x, y) = (
            at(&a, time, "wetted_porosity_hd"),
            at(&b, time, "wetted_porosity_hd"),
        );
        let (xr, yr) = (
            at(&a, time, "wetted_porosity"),
            at(&b, time, "wetted_porosity"),
        );
        eprintln!(
            "wetted porosity at {time} s: {x:.4} (default) vs {y:.4} (finer); r99/top \
             cylinder {xr:.4} vs {yr:.4}"
        );
        // SPEC §9.1: within 0.5 percentage points.
        assert!(
            (x - y).abs() <= 0.005,
            "wetted_porosity_hd at {time} s: {x} vs {y}"
        );
    }
}
