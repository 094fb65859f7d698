//! Pore-analysis throughput: the regular tetrahedralisation of 100,000 random weighted points
//! (issue 5 asks for under 10 s in release mode), and the pore units (pore bodies and flags)
//! on top, and the pore network (issue 25: bodies with their void, throats, the outer
//! surface). Results go into docs/performance.md.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tabletdem::analysis::network::PoreNetwork;
use tabletdem::analysis::regular::RegularTriangulation;
use tabletdem::analysis::units::pore_units;

/// `n` spheres at uniform random centres in the unit cube, radii uniform in [r/2, r] with r
/// half the mean spacing (so neighbours overlap as in a compacted tablet).
fn random_spheres(n: usize, seed: u64) -> (Vec<DVec3>, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let centres = (0..n)
        .map(|_| DVec3::new(rng.random(), rng.random(), rng.random()))
        .collect();
    let r = 0.5 * (1.0 / n as f64).cbrt();
    let radii = (0..n).map(|_| rng.random_range(0.5 * r..r)).collect();
    (centres, radii)
}

fn triangulation(c: &mut Criterion) {
    let mut g = c.benchmark_group("regular_triangulation");
    g.sample_size(10);
    for n in [10_000usize, 100_000] {
        let (centres, radii) = random_spheres(n, 1);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(format!("random_{n}"), |b| {
            b.iter(|| {
                RegularTriangulation::of_spheres(&centres, &radii)
                    .tetrahedra()
                    .count()
            })
        });
        // Units with their pore bodies and flags (the triangulation included).
        g.bench_function(format!("pore_units_{n}"), |b| {
            b.iter(|| pore_units(&centres, &radii).len())
        });
        // The network (the triangulation and the units included).
        g.bench_function(format!("pore_network_{n}"), |b| {
            b.iter(|| PoreNetwork::of_spheres(&centres, &radii).throats.len())
        });
    }
    g.finish();
}

/// Issue 25's benchmark: the network of 2,000 and 10⁴ spheres and one pressure solve of its
/// imbibition with the upper half full (the front across the middle).
fn imbibition(c: &mut Criterion) {
    use tabletdem::physics::imbibition::{BodyState, Imbibition, Liquid};
    use tabletdem::protocol::network_front::NetworkFront;
    let water = Liquid {
        surface_tension_n_per_m: 0.072,
        viscosity_pa_s: 1e-3,
        contact_angle_rad: 0.7,
    };
    let mut g = c.benchmark_group("imbibition");
    g.sample_size(10);
    for n in [2_000usize, 10_000] {
        let (centres, radii) = random_spheres(n, 1);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(format!("pore_network_{n}"), |b| {
            b.iter(|| PoreNetwork::of_spheres(&centres, &radii).throats.len())
        });
        let net = PoreNetwork::of_spheres(&centres, &radii);
        let flow = net.flow_network(&water);
        let mut imb = Imbibition::new(&flow);
        let upper = |j: usize| net.bodies[j].unit.centre.z > 0.5;
        for j in 0..flow.volume_m3.len() {
            if upper(j) {
                imb.state[j] = BodyState::Full;
                imb.fill[j] = 1.0;
            }
        }
        for &(a, b, _) in &flow.throats {
            for (x, y) in [(a, b), (b, a)] {
                if imb.state[x as usize] == BodyState::Full
                    && imb.state[y as usize] == BodyState::Empty
                {
                    imb.state[y as usize] = BodyState::Filling;
                }
            }
        }
        let sinks = vec![0.0; flow.volume_m3.len()];
        g.bench_function(format!("pressure_solve_{n}"), |b| {
            b.iter(|| {
                // From zero pressures each time: a cold solve, the warm start's worst case.
                for p in imb.pressure_pa.iter_mut() {
                    *p = 0.0;
                }
                imb.solve(&flow, &water, &sinks)
            })
        });
        // One update of the network front (protocol::network_front): the network rebuilt
        // under the liquid of the last and the imbibition over a 0.00625-s interval (the
        // default update) with every touched sphere taking up 0.1% of its volume; from a
        // state with the liquid part-way in; the cube scaled to 1 mm (spheres of 20–40 µm at
        // 2,000, a tablet's).
        let centres: Vec<DVec3> = centres.iter().map(|c| *c * 1e-3).collect();
        let radii: Vec<f64> = radii.iter().map(|r| r * 1e-3).collect();
        let liquid = tabletdem::config::NetworkLiquid {
            surface_tension_n_per_m: 0.0728,
            viscosity_pa_s: 1.002e-3,
            event_window_s: 0.00625 / 100.0,
            event_fraction: tabletdem::config::DEFAULT_EVENT_FRACTION,
        };
        let material = vec![0u32; n];
        let mut front = NetworkFront::new(liquid, &[40f64.to_radians()]);
        let uptake = |front: &NetworkFront| -> Vec<f64> {
            front
                .touched(n)
                .iter()
                .zip(&radii)
                .map(|(t, r)| if *t { 1e-3 * 4.19 * r.powi(3) } else { 0.0 })
                .collect()
        };
        let update = |f: &mut NetworkFront| {
            f.rebuild(&centres, &radii, &material, &[]);
            let u = uptake(f);
            f.advance(&u, 0.00625);
            (f.carried.held_m3(), f.carried.passes)
        };
        for _ in 0..3 {
            update(&mut front);
        }
        // The update as configured, and with an event fraction of 0.05 (a pass lasts until
        // a twentieth of the menisci have filled), from the same state. Three updates in,
        // the 1-mm cube is nearly full (8 passes an update, against ~100 in the first
        // three): a late update, not a moving front (docs/performance.md).
        let mut faster = front.clone();
        faster.set_event_fraction(0.05);
        for (name, start) in [
            ("network_front_update", &front),
            ("network_front_update_fraction", &faster),
        ] {
            g.bench_function(format!("{name}_{n}"), |b| {
                b.iter_batched(
                    || start.clone(),
                    |mut f| update(&mut f),
                    criterion::BatchSize::LargeInput,
                )
            });
        }
    }
    g.finish();
}

criterion_group!(benches, triangulation, imbibition);
criterion_main!(benches);
