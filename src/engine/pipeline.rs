//! The stage order of SPEC §11 in one place: `Simulation::step` reads like the algorithm.

use crate::engine::cpu::{self, CellGrid, Diagnostics};
use crate::engine::stages::{StageId, STEP};
use crate::engine::state::{
    ForceBalance, NeighbourList, Particles, SimParams, StepForces, WallTotals, Walls, NUM_WALLS,
};
use crate::physics::contact::ContactHistory;
use crate::physics::params::PairTable;
use serde::{Deserialize, Serialize};

/// A speed no particle of a tablet reaches unless the integration has blown up (m/s): the
/// punch moves at 0.01–1 m/s and elastic recovery after ejection throws spheres at well
/// under 10 m/s, while an unstable step grows speeds geometrically past any bound.
pub const BLOWUP_SPEED_M_PER_S: f64 = 100.0;

/// A particle farther than this many die radii from the die centre has escaped the domain.
pub const ESCAPE_FACTOR: f64 = 100.0;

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

/// The state of a [`Simulation`] that a checkpoint keeps: everything a step reads before it
/// writes it. The cell grid and the force buffers are rebuilt (the grid at the next
/// neighbour rebuild, the forces at the next step) and the pair table comes from the config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimState {
    pub particles: Particles,
    pub walls: Walls,
    pub wall_history: Vec<[ContactHistory; NUM_WALLS]>,
    pub neighbours: NeighbourList,
    pub params: SimParams,
    pub wall_totals: WallTotals,
    pub time_s: f64,
    pub steps: u64,
}

/// Heap bytes a vector holds (its capacity, not its length).
fn held<T>(v: &Vec<T>) -> u64 {
    (v.capacity() * std::mem::size_of::<T>()) as u64
}

impl Simulation {
    /// Heap bytes the engine's arrays hold now (their capacities), to compare with
    /// [`crate::engine::memory::cpu_estimate`] (the pair table, a few kB, not counted).
    pub fn allocated_bytes(&self) -> u64 {
        let p = &self.particles;
        let (n, g, f) = (&self.neighbours, &self.grid, &self.forces);
        held(&p.id)
            + held(&p.pos)
            + held(&p.vel)
            + held(&p.omega)
            + held(&p.radius)
            + held(&p.radius_dry)
            + held(&p.mass)
            + held(&p.inertia)
            + held(&p.material)
            + held(&p.wetted)
            + held(&self.wall_history)
            + held(&n.offsets)
            + held(&n.entries)
            + held(&n.ref_pos)
            + held(&n.ref_radius)
            + held(&n.plan.pair_offsets)
            + held(&n.plan.pair_of)
            + held(&g.cell_start)
            + held(&g.sorted)
            + held(&g.cell_of)
            + held(&f.force)
            + held(&f.torque)
            + held(&f.wall_force)
            + held(&f.contact_n)
            + held(&f.kinematics)
            + held(&f.pair_results)
    }

    /// The checkpointed part of the state.
    pub fn state(&self) -> SimState {
        SimState {
            particles: self.particles.clone(),
            walls: self.walls,
            wall_history: self.wall_history.clone(),
            neighbours: self.neighbours.clone(),
            params: self.params,
            wall_totals: self.wall_totals,
            time_s: self.time_s,
            steps: self.steps,
        }
    }

    /// This simulation without the particles `keep` marks false (spheres carried off): the
    /// others renumbered in their order (ids again the indices), their wall histories and
    /// the neighbour entries among them with their histories kept, so that the kept
    /// particles step on as they would have with the others far away.
    pub fn keeping(&self, keep: &[bool]) -> Simulation {
        let order: Vec<usize> = (0..keep.len()).filter(|&i| keep[i]).collect();
        let state = SimState {
            particles: self.particles.permuted(&order),
            walls: self.walls,
            wall_history: order.iter().map(|&i| self.wall_history[i]).collect(),
            neighbours: self.neighbours.keeping(keep),
            params: self.params,
            wall_totals: self.wall_totals,
            time_s: self.time_s,
            steps: self.steps,
        };
        Simulation::from_state(state, self.pairs.clone())
    }

    /// The simulation of a checkpointed state with the pair table `pairs`; no rebuild, so
    /// it continues exactly where the state was taken.
    pub fn from_state(state: SimState, pairs: PairTable) -> Simulation {
        Simulation {
            particles: state.particles,
            walls: state.walls,
            wall_history: state.wall_history,
            neighbours: state.neighbours,
            grid: CellGrid::default(),
            pairs,
            params: state.params,
            forces: StepForces::default(),
            wall_totals: state.wall_totals,
            time_s: state.time_s,
            steps: state.steps,
        }
    }

    /// A simulation of `particles` between `walls`; builds the first neighbour list.
    pub fn new(
        mut particles: Particles,
        walls: Walls,
        pairs: PairTable,
        params: SimParams,
    ) -> Self {
        // A packing grows its arrays as it is made: hold exactly the particles from here on.
        particles.shrink_to_fit();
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
        self.bin_stage();
        self.neighbours_stage();
    }

    /// The bin stage: the cell grid of the current positions.
    fn bin_stage(&mut self) {
        self.grid = cpu::bin(&self.particles.pos, self.interaction_range_m());
    }

    /// The neighbours stage: the list from the grid, the history carried over.
    fn neighbours_stage(&mut self) {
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

    /// One time step: the stages of [`STEP`] in its order — bin and neighbours when a
    /// rebuild is needed, forces (walls included), integrate, reduce. The control stage,
    /// last in the list, runs right after this in [`crate::engine::Engine::advance`], which
    /// holds the punch's control state.
    pub fn step(&mut self) {
        self.step_timed(None);
    }

    /// [`Simulation::step`], adding each stage's wall time to `seconds` (one entry a stage
    /// of [`STEP`], in its order; bin and neighbours only in a rebuild step): the CPU engine's
    /// per-stage split of `tabletdem bench --stages`.
    pub fn step_profiled(&mut self, seconds: &mut [f64; STEP.len()]) {
        self.step_timed(Some(seconds));
    }

    fn step_timed(&mut self, mut seconds: Option<&mut [f64; STEP.len()]>) {
        let rebuild = self.needs_rebuild();
        for (k, stage) in STEP.into_iter().enumerate() {
            let start = seconds.is_some().then(std::time::Instant::now);
            // Whether the stage did work this step (what the profile counts).
            let ran = match stage {
                StageId::Bin if rebuild => {
                    self.bin_stage();
                    true
                }
                StageId::Neighbours if rebuild => {
                    self.neighbours_stage();
                    true
                }
                StageId::Bin | StageId::Neighbours => false,
                StageId::Forces => {
                    cpu::forces(
                        &self.particles,
                        &mut self.neighbours,
                        &mut self.wall_history,
                        &self.walls,
                        &self.pairs,
                        &self.params,
                        &mut self.forces,
                    );
                    true
                }
                StageId::Integrate => {
                    cpu::integrate(
                        &mut self.particles,
                        &self.forces,
                        &mut self.walls,
                        &self.params,
                    );
                    true
                }
                StageId::Reduce => {
                    self.wall_totals = cpu::reduce(&self.forces);
                    true
                }
                StageId::Control | StageId::Swell => false,
            };
            if let (Some(s), Some(start), true) = (seconds.as_deref_mut(), start, ran) {
                s[k] += start.elapsed().as_secs_f64();
            }
        }
        self.time_s += self.params.dt_s;
        self.steps += 1;
    }

    /// The force balance of the last step's forces (SPEC §9.1's equilibrium criterion).
    pub fn force_balance(&self) -> ForceBalance {
        cpu::force_balance(&self.forces, &self.particles)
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

    /// The first sign of a blow-up, as a message naming the particle: a non-finite
    /// position or velocity, a speed above [`BLOWUP_SPEED_M_PER_S`], or a position more than
    /// [`ESCAPE_FACTOR`] × `length_m` (the die radius) from the origin.
    pub fn blow_up(&self, length_m: f64) -> Option<String> {
        let p = &self.particles;
        if let Some(i) = self.first_non_finite() {
            return Some(format!(
                "particle {i} has a non-finite state (position {}, velocity {})",
                p.pos[i], p.vel[i]
            ));
        }
        let (i, v) = p
            .vel
            .iter()
            .map(|v| v.length())
            .enumerate()
            .fold((0, 0.0), |a, (i, v)| if v > a.1 { (i, v) } else { a });
        if v > BLOWUP_SPEED_M_PER_S {
            return Some(format!(
                "particle {i} moves at {v:.3e} m/s, above the blow-up bound of \
                 {BLOWUP_SPEED_M_PER_S} m/s (the time step is too large, or the contact \
                 stiffness too high for it)"
            ));
        }
        let far = ESCAPE_FACTOR * length_m;
        (0..p.len()).find(|&i| p.pos[i].length() > far).map(|i| {
            format!(
                "particle {i} escaped the domain: at {} m, more than {far:.3e} m from the die \
                 centre",
                p.pos[i]
            )
        })
    }

    /// First particle with a non-finite position or velocity, if any.
    pub fn first_non_finite(&self) -> Option<usize> {
        (0..self.particles.len())
            .find(|&i| !(self.particles.pos[i].is_finite() && self.particles.vel[i].is_finite()))
    }
}
