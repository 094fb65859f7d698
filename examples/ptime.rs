use glam::{DVec2, DVec3};
use tabletdem::analysis::porosity::*;
use tabletdem::io::packing::read_packing;
fn main() {
    let s = read_packing(std::path::Path::new("/tmp/p.csv")).unwrap();
    let pos: Vec<DVec3> = s.iter().map(|p| p.pos).collect();
    let rad: Vec<f64> = s.iter().map(|p| p.radius_m).collect();
    let region = Region::Cylinder {
        center_xy: DVec2::ZERO,
        radius_m: 0.585e-3,
        z0_m: 0.0,
        z1_m: 1.5e-3,
    };
    let t = std::time::Instant::now();
    let p = voxel_porosity(&pos, &rad, &region, 2e-6);
    println!("{:?} {:?}", p, t.elapsed());
}
