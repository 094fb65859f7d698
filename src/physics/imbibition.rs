//! Capillary imbibition of a pore network (issue 25): liquid from a reservoir at the inlet
//! faces fills the bodies of a network through Hagen–Poiseuille throats, pulled by the
//! capillary suction of its menisci.
//!
//! The model (docs/pores.md, "Imbibition"), a dynamic pore-network model with one meniscus
//! per filling body:
//!
//! - a body is *empty*, *filling* (0 ≤ fill < 1, a meniscus in it) or *full*;
//! - a filling body's liquid is at the capillary pressure of its meniscus,
//!   p = −2γ·cosθ / r (r its entry radius: the pore body's radius), the reservoir at 0, the
//!   air everywhere at 0 (it escapes freely);
//! - the full bodies' pressures follow from conservation: for each, Σ g·(p_nb − p) over its
//!   throats to full and filling bodies and to the reservoir equals its absorption sink;
//!   a throat of radius r_t and length L carries g = π·r_t⁴ / (8·μ·L);
//! - a filling body takes Σ g·(p_nb − p) from its full neighbours and the reservoir;
//! - once full, its empty neighbours start filling (θ < 90°: a wetting liquid enters every
//!   open throat of its own accord; closed throats, with no radius, carry nothing).
//!
//! Between two events (a body becoming full) every pressure is constant, so the fills grow
//! linearly and the next event time is exact: the solver steps from event to event, with no
//! time step of its own. The straight capillary of this model, a chain of bodies of volume
//! π·r²·L joined by throats of radius r and length L, follows Washburn's
//! l² = γ·r·cosθ·t/(2μ) up to a factor (k + 1)/k at the k-th body (the throat into the
//! filling body is counted whole while it fills).

use std::f64::consts::PI;

/// The liquid and its wetting of the solid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Liquid {
    pub surface_tension_n_per_m: f64,
    pub viscosity_pa_s: f64,
    /// Contact angle on the solid (radians, below π/2 for imbibition).
    pub contact_angle_rad: f64,
}

impl Liquid {
    /// Capillary suction 2γ·cosθ / r of a meniscus of radius `r_m` (Pa).
    pub fn suction_pa(&self, r_m: f64) -> f64 {
        self.suction_with_cos_pa(self.contact_angle_rad.cos(), r_m)
    }

    /// Capillary suction 2γ·cosθ / r with the given cos θ (a body whose solid is not the
    /// liquid's own angle, [`FlowNetwork::cos_theta`]).
    pub fn suction_with_cos_pa(&self, cos_theta: f64, r_m: f64) -> f64 {
        2.0 * self.surface_tension_n_per_m * cos_theta / r_m
    }

    /// Hagen–Poiseuille conductance π·r⁴ / (8·μ·L) of a throat (m³/(s·Pa)).
    pub fn conductance(&self, radius_m: f64, length_m: f64) -> f64 {
        PI * radius_m.powi(4) / (8.0 * self.viscosity_pa_s * length_m)
    }
}

/// The network as the imbibition sees it.
#[derive(Debug, Clone, Default)]
pub struct FlowNetwork {
    /// Void volume of each body (m³).
    pub volume_m3: Vec<f64>,
    /// Entry radius of each body (m): its meniscus' radius while it fills.
    pub radius_m: Vec<f64>,
    /// Throats: the two bodies and the conductance.
    pub throats: Vec<(u32, u32, f64)>,
    /// Inlet throats from the reservoir: the body and the conductance.
    pub inlets: Vec<(u32, f64)>,
    /// cos θ of each body's meniscus (the wetting of its own solid); empty: every body
    /// takes the liquid's [`Liquid::contact_angle_rad`].
    pub cos_theta: Vec<f64>,
}

impl FlowNetwork {
    /// The suction of body `j`'s meniscus (Pa).
    fn suction_pa(&self, liquid: &Liquid, j: usize) -> f64 {
        match self.cos_theta.get(j) {
            Some(&c) => liquid.suction_with_cos_pa(c, self.radius_m[j]),
            None => liquid.suction_pa(self.radius_m[j]),
        }
    }
}

/// The state of each body.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum BodyState {
    Empty,
    Filling,
    Full,
}

/// An imbibition in progress.
#[derive(Debug, Clone)]
pub struct Imbibition {
    pub state: Vec<BodyState>,
    /// Filled fraction of each body.
    pub fill: Vec<f64>,
    /// Process time (s).
    pub time_s: f64,
    /// Liquid that entered from the reservoir, and that the sinks took (m³).
    pub entered_m3: f64,
    pub absorbed_m3: f64,
    /// Sinks asked of full bodies that no liquid reaches (a pocket cut off from the
    /// reservoir and every meniscus): not taken, so not in `absorbed_m3` (m³).
    pub unsupplied_m3: f64,
    /// Time at which each body became full (NaN: not yet, or full already when the
    /// imbibition was made, [`Imbibition::with_state`]).
    pub full_at_s: Vec<f64>,
    /// Events closer than this (s) are taken together: each pass advances by at least it,
    /// and every body that fills within the pass fills; its overflow (what the pass's
    /// frozen pressures would have pushed in after it filled) goes on into the filling
    /// bodies beside it as far as they have room, the rest never enters. 0: exact, one
    /// event a pass.
    pub batch_window_s: f64,
    /// A pass also lasts until at least this fraction of the advancing menisci (filling
    /// bodies with inflow) have filled, if that is longer than `batch_window_s`: the pass
    /// follows the front's own pace where its events are sparser than the window. 0: off.
    pub batch_fraction: f64,
    /// Passes of [`Imbibition::advance`] and pressure solves (a pass solves again for each
    /// round of held menisci), since the imbibition was made (diagnostics).
    pub passes: u64,
    pub solves: u64,
    /// Pressure solves the incomplete factor did not bring to [`RESIDUAL_CHECK`] and the
    /// diagonal preconditioner did again, and those that neither did (diagnostics).
    pub retried_solves: u64,
    pub unsolved: u64,
    /// Pressure of each body at the last solve (Pa; 0 for empty ones, NaN for a filling
    /// one without an entry radius).
    pub pressure_pa: Vec<f64>,
    adjacency: Vec<Vec<(u32, f64)>>,
    inlet: Vec<f64>,
}

/// Throats and inlets whose conductance is below this fraction of the widest one's are
/// closed (a radius ratio of about 1/300: a 0.25-µm throat beside 80-µm surface openings).
pub const CONDUCTANCE_FLOOR: f64 = 1e-10;

/// An incomplete-Cholesky pivot below this fraction of its diagonal is replaced by the
/// diagonal.
const PIVOT_FLOOR: f64 = 1e-8;

/// True relative residual above which a solve is done again with the diagonal
/// preconditioner (the incomplete factor's recurrence may drift from the true residual).
const RESIDUAL_CHECK: f64 = 1e-9;

/// Relative residual at which the conjugate-gradient pressure solve stops.
const CG_TOLERANCE: f64 = 1e-13;

impl Imbibition {
    /// A dry network: the bodies with an inlet start filling.
    pub fn new(net: &FlowNetwork) -> Imbibition {
        let n = net.volume_m3.len();
        let mut imb = Imbibition::with_state(net, vec![BodyState::Empty; n], vec![0.0; n]);
        for j in 0..n {
            if imb.inlet[j] > 0.0 {
                imb.state[j] = BodyState::Filling;
            }
        }
        imb
    }

    /// An imbibition of `net` in the given state (a network rebuilt under liquid that was
    /// already in it): the time, the totals and the fill times start at zero and NaN, for
    /// the caller to carry over.
    pub fn with_state(net: &FlowNetwork, state: Vec<BodyState>, fill: Vec<f64>) -> Imbibition {
        let n = net.volume_m3.len();
        assert!(
            state.len() == n && fill.len() == n,
            "one state and fill per body"
        );
        // Throats far narrower than the widest carry nothing that matters, and in the solve
        // they make rows that no double-precision residual resolves: closed.
        let widest = net
            .throats
            .iter()
            .map(|t| t.2)
            .chain(net.inlets.iter().map(|i| i.1))
            .fold(0.0, f64::max);
        let floor = CONDUCTANCE_FLOOR * widest;
        let mut adjacency = vec![Vec::new(); n];
        for &(a, b, g) in &net.throats {
            if g > floor && a != b {
                adjacency[a as usize].push((b, g));
                adjacency[b as usize].push((a, g));
            }
        }
        let mut inlet = vec![0.0; n];
        for &(b, g) in &net.inlets {
            if g > floor {
                inlet[b as usize] += g;
            }
        }
        Imbibition {
            state,
            fill,
            time_s: 0.0,
            entered_m3: 0.0,
            absorbed_m3: 0.0,
            unsupplied_m3: 0.0,
            batch_window_s: 0.0,
            batch_fraction: 0.0,
            passes: 0,
            solves: 0,
            retried_solves: 0,
            unsolved: 0,
            full_at_s: vec![f64::NAN; n],
            pressure_pa: vec![0.0; n],
            adjacency,
            inlet,
        }
    }

    /// Whether body `j` has an inlet from the reservoir.
    pub fn has_inlet(&self, j: usize) -> bool {
        self.inlet[j] > 0.0
    }

    /// The open throats of body `j`: each neighbour and the conductance.
    pub fn neighbours(&self, j: usize) -> &[(u32, f64)] {
        &self.adjacency[j]
    }

    /// Liquid held in the bodies (m³).
    pub fn held_m3(&self, net: &FlowNetwork) -> f64 {
        self.fill
            .iter()
            .zip(&net.volume_m3)
            .map(|(f, v)| f * v)
            .sum()
    }

    /// Advances the imbibition by `duration_s`, the full bodies losing `sink_m3_per_s`
    /// each (the particles' uptake; zero for the others), event by event.
    pub fn advance(
        &mut self,
        net: &FlowNetwork,
        liquid: &Liquid,
        sink_m3_per_s: &[f64],
        duration_s: f64,
    ) {
        let end = self.time_s + duration_s;
        // Each pass either fills a body or ends the interval.
        loop {
            let remaining = end - self.time_s;
            if remaining <= 0.0 {
                break;
            }
            self.passes += 1;
            let (flux, inflow, supplied) = self.fluxes(net, liquid, sink_m3_per_s);
            // When each advancing meniscus would fill, and the next to.
            let mut times = Vec::new();
            let mut next: Option<(usize, f64)> = None;
            for (j, &q) in flux.iter().enumerate() {
                if self.state[j] != BodyState::Filling || q <= 0.0 {
                    continue;
                }
                let dt = ((1.0 - self.fill[j]) * net.volume_m3[j]).max(0.0) / q;
                times.push(dt);
                if next.is_none_or(|(_, t)| dt < t) {
                    next = Some((j, dt));
                }
            }
            // With a batch window or fraction, every body that fills within the pass
            // fills in it.
            let dt = next.map_or(remaining, |(_, t)| {
                let mut window = t.max(self.batch_window_s);
                if self.batch_fraction > 0.0 {
                    let k = (self.batch_fraction * times.len() as f64).ceil() as usize;
                    let k = k.clamp(1, times.len());
                    window = window.max(*times.select_nth_unstable_by(k - 1, f64::total_cmp).1);
                }
                window.min(remaining)
            });
            // The bodies that fill in the pass, with what the frozen pressures would have
            // pushed into each after it was full (its overflow).
            let mut filled = Vec::new();
            let mut overflow = 0.0;
            for (j, &q) in flux.iter().enumerate() {
                if self.state[j] != BodyState::Filling || q <= 0.0 {
                    continue;
                }
                let room = ((1.0 - self.fill[j]) * net.volume_m3[j]).max(0.0);
                let add = q * dt;
                if add >= room || next.is_some_and(|(k, t)| k == j && t <= dt) {
                    overflow += add - room;
                    self.fill[j] = 1.0;
                    filled.push((j, (add - room).max(0.0)));
                } else {
                    self.fill[j] += add / net.volume_m3[j];
                }
            }
            let (mut sunk, mut cut_off) = (0.0, 0.0);
            for j in (0..flux.len()).filter(|&j| self.state[j] == BodyState::Full) {
                let s = sink_m3_per_s.get(j).copied().unwrap_or(0.0);
                if supplied[j] {
                    sunk += s;
                } else {
                    cut_off += s;
                }
            }
            self.absorbed_m3 += sunk * dt;
            self.unsupplied_m3 += cut_off * dt;
            self.time_s += dt;
            if filled.is_empty() {
                self.entered_m3 += inflow * dt - overflow;
                break;
            }
            for &(j, _) in &filled {
                self.fill_body(j);
            }
            // The overflow goes on through the full body into the menisci beyond it, split
            // by the conductances of the throats to them (where the next solve's pressures
            // would send it first), as far as they have room; the rest never entered.
            let mut passed_on = 0.0;
            for &(j, over) in &filled {
                let state = &self.state;
                let on = || {
                    self.adjacency[j]
                        .iter()
                        .map(|&(k, g)| (k as usize, g))
                        .filter(|&(k, _)| state[k] == BodyState::Filling)
                };
                let total: f64 = on().map(|o| o.1).sum();
                if over <= 0.0 || total <= 0.0 {
                    continue;
                }
                for (k, g) in on() {
                    let room = ((1.0 - self.fill[k]) * net.volume_m3[k]).max(0.0);
                    let take = (over * g / total).min(room);
                    if take > 0.0 {
                        self.fill[k] += take / net.volume_m3[k];
                        passed_on += take;
                    }
                }
            }
            self.entered_m3 += inflow * dt - overflow + passed_on;
        }
        self.time_s = end;
    }

    /// One pressure solve of the present state (the full bodies' pressures, written to
    /// [`Imbibition::pressure_pa`]); returns the inflow from the reservoir (m³/s).
    pub fn solve(&mut self, net: &FlowNetwork, liquid: &Liquid, sink_m3_per_s: &[f64]) -> f64 {
        self.fluxes(net, liquid, sink_m3_per_s).1
    }

    fn fill_body(&mut self, j: usize) {
        self.fill[j] = 1.0;
        self.state[j] = BodyState::Full;
        self.full_at_s[j] = self.time_s;
        for &(k, _) in &self.adjacency[j] {
            if self.state[k as usize] == BodyState::Empty {
                self.state[k as usize] = BodyState::Filling;
            }
        }
    }

    /// Solves the full bodies' pressures; returns the flux into each filling body (m³/s),
    /// the inflow from the reservoir and which full bodies the liquid reaches (their sinks
    /// are taken). A meniscus does not recede: a filling body that the solve would drain
    /// (its neighbours pulling harder than its own meniscus) is held as it is, without
    /// flow, and the pressures are solved again without it.
    fn fluxes(
        &mut self,
        net: &FlowNetwork,
        liquid: &Liquid,
        sink: &[f64],
    ) -> (Vec<f64>, f64, Vec<bool>) {
        let n = self.state.len();
        let mut held = vec![false; n];
        loop {
            self.solves += 1;
            let (flux, inflow, supplied) = self.solve_with(net, liquid, sink, &held);
            let draining: Vec<usize> = (0..n)
                .filter(|&j| self.state[j] == BodyState::Filling && !held[j] && flux[j] < 0.0)
                .collect();
            if draining.is_empty() {
                return (flux, inflow, supplied);
            }
            for j in draining {
                held[j] = true;
            }
        }
    }

    /// One solve, the `held` filling bodies out of the flow.
    fn solve_with(
        &mut self,
        net: &FlowNetwork,
        liquid: &Liquid,
        sink: &[f64],
        held: &[bool],
    ) -> (Vec<f64>, f64, Vec<bool>) {
        let n = self.state.len();
        for j in 0..n {
            match self.state[j] {
                BodyState::Filling => self.pressure_pa[j] = -net.suction_pa(liquid, j),
                BodyState::Empty => self.pressure_pa[j] = 0.0,
                BodyState::Full => {} // the last solve's, the start of this one
            }
        }
        // Whether body j is a meniscus the flow sees: filling, not held, and with an entry
        // radius (a body with neither a pore body nor an open throat has none).
        let is_meniscus: Vec<bool> = (0..n)
            .map(|j| {
                self.state[j] == BodyState::Filling && !held[j] && self.pressure_pa[j].is_finite()
            })
            .collect();
        // The full bodies the liquid reaches: joined through full bodies to the reservoir
        // or to a meniscus. A pocket cut off from both has no pressure to solve for (its
        // rows alone are singular) and no supply for a sink: it takes no part.
        let mut supplied = vec![false; n];
        let mut queue: Vec<usize> = (0..n)
            .filter(|&j| {
                self.state[j] == BodyState::Full
                    && (self.inlet[j] > 0.0
                        || self.adjacency[j]
                            .iter()
                            .any(|&(nb, _)| is_meniscus[nb as usize]))
            })
            .collect();
        for &j in &queue {
            supplied[j] = true;
        }
        while let Some(j) = queue.pop() {
            for &(nb, _) in &self.adjacency[j] {
                let nb = nb as usize;
                if self.state[nb] == BodyState::Full && !supplied[nb] {
                    supplied[nb] = true;
                    queue.push(nb);
                }
            }
        }
        // The full bodies: (Σg)·p − Σ g·p_full = Σ g·p_filling − sink.
        let full: Vec<usize> = (0..n).filter(|&j| supplied[j]).collect();
        let mut index = vec![u32::MAX; n];
        for (k, &j) in full.iter().enumerate() {
            index[j] = k as u32;
        }
        let m = full.len();
        let mut diag = vec![0.0; m];
        let mut rhs = vec![0.0; m];
        for (k, &j) in full.iter().enumerate() {
            diag[k] = self.inlet[j];
            rhs[k] = -sink.get(j).copied().unwrap_or(0.0);
            for &(nb, g) in &self.adjacency[j] {
                let nb = nb as usize;
                if supplied[nb] {
                    diag[k] += g;
                } else if is_meniscus[nb] {
                    diag[k] += g;
                    rhs[k] += g * self.pressure_pa[nb];
                }
            }
        }
        // The matrix in compressed rows (columns ascending, the diagonal among them), and
        // its incomplete Cholesky factor as the preconditioner: the conductances span many
        // decades (r⁴), where a diagonal one needs hundreds of iterations.
        let mut a = Csr::default();
        for (k, &j) in full.iter().enumerate() {
            let mut row: Vec<(u32, f64)> = self.adjacency[j]
                .iter()
                .filter_map(|&(nb, g)| {
                    let i = index[nb as usize];
                    (i != u32::MAX).then_some((i, -g))
                })
                .collect();
            row.push((k as u32, diag[k]));
            row.sort_unstable_by_key(|e| e.0);
            a.push_row(&row);
        }
        let factor = IncompleteCholesky::of(&a);
        let apply = |x: &[f64], y: &mut [f64]| a.mul(x, y);
        let precondition = |r: &[f64], z: &mut [f64]| factor.solve(r, z);
        // Warm start: the last solve's pressures (a newly full body starts from its
        // meniscus' pressure); only the bodies near the last event change much.
        let start: Vec<f64> = full.iter().map(|&j| self.pressure_pa[j]).collect();
        let mut p = conjugate_gradient(&apply, &precondition, &rhs, start);
        if !solved(&apply, &rhs, &p) {
            self.retried_solves += 1;
            let jacobi = |r: &[f64], z: &mut [f64]| {
                for ((z, r), d) in z.iter_mut().zip(r).zip(&diag) {
                    *z = r / d;
                }
            };
            p = conjugate_gradient(&apply, &jacobi, &rhs, vec![0.0; rhs.len()]);
            if !solved(&apply, &rhs, &p) {
                self.unsolved += 1;
            }
        }
        for (k, &j) in full.iter().enumerate() {
            self.pressure_pa[j] = p[k];
        }
        let mut flux = vec![0.0; n];
        let mut inflow = 0.0;
        for (j, into) in flux.iter_mut().enumerate() {
            let flowing = supplied[j] || is_meniscus[j];
            if self.inlet[j] > 0.0 && flowing {
                let q = self.inlet[j] * (0.0 - self.pressure_pa[j]);
                inflow += q;
                if self.state[j] == BodyState::Filling {
                    *into += q;
                }
            }
            if !is_meniscus[j] {
                continue;
            }
            for &(nb, g) in &self.adjacency[j] {
                if supplied[nb as usize] {
                    *into += g * (self.pressure_pa[nb as usize] - self.pressure_pa[j]);
                }
            }
        }
        (flux, inflow, supplied)
    }
}

/// Whether `x` solves `A·x = b` to [`RESIDUAL_CHECK`] (the true residual, recomputed).
fn solved(apply: &dyn Fn(&[f64], &mut [f64]), b: &[f64], x: &[f64]) -> bool {
    let mut ax = vec![0.0; b.len()];
    apply(x, &mut ax);
    let norm = |v: &mut dyn Iterator<Item = f64>| v.map(|x| x * x).sum::<f64>().sqrt();
    let r = norm(&mut b.iter().zip(&ax).map(|(b, a)| b - a));
    let b = norm(&mut b.iter().copied());
    r.is_finite() && r <= RESIDUAL_CHECK * b.max(f64::MIN_POSITIVE)
}

/// A sparse symmetric matrix in compressed rows, each row's columns ascending.
#[derive(Debug, Default)]
struct Csr {
    start: Vec<usize>,
    col: Vec<u32>,
    val: Vec<f64>,
}

impl Csr {
    fn push_row(&mut self, row: &[(u32, f64)]) {
        if self.start.is_empty() {
            self.start.push(0);
        }
        for &(c, v) in row {
            self.col.push(c);
            self.val.push(v);
        }
        self.start.push(self.col.len());
    }

    fn rows(&self) -> usize {
        self.start.len().saturating_sub(1)
    }

    fn row(&self, i: usize) -> (&[u32], &[f64]) {
        let r = self.start[i]..self.start[i + 1];
        (&self.col[r.clone()], &self.val[r])
    }

    /// y = A·x.
    fn mul(&self, x: &[f64], y: &mut [f64]) {
        for (i, y) in y.iter_mut().enumerate().take(self.rows()) {
            let (c, v) = self.row(i);
            *y = c.iter().zip(v).map(|(&c, &v)| v * x[c as usize]).sum();
        }
    }
}

/// The incomplete Cholesky factor IC(0) of a symmetric positive definite [`Csr`]: the lower
/// triangular L with A's pattern whose L·Lᵀ matches A on that pattern. It exists for the
/// pressure matrices here (diagonally dominant with non-positive off-diagonals, an
/// M-matrix); a pivot that cancellation leaves below [`PIVOT_FLOOR`] of its diagonal takes
/// the diagonal instead.
struct IncompleteCholesky {
    /// Row i of L: columns ascending, the diagonal last.
    l: Csr,
}

impl IncompleteCholesky {
    fn of(a: &Csr) -> IncompleteCholesky {
        let mut l = Csr::default();
        for i in 0..a.rows() {
            let (cols, vals) = a.row(i);
            let mut row: Vec<(u32, f64)> = Vec::with_capacity(cols.len());
            let mut a_ii = 0.0;
            for (&k, &a_ik) in cols.iter().zip(vals) {
                let k = k as usize;
                if k > i {
                    break;
                }
                if k == i {
                    a_ii = a_ik;
                    break;
                }
                // L_ik = (a_ik − Σ_{j<k} L_ij·L_kj) / L_kk over the pattern.
                let (kc, kv) = l.row(k);
                let mut s = a_ik;
                let (mut p, mut q) = (0, 0);
                while p < row.len() && q + 1 < kc.len() {
                    match row[p].0.cmp(&kc[q]) {
                        std::cmp::Ordering::Less => p += 1,
                        std::cmp::Ordering::Greater => q += 1,
                        std::cmp::Ordering::Equal => {
                            s -= row[p].1 * kv[q];
                            p += 1;
                            q += 1;
                        }
                    }
                }
                row.push((k as u32, s / kv[kc.len() - 1]));
            }
            let pivot = a_ii - row.iter().map(|e| e.1 * e.1).sum::<f64>();
            // A pivot that cancellation has left tiny (a body joined to the rest by
            // throats far wider than its own way out) would make the factor ill
            // conditioned: it takes A's diagonal.
            let d = if pivot > PIVOT_FLOOR * a_ii {
                pivot
            } else {
                a_ii
            };
            row.push((i as u32, d.sqrt()));
            l.push_row(&row);
        }
        IncompleteCholesky { l }
    }

    /// z = (L·Lᵀ)⁻¹·r.
    fn solve(&self, r: &[f64], z: &mut [f64]) {
        let n = self.l.rows();
        // L·y = r, into z.
        for i in 0..n {
            let (c, v) = self.l.row(i);
            let last = c.len() - 1;
            let s: f64 = (0..last).map(|e| v[e] * z[c[e] as usize]).sum();
            z[i] = (r[i] - s) / v[last];
        }
        // Lᵀ·z = y, column by column from the bottom.
        for i in (0..n).rev() {
            let (c, v) = self.l.row(i);
            let last = c.len() - 1;
            z[i] /= v[last];
            let zi = z[i];
            for e in 0..last {
                z[c[e] as usize] -= v[e] * zi;
            }
        }
    }
}

/// Solves `A·x = b` for the symmetric positive definite `A` given by `apply`,
/// preconditioned by `precondition` (z = M⁻¹·r); to [`CG_TOLERANCE`] relative residual.
fn conjugate_gradient(
    apply: &dyn Fn(&[f64], &mut [f64]),
    precondition: &dyn Fn(&[f64], &mut [f64]),
    b: &[f64],
    start: Vec<f64>,
) -> Vec<f64> {
    let m = b.len();
    let mut x = start;
    if m == 0 {
        return x;
    }
    let b_norm = b.iter().map(|v| v * v).sum::<f64>().sqrt();
    if b_norm == 0.0 {
        return vec![0.0; m];
    }
    let mut ax = vec![0.0; m];
    apply(&x, &mut ax);
    let mut r: Vec<f64> = b.iter().zip(&ax).map(|(b, a)| b - a).collect();
    if r.iter().map(|v| v * v).sum::<f64>().sqrt() <= CG_TOLERANCE * b_norm {
        return x;
    }
    let mut z = vec![0.0; m];
    precondition(&r, &mut z);
    let mut p = z.clone();
    let mut rz: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
    let mut ap = vec![0.0; m];
    for _ in 0..10 * m + 100 {
        apply(&p, &mut ap);
        let alpha = rz / p.iter().zip(&ap).map(|(a, b)| a * b).sum::<f64>();
        for k in 0..m {
            x[k] += alpha * p[k];
            r[k] -= alpha * ap[k];
        }
        let r_norm = r.iter().map(|v| v * v).sum::<f64>().sqrt();
        if r_norm <= CG_TOLERANCE * b_norm || !r_norm.is_finite() {
            break;
        }
        precondition(&r, &mut z);
        let rz_new: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
        let beta = rz_new / rz;
        rz = rz_new;
        for k in 0..m {
            p[k] = z[k] + beta * p[k];
        }
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn water() -> Liquid {
        Liquid {
            surface_tension_n_per_m: 0.072,
            viscosity_pa_s: 1.0e-3,
            contact_angle_rad: 40f64.to_radians(),
        }
    }

    /// A chain of `n` bodies of volume `v` and entry radius `r`, joined by throats of
    /// conductance `g[k]` (the k-th joins body k − 1 to k; g[0] is the inlet into body 0).
    fn chain(v: f64, r: f64, g: &[f64]) -> FlowNetwork {
        let n = g.len();
        FlowNetwork {
            volume_m3: vec![v; n],
            radius_m: vec![r; n],
            throats: (1..n).map(|k| ((k - 1) as u32, k as u32, g[k])).collect(),
            inlets: vec![(0, g[0])],
            cos_theta: Vec::new(),
        }
    }

    /// On a tridiagonal matrix (a chain's) IC(0) has no fill-in to drop: it is the exact
    /// Cholesky factor, and its solve inverts the matrix; the CG with it converges at once.
    #[test]
    fn incomplete_cholesky_of_a_chain_is_exact() {
        let n = 6;
        let g = [3.0, 1.0, 1e-4, 10.0, 0.5];
        let mut a = Csr::default();
        for i in 0..n {
            let mut row = Vec::new();
            let mut d = if i == 0 { 2.0 } else { 0.0 };
            if i > 0 {
                row.push(((i - 1) as u32, -g[i - 1]));
                d += g[i - 1];
            }
            if i + 1 < n {
                d += g[i];
            }
            row.push((i as u32, d));
            if i + 1 < n {
                row.push(((i + 1) as u32, -g[i]));
            }
            a.push_row(&row);
        }
        let x: Vec<f64> = (0..n).map(|i| (i as f64 - 2.5).powi(3)).collect();
        let mut b = vec![0.0; n];
        a.mul(&x, &mut b);
        let f = IncompleteCholesky::of(&a);
        let mut z = vec![0.0; n];
        f.solve(&b, &mut z);
        for (z, x) in z.iter().zip(&x) {
            assert!((z - x).abs() <= 1e-9 * x.abs().max(1.0), "{z} against {x}");
        }
        let apply = |v: &[f64], y: &mut [f64]| a.mul(v, y);
        let pre = |r: &[f64], z: &mut [f64]| f.solve(r, z);
        let cg = conjugate_gradient(&apply, &pre, &b, vec![0.0; n]);
        for (c, x) in cg.iter().zip(&x) {
            assert!((c - x).abs() <= 1e-9 * x.abs().max(1.0), "{c} against {x}");
        }
    }

    /// A batch window fills every body that fills within it together, and the liquid that
    /// the frozen pressures would have pushed past a full body never enters: the balance
    /// holds exactly, and the front is within a window of the exact one.
    #[test]
    fn a_batch_window_keeps_the_balance_and_the_front_close() {
        let liquid = water();
        let (r, l) = (5e-6, 2e-6);
        let n = 400;
        let g = liquid.conductance(r, l);
        let net = chain(PI * r * r * l, r, &vec![g; n]);
        let sinks = vec![0.0; n];
        let mut exact = Imbibition::new(&net);
        exact.advance(&net, &liquid, &sinks, 2.6e-3);
        let mut batched = Imbibition::new(&net);
        batched.batch_window_s = 2e-6;
        batched.advance(&net, &liquid, &sinks, 2.6e-3);
        let full = |imb: &Imbibition| imb.state.iter().filter(|s| **s == BodyState::Full).count();
        let (a, b) = (full(&exact), full(&batched));
        assert!(a.abs_diff(b) <= 2, "{a} against {b} bodies full");
        let held = batched.held_m3(&net);
        assert!((batched.entered_m3 - held).abs() <= 1e-9 * held);
    }

    /// An event fraction lets a pass run until that fraction of the advancing menisci
    /// have filled: on a lattice whose throats' conductances span a decade (64 menisci,
    /// every one at its own pace) it takes a fraction of the exact passes, keeps the
    /// balance exactly, and stays on the exact front.
    #[test]
    fn an_event_fraction_takes_fewer_passes_and_stays_on_the_exact_front() {
        let liquid = water();
        let (nx, nz, l, r) = (8, 40, 10e-6, 2e-6);
        let mut net = lattice(nx, nz, l, r, None);
        for (k, t) in net.throats.iter_mut().enumerate() {
            t.2 *= 0.3 + 2.7 * ((k * 7919) % 101) as f64 / 100.0;
        }
        // Some bodies without void (closed units have none): an overflow must pass them by.
        for v in net.volume_m3.iter_mut().step_by(37) {
            *v = 0.0;
        }
        let sinks = vec![0.0; net.volume_m3.len()];
        let run = |fraction: f64| {
            let mut imb = Imbibition::new(&net);
            imb.batch_fraction = fraction;
            imb.advance(&net, &liquid, &sinks, 0.004);
            let full = imb.state.iter().filter(|s| **s == BodyState::Full).count();
            let held = imb.held_m3(&net);
            assert!(
                (imb.entered_m3 - held).abs() <= 1e-9 * held,
                "balance at {fraction}"
            );
            assert!(imb.fill.iter().all(|f| f.is_finite()), "a fill not finite");
            (full, imb.entered_m3, imb.passes)
        };
        let (full, entered, passes) = run(0.0);
        assert!(full > 400 && full < nx * nx * nz, "{full} bodies full");
        // Within 0.5% of the exact liquid and full bodies from a tenth of the menisci a pass
        // down (measured 0.09–0.10%: the overflow is sent on to the menisci beside the full
        // body, not where the next solve would take it; 0.75% at a fifth; dropped, as the
        // window alone did before, 10% at a fifth), in a third of the passes or fewer.
        for fraction in [0.1, 0.05] {
            let (f, e, p) = run(fraction);
            assert!(
                (e / entered - 1.0).abs() < 5e-3,
                "entered {e} against {entered} at {fraction}"
            );
            assert!(
                f.abs_diff(full) * 200 < full,
                "{f} full against {full} at {fraction}"
            );
            assert!(
                p * 3 < passes,
                "{p} passes at {fraction} against {passes} exact"
            );
        }
    }

    #[test]
    fn a_straight_capillary_follows_washburn() {
        let liquid = water();
        let (r, l) = (5e-6, 2e-6);
        let n = 400;
        let g = liquid.conductance(r, l);
        let net = chain(PI * r * r * l, r, &vec![g; n]);
        let mut imb = Imbibition::new(&net);
        let sinks = vec![0.0; n];
        imb.advance(&net, &liquid, &sinks, 2.6e-3);
        let k = imb
            .state
            .iter()
            .take_while(|s| **s == BodyState::Full)
            .count();
        assert!(k > 200 && k < n, "{k} bodies full");
        let washburn = |t: f64| {
            (liquid.surface_tension_n_per_m * r * liquid.contact_angle_rad.cos() * t
                / (2.0 * liquid.viscosity_pa_s))
                .sqrt()
        };
        for m in [200, k] {
            let t = imb.full_at_s[m - 1];
            let depth = m as f64 * l;
            // The model's (k + 1)/k in time, √ of it in depth: within 1% from 100 bodies.
            let rel = depth / washburn(t) - 1.0;
            assert!(rel.abs() < 0.01, "at {m}: {depth} vs {}", washburn(t));
            // And exactly the discrete law t_m = V·m(m + 1)/(2·g·pc).
            let exact = net.volume_m3[0] * (m * (m + 1)) as f64 / (2.0 * g * liquid.suction_pa(r));
            assert!((t / exact - 1.0).abs() < 1e-9, "{t} vs {exact}");
        }
        // Every body fills in order, and the liquid is where it entered.
        assert!(imb.full_at_s[..k].windows(2).all(|w| w[0] < w[1]));
        let held = imb.held_m3(&net);
        assert!((imb.entered_m3 - held).abs() <= 1e-9 * held);
    }

    /// A cubic lattice of `nx` × `nx` × `nz` bodies (spacing `l`), every throat of radius
    /// `r` but the vertical ones below layer `narrow` (radius `r_narrow`), inlets into the
    /// top layer (z = 0) of the same radius as the vertical throats above it.
    fn lattice(nx: usize, nz: usize, l: f64, r: f64, narrow: Option<(usize, f64)>) -> FlowNetwork {
        let liquid = water();
        let id = |x: usize, y: usize, z: usize| (z * nx * nx + y * nx + x) as u32;
        let mut net = FlowNetwork {
            volume_m3: vec![0.6 * l * l * l; nx * nx * nz],
            radius_m: vec![0.3 * l; nx * nx * nz],
            ..FlowNetwork::default()
        };
        for z in 0..nz {
            for y in 0..nx {
                for x in 0..nx {
                    let g = liquid.conductance(r, l);
                    if x + 1 < nx {
                        net.throats.push((id(x, y, z), id(x + 1, y, z), g));
                    }
                    if y + 1 < nx {
                        net.throats.push((id(x, y, z), id(x, y + 1, z), g));
                    }
                    if z + 1 < nz {
                        let rv = match narrow {
                            Some((layer, rn)) if z == layer => rn,
                            _ => r,
                        };
                        net.throats
                            .push((id(x, y, z), id(x, y, z + 1), liquid.conductance(rv, l)));
                    }
                    if z == 0 {
                        net.inlets.push((id(x, y, 0), g));
                    }
                }
            }
        }
        net
    }

    #[test]
    fn a_lattice_fills_layer_by_layer_with_depth_growing_as_the_root_of_time() {
        let liquid = water();
        let (nx, nz, l, r) = (4, 60, 10e-6, 2e-6);
        let net = lattice(nx, nz, l, r, None);
        let mut imb = Imbibition::new(&net);
        let sinks = vec![0.0; net.volume_m3.len()];
        imb.advance(&net, &liquid, &sinks, 0.03);
        // By symmetry every column is the chain of one body: layer m is full at
        // t_m = V·m(m + 1)/(2·g·pc), so depth² → 2·g·pc·l²·t/V (the lattice's prefactor).
        let (v, g, pc) = (
            net.volume_m3[0],
            liquid.conductance(r, l),
            liquid.suction_pa(0.3 * l),
        );
        let layers = (0..nz)
            .take_while(|&z| (0..nx * nx).all(|k| imb.state[z * nx * nx + k] == BodyState::Full))
            .count();
        assert!(layers > 30 && layers < nz, "{layers} layers full");
        for m in 1..=layers {
            let want = v * (m * (m + 1)) as f64 / (2.0 * g * pc);
            for k in 0..nx * nx {
                let t = imb.full_at_s[(m - 1) * nx * nx + k];
                assert!((t / want - 1.0).abs() < 1e-9, "layer {m}: {t} vs {want}");
            }
        }
        let m = layers;
        let t = imb.full_at_s[(m - 1) * nx * nx];
        let depth = m as f64 * l;
        let prefactor = 2.0 * g * pc * l * l / v;
        assert!((depth * depth / (prefactor * t) - m as f64 / (m + 1) as f64).abs() < 1e-9);
    }

    #[test]
    fn the_front_waits_at_a_layer_of_narrow_throats() {
        let liquid = water();
        let (nx, nz, l, r) = (3, 30, 10e-6, 2e-6);
        let layer = 10; // the throats from layer 10 to 11 are half as wide
        let net = lattice(nx, nz, l, r, Some((layer, 0.5 * r)));
        let mut imb = Imbibition::new(&net);
        imb.advance(&net, &liquid, &vec![0.0; net.volume_m3.len()], 0.2);
        let at = |z: usize| imb.full_at_s[z * nx * nx];
        // The chain again, with a resistance 16 times the others' between layers 10 and 11:
        // layer m (from 1) is full after Σ_{j ≤ m} V·R_j/pc with R_j the resistance from
        // the reservoir to layer j.
        let (v, g, pc) = (
            net.volume_m3[0],
            liquid.conductance(r, l),
            liquid.suction_pa(0.3 * l),
        );
        let mut t = 0.0;
        let mut resistance = 0.0;
        for z in 0..nz {
            resistance += if z == layer + 1 { 16.0 / g } else { 1.0 / g };
            t += v * resistance / pc;
            if imb.state[z * nx * nx] != BodyState::Full {
                break;
            }
            assert!(
                (at(z) / t - 1.0).abs() < 1e-9,
                "layer {z}: {} vs {t}",
                at(z)
            );
        }
        // It waits: the layer behind the narrow throats takes far longer than those before.
        let before = at(layer) - at(layer - 1);
        let across = at(layer + 1) - at(layer);
        assert!(across > 2.0 * before, "{across} vs {before}");
    }

    #[test]
    fn a_meniscus_is_held_while_a_narrower_one_pulls_harder_and_never_recedes() {
        // The inlet feeds body 0; from it a wide body 1 (weak suction) through a narrow
        // throat and a narrow body 2 (strong suction) through a wide one. While 2 fills, 0
        // is pulled below 1's meniscus pressure: 1 would drain, so it is held, with no flow.
        let liquid = water();
        let g = liquid.conductance(1e-6, 10e-6);
        let net = FlowNetwork {
            volume_m3: vec![1e-18, 1e-15, 1e-15],
            radius_m: vec![5e-6, 100e-6, 1e-6],
            throats: vec![(0, 1, g), (0, 2, 100.0 * g)],
            inlets: vec![(0, g)],
            cos_theta: Vec::new(),
        };
        let mut imb = Imbibition::new(&net);
        let sinks = [0.0; 3];
        imb.advance(&net, &liquid, &sinks, 1e-5);
        assert_eq!(imb.state[0], BodyState::Full);
        assert_eq!(imb.state[2], BodyState::Filling);
        assert!(
            imb.pressure_pa[0] < -liquid.suction_pa(100e-6),
            "0 pulls harder than 1"
        );
        assert_eq!(imb.fill[1], 0.0, "held, not drained");
        let until_full = 2.0 * 1e-15 / (g * liquid.suction_pa(1e-6));
        imb.advance(&net, &liquid, &sinks, until_full);
        assert_eq!(imb.state[2], BodyState::Full);
        // Once 2 is full, 0 sits between the reservoir and 1's meniscus: 1 fills.
        let before = imb.fill[1];
        imb.advance(&net, &liquid, &sinks, 1e-3);
        assert!(imb.fill[1] > before, "{} after {before}", imb.fill[1]);
        let held = imb.held_m3(&net);
        assert!((imb.entered_m3 - held).abs() <= 1e-9 * held);
    }

    #[test]
    fn a_body_without_an_entry_radius_and_an_isolated_full_body_leave_the_solve_finite() {
        let liquid = water();
        let g = liquid.conductance(1e-6, 10e-6);
        // Body 1 has no entry radius: no meniscus, it never fills and blocks the chain;
        // body 3 is joined to nothing.
        let net = FlowNetwork {
            volume_m3: vec![1e-18, 1e-18, 1e-18, 1e-18],
            radius_m: vec![5e-6, f64::NAN, 5e-6, 5e-6],
            throats: vec![(0, 1, g), (1, 2, g)],
            inlets: vec![(0, g)],
            cos_theta: Vec::new(),
        };
        let mut imb = Imbibition::new(&net);
        imb.state[3] = BodyState::Full;
        imb.fill[3] = 1.0;
        let sinks = [0.0; 4];
        imb.advance(&net, &liquid, &sinks, 1e-3);
        assert_eq!(
            imb.state[..3],
            [BodyState::Full, BodyState::Filling, BodyState::Empty]
        );
        assert_eq!(imb.fill[1], 0.0);
        // The full bodies' pressures are finite (body 1's, with no meniscus, is NaN: there
        // is none to give).
        assert!(
            [0, 3].iter().all(|&j| imb.pressure_pa[j].is_finite()),
            "{:?}",
            imb.pressure_pa
        );
        assert!(imb.entered_m3.is_finite());
        let held = imb.held_m3(&net) - 1e-18; // less the isolated body's
        assert!((imb.entered_m3 - held).abs() <= 1e-9 * held);
    }

    /// A throat 10¹² times narrower (in conductance) than the widest is closed: the body
    /// behind it never fills, and a full pocket behind it, cut off, has its sink counted
    /// as unsupplied, not taken, with the balance exact.
    #[test]
    fn a_throat_below_the_conductance_floor_is_closed() {
        let liquid = water();
        let g = liquid.conductance(2e-6, 10e-6);
        let mut net = chain(1e-18, 5e-6, &[g, g, g * 1e-12, g]);
        net.volume_m3[3] = 1e-18;
        let mut imb = Imbibition::new(&net);
        imb.state[3] = BodyState::Full;
        imb.fill[3] = 1.0;
        let sinks = [0.0, 1e-16, 0.0, 1e-16];
        imb.advance(&net, &liquid, &sinks, 1e-2);
        assert_eq!(imb.state[..2], [BodyState::Full, BodyState::Full]);
        // Body 2's way in from body 1 is closed: it stays empty.
        assert_eq!(imb.state[2], BodyState::Empty);
        assert_eq!(imb.fill[2], 0.0);
        assert!(imb.unsupplied_m3 > 0.0);
        let held = imb.held_m3(&net) - 1e-18; // less the pocket's own liquid
        let balance = imb.entered_m3 - held - imb.absorbed_m3;
        assert!(balance.abs() <= 1e-9 * imb.entered_m3, "{balance:e}");
    }

    #[test]
    fn entered_liquid_is_held_or_absorbed() {
        let liquid = water();
        let net = lattice(3, 12, 10e-6, 2e-6, Some((5, 1e-6)));
        let mut imb = Imbibition::new(&net);
        let n = net.volume_m3.len();
        // Each full body's particles take up a tenth of its void a millisecond.
        let sinks: Vec<f64> = net.volume_m3.iter().map(|v| 0.1 * v / 1e-3).collect();
        for _ in 0..40 {
            let sink: Vec<f64> = (0..n)
                .map(|j| {
                    if imb.state[j] == BodyState::Full {
                        sinks[j]
                    } else {
                        0.0
                    }
                })
                .collect();
            imb.advance(&net, &liquid, &sink, 2e-4);
        }
        let held = imb.held_m3(&net);
        assert!(imb.absorbed_m3 > 0.0 && held > 0.0);
        let balance = imb.entered_m3 - held - imb.absorbed_m3;
        assert!(
            balance.abs() <= 1e-9 * imb.entered_m3,
            "{balance} of {}",
            imb.entered_m3
        );
    }
}
