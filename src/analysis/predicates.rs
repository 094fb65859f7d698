//! Exact geometric predicates for the regular (weighted Delaunay) tetrahedralisation of
//! SPEC §10.2: the orientation of four points and the power test of a fifth weighted point
//! against the orthosphere of four. Each is a floating-point evaluation with a
//! conservative error bound, falling back to exact integer arithmetic when the sign is in
//! doubt: every f64 is an integer times a power of two, so scaling the inputs of one
//! predicate to their smallest unit makes the determinant an exact big-integer sum.

use glam::DVec3;

/// Sign of a value: −1, 0 or 1.
fn sign_f(v: f64) -> i32 {
    (v > 0.0) as i32 - (v < 0.0) as i32
}

/// A signed big integer: magnitude in 32-bit limbs, least significant first.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Big {
    negative: bool,
    limbs: Vec<u32>,
}

impl Big {
    fn zero() -> Big {
        Big {
            negative: false,
            limbs: Vec::new(),
        }
    }

    fn from_i128(v: i128) -> Big {
        let mut m = v.unsigned_abs();
        let mut limbs = Vec::new();
        while m > 0 {
            limbs.push(m as u32);
            m >>= 32;
        }
        Big {
            negative: v < 0,
            limbs,
        }
    }

    fn trim(mut self) -> Big {
        while self.limbs.last() == Some(&0) {
            self.limbs.pop();
        }
        if self.limbs.is_empty() {
            self.negative = false;
        }
        self
    }

    fn sign(&self) -> i32 {
        if self.limbs.is_empty() {
            0
        } else if self.negative {
            -1
        } else {
            1
        }
    }

    fn shl(&self, bits: u32) -> Big {
        let (words, rem) = ((bits / 32) as usize, bits % 32);
        let mut limbs = vec![0u32; words];
        let mut carry = 0u32;
        for &l in &self.limbs {
            if rem == 0 {
                limbs.push(l);
            } else {
                limbs.push((l << rem) | carry);
                carry = l >> (32 - rem);
            }
        }
        if carry != 0 {
            limbs.push(carry);
        }
        Big {
            negative: self.negative,
            limbs,
        }
        .trim()
    }

    fn cmp_mag(a: &[u32], b: &[u32]) -> std::cmp::Ordering {
        a.len()
            .cmp(&b.len())
            .then_with(|| a.iter().rev().cmp(b.iter().rev()))
    }

    fn add_mag(a: &[u32], b: &[u32]) -> Vec<u32> {
        let mut out = Vec::with_capacity(a.len().max(b.len()) + 1);
        let mut carry = 0u64;
        for i in 0..a.len().max(b.len()) {
            let s = *a.get(i).unwrap_or(&0) as u64 + *b.get(i).unwrap_or(&0) as u64 + carry;
            out.push(s as u32);
            carry = s >> 32;
        }
        if carry != 0 {
            out.push(carry as u32);
        }
        out
    }

    /// |a| − |b| for |a| ≥ |b|.
    fn sub_mag(a: &[u32], b: &[u32]) -> Vec<u32> {
        let mut out = Vec::with_capacity(a.len());
        let mut borrow = 0i64;
        for (i, &ai) in a.iter().enumerate() {
            let mut d = ai as i64 - *b.get(i).unwrap_or(&0) as i64 - borrow;
            borrow = (d < 0) as i64;
            if d < 0 {
                d += 1 << 32;
            }
            out.push(d as u32);
        }
        out
    }

    fn add(&self, o: &Big) -> Big {
        if self.negative == o.negative {
            return Big {
                negative: self.negative,
                limbs: Big::add_mag(&self.limbs, &o.limbs),
            }
            .trim();
        }
        match Big::cmp_mag(&self.limbs, &o.limbs) {
            std::cmp::Ordering::Less => Big {
                negative: o.negative,
                limbs: Big::sub_mag(&o.limbs, &self.limbs),
            },
            _ => Big {
                negative: self.negative,
                limbs: Big::sub_mag(&self.limbs, &o.limbs),
            },
        }
        .trim()
    }

    fn neg(&self) -> Big {
        Big {
            negative: !self.negative,
            limbs: self.limbs.clone(),
        }
        .trim()
    }

    fn sub(&self, o: &Big) -> Big {
        self.add(&o.neg())
    }

    fn mul(&self, o: &Big) -> Big {
        let mut out = vec![0u64; self.limbs.len() + o.limbs.len() + 1];
        for (i, &a) in self.limbs.iter().enumerate() {
            let mut carry = 0u64;
            for (j, &b) in o.limbs.iter().enumerate() {
                let t = out[i + j] + a as u64 * b as u64 + carry;
                out[i + j] = t & 0xffff_ffff;
                carry = t >> 32;
            }
            let mut k = i + o.limbs.len();
            while carry != 0 {
                let t = out[k] + carry;
                out[k] = t & 0xffff_ffff;
                carry = t >> 32;
                k += 1;
            }
        }
        Big {
            negative: self.negative != o.negative,
            limbs: out.into_iter().map(|v| v as u32).collect(),
        }
        .trim()
    }
}

/// An f64 as (integer mantissa, binary exponent): v = m·2^e exactly.
fn decompose(v: f64) -> (i128, i32) {
    if v == 0.0 {
        return (0, i32::MAX);
    }
    let bits = v.to_bits();
    let exp = ((bits >> 52) & 0x7ff) as i32;
    let frac = (bits & ((1u64 << 52) - 1)) as i128;
    let (m, e) = if exp == 0 {
        (frac, -1074)
    } else {
        (frac | (1i128 << 52), exp - 1075)
    };
    (if v < 0.0 { -m } else { m }, e)
}

/// Exact integers for `values`, all at the unit 2^(min exponent); returns them and that
/// exponent.
fn to_common(values: &[f64]) -> (Vec<Big>, i32) {
    let parts: Vec<(i128, i32)> = values.iter().map(|&v| decompose(v)).collect();
    let e0 = parts.iter().map(|p| p.1).min().unwrap_or(0);
    let ints = parts
        .iter()
        .map(|&(m, e)| {
            if m == 0 {
                Big::zero()
            } else {
                Big::from_i128(m).shl((e - e0) as u32)
            }
        })
        .collect();
    (ints, if e0 == i32::MAX { 0 } else { e0 })
}

fn det3_big(m: [[&Big; 3]; 3]) -> Big {
    let t0 = m[1][1].mul(m[2][2]).sub(&m[1][2].mul(m[2][1]));
    let t1 = m[1][0].mul(m[2][2]).sub(&m[1][2].mul(m[2][0]));
    let t2 = m[1][0].mul(m[2][1]).sub(&m[1][1].mul(m[2][0]));
    m[0][0]
        .mul(&t0)
        .sub(&m[0][1].mul(&t1))
        .add(&m[0][2].mul(&t2))
}

/// Relative error bound of the f64 evaluation of a degree-d determinant: generous (several
/// times Shewchuk's static bounds) so that a sign it returns is certain.
const FILTER: f64 = 1e-12;

/// Orientation of d relative to the plane of a, b, c: the sign of det[b − a, c − a, d − a]
/// = (d − a)·((b − a) × (c − a)), positive when d lies on the side the normal
/// (b − a) × (c − a) points to, zero when the four are coplanar.
pub fn orient3d(a: DVec3, b: DVec3, c: DVec3, d: DVec3) -> i32 {
    let (u, v, w) = (b - a, c - a, d - a);
    let det = u.dot(v.cross(w));
    let perm = u.abs().dot(v.abs().cross(w.abs()).abs())
        + (u.abs().x * (v.y.abs() * w.z.abs() + v.z.abs() * w.y.abs())
            + u.abs().y * (v.x.abs() * w.z.abs() + v.z.abs() * w.x.abs())
            + u.abs().z * (v.x.abs() * w.y.abs() + v.y.abs() * w.x.abs()));
    if det.abs() > FILTER * perm {
        return sign_f(det);
    }
    orient3d_exact(a, b, c, d)
}

fn orient3d_exact(a: DVec3, b: DVec3, c: DVec3, d: DVec3) -> i32 {
    let vals = [a, b, c, d].map(|p| p.to_array()).concat();
    let (ints, _) = to_common(&vals);
    let rel = |k: usize, axis: usize| ints[3 * k + axis].sub(&ints[axis]);
    let r: Vec<Vec<Big>> = (1..4)
        .map(|k| (0..3).map(|ax| rel(k, ax)).collect())
        .collect();
    det3_big([
        [&r[0][0], &r[0][1], &r[0][2]],
        [&r[1][0], &r[1][1], &r[1][2]],
        [&r[2][0], &r[2][1], &r[2][2]],
    ])
    .sign()
}

/// Power test of the weighted point (e, we) against the orthosphere of (pᵢ, wᵢ): the sign of
/// the 4×4 determinant with rows (pᵢ − e, |pᵢ − e|² − (wᵢ − we)), i = 0..3. Multiplied by
/// [`orient3d`] of the four points it is negative when e lies inside the orthosphere
/// (power distance below zero: e's sphere conflicts with the unit) and zero when on it.
pub fn power_det(p: [DVec3; 4], w: [f64; 4], e: DVec3, we: f64) -> i32 {
    let d = p.map(|q| q - e);
    let lift = [0, 1, 2, 3].map(|i| d[i].length_squared() - (w[i] - we));
    let (mut det, mut perm) = (0.0, 0.0);
    for i in 0..4 {
        // The 3×3 minor without row i, and its permanent of absolute values.
        let [a, b, c] = match i {
            0 => [d[1], d[2], d[3]],
            1 => [d[0], d[2], d[3]],
            2 => [d[0], d[1], d[3]],
            _ => [d[0], d[1], d[2]],
        };
        let s = if i % 2 == 0 { -1.0 } else { 1.0 };
        det += s * lift[i] * a.dot(b.cross(c));
        let (a, b, c) = (a.abs(), b.abs(), c.abs());
        let mag = a.x * (b.y * c.z + b.z * c.y)
            + a.y * (b.x * c.z + b.z * c.x)
            + a.z * (b.x * c.y + b.y * c.x);
        perm += (d[i].length_squared() + w[i].abs() + we.abs()) * mag;
    }
    if det.abs() > FILTER * perm {
        return sign_f(det);
    }
    power_det_exact(p, w, e, we)
}

fn power_det_exact(p: [DVec3; 4], w: [f64; 4], e: DVec3, we: f64) -> i32 {
    // Coordinates at unit 2^ec, weights at unit 2^ew; the lifted column at unit 2^f with
    // f = min(2·ec, ew), so that every term is an exact integer.
    let mut coords: Vec<f64> = p.iter().flat_map(|q| q.to_array()).collect();
    coords.extend(e.to_array());
    let (ci, ec) = to_common(&coords);
    let mut weights = w.to_vec();
    weights.push(we);
    let (wi, ew) = to_common(&weights);
    let ew = if weights.iter().all(|&v| v == 0.0) {
        2 * ec
    } else {
        ew
    };
    let f = (2 * ec).min(ew);
    let d = |k: usize, ax: usize| ci[3 * k + ax].sub(&ci[12 + ax]);
    let rel: Vec<[Big; 3]> = (0..4).map(|k| [d(k, 0), d(k, 1), d(k, 2)]).collect();
    let lifted: Vec<Big> = (0..4)
        .map(|k| {
            let sq = rel[k][0]
                .mul(&rel[k][0])
                .add(&rel[k][1].mul(&rel[k][1]))
                .add(&rel[k][2].mul(&rel[k][2]))
                .shl((2 * ec - f) as u32);
            let dw = wi[k].sub(&wi[4]).shl((ew - f) as u32);
            sq.sub(&dw)
        })
        .collect();
    let mut det = Big::zero();
    for (i, lift) in lifted.iter().enumerate() {
        let r: Vec<&[Big; 3]> = (0..4).filter(|&k| k != i).map(|k| &rel[k]).collect();
        let m = det3_big([
            [&r[0][0], &r[0][1], &r[0][2]],
            [&r[1][0], &r[1][1], &r[1][2]],
            [&r[2][0], &r[2][1], &r[2][2]],
        ]);
        let term = lift.mul(&m);
        det = if i % 2 == 0 {
            det.sub(&term)
        } else {
            det.add(&term)
        };
    }
    det.sign()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn det3_i(m: [[i128; 3]; 3]) -> i128 {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    }

    fn v(p: [i64; 3]) -> DVec3 {
        DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
    }

    #[test]
    fn big_integers_add_subtract_multiply() {
        let a = Big::from_i128(-123_456_789_012_345_678_901);
        let b = Big::from_i128(987_654_321_098_765);
        assert_eq!(
            a.add(&b),
            Big::from_i128(-123_456_789_012_345_678_901 + 987_654_321_098_765)
        );
        assert_eq!(a.sub(&a), Big::zero());
        assert_eq!(
            Big::from_i128(-3_000_000_007).mul(&Big::from_i128(5_000_000_003)),
            Big::from_i128(-15_000_000_044_000_000_021)
        );
        assert_eq!(Big::from_i128(5).shl(70), Big::from_i128(5i128 << 70));
    }

    #[test]
    fn predicates_match_integer_arithmetic_on_random_and_degenerate_input() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for case in 0..4000 {
            // Small integer grids make exact zeros (coplanar, cospherical) common.
            let span = if case % 2 == 0 { 3 } else { 1000 };
            let pt =
                |rng: &mut rand_chacha::ChaCha8Rng| [0; 3].map(|_| rng.random_range(-span..=span));
            let p: Vec<[i64; 3]> = (0..5).map(|_| pt(&mut rng)).collect();
            let w: Vec<i64> = (0..5).map(|_| rng.random_range(0..=4 * span)).collect();
            let rel = |k: usize| [0, 1, 2].map(|a| (p[k][a] - p[0][a]) as i128);
            let want_o = det3_i([rel(1), rel(2), rel(3)]).signum() as i32;
            assert_eq!(
                orient3d(v(p[0]), v(p[1]), v(p[2]), v(p[3])),
                want_o,
                "orient3d case {case}"
            );
            let d = |k: usize| [0, 1, 2].map(|a| (p[k][a] - p[4][a]) as i128);
            let lift = |k: usize| {
                let r = d(k);
                r[0] * r[0] + r[1] * r[1] + r[2] * r[2] - (w[k] - w[4]) as i128
            };
            let mut det = 0i128;
            for i in 0..4 {
                let r: Vec<[i128; 3]> = (0..4).filter(|&k| k != i).map(d).collect();
                let term = lift(i) * det3_i([r[0], r[1], r[2]]);
                det += if i % 2 == 0 { -term } else { term };
            }
            let got = power_det(
                [v(p[0]), v(p[1]), v(p[2]), v(p[3])],
                [w[0] as f64, w[1] as f64, w[2] as f64, w[3] as f64],
                v(p[4]),
                w[4] as f64,
            );
            assert_eq!(got, det.signum() as i32, "power test case {case}");
        }
    }

    #[test]
    fn cospherical_and_nearly_coplanar_points_are_decided_exactly() {
        // The six vertices of an octahedron are cospherical: the power test of the sixth
        // against four of them (equal weights) is exactly zero.
        let o = [DVec3::X, DVec3::Y, DVec3::Z, -DVec3::Z];
        assert_eq!(power_det(o, [0.3; 4], -DVec3::X, 0.3), 0);
        assert_ne!(
            power_det(o, [0.3; 4], -DVec3::X * 1.000_000_000_000_1, 0.3),
            0
        );
        // Far from the origin, a point 1e-13 off a plane: naive f64 loses it, the exact path
        // does not.
        let base = DVec3::splat(1e3);
        let (a, b, c) = (base, base + DVec3::X * 1e-3, base + DVec3::Y * 1e-3);
        let d_on = base + DVec3::new(0.5e-3, 0.5e-3, 0.0);
        assert_eq!(orient3d(a, b, c, d_on), 0);
        let up = d_on + DVec3::Z * 1e-13;
        assert_eq!(orient3d(a, b, c, up), 1);
        assert_eq!(orient3d(a, b, c, d_on - DVec3::Z * 1e-13), -1);
    }
}
