//! Contact clusters: particles connected through touching contacts (δ ≥ 0), by union–find
//! over the neighbour list. SPEC §9 measures the tablet height over the largest cluster
//! only, so that spheres knocked off the tablet do not count as its top surface; the
//! disintegration outputs count clusters and the mass outside the largest one.

use crate::engine::state::{NeighbourList, Particles};

/// Cluster label of every particle and the size of each cluster.
#[derive(Debug, Clone, PartialEq)]
pub struct Clusters {
    /// Cluster index of each particle (clusters numbered by their smallest particle).
    pub label: Vec<u32>,
    /// Particles per cluster.
    pub sizes: Vec<usize>,
}

impl Clusters {
    /// Index of the largest cluster (the first of equal size), if any.
    pub fn largest(&self) -> Option<u32> {
        (0..self.sizes.len())
            .max_by_key(|&k| (self.sizes[k], std::cmp::Reverse(k)))
            .map(|k| k as u32)
    }

    /// Whether each particle belongs to the largest cluster.
    pub fn largest_mask(&self) -> Vec<bool> {
        let big = self.largest();
        self.label.iter().map(|&l| Some(l) == big).collect()
    }
}

fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let up = parent[parent[i as usize] as usize];
        parent[i as usize] = up;
        i = up;
    }
    i
}

/// Clusters of `particles` connected by touching pairs of `list` (centre distance ≤ ri + rj).
pub fn contact_clusters(particles: &Particles, list: &NeighbourList) -> Clusters {
    let n = particles.len();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    if list.offsets.len() == n + 1 {
        for i in 0..n {
            for e in list.of(i) {
                let j = e.partner as usize;
                if j <= i {
                    continue;
                }
                let d = (particles.pos[j] - particles.pos[i]).length();
                if d <= particles.radius[i] + particles.radius[j] {
                    let (a, b) = (find(&mut parent, i as u32), find(&mut parent, j as u32));
                    // The smaller root wins: labels do not depend on the visiting order.
                    let (lo, hi) = (a.min(b), a.max(b));
                    parent[hi as usize] = lo;
                }
            }
        }
    }
    let mut index = vec![u32::MAX; n];
    let mut label = vec![0u32; n];
    let mut sizes = Vec::new();
    for (i, l) in label.iter_mut().enumerate() {
        let root = find(&mut parent, i as u32) as usize;
        if index[root] == u32::MAX {
            index[root] = sizes.len() as u32;
            sizes.push(0);
        }
        *l = index[root];
        sizes[index[root] as usize] += 1;
    }
    Clusters { label, sizes }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::cpu::{bin, neighbours};
    use glam::DVec3;

    #[test]
    fn touching_chains_form_clusters_and_a_gap_separates_them() {
        let mut p = Particles::default();
        // Chain 0–1–2 (touching), a lone sphere 3, a touching pair 4–5.
        for x in [0.0, 1.9, 3.8, 8.0, 12.0, 14.0] {
            p.push(DVec3::new(x, 0.0, 0.0), 1.0, 0, 1.0);
        }
        let grid = bin(&p.pos, 2.5);
        let nl = neighbours(&p, &grid, &NeighbourList::default(), 0.5);
        let c = contact_clusters(&p, &nl);
        assert_eq!(c.label, vec![0, 0, 0, 1, 2, 2]);
        assert_eq!(c.sizes, vec![3, 1, 2]);
        assert_eq!(c.largest(), Some(0));
        assert_eq!(
            c.largest_mask(),
            vec![true, true, true, false, false, false]
        );
    }
}
