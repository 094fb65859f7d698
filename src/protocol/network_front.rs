//! The network front (issue 25, `swelling.front = { model = "network" }`): instead of
//! Table 6's prescribed y = a·t^b, the liquid finds its own way into the tablet through its
//! pore network (`analysis::network`) by capillary imbibition (`physics::imbibition`),
//! while the particles it reaches swell and the pores change.
//!
//! At every swelling update (docs/pores.md, "The network front"):
//! 1. the network is rebuilt from the particles as they are, and the liquid carried over
//!    from the last one: a body with the same four particles keeps its state (a filling
//!    one its liquid volume), a new body (a changed tetrahedron) is full where at least
//!    half the old bodies it shares a face with were, and the saturated domain keeps in
//!    step with the reservoir: what its changed volume needs is drawn in, what it no
//!    longer holds is pushed back (`exchanged_m3`);
//! 2. a particle is wetted once it is a corner of a full body (the liquid touches it) and
//!    swells by the single-particle model from then on (Eq. 4–12, as under a prescribed
//!    front);
//! 3. over the update interval the imbibition runs on this network, its full bodies
//!    losing the water their particles took up in the update (each particle's uptake, the
//!    growth of its volume, split equally between its full bodies): the uptake of Eq. 4–5
//!    is removed from the liquid.
//!
//! The liquid balance — entered through the top + exchanged at rebuilds = held in the pores
//! + absorbed by particles — holds to rounding at every update.

use std::collections::{BTreeMap, HashMap};

use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

use crate::analysis::network::{PoreNetwork, ThroatCircle};
use crate::config::NetworkLiquid;
use crate::physics::imbibition::{BodyState, FlowNetwork, Imbibition, Liquid};

/// The liquid between two rebuilds, keyed by each body's four particles (their ids at the
/// start of the run, so that spheres carried off do not renumber it): what a rebuilt
/// network inherits and a checkpoint keeps.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LiquidState {
    pub keys: Vec<[u32; 4]>,
    pub state: Vec<BodyState>,
    /// Liquid in each body (m³).
    pub liquid_m3: Vec<f64>,
    /// Entered through the top surface (m³).
    pub entered_m3: f64,
    /// Drawn from the reservoir (positive) or pushed back (negative) at rebuilds (m³).
    pub exchanged_m3: f64,
    /// Taken up by the particles (m³).
    pub absorbed_m3: f64,
    /// Uptake asked of full bodies the liquid does not reach, not taken (m³).
    pub unsupplied_m3: f64,
    /// Uptake of wetted particles with no full body at hand, not taken (m³).
    pub stranded_m3: f64,
    /// Pressure solves done again with the diagonal preconditioner, and those left above
    /// the residual check (`physics::imbibition`).
    pub retried_solves: u64,
    pub unsolved: u64,
    /// Passes of the imbibition and pressure solves (`physics::imbibition`).
    #[serde(default)]
    pub passes: u64,
    #[serde(default)]
    pub solves: u64,
}

impl LiquidState {
    /// Liquid in the pores (m³).
    pub fn held_m3(&self) -> f64 {
        self.liquid_m3.iter().sum()
    }

    /// entered + exchanged − held − absorbed (m³): zero but for rounding.
    pub fn imbalance_m3(&self) -> f64 {
        self.entered_m3 + self.exchanged_m3 - self.held_m3() - self.absorbed_m3
    }
}

/// The network front of a run.
#[derive(Debug, Clone)]
pub struct NetworkFront {
    liquid: Liquid,
    /// cos θ of each material.
    cos_theta: Vec<f64>,
    /// The imbibition's batch window (s) and fraction.
    event_window_s: f64,
    event_fraction: f64,
    /// The liquid after the last interval.
    pub carried: LiquidState,
    /// The network of the last rebuild, its flow network and its imbibition.
    pub network: PoreNetwork,
    flow: FlowNetwork,
    imbibition: Option<Imbibition>,
    /// Centroid of each body's four centres (m).
    centroids: Vec<DVec3>,
}

/// The front at an output, from the network of the last rebuild.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrontStats {
    /// Mean over the tablet's cross-section of the depth of the liquid below the initial top
    /// surface (m): in each column, the depth of its deepest full body's centroid (0 where
    /// none is full).
    pub depth_mean_m: f64,
    /// Standard deviation of the columns' depths (m).
    pub depth_spread_m: f64,
    /// Liquid held / void volume of all bodies.
    pub filled_fraction: f64,
    /// 10th, 50th and 90th percentile of the radii of the open throats between a full and a
    /// not yet full body (the menisci's way on; m; NaN when there is none).
    pub front_throat_radius_m: [f64; 3],
}

impl NetworkFront {
    /// A dry tablet of materials with contact angles `contact_angle_rad` (per material).
    pub fn new(liquid: NetworkLiquid, contact_angle_rad: &[f64]) -> NetworkFront {
        NetworkFront::resume(liquid, contact_angle_rad, LiquidState::default())
    }

    /// The front with the liquid of a checkpoint.
    pub fn resume(
        liquid: NetworkLiquid,
        contact_angle_rad: &[f64],
        carried: LiquidState,
    ) -> NetworkFront {
        NetworkFront {
            liquid: Liquid {
                surface_tension_n_per_m: liquid.surface_tension_n_per_m,
                viscosity_pa_s: liquid.viscosity_pa_s,
                // Unused: every body has its own cos θ.
                contact_angle_rad: 0.0,
            },
            cos_theta: contact_angle_rad.iter().map(|a| a.cos()).collect(),
            event_window_s: liquid.event_window_s,
            event_fraction: liquid.event_fraction,
            carried,
            network: PoreNetwork::default(),
            flow: FlowNetwork::default(),
            imbibition: None,
            centroids: Vec::new(),
        }
    }

    /// Sets the imbibition's event fraction (`physics::imbibition`) from the next rebuild
    /// on.
    pub fn set_event_fraction(&mut self, fraction: f64) {
        self.event_fraction = fraction;
    }

    /// Step 1: the network of the particles as they are (`ids`: each particle's id at the
    /// start, empty while it is its index), with the carried liquid.
    pub fn rebuild(&mut self, pos: &[DVec3], radius: &[f64], material: &[u32], ids: &[u32]) {
        let id = |i: u32| ids.get(i as usize).copied().unwrap_or(i);
        let network = PoreNetwork::of_spheres(pos, radius);
        let mut flow = network.flow_network(&self.liquid);
        flow.cos_theta = network
            .bodies
            .iter()
            .map(|b| corner_mean(&b.unit.particles, |p| self.cos_theta[material[p] as usize]))
            .collect();
        let keys: Vec<[u32; 4]> = network
            .bodies
            .iter()
            .map(|b| {
                let mut k = b.unit.particles.map(id);
                k.sort_unstable();
                k
            })
            .collect();
        self.centroids = network
            .bodies
            .iter()
            .map(|b| corner_mean(&b.unit.particles, |p| pos[p]))
            .collect();
        let mut imbibition = inherit(&self.carried, &keys, &flow);
        imbibition.batch_window_s = self.event_window_s;
        imbibition.batch_fraction = self.event_fraction;
        let held_before = self.carried.held_m3();
        let mut carried = carried_state(&self.carried, keys, &imbibition, &flow);
        // What the pores hold now that the imbibition did not bring in is the exchange
        // with the reservoir.
        carried.exchanged_m3 += carried.held_m3() - held_before;
        self.carried = carried;
        self.network = network;
        self.flow = flow;
        self.imbibition = Some(imbibition);
    }

    /// Step 2: which of the `n` particles the liquid touches (a corner of a full body).
    pub fn touched(&self, n: usize) -> Vec<bool> {
        let mut touched = vec![false; n];
        if let Some(imb) = &self.imbibition {
            for (b, s) in self.network.bodies.iter().zip(&imb.state) {
                if *s == BodyState::Full {
                    for &p in &b.unit.particles {
                        touched[p as usize] = true;
                    }
                }
            }
        }
        touched
    }

    /// Step 3: the imbibition over `interval_s`, the particles having taken up
    /// `uptake_m3[i]` in the update (their volume growth).
    pub fn advance(&mut self, uptake_m3: &[f64], interval_s: f64) {
        let Some(imb) = &mut self.imbibition else {
            return;
        };
        let mut full_of: Vec<u32> = vec![0; uptake_m3.len()];
        for (b, s) in self.network.bodies.iter().zip(&imb.state) {
            if *s == BodyState::Full {
                for &p in &b.unit.particles {
                    full_of[p as usize] += 1;
                }
            }
        }
        let mut sink = vec![0.0; self.flow.volume_m3.len()];
        for (b, (s, sink)) in self
            .network
            .bodies
            .iter()
            .zip(imb.state.iter().zip(&mut sink))
        {
            if *s == BodyState::Full {
                *sink = b
                    .unit
                    .particles
                    .iter()
                    .map(|&p| uptake_m3[p as usize] / full_of[p as usize] as f64)
                    .sum::<f64>()
                    / interval_s;
            }
        }
        let stranded: f64 = uptake_m3
            .iter()
            .zip(&full_of)
            .filter(|(_, &k)| k == 0)
            .map(|(u, _)| u)
            .sum();
        imb.advance(&self.flow, &self.liquid, &sink, interval_s);
        let keys = std::mem::take(&mut self.carried.keys);
        let mut carried = carried_state(&self.carried, keys, imb, &self.flow);
        carried.stranded_m3 += stranded;
        self.carried = carried;
        // The counters are carried: a second interval on the same network counts its own.
        (imb.retried_solves, imb.unsolved, imb.passes, imb.solves) = (0, 0, 0, 0);
    }

    /// The front at an output: columns of side `column_m` over the cross-section, depths
    /// below `top0_m`.
    pub fn stats(&self, top0_m: f64, column_m: f64) -> FrontStats {
        let mut fs = FrontStats {
            depth_mean_m: 0.0,
            depth_spread_m: 0.0,
            filled_fraction: 0.0,
            front_throat_radius_m: [f64::NAN; 3],
        };
        let Some(imb) = &self.imbibition else {
            return fs;
        };
        let void: f64 = self.flow.volume_m3.iter().sum();
        if void > 0.0 {
            fs.filled_fraction = self.carried.held_m3() / void;
        }
        let column = |c: DVec3| {
            let k = (DVec2::new(c.x, c.y) / column_m).floor();
            (k.x as i64, k.y as i64)
        };
        // Ordered, so that the sums below (and the outputs) do not depend on a hash seed.
        let mut deepest: BTreeMap<(i64, i64), f64> = BTreeMap::new();
        for (c, s) in self.centroids.iter().zip(&imb.state) {
            let d = deepest.entry(column(*c)).or_insert(0.0);
            if *s == BodyState::Full {
                *d = d.max(top0_m - c.z);
            }
        }
        let depths: Vec<f64> = deepest.values().copied().collect();
        if !depths.is_empty() {
            let n = depths.len() as f64;
            let mean = depths.iter().sum::<f64>() / n;
            let var = depths.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n;
            fs.depth_mean_m = mean;
            fs.depth_spread_m = var.sqrt();
        }
        let mut radii: Vec<f64> = self
            .network
            .throats
            .iter()
            .filter(|t| {
                let [a, b] = t.bodies.map(|j| imb.state[j as usize] == BodyState::Full);
                a != b
            })
            .filter_map(|t| match t.circle {
                ThroatCircle::Open { radius_m, .. } if radius_m > 0.0 => Some(radius_m),
                _ => None,
            })
            .collect();
        radii.sort_by(f64::total_cmp);
        if !radii.is_empty() {
            fs.front_throat_radius_m = [0.1, 0.5, 0.9].map(|q| percentile(&radii, q));
        }
        fs
    }
}

/// The mean of `f` over a body's four particles.
fn corner_mean<T>(particles: &[u32; 4], f: impl Fn(usize) -> T) -> T
where
    T: std::iter::Sum<T> + std::ops::Div<f64, Output = T>,
{
    particles.iter().map(|&p| f(p as usize)).sum::<T>() / 4.0
}

/// The `q`-quantile of ascending `v` (linear between ranks).
fn percentile(v: &[f64], q: f64) -> f64 {
    let x = q * (v.len() - 1) as f64;
    let (lo, hi) = (x.floor() as usize, x.ceil() as usize);
    v[lo] + (x - lo as f64) * (v[hi] - v[lo])
}

/// The liquid state of `imb` on `flow` with its `keys`, the totals carried on from `old`.
fn carried_state(
    old: &LiquidState,
    keys: Vec<[u32; 4]>,
    imb: &Imbibition,
    flow: &FlowNetwork,
) -> LiquidState {
    let liquid_m3: Vec<f64> = imb
        .fill
        .iter()
        .zip(&flow.volume_m3)
        .map(|(f, v)| f * v)
        .collect();
    LiquidState {
        keys,
        state: imb.state.clone(),
        liquid_m3,
        entered_m3: imb.entered_m3,
        exchanged_m3: old.exchanged_m3,
        absorbed_m3: imb.absorbed_m3,
        unsupplied_m3: imb.unsupplied_m3,
        stranded_m3: old.stranded_m3,
        retried_solves: old.retried_solves + imb.retried_solves,
        unsolved: old.unsolved + imb.unsolved,
        passes: old.passes + imb.passes,
        solves: old.solves + imb.solves,
    }
}

/// The imbibition of a rebuilt network (`keys`, `flow`) that inherits `old`'s liquid (the
/// module's step 1); its totals are `old`'s.
fn inherit(old: &LiquidState, keys: &[[u32; 4]], flow: &FlowNetwork) -> Imbibition {
    let n = keys.len();
    if old.keys.is_empty() {
        return Imbibition::new(flow);
    }
    let by_key: HashMap<[u32; 4], usize> = old
        .keys
        .iter()
        .enumerate()
        .map(|(k, key)| (*key, k))
        .collect();
    let mut by_face: HashMap<[u32; 3], Vec<usize>> = HashMap::new();
    for (k, key) in old.keys.iter().enumerate() {
        for f in faces(key) {
            by_face.entry(f).or_default().push(k);
        }
    }
    let mut state = vec![BodyState::Empty; n];
    let mut fill = vec![0.0; n];
    for (j, key) in keys.iter().enumerate() {
        let v = flow.volume_m3[j];
        if let Some(&k) = by_key.get(key) {
            match old.state[k] {
                BodyState::Full => {
                    state[j] = BodyState::Full;
                    fill[j] = 1.0;
                }
                BodyState::Filling => {
                    state[j] = BodyState::Filling;
                    fill[j] = if v > 0.0 {
                        (old.liquid_m3[k] / v).min(1.0)
                    } else {
                        1.0
                    };
                }
                BodyState::Empty => {}
            }
            continue;
        }
        let near: Vec<usize> = faces(key)
            .iter()
            .filter_map(|f| by_face.get(f))
            .flatten()
            .copied()
            .collect();
        let full = near
            .iter()
            .filter(|&&k| old.state[k] == BodyState::Full)
            .count();
        if !near.is_empty() && 2 * full >= near.len() {
            state[j] = BodyState::Full;
            fill[j] = 1.0;
        }
    }
    // A filling body the carried liquid fills is full.
    for j in 0..n {
        if state[j] == BodyState::Filling && fill[j] >= 1.0 {
            state[j] = BodyState::Full;
            fill[j] = 1.0;
        }
    }
    let mut imb = Imbibition::with_state(flow, state, fill);
    // Menisci where the liquid now meets a dry body; none where it no longer does.
    for j in 0..n {
        let at_liquid = imb.has_inlet(j)
            || imb
                .neighbours(j)
                .iter()
                .any(|&(k, _)| imb.state[k as usize] == BodyState::Full);
        match imb.state[j] {
            BodyState::Empty if at_liquid => imb.state[j] = BodyState::Filling,
            BodyState::Filling if !at_liquid && imb.fill[j] == 0.0 => {
                imb.state[j] = BodyState::Empty
            }
            _ => {}
        }
    }
    imb.entered_m3 = old.entered_m3;
    imb.absorbed_m3 = old.absorbed_m3;
    imb.unsupplied_m3 = old.unsupplied_m3;
    imb
}

/// The four faces (three particles, ascending) of a body's ascending key.
fn faces(key: &[u32; 4]) -> [[u32; 3]; 4] {
    std::array::from_fn(|skip| {
        let mut f = [0; 3];
        let mut k = 0;
        for (i, &p) in key.iter().enumerate() {
            if i != skip {
                f[k] = p;
                k += 1;
            }
        }
        f
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::units::fcc_lattice;

    fn water() -> NetworkLiquid {
        NetworkLiquid {
            surface_tension_n_per_m: 0.0728,
            viscosity_pa_s: 1.002e-3,
            event_window_s: 0.0,
            event_fraction: 0.0,
        }
    }

    #[test]
    fn faces_of_a_key_leave_out_one_particle_each() {
        assert_eq!(
            faces(&[1, 4, 6, 9]),
            [[4, 6, 9], [1, 6, 9], [1, 4, 9], [1, 4, 6]]
        );
    }

    #[test]
    fn percentiles_interpolate_between_ranks() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(percentile(&v, 0.5), 3.0);
        assert!((percentile(&v, 0.1) - 1.4).abs() < 1e-12);
        assert_eq!(percentile(&[7.0], 0.9), 7.0);
    }

    /// A loose FCC block, its spheres shrunk so that every throat is open, swelling while
    /// the liquid enters from the top: the liquid balance holds to 1e-9 at every update,
    /// through rebuilds, and a moved sphere changes the network without losing liquid.
    #[test]
    fn the_liquid_balance_holds_through_uptake_and_rebuilds() {
        let mut pos = fcc_lattice(3, 50e-6);
        let mut radius = vec![0.8 * 50e-6; pos.len()];
        let material = vec![0u32; pos.len()];
        let mut front = NetworkFront::new(water(), &[40f64.to_radians()]);
        let interval = 2e-4;
        let mut wetted_ever = 0;
        for update in 0..30 {
            if update == 15 {
                // A rearrangement: one sphere moves, its tetrahedra change.
                pos[10] += DVec3::new(3e-6, -2e-6, 4e-6);
            }
            front.rebuild(&pos, &radius, &material, &[]);
            let touched = front.touched(pos.len());
            wetted_ever = wetted_ever.max(touched.iter().filter(|t| **t).count());
            // Each touched sphere grows its volume by 0.1% an update.
            let uptake: Vec<f64> = touched
                .iter()
                .zip(&radius)
                .map(|(t, r)| {
                    if *t {
                        1e-3 * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3)
                    } else {
                        0.0
                    }
                })
                .collect();
            for (r, u) in radius.iter_mut().zip(&uptake) {
                *r = (r.powi(3) + u * 3.0 / (4.0 * std::f64::consts::PI)).cbrt();
            }
            front.advance(&uptake, interval);
            let c = &front.carried;
            let scale = c.entered_m3.abs().max(c.held_m3());
            assert!(
                c.imbalance_m3().abs() <= 1e-9 * scale,
                "update {update}: imbalance {:e} of {:e}",
                c.imbalance_m3(),
                scale
            );
        }
        let c = &front.carried;
        assert!(c.absorbed_m3 > 0.0, "{c:?}");
        assert!(c.exchanged_m3 != 0.0);
        assert!(wetted_ever > 0);
        let stats = front.stats(pos.iter().map(|p| p.z).fold(f64::MIN, f64::max), 100e-6);
        assert!(stats.filled_fraction > 0.0 && stats.filled_fraction <= 1.0);
        assert!(stats.depth_mean_m > 0.0, "{stats:?}");
    }

    /// A network rebuilt from the same spheres inherits every body's state and liquid as
    /// it was, and exchanges nothing.
    #[test]
    fn a_rebuild_of_unchanged_spheres_changes_nothing() {
        let pos = fcc_lattice(2, 50e-6);
        let radius = vec![0.8 * 50e-6; pos.len()];
        let material = vec![0u32; pos.len()];
        let mut front = NetworkFront::new(water(), &[0.5]);
        front.rebuild(&pos, &radius, &material, &[]);
        front.advance(&vec![0.0; pos.len()], 1e-4);
        let before = front.carried.clone();
        assert!(before.held_m3() > 0.0);
        front.rebuild(&pos, &radius, &material, &[]);
        let after = &front.carried;
        assert_eq!(after.state, before.state);
        assert_eq!(after.exchanged_m3, before.exchanged_m3);
        for (a, b) in after.liquid_m3.iter().zip(&before.liquid_m3) {
            assert!((a - b).abs() <= 1e-15 * b.abs().max(1e-30), "{a} {b}");
        }
        assert_eq!((after.passes, after.solves), (before.passes, before.solves));
    }

    /// The imbibition's counters are carried once: two intervals on one network count the
    /// passes of each, as one interval and a rebuild between would.
    #[test]
    fn the_counters_count_each_interval_once() {
        let pos = fcc_lattice(2, 50e-6);
        let radius = vec![0.8 * 50e-6; pos.len()];
        let material = vec![0u32; pos.len()];
        let dry = vec![0.0; pos.len()];
        let mut twice = NetworkFront::new(water(), &[0.5]);
        twice.rebuild(&pos, &radius, &material, &[]);
        twice.advance(&dry, 5e-5);
        let first = twice.carried.passes;
        twice.advance(&dry, 5e-5);
        let mut rebuilt = NetworkFront::new(water(), &[0.5]);
        rebuilt.rebuild(&pos, &radius, &material, &[]);
        rebuilt.advance(&dry, 5e-5);
        rebuilt.rebuild(&pos, &radius, &material, &[]);
        rebuilt.advance(&dry, 5e-5);
        assert!(first > 0);
        assert_eq!(twice.carried.passes, rebuilt.carried.passes);
        assert_eq!(twice.carried.solves, rebuilt.carried.solves);
    }
}
