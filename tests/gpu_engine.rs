//! The whole GPU engine against the CPU reference (SPEC §11): the bin and neighbours stages
//! rebuild the same list with the same histories and grow it when full; a whole compaction
//! on both backends gives the same curves; two GPU runs are bitwise identical; a list split
//! into chunks (small bindings) gives the same run bit for bit; a GPU step runs the stages
//! of the one stage list in its order.

mod common;

use std::collections::BTreeSet;

use tabletdem::engine::control::ControlState;
use tabletdem::engine::gpu::simulation::{round_to_gpu_state, GpuSimulation};
use tabletdem::engine::stages::STEP;
use tabletdem::engine::state::NeighbourList;
use tabletdem::engine::{Device, Simulation};
use tabletdem::protocol::compaction::{compact, CompactionOutcome};
use tabletdem::protocol::packing::generate_packing;

/// Pairs (i < j) of a neighbour list.
fn pairs(sim: &Simulation) -> BTreeSet<(u32, u32)> {
    let nl = &sim.neighbours;
    (0..sim.particles.len())
        .flat_map(|i| nl.of(i).iter().map(move |e| (i as u32, e.partner)))
        .filter(|(i, j)| i < j)
        .collect()
}

#[test]
fn gpu_rebuild_gives_the_cpu_list_with_histories_and_grows_when_full() {
    let Some(gpu) = common::gpu() else { return };
    let s = common::small_tablet(1500, 0.5, 100.0);
    let (packing, _) = generate_packing(&s, &Device::Cpu, false).unwrap();
    let die = tabletdem::engine::state::die_walls(s.config.die.radius_m, 1.0);
    let params = tabletdem::protocol::sim_params(&s, 1e-5);
    let mut sim = Simulation::new(packing, die, s.pairs.clone(), params);
    // Some steps so that the contacts carry non-trivial histories.
    for _ in 0..200 {
        sim.step();
    }
    round_to_gpu_state(&mut sim);
    let before = sim.clone();
    // From no list at all, with the smallest buffers allowed: the rebuild overflows them
    // and must grow them.
    let mut bare = sim.clone();
    bare.neighbours = NeighbourList::default();
    let mut g = GpuSimulation::upload(&gpu, &bare, None, &ControlState::default()).unwrap();
    g.resize_list(&gpu, sim.particles.len() as u32 + 1).unwrap();
    let small = g.list_capacity();
    g.rebuild(&gpu).unwrap();
    let grown = g.read_list(&gpu).unwrap();
    assert!(
        g.list_capacity() > small && g.list_capacity() as usize >= grown.entries.len(),
        "capacity {small} → {}",
        g.list_capacity()
    );
    // From the CPU's list: the GPU rebuild carries its histories over.
    let mut g = GpuSimulation::upload(&gpu, &before, None, &ControlState::default()).unwrap();
    // Both engines follow the one stage list: a GPU step dispatches STEP's stages in order.
    let mut order = g.step_stages();
    order.dedup();
    assert_eq!(order, STEP.map(|s| s.name()).to_vec());
    g.rebuild(&gpu).unwrap();
    let list = g.read_list(&gpu).unwrap();
    assert_eq!(
        grown.entries.iter().map(|e| e.partner).collect::<Vec<_>>(),
        list.entries.iter().map(|e| e.partner).collect::<Vec<_>>(),
        "the grown list has the same pairs"
    );
    // The CPU rebuild from the same positions, carrying the same histories.
    sim.rebuild();
    let mut gpu_sim = sim.clone();
    gpu_sim.neighbours = list;
    let (want, got) = (pairs(&sim), pairs(&gpu_sim));
    // Only pairs within f32 rounding of the reach ri + rj + skin may differ (the GPU
    // measures the distance in f32 from double-single positions).
    let p = &sim.particles;
    for &(i, j) in want.symmetric_difference(&got) {
        let (i, j) = (i as usize, j as usize);
        let reach = p.radius[i] + p.radius[j] + sim.params.skin_m;
        let d = (p.pos[i] - p.pos[j]).length();
        assert!(
            (d - reach).abs() <= 1e-6 * reach,
            "pair ({i}, {j}) differs: distance {d:e}, reach {reach:e}"
        );
    }
    assert!(
        want.len() > 2 * p.len(),
        "{} pairs: a packed state",
        want.len()
    );
    // Lists sorted by partner, both directions stored, histories carried over exactly.
    let mut carried = 0;
    for i in 0..p.len() {
        let row = gpu_sim.neighbours.of(i);
        assert!(row.windows(2).all(|w| w[0].partner < w[1].partner));
        for e in row {
            let j = e.partner as usize;
            assert!(gpu_sim
                .neighbours
                .of(j)
                .iter()
                .any(|b| b.partner as usize == i));
            if let Some(c) = sim.neighbours.of(i).iter().find(|c| c.partner == e.partner) {
                assert_eq!(c.history, e.history, "history of ({i}, {j})");
                carried += c.history.active as usize;
            }
        }
    }
    assert!(carried > p.len(), "{carried} contacts carried over");
    assert_eq!(gpu_sim.neighbours.ref_pos, sim.particles.pos);
}

fn porosity_by_step(o: &CompactionOutcome, dt: f64, every: u64) -> Vec<(u64, f64, f64)> {
    let t = o.series.column("t_s").unwrap();
    let phi = o.series.column("porosity").unwrap();
    let pressure = o.series.column("pressure_mpa").unwrap();
    (0..t.len())
        .map(|k| ((t[k] / dt).round() as u64, phi[k], pressure[k]))
        .filter(|(step, _, _)| step % every == 0)
        .collect()
}

#[test]
fn whole_compaction_on_the_gpu_matches_the_cpu() {
    let Some(device) = common::gpu_device() else {
        return;
    };
    // 2,000 PH101 spheres; mass scaling 1e4 and dt = 1e-6 s keep the run to 5,700 steps.
    // The planned stroke is the one this test was made with (0.5 × the dense height; the
    // default is now 0.3): this tablet is not quasi-static (mass scaling 1e4), and with the
    // longer default stroke the punch turns faster, the ejected tablet expands faster, and
    // the f32 and f64 trajectories drift apart during ejection to 0.0055 in porosity by the
    // end — over the 0.005 of the parity bound, while loading agrees to 1e-4. The bound
    // is the GPU issue's; the scenario is kept rather than the bound moved.
    let s = common::setup(
        &common::fast_tablet_toml(r#"{ material = "PH101", count = 2000 }"#, 0.585e-3, "", "")
            .replace(
                "target_pressure_mpa = 100",
                "target_pressure_mpa = 100\n        stroke_end_over_dense_height = 0.5",
            ),
    );
    let (packing, _) = generate_packing(&s, &Device::Cpu, false).unwrap();
    let cpu = compact(&s, packing.clone(), &Device::Cpu, false).unwrap();
    let gpu = compact(&s, packing, &device, false).unwrap();
    assert_eq!(gpu.summary.backend, "gpu");
    let every = (s.config.numerics.output_interval_s / s.config.numerics.dt_s).round() as u64;
    let (a, b) = (
        porosity_by_step(&cpu, s.config.numerics.dt_s, every),
        porosity_by_step(&gpu, s.config.numerics.dt_s, every),
    );
    let common_steps: Vec<_> = a
        .iter()
        .filter_map(|x| b.iter().find(|y| y.0 == x.0).map(|y| (x, y)))
        .collect();
    assert!(
        common_steps.len() + 2 >= a.len().max(b.len()),
        "output times differ"
    );
    let mut worst = 0.0f64;
    for (x, y) in &common_steps {
        worst = worst.max((x.1 - y.1).abs());
        assert!(
            (x.1 - y.1).abs() <= 0.005,
            "step {}: porosity {} (CPU) vs {} (GPU)",
            x.0,
            x.1,
            y.1
        );
    }
    let (pc, pg) = (cpu.summary.peak_pressure_mpa, gpu.summary.peak_pressure_mpa);
    eprintln!(
        "{} output times, largest porosity difference {worst:.4}; peak {pc:.3} vs {pg:.3} MPa",
        common_steps.len()
    );
    assert!(
        (pc - pg).abs() <= 0.01 * pc,
        "peak pressure {pc} vs {pg} MPa"
    );
    for (label, x, y) in [
        ("at peak", &cpu.summary.at_peak, &gpu.summary.at_peak),
        (
            "after unloading",
            &cpu.summary.after_unloading,
            &gpu.summary.after_unloading,
        ),
        (
            "after ejection",
            &cpu.summary.after_ejection,
            &gpu.summary.after_ejection,
        ),
    ] {
        assert!(
            (x.porosity - y.porosity).abs() <= 0.005,
            "porosity {label}: {} vs {}",
            x.porosity,
            y.porosity
        );
        // The half-density envelope: the comparisons' volume (docs/compaction.md), held to
        // the same bound.
        let (hx, hy) = (x.half_density.unwrap(), y.half_density.unwrap());
        eprintln!(
            "{label}: porosity {:.4} vs {:.4} (r99/top), {:.4} vs {:.4} (half density)",
            x.porosity, y.porosity, hx.porosity, hy.porosity
        );
        assert!(
            (hx.porosity - hy.porosity).abs() <= 0.005,
            "half-density porosity {label}: {} vs {}",
            hx.porosity,
            hy.porosity
        );
    }
}

#[test]
fn two_gpu_runs_are_bitwise_identical() {
    let Some(device) = common::gpu_device() else {
        return;
    };
    let s = common::setup(&common::fast_tablet_toml(
        r#"{ material = "PH101", count = 300 }, { material = "CCS", count = 60 }"#,
        0.3e-3,
        "",
        "",
    ));
    let (packing, _) = generate_packing(&s, &Device::Cpu, false).unwrap();
    let a = compact(&s, packing.clone(), &device, false).unwrap();
    let b = compact(&s, packing, &device, false).unwrap();
    assert!(a.series.column("t_s").unwrap().len() > 20);
    for name in [
        "t_s",
        "porosity",
        "pressure_mpa",
        "kinetic_energy_j",
        "contacts",
    ] {
        let (x, y) = (
            a.series.column(name).unwrap(),
            b.series.column(name).unwrap(),
        );
        assert!(
            x.iter().zip(&y).all(|(p, q)| p.to_bits() == q.to_bits()) && x.len() == y.len(),
            "column {name} differs"
        );
    }
    assert_eq!(a.sim.particles.pos, b.sim.particles.pos);
    assert_eq!(a.sim.particles.vel, b.sim.particles.vel);
    assert_eq!(a.sim.neighbours.entries, b.sim.neighbours.entries);
}

/// A loose 400-sphere packing with the upper punch moving in at 0.25 m/s under the control
/// stage (towards an unreachable target), and its punch control.
fn loose_tablet_under_punch() -> (Simulation, tabletdem::engine::control::PunchControl) {
    use tabletdem::engine::control::{PunchControl, PunchProfile};
    let s = common::setup(&common::fast_tablet_toml(
        r#"{ material = "PH101", count = 400 }"#,
        0.35e-3,
        "",
        "",
    ));
    let (packing, _) = generate_packing(&s, &Device::Cpu, false).unwrap();
    let top = packing.top_m();
    let mut walls = tabletdem::engine::state::die_walls(s.config.die.radius_m, top);
    walls[1].enabled = true;
    let r_min = packing.radius.iter().copied().fold(f64::INFINITY, f64::min);
    let sim = Simulation::new(
        packing,
        walls,
        s.pairs.clone(),
        tabletdem::protocol::sim_params(&s, r_min),
    );
    let punch = PunchControl {
        profile: PunchProfile {
            kind: tabletdem::config::SpeedProfile::Constant,
            mean_speed_m_per_s: 0.25,
            stroke_time_s: 1.0,
        },
        area_m2: std::f64::consts::PI * 0.35e-3 * 0.35e-3,
        target_pa: 1e12,
        stroke_end_m: 0.0,
    };
    let mut start = sim;
    start.walls[1].velocity_m_per_s = -0.25;
    (start, punch)
}

#[test]
fn a_list_that_outgrows_its_buffers_mid_run_grows_without_changing_the_run() {
    let Some(gpu) = common::gpu() else { return };
    let (start, punch) = loose_tablet_under_punch();
    let run = |tight: bool| {
        let mut g =
            GpuSimulation::upload(&gpu, &start, Some(&punch), &ControlState::loading(0)).unwrap();
        if tight {
            // Exactly the uploaded list: the first rebuild of a denser state overflows.
            g.resize_list(&gpu, start.neighbours.entries.len() as u32)
                .unwrap();
        }
        let small = g.list_capacity();
        // 1,500 steps: the punch moves 0.375 mm into the loose packing.
        assert_eq!(g.advance(&gpu, 1500).unwrap(), 1500);
        let mut out = start.clone();
        g.download(&gpu, &mut out).unwrap();
        (out, small, g.list_capacity())
    };
    let (wide, _, _) = run(false);
    let (tight, small, grown) = run(true);
    assert!(grown > small, "the list grew: {small} → {grown}");
    assert!(wide.neighbours.entries.len() > start.neighbours.entries.len());
    assert!(wide.neighbours.builds > start.neighbours.builds + 2);
    assert_eq!(
        wide.particles.pos, tight.particles.pos,
        "same run bit for bit"
    );
    assert_eq!(wide.particles.vel, tight.particles.vel);
    assert_eq!(wide.neighbours.entries, tight.neighbours.entries);
}

#[test]
fn a_list_split_into_chunks_gives_the_same_run_bit_for_bit_and_relayouts_when_full() {
    // What an adapter with small bindings (lavapipe: 128 MiB, ≥ 262k spheres) runs: the list
    // in chunks with their own buffers, every list stage once per chunk. A binding limit of
    // about 100 particles' lists splits this 400-sphere tablet into four; a tight capacity
    // makes the first denser rebuild overflow, so the list is re-laid out mid-run. Every
    // pair is still computed by the same code on the same values, so the run must not
    // change by a bit: compaction, then a swell update (the swell stage reads the list
    // per chunk too) and more steps.
    let Some(gpu) = common::gpu() else { return };
    use tabletdem::engine::state::SwellStep;
    use tabletdem::physics::swelling::SwellingMaterial;
    let (start, punch) = loose_tablet_under_punch();
    let n = start.particles.len();
    let entry = std::mem::size_of::<tabletdem::engine::gpu::layout::GpuEntry>() as u64;
    let material = SwellingMaterial {
        solid_density_kg_per_m3: 1560.0,
        q_max: 3.0,
        diffusion_m2_per_s: 1e-9,
    };
    let run = |binding_limit: Option<u64>| {
        let controls = [ControlState::loading(0)];
        let sims = std::slice::from_ref(&start);
        let mut g = match binding_limit {
            None => GpuSimulation::upload(&gpu, &start, Some(&punch), &controls[0]).unwrap(),
            Some(limit) => GpuSimulation::upload_batch_with_binding_limit(
                &gpu,
                sims,
                &[Some(punch)],
                &controls,
                limit,
            )
            .unwrap(),
        };
        let uploaded = g.list_layout();
        let mut tight = uploaded;
        if binding_limit.is_some() {
            // Tight: exactly the longest chunk list of the uploaded state.
            let longest = uploaded.longest(&start.neighbours.offsets);
            g.resize_list(&gpu, longest.max(uploaded.chunk_len + 1))
                .unwrap();
            tight = g.list_layout();
        }
        assert_eq!(g.advance(&gpu, 1500).unwrap(), 1500);
        let compacted = g.list_layout();
        let mut out = start.clone();
        g.download(&gpu, &mut out).unwrap();
        let r_max = out.particles.radius.iter().copied().fold(0.0, f64::max);
        g.set_max_radius(&gpu, 1.3 * r_max, out.params.skin_m, &out.particles.pos);
        let top = out
            .particles
            .pos
            .iter()
            .map(|p| p.z)
            .fold(f64::MIN, f64::max);
        g.swell(
            &gpu,
            &SwellStep {
                materials: &[material],
                water_density_kg_per_m3: 1000.0,
                front_z_m: top - 0.3e-3,
                interval_s: 1.0,
                contact_point: tabletdem::physics::geometry::ContactPoint::Radical,
            },
        )
        .unwrap();
        assert_eq!(g.advance(&gpu, 200).unwrap(), 200);
        g.download(&gpu, &mut out).unwrap();
        (out, uploaded, tight, compacted, g.allocated_bytes())
    };
    let (whole, one, _, _, _) = run(None);
    assert_eq!(one.chunks, 1);
    // The unsplit list's room a particle (the engine's growth and minimum), for 100 of them.
    let limit = one.capacity as u64 * 100 / n as u64 * entry;
    let (chunked, four, tight, relaid, bytes) = run(Some(limit));
    eprintln!(
        "uploaded {four:?}, made tight {tight:?}, after compaction {relaid:?}, {bytes} bytes"
    );
    assert_eq!(four.chunks, 4, "{four:?}");
    assert!(relaid.chunks > 1, "still split: {relaid:?}");
    // The tight list overflowed and was re-laid out: more room a chunk, or other chunks.
    assert!(
        relaid.chunk_len != tight.chunk_len || relaid.capacity > tight.capacity,
        "re-laid out: {tight:?} → {relaid:?}"
    );
    assert!(
        relaid.capacity as u64 * entry <= limit,
        "within the limit: {relaid:?}"
    );
    assert!(
        whole.particles.radius != start.particles.radius,
        "the swell update swelled"
    );
    assert_eq!(
        whole.particles.pos, chunked.particles.pos,
        "same run bit for bit"
    );
    assert_eq!(whole.particles.vel, chunked.particles.vel);
    assert_eq!(whole.particles.radius, chunked.particles.radius);
    assert_eq!(whole.neighbours.offsets, chunked.neighbours.offsets);
    assert_eq!(whole.neighbours.entries, chunked.neighbours.entries);
    assert_eq!(whole.wall_history, chunked.wall_history);
    assert_eq!(whole.wall_totals, chunked.wall_totals);
}

/// Four tablets of one packing with their own stiffnesses and targets, for the batch
/// tests: (k1, kp) N/m and the target pressure (MPa). The stiffnesses stay below the
/// config's dt limit, so all four share dt (a batch requires it).
fn batch_setups() -> (
    Vec<tabletdem::config::Setup>,
    tabletdem::engine::state::Particles,
) {
    use tabletdem::protocol::calibrate::with_stiffness;
    let s = common::setup(&common::fast_tablet_toml(
        r#"{ material = "PH101", count = 160 }"#,
        0.25e-3,
        "",
        "",
    ));
    let (packing, _) = generate_packing(&s, &Device::Cpu, false).unwrap();
    let setups = [
        (10_000.0, 140_000.0, 100.0),
        (8_000.0, 110_000.0, 100.0),
        (12_000.0, 170_000.0, 60.0),
        (6_000.0, 84_000.0, 80.0),
    ]
    .iter()
    .map(|&(k1, kp, p)| {
        let mut c = s.config.clone();
        c.compaction.target_pressure_mpa = p;
        let setup = with_stiffness(&c, k1, kp).unwrap();
        assert_eq!(setup.config.numerics.dt_s, s.config.numerics.dt_s);
        setup
    })
    .collect();
    (setups, packing)
}

/// Whether two compactions gave bitwise the same series and final state.
fn same_run(a: &CompactionOutcome, b: &CompactionOutcome) -> Result<(), String> {
    for name in [
        "t_s",
        "porosity",
        "pressure_mpa",
        "upper_punch_z_m",
        "contacts",
    ] {
        let (x, y) = (
            a.series.column(name).unwrap(),
            b.series.column(name).unwrap(),
        );
        if x.len() != y.len() || x.iter().zip(&y).any(|(p, q)| p.to_bits() != q.to_bits()) {
            return Err(format!("column {name} differs"));
        }
    }
    if a.sim.particles.pos != b.sim.particles.pos {
        return Err("final positions differ".into());
    }
    Ok(())
}

#[test]
fn a_cpu_batch_of_four_tablets_gives_each_tablet_run_alone() {
    use tabletdem::protocol::compaction::compact_batch;
    let (setups, packing) = batch_setups();
    let refs: Vec<_> = setups.iter().collect();
    let batch = compact_batch(&refs, vec![packing.clone(); 4], &Device::Cpu).unwrap();
    for (k, (setup, b)) in setups.iter().zip(&batch).enumerate() {
        let alone = compact(setup, packing.clone(), &Device::Cpu, false).unwrap();
        let b = b.as_ref().unwrap();
        same_run(&alone, b).unwrap_or_else(|e| panic!("tablet {k}: {e}"));
    }
    // The four differ from each other: the parameters reached each tablet.
    let peaks: Vec<f64> = batch
        .iter()
        .map(|b| b.as_ref().unwrap().summary.after_ejection.porosity)
        .collect();
    assert!(
        peaks.windows(2).all(|w| w[0] != w[1]),
        "final porosities {peaks:?}"
    );
}

/// The GPU batch runs the four tablets in one engine. Each tablet's work is the work of
/// its run alone in the same order (its own reduce workgroups, its own walls and control,
/// the neighbour search restricted to its particles; a rebuild decided over the whole
/// batch changes no contact), so the batch is held to bitwise equality, stricter than the
/// GPU–CPU parity tolerances.
#[test]
fn a_gpu_batch_of_four_tablets_gives_each_tablet_run_alone() {
    use tabletdem::protocol::compaction::compact_batch;
    let Some(device) = common::gpu_device() else {
        return;
    };
    let (setups, packing) = batch_setups();
    // A fifth tablet cannot reach its target: it fails with the error of its run alone,
    // and the others go on.
    let mut hopeless = setups[0].clone();
    hopeless.config.compaction.target_pressure_mpa = 1e5;
    let mut refs: Vec<_> = setups.iter().collect();
    refs.push(&hopeless);
    let batch = compact_batch(&refs, vec![packing.clone(); 5], &device).unwrap();
    let failed = batch[4].as_ref().err().expect("the hopeless tablet fails");
    let alone = compact(&hopeless, packing.clone(), &device, false).err();
    assert_eq!(
        Some(failed.to_string()),
        alone.map(|e| e.to_string()),
        "the failure is the run's own"
    );
    assert!(failed.to_string().contains("not reached"), "{failed}");
    for (k, (setup, b)) in setups.iter().zip(&batch).enumerate() {
        let alone = compact(setup, packing.clone(), &device, false).unwrap();
        let b = b.as_ref().unwrap();
        assert_eq!(b.summary.backend, "gpu");
        eprintln!(
            "tablet {k}: peak {:.2} MPa, ejected porosity {:.4} (alone {:.4})",
            b.summary.peak_pressure_mpa,
            b.summary.after_ejection.porosity,
            alone.summary.after_ejection.porosity
        );
        same_run(&alone, b).unwrap_or_else(|e| panic!("tablet {k}: {e}"));
    }
}
