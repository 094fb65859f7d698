//! The regular (weighted Delaunay) tetrahedralisation of weighted points (SPEC §10.2): the
//! pore units of a packing are its tetrahedra, with the particle centres as points and r² as
//! weights.
//!
//! Incremental Bowyer–Watson insertion over a spatially sorted (Morton) order, with the exact
//! predicates of [`crate::analysis::predicates`]:
//!
//! * the triangulation is closed by a symbolic *infinite vertex*: every convex-hull face is
//!   the finite face of one infinite cell, so a point outside the hull is inserted like any
//!   other;
//! * a new point is located by a remembering stochastic walk (orientation tests) and its
//!   *conflict region* — the cells whose orthosphere it lies strictly inside (power distance
//!   below zero), and the infinite cells whose hull face it lies strictly beyond, or on
//!   whose plane it lies and whose finite neighbour is in conflict — is grown from there;
//!   the region is star-shaped from the point, so it is replaced by the cone of its boundary
//!   faces to the point;
//! * a point in no conflict (inside the hull, power distance ≥ 0 to the cell that holds it) is
//!   *hidden*: it is no vertex of the regular triangulation (duplicates of a point fall in
//!   here). A vertex whose every cell is in conflict disappears and becomes hidden as well.
//!
//! Ties (cospherical points of a lattice, a point on an orthosphere) are decided by the strict
//! inequality, which keeps every cell positively oriented and yields one of the valid regular
//! triangulations; no perturbation is needed. Points that are all coplanar have no
//! tetrahedra: the triangulation is empty.

use glam::DVec3;

use crate::analysis::predicates::{orient3d, power_det};

/// The infinite vertex.
pub const INFINITE: u32 = u32::MAX;

/// A cell: four vertices, positively oriented when finite, and the neighbour across the face
/// opposite each vertex.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cell {
    pub vertices: [u32; 4],
    pub neighbours: [u32; 4],
}

impl Cell {
    /// Slot of the infinite vertex, if the cell has it.
    pub fn infinite_slot(&self) -> Option<usize> {
        self.vertices.iter().position(|&v| v == INFINITE)
    }
}

/// A regular triangulation of weighted points.
#[derive(Debug, Clone)]
pub struct RegularTriangulation {
    points: Vec<DVec3>,
    weights: Vec<f64>,
    cells: Vec<Cell>,
    alive: Vec<bool>,
    free: Vec<u32>,
    /// Per cell: 2·generation when in the current conflict region, 2·generation + 1 when
    /// tested and not.
    mark: Vec<u32>,
    generation: u32,
    last: u32,
    rng: u64,
}

/// Walk steps per point beyond which location falls back to a scan of every cell (the walk
/// of a regular triangulation can cycle in principle; the random face order makes that
/// vanishingly rare).
const WALK_LIMIT_FACTOR: usize = 8;

impl RegularTriangulation {
    /// Triangulates `points` with `weights` (same length; weights are squared radii for
    /// pore units). Panics on a non-finite coordinate or weight: readers and runs refuse
    /// those first.
    pub fn new(points: &[DVec3], weights: &[f64]) -> RegularTriangulation {
        assert_eq!(points.len(), weights.len(), "one weight per point");
        assert!(
            points.iter().all(|p| p.is_finite()) && weights.iter().all(|w| w.is_finite()),
            "points and weights must be finite"
        );
        let mut t = RegularTriangulation {
            points: points.to_vec(),
            weights: weights.to_vec(),
            cells: Vec::new(),
            alive: Vec::new(),
            free: Vec::new(),
            mark: Vec::new(),
            generation: 0,
            last: 0,
            rng: 0x9E37_79B9_7F4A_7C15,
        };
        let order = morton_order(points);
        let Some(first) = t.initial_cell(&order) else {
            return t;
        };
        for (k, &i) in order.iter().enumerate() {
            // A stop request cuts a long triangulation short: the caller checks for it
            // (crate::stop::check_stop) and drops the unfinished one.
            if k % 4096 == 0 && crate::stop::stop_due() {
                break;
            }
            if !first.contains(&i) {
                t.insert(i);
            }
        }
        t
    }

    /// Triangulation of spheres: centres with weights r².
    pub fn of_spheres(centres: &[DVec3], radii: &[f64]) -> RegularTriangulation {
        let w: Vec<f64> = radii.iter().map(|r| r * r).collect();
        RegularTriangulation::new(centres, &w)
    }

    /// The input points.
    pub fn points(&self) -> &[DVec3] {
        &self.points
    }

    /// Every live cell, finite and infinite, with its index.
    pub fn cells(&self) -> impl Iterator<Item = (u32, &Cell)> {
        self.cells
            .iter()
            .enumerate()
            .filter(|(i, _)| self.alive[*i])
            .map(|(i, c)| (i as u32, c))
    }

    /// The cell with index `i`.
    pub fn cell(&self, i: u32) -> &Cell {
        &self.cells[i as usize]
    }

    /// The finite cells (the tetrahedra), each positively oriented.
    pub fn tetrahedra(&self) -> impl Iterator<Item = (u32, [u32; 4])> + '_ {
        self.cells()
            .filter(|(_, c)| c.infinite_slot().is_none())
            .map(|(i, c)| (i, c.vertices))
    }

    /// Whether the finite cell `i` has a face on the convex hull.
    pub fn on_hull(&self, i: u32) -> bool {
        self.cells[i as usize]
            .neighbours
            .iter()
            .any(|&n| self.cells[n as usize].infinite_slot().is_some())
    }

    /// Per input point: whether it is a vertex of the triangulation (false: hidden by its
    /// neighbours' weights, a duplicate, or all points coplanar).
    pub fn vertex_mask(&self) -> Vec<bool> {
        let mut used = vec![false; self.points.len()];
        for (_, c) in self.cells() {
            for &v in &c.vertices {
                if v != INFINITE {
                    used[v as usize] = true;
                }
            }
        }
        used
    }

    /// The first four affinely independent points in `order` as a positively oriented cell
    /// closed by four infinite cells; `None` when all points are coplanar.
    fn initial_cell(&mut self, order: &[u32]) -> Option<[u32; 4]> {
        let p = |i: u32| self.points[i as usize];
        let a = *order.first()?;
        let b = *order.iter().find(|&&i| p(i) != p(a))?;
        // The third point: not collinear with a, b — some offset of a along an axis is off
        // the plane of a, b, c unless c is on the line ab.
        let span = order
            .iter()
            .map(|&i| (p(i) - p(a)).abs().max_element())
            .fold(0.0, f64::max);
        let probes = [DVec3::X, DVec3::Y, DVec3::Z].map(|e| p(a) + e * span);
        let c = *order
            .iter()
            .find(|&&i| probes.iter().any(|&q| orient3d(p(a), p(b), p(i), q) != 0))?;
        let d = *order
            .iter()
            .find(|&&i| orient3d(p(a), p(b), p(c), p(i)) != 0)?;
        let finite = if orient3d(p(a), p(b), p(c), p(d)) > 0 {
            [a, b, c, d]
        } else {
            [b, a, c, d]
        };
        let mut cells = vec![finite];
        for i in 0..4 {
            // Infinite vertex in slot i, two other slots swapped: the cell is positive for
            // points beyond the face, the side away from the finite vertex it replaces.
            let mut v = finite;
            v[i] = INFINITE;
            let (j, k) = [(1, 2), (0, 2), (0, 1), (0, 1)][i];
            v.swap(j, k);
            cells.push(v);
        }
        for v in &cells {
            self.new_cell(*v, [INFINITE; 4]);
        }
        // Glue the five cells by their shared faces.
        for x in 0..5usize {
            for f in 0..4 {
                let key = face_key(&self.cells[x].vertices, f);
                let y = (0..5)
                    .find(|&y| {
                        y != x && (0..4).any(|g| face_key(&self.cells[y].vertices, g) == key)
                    })
                    .expect("each face of the initial cells is shared");
                self.cells[x].neighbours[f] = y as u32;
            }
        }
        self.last = 0;
        Some([a, b, c, d])
    }

    fn new_cell(&mut self, vertices: [u32; 4], neighbours: [u32; 4]) -> u32 {
        let cell = Cell {
            vertices,
            neighbours,
        };
        if let Some(i) = self.free.pop() {
            self.cells[i as usize] = cell;
            self.alive[i as usize] = true;
            self.mark[i as usize] = 0;
            i
        } else {
            self.cells.push(cell);
            self.alive.push(true);
            self.mark.push(0);
            (self.cells.len() - 1) as u32
        }
    }

    fn random(&mut self) -> u64 {
        // xorshift64*: a fixed seed, so triangulations are reproducible.
        self.rng ^= self.rng >> 12;
        self.rng ^= self.rng << 25;
        self.rng ^= self.rng >> 27;
        self.rng.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Orientation of cell `c` with the vertex in `slot` replaced by `q`.
    fn orient_with(&self, c: &Cell, slot: usize, q: DVec3) -> i32 {
        let v = |k: usize| {
            if k == slot {
                q
            } else {
                self.points[c.vertices[k] as usize]
            }
        };
        orient3d(v(0), v(1), v(2), v(3))
    }

    /// Whether `q` (weight `wq`) lies strictly inside the orthosphere of finite cell `c`.
    fn power_conflict(&self, c: u32, q: DVec3, wq: f64) -> bool {
        let v = self.cells[c as usize].vertices;
        let p = v.map(|i| self.points[i as usize]);
        let w = v.map(|i| self.weights[i as usize]);
        power_det(p, w, q, wq) < 0
    }

    /// Whether point `q` conflicts with cell `c` (see the module notes).
    fn conflict(&self, c: u32, q: DVec3, wq: f64) -> bool {
        let cell = self.cells[c as usize];
        match cell.infinite_slot() {
            None => self.power_conflict(c, q, wq),
            Some(s) => match self.orient_with(&cell, s, q) {
                0 => self.power_conflict(cell.neighbours[s], q, wq),
                o => o > 0,
            },
        }
    }

    /// A cell that contains `q` (finite, all orientations ≥ 0) or an infinite cell whose
    /// hull face `q` lies strictly beyond.
    fn locate(&mut self, q: DVec3) -> u32 {
        let mut c = self.last;
        if !self.alive[c as usize] {
            c = (0..self.cells.len() as u32)
                .find(|&i| self.alive[i as usize])
                .expect("a triangulation has cells");
        }
        if let Some(s) = self.cells[c as usize].infinite_slot() {
            c = self.cells[c as usize].neighbours[s];
        }
        let limit = WALK_LIMIT_FACTOR * self.cells.len() + 64;
        let mut previous = INFINITE;
        'walk: for _ in 0..limit {
            let cell = self.cells[c as usize];
            if cell.infinite_slot().is_some() {
                return c;
            }
            let start = (self.random() % 4) as usize;
            for k in 0..4 {
                let f = (start + k) % 4;
                let next = cell.neighbours[f];
                if next == previous {
                    continue;
                }
                if self.orient_with(&cell, f, q) < 0 {
                    previous = c;
                    c = next;
                    continue 'walk;
                }
            }
            // The face we came through cannot have q beyond it; check it anyway so the
            // answer never depends on the walk.
            if let Some(f) = cell.neighbours.iter().position(|&n| n == previous) {
                if self.orient_with(&cell, f, q) < 0 {
                    std::mem::swap(&mut previous, &mut c);
                    continue;
                }
            }
            return c;
        }
        self.locate_by_scan(q)
    }

    /// Location by testing every cell (the walk's fallback).
    fn locate_by_scan(&self, q: DVec3) -> u32 {
        let mut beyond = None;
        for (i, cell) in self.cells() {
            match cell.infinite_slot() {
                None => {
                    if (0..4).all(|f| self.orient_with(cell, f, q) >= 0) {
                        return i;
                    }
                }
                Some(s) => {
                    if beyond.is_none() && self.orient_with(cell, s, q) > 0 {
                        beyond = Some(i);
                    }
                }
            }
        }
        beyond.expect("a point is inside the hull or beyond one of its faces")
    }

    /// Inserts point `i`; false when it is hidden.
    fn insert(&mut self, i: u32) -> bool {
        let (q, wq) = (self.points[i as usize], self.weights[i as usize]);
        let start = self.locate(q);
        if !self.conflict(start, q, wq) {
            return false;
        }
        self.generation += 1;
        let (inside, outside) = (2 * self.generation, 2 * self.generation + 1);
        let mut stack = vec![start];
        self.mark[start as usize] = inside;
        let mut cavity = Vec::new();
        let mut boundary: Vec<(u32, usize)> = Vec::new();
        while let Some(c) = stack.pop() {
            cavity.push(c);
            for f in 0..4 {
                let n = self.cells[c as usize].neighbours[f];
                let m = self.mark[n as usize];
                if m == inside {
                    continue;
                }
                if m != outside {
                    if self.conflict(n, q, wq) {
                        self.mark[n as usize] = inside;
                        stack.push(n);
                        continue;
                    }
                    self.mark[n as usize] = outside;
                }
                boundary.push((c, f));
            }
        }
        // The cone of the boundary faces to the new point: each new cell is the cavity cell
        // with the vertex opposite the face replaced by the point (orientation kept).
        let mut edges: Vec<((u32, u32), u32, usize)> = Vec::with_capacity(3 * boundary.len());
        for &(c, f) in &boundary {
            let old = self.cells[c as usize];
            let outer = old.neighbours[f];
            let mut v = old.vertices;
            v[f] = i;
            let mut n = [INFINITE; 4];
            n[f] = outer;
            let new = self.new_cell(v, n);
            let back = self.cells[outer as usize]
                .neighbours
                .iter()
                .position(|&x| x == c)
                .expect("neighbours are mutual");
            self.cells[outer as usize].neighbours[back] = new;
            for g in (0..4).filter(|&g| g != f) {
                let mut e = [INFINITE; 2];
                let mut k = 0;
                for (s, &x) in v.iter().enumerate() {
                    if s != f && s != g {
                        e[k] = x;
                        k += 1;
                    }
                }
                edges.push(((e[0].min(e[1]), e[0].max(e[1])), new, g));
            }
        }
        // New cells that share an edge of the boundary share the face through it and q.
        edges.sort_unstable_by_key(|e| e.0);
        for pair in edges.chunks_exact(2) {
            let ((ka, a, fa), (kb, b, fb)) = (pair[0], pair[1]);
            assert_eq!(ka, kb, "each cavity edge joins two new cells");
            self.cells[a as usize].neighbours[fa] = b;
            self.cells[b as usize].neighbours[fb] = a;
        }
        for &c in &cavity {
            self.alive[c as usize] = false;
            self.free.push(c);
        }
        self.last = edges.first().map_or(start, |e| e.1);
        true
    }

    /// Signed volume of a finite cell.
    pub fn volume(&self, vertices: [u32; 4]) -> f64 {
        let p = vertices.map(|i| self.points[i as usize]);
        (p[1] - p[0]).dot((p[2] - p[0]).cross(p[3] - p[0])) / 6.0
    }
}

/// The face of `v` opposite slot `f` as a sorted vertex triple.
fn face_key(v: &[u32; 4], f: usize) -> [u32; 3] {
    let mut k = [0u32; 3];
    let mut n = 0;
    for (s, &x) in v.iter().enumerate() {
        if s != f {
            k[n] = x;
            n += 1;
        }
    }
    k.sort_unstable();
    k
}

/// Point indices in Morton (Z-curve) order of a 2¹⁰-per-axis grid over their bounding box:
/// consecutive insertions are close together, so the walk from the last new cell is short.
fn morton_order(points: &[DVec3]) -> Vec<u32> {
    let lo = points.iter().fold(DVec3::INFINITY, |a, &p| a.min(p));
    let hi = points.iter().fold(DVec3::NEG_INFINITY, |a, &p| a.max(p));
    let scale = 1023.0 / (hi - lo).max_element().max(f64::MIN_POSITIVE);
    let spread = |v: u64| {
        // Bits of a 10-bit value to every third position.
        let mut x = v & 0x3ff;
        x = (x | (x << 16)) & 0x0300_00ff;
        x = (x | (x << 8)) & 0x0300_f00f;
        x = (x | (x << 4)) & 0x030c_30c3;
        (x | (x << 2)) & 0x0924_9249
    };
    let mut keyed: Vec<(u64, u32)> = points
        .iter()
        .enumerate()
        .map(|(i, &p)| {
            let g = ((p - lo) * scale).round();
            let key = spread(g.x as u64) | spread(g.y as u64) << 1 | spread(g.z as u64) << 2;
            (key, i as u32)
        })
        .collect();
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Checks the combinatorial structure: live cells, mutual neighbours sharing the face,
    /// finite cells positively oriented, every infinite cell's hull face with all points on
    /// or inside.
    fn check_structure(t: &RegularTriangulation) {
        for (i, c) in t.cells() {
            for f in 0..4 {
                let n = c.neighbours[f];
                assert!(t.alive[n as usize], "cell {i} has a dead neighbour");
                let nc = t.cell(n);
                let back = nc.neighbours.iter().position(|&x| x == i).expect("mutual");
                assert_eq!(face_key(&c.vertices, f), face_key(&nc.vertices, back));
            }
            match c.infinite_slot() {
                None => assert!(t.orient_with(c, 0, t.points[c.vertices[0] as usize]) > 0),
                Some(s) => {
                    for &p in &t.points {
                        assert!(t.orient_with(c, s, p) <= 0, "a point beyond the hull");
                    }
                }
            }
        }
    }

    /// Brute force: no input point (hidden ones included) lies strictly inside any
    /// tetrahedron's orthosphere.
    fn check_empty_orthospheres(t: &RegularTriangulation) {
        for (i, v) in t.tetrahedra() {
            for (k, &p) in t.points.iter().enumerate() {
                assert!(
                    !t.power_conflict(i, p, t.weights[k]),
                    "point {k} conflicts with tetrahedron {v:?}"
                );
            }
        }
    }

    fn total_volume(t: &RegularTriangulation) -> f64 {
        t.tetrahedra().map(|(_, v)| t.volume(v)).sum()
    }

    fn cube_with_random_points(n: usize, seed: u64, weighted: bool) -> (Vec<DVec3>, Vec<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut pts: Vec<DVec3> = (0..8)
            .map(|k| DVec3::new((k & 1) as f64, (k >> 1 & 1) as f64, (k >> 2) as f64))
            .collect();
        while pts.len() < n {
            pts.push(DVec3::new(rng.random(), rng.random(), rng.random()));
        }
        let w = (0..n)
            .map(|k| {
                if weighted && k >= 8 {
                    let r: f64 = rng.random_range(0.0..0.06);
                    r * r
                } else {
                    0.0
                }
            })
            .collect();
        (pts, w)
    }

    #[test]
    fn random_weighted_points_tile_the_hull_with_empty_orthospheres() {
        // 2,000 weighted points in the unit cube with its corners: the hull is the cube, so
        // the volumes must add up to 1 (to rounding: 1e-9 relative).
        let (pts, w) = cube_with_random_points(2000, 7, true);
        let t = RegularTriangulation::new(&pts, &w);
        check_structure(&t);
        check_empty_orthospheres(&t);
        assert!(
            (total_volume(&t) - 1.0).abs() <= 1e-9,
            "{}",
            total_volume(&t)
        );
        let hidden = t.vertex_mask().iter().filter(|&&u| !u).count();
        // Weights this large hide some points: the weighted case is exercised.
        assert!(hidden > 0 && hidden < 200, "{hidden} hidden");
    }

    #[test]
    fn matches_the_lower_hull_of_the_lifted_points_by_brute_force() {
        // In general position the regular tetrahedra are exactly the 4-subsets whose
        // orthosphere no other point is inside (the lower facets of the lifted hull of
        // (p, |p|² − w)): enumerate them all for 28 points.
        // No cube corners here: four of them on a face are cocircular, not general position.
        let (mut pts, mut w) = cube_with_random_points(36, 3, true);
        pts.drain(..8);
        w.drain(..8);
        let t = RegularTriangulation::new(&pts, &w);
        let mut want = Vec::new();
        let n = pts.len() as u32;
        for a in 0..n {
            for b in a + 1..n {
                for c in b + 1..n {
                    for d in c + 1..n {
                        let v = [a, b, c, d];
                        let o = orient3d(
                            pts[a as usize],
                            pts[b as usize],
                            pts[c as usize],
                            pts[d as usize],
                        );
                        if o == 0 {
                            continue;
                        }
                        let p = v.map(|i| pts[i as usize]);
                        let wv = v.map(|i| w[i as usize]);
                        let empty = (0..n as usize)
                            .filter(|k| !v.contains(&(*k as u32)))
                            .all(|k| power_det(p, wv, pts[k], w[k]) * o > 0);
                        if empty {
                            want.push(v);
                        }
                    }
                }
            }
        }
        let mut got: Vec<[u32; 4]> = t
            .tetrahedra()
            .map(|(_, mut v)| {
                v.sort_unstable();
                v
            })
            .collect();
        got.sort_unstable();
        want.sort_unstable();
        assert_eq!(got, want);
    }

    #[test]
    fn lattices_and_duplicates_are_triangulated() {
        // A 7×6×5 grid (every cube's eight corners cospherical) with every point given twice:
        // duplicates are hidden, the volumes tile the box, every sphere is empty.
        let mut pts = Vec::new();
        for k in 0..5 {
            for j in 0..6 {
                for i in 0..7 {
                    pts.push(DVec3::new(i as f64 * 0.1, j as f64 * 0.1, k as f64 * 0.1));
                }
            }
        }
        let m = pts.len();
        pts.extend(pts.clone());
        let t = RegularTriangulation::new(&pts, &vec![0.0; pts.len()]);
        check_structure(&t);
        check_empty_orthospheres(&t);
        let want = 0.6 * 0.5 * 0.4;
        assert!((total_volume(&t) - want).abs() <= 1e-9 * want);
        assert_eq!(t.vertex_mask().iter().filter(|&&u| u).count(), m);
        // Each unit cube of the grid splits into tetrahedra of total volume 0.001: 120 cubes.
        assert!(t.tetrahedra().count() >= 5 * 120);
    }

    #[test]
    fn coplanar_and_tiny_inputs_have_no_tetrahedra() {
        let flat: Vec<DVec3> = (0..20)
            .map(|k| DVec3::new(k as f64 % 5.0, (k / 5) as f64, 0.0))
            .collect();
        assert_eq!(
            RegularTriangulation::new(&flat, &[0.0; 20])
                .tetrahedra()
                .count(),
            0
        );
        let line: Vec<DVec3> = (0..6).map(|k| DVec3::splat(k as f64)).collect();
        assert_eq!(
            RegularTriangulation::new(&line, &[0.0; 6])
                .tetrahedra()
                .count(),
            0
        );
        assert_eq!(RegularTriangulation::new(&[], &[]).tetrahedra().count(), 0);
        // Four points: one tetrahedron, all on the hull.
        let four = [DVec3::ZERO, DVec3::X, DVec3::Y, DVec3::Z];
        let t = RegularTriangulation::new(&four, &[0.0; 4]);
        let tets: Vec<_> = t.tetrahedra().collect();
        assert_eq!(tets.len(), 1);
        assert!(t.on_hull(tets[0].0));
        assert!((t.volume(tets[0].1) - 1.0 / 6.0).abs() < 1e-15);
    }

    #[test]
    fn a_heavy_point_hides_its_light_neighbours() {
        // A cube's corners (weight 0), six light points 0.1 from its centre (weight 0) and a
        // heavy point at the centre (weight 0.7): the light points lie deep inside the heavy
        // one's power cell and must be hidden — whichever comes first in the insertion order,
        // so both the hidden insertion and the removal of a vertex are exercised.
        let mut pts: Vec<DVec3> = (0..8)
            .map(|k| DVec3::new((k & 1) as f64, (k >> 1 & 1) as f64, (k >> 2) as f64))
            .collect();
        for axis in 0..3 {
            for side in [-0.1, 0.1] {
                let mut p = DVec3::splat(0.5);
                p[axis] += side;
                pts.push(p);
            }
        }
        pts.push(DVec3::splat(0.5));
        let mut w = vec![0.0; 14];
        w.push(0.7);
        for order in [false, true] {
            let (p, wv) = if order {
                (
                    pts.iter().rev().copied().collect::<Vec<_>>(),
                    w.iter().rev().copied().collect::<Vec<_>>(),
                )
            } else {
                (pts.clone(), w.clone())
            };
            let t = RegularTriangulation::new(&p, &wv);
            check_structure(&t);
            check_empty_orthospheres(&t);
            assert!((total_volume(&t) - 1.0).abs() <= 1e-12);
            let used = t.vertex_mask();
            let light: Vec<usize> = (0..p.len())
                .filter(|&k| wv[k] == 0.0 && (p[k] - DVec3::splat(0.5)).length() < 0.2)
                .collect();
            assert_eq!(light.len(), 6);
            assert!(light.iter().all(|&k| !used[k]));
            assert_eq!(used.iter().filter(|&&u| u).count(), 9);
        }
    }
}
