//! Loose packing (SPEC §6) and its CSV round trip.

mod common;

use common::*;
use tabletdem::config::Config;
use tabletdem::engine::Device;
use tabletdem::io::packing::{parse_packing, to_csv};
use tabletdem::protocol::packing::{from_packed, generate_packing, to_packed, Placement};

#[test]
fn small_packing_is_loose_random_inside_the_die_and_reproducible() {
    let s = small_tablet(1500, 0.6, 100.0);
    let (a, report) = generate_packing(&s, &Device::Cpu, false).unwrap();
    assert_eq!(a.len(), 1500);
    assert!(
        (0.52..=0.60).contains(&report.solid_fraction),
        "solid fraction {}",
        report.solid_fraction
    );
    let r_die = s.config.die.radius_m;
    for i in 0..a.len() {
        let p = a.pos[i];
        let rho = (p.x * p.x + p.y * p.y).sqrt();
        // Settled against elastic walls: overlaps are a small fraction of a radius.
        assert!(
            rho + a.radius[i] <= r_die + 0.02 * a.radius[i],
            "sphere {i} outside the die wall"
        );
        assert!(
            p.z - a.radius[i] >= -0.02 * a.radius[i],
            "sphere {i} below the punch"
        );
    }
    let (b, _) = generate_packing(&s, &Device::Cpu, false).unwrap();
    assert_eq!(a, b, "same seed, same packing");
    let mut other = s.config.clone();
    other.numerics.seed += 1;
    let (c, _) = generate_packing(&other.validate().unwrap(), &Device::Cpu, false).unwrap();
    assert_ne!(a.pos, c.pos, "another seed, another packing");
    // CSV round trip is exact.
    let back = from_packed(
        &parse_packing(&to_csv(&to_packed(&a, &s)), "t").unwrap(),
        &s,
        "t",
        Placement::InDie,
    )
    .unwrap();
    assert_eq!(back.pos, a.pos);
    assert_eq!(back.radius, a.radius);
}

#[test]
fn largest_formulation_fits_the_3_mm_die() {
    // PH101 ε0 = 10%: 11,117 spheres, the most sphere volume of the six (SPEC §3).
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/ph101_eps10.toml");
    let s = Config::from_file(std::path::Path::new(path))
        .unwrap()
        .validate()
        .unwrap();
    assert_eq!(s.counts, vec![11_117]);
    let (p, report) = generate_packing(&s, &Device::Cpu, false).unwrap();
    assert!(
        report.max_top_m <= s.config.die.height_m,
        "fill top {} mm above the die height {} mm",
        report.max_top_m * 1e3,
        s.config.die.height_m * 1e3
    );
    assert!(
        (0.52..=0.60).contains(&report.solid_fraction),
        "{}",
        report.solid_fraction
    );
    assert_eq!(p.len(), 11_117);
}
