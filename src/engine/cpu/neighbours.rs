//! Stage 2, `neighbours`: Verlet list in CSR form with a skin, contact history carried over
//! by partner id (SPEC §11).

use rayon::prelude::*;

use super::bin::CellGrid;
use crate::engine::state::{NeighbourEntry, NeighbourList, PairPlan, Particles};

/// Builds the neighbour list of `particles` from the binned `grid`: every pair closer than
/// ri + rj + `skin_m` in both directions, sorted by partner id, histories copied from `old`,
/// and its [`PairPlan`].
pub fn neighbours(
    particles: &Particles,
    grid: &CellGrid,
    old: &NeighbourList,
    skin_m: f64,
) -> NeighbourList {
    let n = particles.len();
    let has_old = old.offsets.len() == n + 1;
    let lists: Vec<Vec<NeighbourEntry>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let pi = particles.pos[i];
            let ri = particles.radius[i];
            let c = grid.coords(pi);
            let mut found: Vec<u32> = Vec::new();
            for dz in -1..=1i64 {
                for dy in -1..=1i64 {
                    for dx in -1..=1i64 {
                        let q = [c[0] + dx, c[1] + dy, c[2] + dz];
                        if (0..3).any(|k| q[k] < 0 || q[k] >= grid.dims[k] as i64) {
                            continue;
                        }
                        for &j in grid.cell(grid.index(q)) {
                            let j = j as usize;
                            if j == i {
                                continue;
                            }
                            let reach = ri + particles.radius[j] + skin_m;
                            if (particles.pos[j] - pi).length_squared() < reach * reach {
                                found.push(j as u32);
                            }
                        }
                    }
                }
            }
            found.sort_unstable_by_key(|&j| particles.id[j as usize]);
            let previous = if has_old { old.of(i) } else { &[] };
            found
                .into_iter()
                .map(|j| {
                    let history = previous
                        .binary_search_by_key(&particles.id[j as usize], |e| {
                            particles.id[e.partner as usize]
                        })
                        .map(|k| previous[k].history)
                        .unwrap_or_default();
                    NeighbourEntry {
                        partner: j,
                        history,
                    }
                })
                .collect()
        })
        .collect();
    let mut offsets = Vec::with_capacity(n + 1);
    offsets.push(0u32);
    for l in &lists {
        offsets.push(offsets.last().copied().unwrap_or(0) + l.len() as u32);
    }
    // One allocation of the exact length (collecting the flattened lists would grow the
    // vector by doubling: up to twice the bytes of the engine's largest array).
    let mut entries = Vec::with_capacity(offsets[n] as usize);
    for l in lists {
        entries.extend(l);
    }
    let mut list = NeighbourList {
        offsets,
        entries,
        ref_pos: particles.pos.clone(),
        ref_radius: particles.radius.clone(),
        builds: old.builds + 1,
        plan: PairPlan::default(),
    };
    list.plan = pair_plan(&list, &particles.id);
    list
}

/// The [`PairPlan`] of `list` for particles of ids `ids`: a pair is owned by its smaller
/// id, or by the side that alone lists it (a list read back from elsewhere need not be
/// symmetric, and its rows are searched by partner id, so an unsorted row only makes both
/// sides evaluate the pair, as a full list does).
pub fn pair_plan(list: &NeighbourList, ids: &[u32]) -> PairPlan {
    let n = list.offsets.len().saturating_sub(1);
    // Per entry: `None` where the row owns it, else the index of the owner's copy.
    let other_copy: Vec<Vec<Option<u32>>> = (0..n)
        .into_par_iter()
        .map(|i| {
            list.of(i)
                .iter()
                .map(|e| {
                    let j = e.partner as usize;
                    if ids[i] < ids[j] {
                        return None;
                    }
                    list.of(j)
                        .binary_search_by_key(&ids[i], |m| ids[m.partner as usize])
                        .ok()
                        .map(|k| list.offsets[j] + k as u32)
                })
                .collect()
        })
        .collect();
    let mut pair_offsets = Vec::with_capacity(n + 1);
    pair_offsets.push(0u32);
    for row in &other_copy {
        let owned = row.iter().filter(|c| c.is_none()).count() as u32;
        pair_offsets.push(pair_offsets[pair_offsets.len() - 1] + owned);
    }
    // Owned entries take their pairs in row order; the other copies are filled after.
    let mut pair_of = Vec::with_capacity(list.entries.len());
    for (i, row) in other_copy.iter().enumerate() {
        let mut next = pair_offsets[i];
        for c in row {
            pair_of.push(if c.is_none() {
                next += 1;
                next - 1
            } else {
                u32::MAX
            });
        }
    }
    for (e, c) in other_copy.iter().flatten().enumerate() {
        if let Some(owner) = c {
            pair_of[e] = pair_of[*owner as usize];
        }
    }
    PairPlan {
        pair_offsets,
        pair_of,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::cpu::bin::bin;
    use glam::DVec3;

    #[test]
    fn list_is_symmetric_sorted_and_keeps_history() {
        let mut p = Particles::default();
        for k in 0..5 {
            p.push(DVec3::new(k as f64 * 1.9, 0.0, 0.0), 1.0, 0, 1.0);
        }
        p.push(DVec3::new(0.0, 2.05, 0.0), 1.0, 0, 1.0);
        let grid = bin(&p.pos, 2.0 + 0.2);
        let mut nl = neighbours(&p, &grid, &NeighbourList::default(), 0.2);
        let partners = |nl: &NeighbourList, i: usize| -> Vec<u32> {
            nl.of(i).iter().map(|e| e.partner).collect()
        };
        assert_eq!(partners(&nl, 0), vec![1, 5]);
        assert_eq!(partners(&nl, 2), vec![1, 3]);
        assert_eq!(partners(&nl, 5), vec![0]);
        nl.entries[1].history.shear = DVec3::X; // 0 → 5
        let again = neighbours(&p, &grid, &nl, 0.2);
        assert_eq!(again.of(0)[1].history.shear, DVec3::X);
        assert_eq!(again.builds, 2);
    }
}
