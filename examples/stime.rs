use std::time::Instant;
use tabletdem::config::Config;
use tabletdem::engine::{cpu, state::die_walls, Simulation};
use tabletdem::io::packing::read_packing;
use tabletdem::protocol::packing::from_packed;
fn main() {
    let setup = Config::quickstart().validate().unwrap();
    let s = read_packing(std::path::Path::new("/tmp/p.csv")).unwrap();
    let p = from_packed(&s, &setup, "p").unwrap();
    let params = tabletdem::protocol::sim_params(&setup, 22e-6);
    let mut sim = Simulation::new(p, die_walls(0.585e-3, 1e-2), setup.pairs.clone(), params);
    let n = 2000;
    let (mut tf, mut tr, mut ti, mut tm) = (0.0, 0.0, 0.0, 0.0);
    for _ in 0..n {
        let t = Instant::now();
        let _ = sim.needs_rebuild();
        tm += t.elapsed().as_secs_f64();
        let t = Instant::now();
        cpu::forces(
            &sim.particles,
            &mut sim.neighbours,
            &mut sim.wall_history,
            &sim.walls,
            &sim.pairs,
            &sim.params,
            &mut sim.forces,
        );
        tf += t.elapsed().as_secs_f64();
        let t = Instant::now();
        sim.wall_totals = cpu::reduce(&sim.forces);
        tr += t.elapsed().as_secs_f64();
        let t = Instant::now();
        cpu::integrate(&mut sim.particles, &sim.forces, &mut sim.walls, &sim.params);
        ti += t.elapsed().as_secs_f64();
    }
    let e = sim.neighbours.entries.len();
    println!("entries {e} per particle {:.1}", e as f64 / 2000.0);
    println!(
        "per step: maxdisp {:.1} us forces {:.1} us reduce {:.1} us integrate {:.1} us",
        tm / n as f64 * 1e6,
        tf / n as f64 * 1e6,
        tr / n as f64 * 1e6,
        ti / n as f64 * 1e6
    );
    let t = Instant::now();
    for _ in 0..20 {
        sim.rebuild();
    }
    println!("rebuild {:.1} us", t.elapsed().as_secs_f64() / 20.0 * 1e6);
}
