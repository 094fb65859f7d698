//! State layout: particles (structure of arrays), analytic walls, the CSR neighbour list
//! with per-entry contact history, and per-step force buffers.

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::physics::contact::{ContactHistory, WallLaw};
use crate::physics::geometry::ContactPoint;
use crate::physics::swelling::SwellingMaterial;

/// Index of the lower punch in [`Walls`].
pub const LOWER_PUNCH: usize = 0;
/// Index of the upper punch in [`Walls`].
pub const UPPER_PUNCH: usize = 1;
/// Index of the die cylinder in [`Walls`].
pub const DIE_WALL: usize = 2;
/// Number of wall slots per particle.
pub const NUM_WALLS: usize = 3;

/// Particle arrays. On the CPU engine the array index is the stable particle id
/// (`id[i] == i`); the contact list stores partner indices and orders pairs by id.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Particles {
    pub id: Vec<u32>,
    pub pos: Vec<DVec3>,
    pub vel: Vec<DVec3>,
    pub omega: Vec<DVec3>,
    pub radius: Vec<f64>,
    pub radius_dry: Vec<f64>,
    /// True (unscaled) mass (kg).
    pub mass: Vec<f64>,
    /// True (unscaled) moment of inertia (kg·m²).
    pub inertia: Vec<f64>,
    pub material: Vec<u32>,
    /// Whether the liquid front has reached the particle (permanent; SPEC §9).
    pub wetted: Vec<bool>,
}

impl Particles {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.pos.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }

    /// Highest sphere top, max(z + r) (m; 0 for none).
    pub fn top_m(&self) -> f64 {
        self.pos
            .iter()
            .zip(&self.radius)
            .map(|(p, r)| p.z + r)
            .fold(0.0, f64::max)
    }

    /// Frees every array's spare capacity.
    pub fn shrink_to_fit(&mut self) {
        self.id.shrink_to_fit();
        self.pos.shrink_to_fit();
        self.vel.shrink_to_fit();
        self.omega.shrink_to_fit();
        self.radius.shrink_to_fit();
        self.radius_dry.shrink_to_fit();
        self.mass.shrink_to_fit();
        self.inertia.shrink_to_fit();
        self.material.shrink_to_fit();
        self.wetted.shrink_to_fit();
    }

    /// Adds a dry sphere at rest; `density` in kg/m³. Its id is its index.
    pub fn push(&mut self, pos: DVec3, radius_m: f64, material: u32, density: f64) {
        let mass = density * 4.0 / 3.0 * std::f64::consts::PI * radius_m.powi(3);
        self.id.push(self.pos.len() as u32);
        self.pos.push(pos);
        self.vel.push(DVec3::ZERO);
        self.omega.push(DVec3::ZERO);
        self.radius.push(radius_m);
        self.radius_dry.push(radius_m);
        self.mass.push(mass);
        self.inertia.push(0.4 * mass * radius_m * radius_m);
        self.material.push(material);
        self.wetted.push(false);
    }

    /// These particles in `order` (`order[k]` is the index of the k-th particle of the
    /// result), ids renumbered so that the id is again the index. For a state no contact
    /// list refers to yet: a packing before its simulation is made.
    pub fn permuted(&self, order: &[usize]) -> Particles {
        fn gather<T: Copy>(v: &[T], order: &[usize]) -> Vec<T> {
            order.iter().map(|&i| v[i]).collect()
        }
        Particles {
            id: (0..order.len() as u32).collect(),
            pos: gather(&self.pos, order),
            vel: gather(&self.vel, order),
            omega: gather(&self.omega, order),
            radius: gather(&self.radius, order),
            radius_dry: gather(&self.radius_dry, order),
            mass: gather(&self.mass, order),
            inertia: gather(&self.inertia, order),
            material: gather(&self.material, order),
            wetted: gather(&self.wetted, order),
        }
    }

    /// These particles in spatial order ([`spatial_order`] over cells of twice the largest
    /// radius), ids renumbered: spheres that touch sit at nearby indices, so a step's
    /// gathers over the neighbour list hit the caches (1.9–3.3× faster than a random order
    /// on the CPU engine at 10⁵–10⁶ particles, docs/performance.md).
    pub fn in_spatial_order(&self) -> Particles {
        let r_max = self.radius.iter().copied().fold(0.0, f64::max);
        self.permuted(&spatial_order(&self.pos, 2.0 * r_max))
    }

    /// Total sphere volume, overlaps not removed (m³).
    pub fn sphere_volume_m3(&self) -> f64 {
        self.radius
            .iter()
            .map(|r| 4.0 / 3.0 * std::f64::consts::PI * r.powi(3))
            .sum()
    }
}

/// Bits of each axis's cell coordinate in a Morton code (3 × 21 = 63 bits).
const MORTON_BITS: u32 = 21;

/// The low [`MORTON_BITS`] bits of `v` spread out to every third bit.
fn spread_bits(v: u64) -> u64 {
    let mut x = v & ((1 << MORTON_BITS) - 1);
    x = (x | (x << 32)) & 0x001f_0000_0000_ffff;
    x = (x | (x << 16)) & 0x001f_0000_ff00_00ff;
    x = (x | (x << 8)) & 0x100f_00f0_0f00_f00f;
    x = (x | (x << 4)) & 0x10c3_0c30_c30c_30c3;
    x = (x | (x << 2)) & 0x1249_2492_4924_9249;
    x
}

/// Morton (Z-order) code of integer cell coordinates: the bits of x, y and z interleaved.
pub fn morton_code(c: [u64; 3]) -> u64 {
    spread_bits(c[0]) | (spread_bits(c[1]) << 1) | (spread_bits(c[2]) << 2)
}

/// A spatial order of `pos`: the indices sorted by the Morton code of their cell (cubes
/// of `cell_m` from the lowest corner; coordinates beyond 2²¹ cells clamped), by index
/// within a cell. A Z-order curve keeps cells that are near in all three directions within
/// small blocks of the order; a row-major order keeps x-neighbours adjacent and y- and
/// z-neighbours a row or a layer away (which the CPU's prefetchers handle well: 5–17%
/// faster than Z order at 10⁵–10⁶ there; a GPU's warps gather from blocks).
pub fn spatial_order(pos: &[DVec3], cell_m: f64) -> Vec<usize> {
    let lo = pos
        .iter()
        .fold(DVec3::splat(f64::INFINITY), |lo, p| lo.min(*p));
    let max = ((1u64 << MORTON_BITS) - 1) as f64;
    let cell = if cell_m > 0.0 { cell_m } else { 1.0 };
    let code = |p: DVec3| {
        let c = ((p - lo) / cell).floor();
        let axis = |v: f64| {
            if v.is_finite() {
                v.clamp(0.0, max) as u64
            } else {
                0
            }
        };
        morton_code([axis(c.x), axis(c.y), axis(c.z)])
    };
    let codes: Vec<u64> = pos.iter().map(|&p| code(p)).collect();
    let mut order: Vec<usize> = (0..pos.len()).collect();
    order.sort_by_key(|&i| (codes[i], i));
    order
}

/// Shape of an analytic wall.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum WallShape {
    /// Plane z = position with particles above it (lower punch).
    Floor,
    /// Plane z = position with particles below it (upper punch).
    Ceiling,
    /// Cylinder of radius = position around the z axis, particles inside (die wall).
    Cylinder,
}

/// An analytic wall (SPEC §4: planes and the die cylinder, no meshes).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Wall {
    pub shape: WallShape,
    /// z of a plane or radius of the cylinder (m).
    pub position_m: f64,
    /// Speed along z of a plane (m/s); the cylinder does not move.
    pub velocity_m_per_s: f64,
    pub enabled: bool,
}

impl Wall {
    /// Overlap of a sphere with this wall and the unit normal from its centre towards the
    /// wall. `None` where the wall is disabled or the geometry is undefined.
    pub fn overlap(&self, pos: DVec3, radius_m: f64) -> Option<(f64, DVec3)> {
        if !self.enabled {
            return None;
        }
        match self.shape {
            WallShape::Floor => Some((radius_m - (pos.z - self.position_m), -DVec3::Z)),
            WallShape::Ceiling => Some((radius_m - (self.position_m - pos.z), DVec3::Z)),
            WallShape::Cylinder => {
                let rho = (pos.x * pos.x + pos.y * pos.y).sqrt();
                if rho <= 0.0 {
                    return (radius_m >= self.position_m)
                        .then_some((radius_m - self.position_m, DVec3::X));
                }
                Some((
                    radius_m + rho - self.position_m,
                    DVec3::new(pos.x / rho, pos.y / rho, 0.0),
                ))
            }
        }
    }

    /// Velocity of the wall surface (m/s).
    pub fn velocity(&self) -> DVec3 {
        match self.shape {
            WallShape::Floor | WallShape::Ceiling => DVec3::new(0.0, 0.0, self.velocity_m_per_s),
            WallShape::Cylinder => DVec3::ZERO,
        }
    }
}

/// The three walls of the die: lower punch, upper punch, die cylinder.
pub type Walls = [Wall; NUM_WALLS];

/// Die walls for a die of radius `radius_m` with the lower punch at z = 0 and the upper
/// punch at `upper_z_m` (disabled until compaction starts).
pub fn die_walls(radius_m: f64, upper_z_m: f64) -> Walls {
    [
        Wall {
            shape: WallShape::Floor,
            position_m: 0.0,
            velocity_m_per_s: 0.0,
            enabled: true,
        },
        Wall {
            shape: WallShape::Ceiling,
            position_m: upper_z_m,
            velocity_m_per_s: 0.0,
            enabled: false,
        },
        Wall {
            shape: WallShape::Cylinder,
            position_m: radius_m,
            velocity_m_per_s: 0.0,
            enabled: true,
        },
    ]
}

/// One entry of a particle's neighbour list: the partner and the contact history.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct NeighbourEntry {
    pub partner: u32,
    pub history: ContactHistory,
}

/// Verlet neighbour list in CSR form: the entries of particle i are
/// `entries[offsets[i]..offsets[i+1]]`, sorted by partner id; both directions are stored.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct NeighbourList {
    pub offsets: Vec<u32>,
    pub entries: Vec<NeighbourEntry>,
    /// Positions and radii when the list was built (for the rebuild criterion).
    pub ref_pos: Vec<DVec3>,
    pub ref_radius: Vec<f64>,
    /// Number of builds so far.
    pub builds: u64,
    /// Which copy of each pair the CPU forces stage evaluates: derived from the entries
    /// (not checkpointed; a list without one gets it at its first step).
    #[serde(skip)]
    pub plan: PairPlan,
}

/// The CPU forces stage's half of the list (SPEC §11): every pair stored twice in the
/// list is evaluated once, by its owner, and both copies read the one result.
///
/// The owner of a pair is the particle with the smaller id (the pair's canonical body a),
/// or whichever side alone lists it. Particle i owns the pairs
/// `pair_offsets[i]..pair_offsets[i+1]`: the entries of its row it owns, in row order.
/// `pair_of[e]` is the pair of entry e, in the owner's range for an owned entry and in
/// the partner's for the other copy. Derived data: two plans of the same entries are the
/// same, so the plan never makes two lists unequal.
#[derive(Debug, Clone, Default)]
pub struct PairPlan {
    pub pair_offsets: Vec<u32>,
    pub pair_of: Vec<u32>,
}

impl PartialEq for PairPlan {
    fn eq(&self, _: &PairPlan) -> bool {
        true
    }
}

impl PairPlan {
    /// Whether this plan has the shape of `list` (a list made elsewhere, or read back, has
    /// no plan yet).
    pub fn fits(&self, list: &NeighbourList) -> bool {
        self.pair_of.len() == list.entries.len() && self.pair_offsets.len() == list.offsets.len()
    }

    /// The pairs particle `i` owns (indices into the pair results).
    pub fn owned(&self, i: usize) -> std::ops::Range<u32> {
        self.pair_offsets[i]..self.pair_offsets[i + 1]
    }

    /// Number of pairs.
    pub fn pairs(&self) -> usize {
        self.pair_offsets.last().map_or(0, |&o| o as usize)
    }
}

impl NeighbourList {
    /// The entries of particle `i`.
    pub fn of(&self, i: usize) -> &[NeighbourEntry] {
        &self.entries[self.offsets[i] as usize..self.offsets[i + 1] as usize]
    }

    /// Deletes every contact history (entries stay as candidates).
    pub fn reset_histories(&mut self) {
        for e in &mut self.entries {
            e.history = ContactHistory::default();
        }
    }

    /// This list without the particles `keep` marks false: the rows and the entries of
    /// the others, partners renumbered to the kept particles' new indices (their order,
    /// so the rows stay sorted by partner), every kept pair's history as it was.
    pub fn keeping(&self, keep: &[bool]) -> NeighbourList {
        let mut new_index = vec![u32::MAX; keep.len()];
        for (new, i) in (0..keep.len()).filter(|&i| keep[i]).enumerate() {
            new_index[i] = new as u32;
        }
        let mut list = NeighbourList {
            offsets: vec![0],
            builds: self.builds,
            ..Default::default()
        };
        for i in (0..keep.len()).filter(|&i| keep[i]) {
            for e in self.of(i) {
                let partner = new_index[e.partner as usize];
                if partner != u32::MAX {
                    list.entries.push(NeighbourEntry {
                        partner,
                        history: e.history,
                    });
                }
            }
            list.offsets.push(list.entries.len() as u32);
            list.ref_pos.push(self.ref_pos[i]);
            list.ref_radius.push(self.ref_radius[i]);
        }
        list
    }
}

/// What the forces stage reads of a particle, packed together (one cache line and a half
/// a partner instead of six arrays): [`StepForces::kinematics`], rebuilt every step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Kinematics {
    pub pos: DVec3,
    pub radius_m: f64,
    pub vel: DVec3,
    pub omega: DVec3,
    pub id: u32,
    pub material: u32,
}

/// Forces of one step.
#[derive(Debug, Clone, Default)]
pub struct StepForces {
    pub force: Vec<DVec3>,
    pub torque: Vec<DVec3>,
    /// Force exerted by each particle on each wall (N).
    pub wall_force: Vec<[DVec3; NUM_WALLS]>,
    /// Sum of the magnitudes of the contact forces on each particle, from other particles
    /// and walls (N): the scale against which [`ForceBalance`] measures the net forces.
    pub contact_n: Vec<f64>,
    /// Scratch of the forces stage: each particle's kinematics, packed (rebuilt every step).
    pub kinematics: Vec<Kinematics>,
    /// Scratch of the forces stage: each pair's result, one per pair of the list's
    /// [`PairPlan`] (rebuilt every step).
    pub pair_results: Vec<PairResult>,
}

/// One pair's evaluation in a step, which both its list entries read: the forces on its
/// canonical body a (b's force is the opposite), b's torque, |force on a| and the
/// contact history after the step (`history.active`: whether the pair touched).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PairResult {
    pub force_a: DVec3,
    pub torque_a: DVec3,
    pub torque_b: DVec3,
    pub force_n: f64,
    pub history: ContactHistory,
}

/// How far a state is from mechanical equilibrium: the summed magnitudes of the particles'
/// net forces (gravity included) against the summed magnitudes of the contact forces on
/// them. Both engines reduce it in particle order from the forces stage's output (the CPU
/// from [`StepForces`], the GPU in the reduce stage).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ForceBalance {
    /// Σ over particles of |net force| (N).
    pub net_n: f64,
    /// Σ over particles of Σ over their contacts of |contact force| (N).
    pub contact_n: f64,
    /// The fastest particle's speed after the step (m/s): whether the tablet is at rest,
    /// not only balanced (`swelling.relax_max_speed_m_per_s`).
    pub max_speed_m_per_s: f64,
}

impl ForceBalance {
    /// The unbalanced-force ratio Σ|F_net| / Σ|F_contact| (dimensionless; 0 at
    /// equilibrium). Yade's `unbalancedForce` (mean net force over mean contact force) is
    /// this times the mean coordination number. Infinite when nothing touches and something
    /// is pulled (a free fall), zero when nothing acts at all.
    pub fn ratio(&self) -> f64 {
        if self.contact_n > 0.0 {
            self.net_n / self.contact_n
        } else if self.net_n > 0.0 {
            f64::INFINITY
        } else {
            0.0
        }
    }
}

/// Parameters that every stage reads.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SimParams {
    pub dt_s: f64,
    pub gravity: DVec3,
    /// Mass scaling s (inertia only; weight uses the true mass).
    pub mass_scaling: f64,
    /// Cundall local damping coefficient.
    pub local_damping: f64,
    /// Background drag rate (1/s); zero except while settling a packing.
    pub drag_rate_per_s: f64,
    pub wall_law: WallLaw,
    pub contact_point: ContactPoint,
    /// Verlet skin (m).
    pub skin_m: f64,
}

/// Summed forces on the walls: what the `reduce` stage of either engine gives every step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct WallTotals {
    /// Total force exerted by the particles on each wall (N).
    pub force: [DVec3; NUM_WALLS],
    /// Sum of the radial force magnitudes on the die wall (N).
    pub die_radial_n: f64,
    /// Number of particles touching each wall.
    pub contacts: [u32; NUM_WALLS],
}

/// Inputs of one swelling update (the `swell` stage of either engine).
#[derive(Debug, Clone, Copy)]
pub struct SwellStep<'a> {
    /// Swelling properties per material index.
    pub materials: &'a [SwellingMaterial],
    pub water_density_kg_per_m3: f64,
    /// Height of the liquid front (m): particles with centres at or above it are wetted.
    pub front_z_m: f64,
    /// Process time of the update interval Δtu (s): simulated interval × time scaling.
    pub interval_s: f64,
    pub contact_point: ContactPoint,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Morton code bit by bit: bit b of axis a goes to bit 3b + a.
    fn morton_by_bits(c: [u64; 3]) -> u64 {
        let mut code = 0;
        for b in 0..MORTON_BITS {
            for (a, v) in c.iter().enumerate() {
                code |= ((v >> b) & 1) << (3 * b + a as u32);
            }
        }
        code
    }

    #[test]
    fn morton_code_interleaves_the_axes_bits() {
        assert_eq!(morton_code([1, 0, 0]), 1);
        assert_eq!(morton_code([0, 1, 0]), 2);
        assert_eq!(morton_code([0, 0, 1]), 4);
        assert_eq!(morton_code([3, 3, 3]), 63);
        assert_eq!(morton_code([1 << 20, 0, 0]), 1 << 60);
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..1000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let c = [x & 0x1f_ffff, (x >> 21) & 0x1f_ffff, (x >> 42) & 0x1f_ffff];
            assert_eq!(morton_code(c), morton_by_bits(c), "{c:?}");
        }
    }

    #[test]
    fn permuted_particles_carry_every_field_and_are_renumbered() {
        let mut p = Particles::default();
        for k in 0..4 {
            p.push(DVec3::splat(k as f64), 1.0 + k as f64, k, 100.0);
        }
        p.wetted[2] = true;
        p.vel[3] = DVec3::X;
        let q = p.permuted(&[3, 2, 0, 1]);
        assert_eq!(q.id, vec![0, 1, 2, 3]);
        assert_eq!(q.material, vec![3, 2, 0, 1]);
        assert_eq!(q.radius, vec![4.0, 3.0, 1.0, 2.0]);
        assert_eq!(q.wetted, vec![false, true, false, false]);
        assert_eq!(q.vel[0], DVec3::X);
        assert_eq!(q.mass[0], p.mass[3]);
        assert_eq!(q.pos[1], p.pos[2]);
    }

    #[test]
    fn spatial_order_puts_touching_spheres_at_nearby_indices() {
        // A 32³ cubic lattice of unit spheres stored in a scrambled order.
        let side = 32usize;
        let n = side.pow(3);
        let mut p = Particles::default();
        for k in 0..n {
            // 7919 is prime to n = 2¹⁵: a permutation of the lattice sites.
            let s = (k * 7919) % n;
            let c = DVec3::new(
                (s % side) as f64,
                ((s / side) % side) as f64,
                (s / side.pow(2)) as f64,
            );
            p.push(2.0 * c, 1.0, 0, 1.0);
        }
        let q = p.in_spatial_order();
        let mut seen = vec![false; n];
        for k in 0..n {
            let i = p.pos.iter().position(|x| *x == q.pos[k]).unwrap();
            assert!(!seen[i]);
            seen[i] = true;
        }
        // Mean index distance of lattice neighbours (spacing 2): about n/3 scrambled; in
        // Z order most neighbours share a block of 8, 64, … cells.
        let gap = |ps: &Particles| {
            let index: std::collections::HashMap<[i64; 3], usize> = ps
                .pos
                .iter()
                .enumerate()
                .map(|(i, x)| ([x.x as i64, x.y as i64, x.z as i64], i))
                .collect();
            let (mut sum, mut count) = (0.0, 0.0);
            for (c, &i) in &index {
                for d in [[2, 0, 0], [0, 2, 0], [0, 0, 2]] {
                    if let Some(&j) = index.get(&[c[0] + d[0], c[1] + d[1], c[2] + d[2]]) {
                        sum += (i as f64 - j as f64).abs();
                        count += 1.0;
                    }
                }
            }
            sum / count
        };
        let (before, after) = (gap(&p), gap(&q));
        assert!(before > 0.2 * n as f64, "scrambled gap {before}");
        assert!(after < 0.02 * n as f64, "spatial-order gap {after} of {n}");
    }
}
