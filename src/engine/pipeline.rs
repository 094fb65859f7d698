//! The stage order of SPEC §11 in one place: `Simulation::step` reads like the algorithm.

use crate::engine::cpu::{self, CellGrid, Diagnostics, WallTotals};
use crate::engine::state::{NeighbourList, Particles, SimParams, StepForces, Walls, NUM_WALLS};
use crate::physics::contact::ContactHistory;
use crate::physics::params::PairTable;

/// A running simulation on the CPU reference engine.
#[derive(Debug, Clone)]
pub struct Simulation {
    pub particles: Particles,
    pub walls: Walls,
    /// Contact history of each particle with each wall.
    pub wall_history: Vec<[ContactHistory; NUM_WALLS]>,
    pub neighbours: NeighbourList,
    pub grid: CellGrid,
    pub pairs: PairTable,
    pub params: SimParams,
    pub forces: StepForces,
    /// Wall forces of the last step.
    pub wall_totals: WallTotals,
    pub time_s: f64,
    pub steps: u64,
}

impl Simulation {
    /// A simulation of `particles` between `walls`; builds the first neighbour list.
    pub fn new(particles: Particles, walls: Walls, pairs: PairTable, params: SimParams) -> Self {
        let n = particles.len();
        let mut sim = Simulation {
            particles,
            walls,
            wall_history: vec![[ContactHistory::default(); NUM_WALLS]; n],
            neighbours: NeighbourList::default(),
            grid: CellGrid::default(),
            pairs,
            params,
            forces: StepForces::default(),
            wall_totals: WallTotals::default(),
            time_s: 0.0,
            steps: 0,
        };
        sim.rebuild();
        sim
    }

    /// Largest interaction distance: the largest diameter plus the skin.
    fn interaction_range_m(&self) -> f64 {
        2.0 * self.particles.radius.iter().copied().fold(0.0, f64::max) + self.params.skin_m
    }

    /// Stages 1–2: bin and rebuild the neighbour list, carrying histories over.
    pub fn rebuild(&mut self) {
        self.grid = cpu::bin(&self.particles.pos, self.interaction_range_m());
        self.neighbours = cpu::neighbours(
            &self.particles,
            &self.grid,
            &self.neighbours,
            self.params.skin_m,
        );
    }

    /// Whether any particle moved (or grew) by more than half the skin since the last build.
    pub fn needs_rebuild(&self) -> bool {
        cpu::max_displacement(&self.particles, &self.neighbours) > 0.5 * self.params.skin_m
    }

    /// One time step: rebuild if needed, forces (walls included), reduce, integrate.
    pub fn step(&mut self) {
        if self.needs_rebuild() {
            self.rebuild();
        }
        cpu::forces(
            &self.particles,
            &mut self.neighbours,
            &mut self.wall_history,
            &self.walls,
            &self.pairs,
            &self.params,
            &mut self.forces,
        );
        self.wall_totals = cpu::reduce(&self.forces);
        cpu::integrate(
            &mut self.particles,
            &self.forces,
            &mut self.walls,
            &self.params,
        );
        self.time_s += self.params.dt_s;
        self.steps += 1;
    }

    /// Diagnostics of the current state.
    pub fn diagnostics(&self) -> Diagnostics {
        cpu::diagnostics(&self.particles, &self.neighbours)
    }

    /// Deletes every particle and wall contact history.
    pub fn reset_histories(&mut self) {
        self.neighbours.reset_histories();
        for h in &mut self.wall_history {
            *h = [ContactHistory::default(); NUM_WALLS];
        }
    }

    /// First particle with a non-finite position or velocity, if any.
    pub fn first_non_finite(&self) -> Option<usize> {
        (0..self.particles.len())
            .find(|&i| !(self.particles.pos[i].is_finite() && self.particles.vel[i].is_finite()))
    }
}
