//! State layout: particles (structure of arrays), analytic walls, the CSR neighbour list
//! with per-entry contact history, and per-step force buffers.

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::physics::contact::{ContactHistory, WallLaw};
use crate::physics::geometry::ContactPoint;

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

    /// Total sphere volume, overlaps not removed (m³).
    pub fn sphere_volume_m3(&self) -> f64 {
        self.radius
            .iter()
            .map(|r| 4.0 / 3.0 * std::f64::consts::PI * r.powi(3))
            .sum()
    }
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
}

/// Forces of one step.
#[derive(Debug, Clone, Default)]
pub struct StepForces {
    pub force: Vec<DVec3>,
    pub torque: Vec<DVec3>,
    /// Force exerted by each particle on each wall (N).
    pub wall_force: Vec<[DVec3; NUM_WALLS]>,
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
