// Double-single arithmetic (SPEC §5): a value is hi + lo, both f32, |lo| ≤ ulp(hi)/2.
// Positions are advanced with the error-free TwoSum so that steps far below one f32 ulp of
// the position still accumulate.
//
// Shader compilers may simplify (a + b) − a to b, which deletes the rounding error that
// TwoSum exists to capture (lavapipe does). Every intermediate is therefore multiplied by
// `ds_one`, a 1.0 the kernel loads from a buffer at run time: the compiler cannot prove it
// is 1, and × 1.0 is exact, so the arithmetic is unchanged. A kernel that uses these
// functions must set `ds_one` first.
var<private> ds_one: f32;

// Knuth's TwoSum: s + e == a + b exactly (round-to-nearest).
fn two_sum(a: f32, b: f32) -> vec2<f32> {
    let s = (a + b) * ds_one;
    let bb = (s - a) * ds_one;
    let e = (a - (s - bb) * ds_one) + (b - bb);
    return vec2<f32>(s, e);
}

// Renormalises hi + lo so that |lo| ≤ ulp(hi)/2 (requires |hi| ≥ |lo|).
fn quick_two_sum(hi: f32, lo: f32) -> vec2<f32> {
    let s = (hi + lo) * ds_one;
    let e = lo - (s - hi) * ds_one;
    return vec2<f32>(s, e);
}

// (hi, lo) + b.
fn ds_add_f32(a: vec2<f32>, b: f32) -> vec2<f32> {
    let s = two_sum(a.x, b);
    return quick_two_sum(s.x, s.y + a.y);
}

// Dekker's TwoProduct without fma: p + e == a·b exactly (splitting at 2^12 + 1).
fn two_prod(a: f32, b: f32) -> vec2<f32> {
    let p = (a * b) * ds_one;
    let ca = (4097.0 * a) * ds_one;
    let a_hi = (ca - (ca - a) * ds_one) * ds_one;
    let a_lo = a - a_hi;
    let cb = (4097.0 * b) * ds_one;
    let b_hi = (cb - (cb - b) * ds_one) * ds_one;
    let b_lo = b - b_hi;
    let e = ((a_hi * b_hi - p) + a_hi * b_lo + a_lo * b_hi) + a_lo * b_lo;
    return vec2<f32>(p, e);
}

// (hi, lo) + (hi, lo).
fn ds_add(a: vec2<f32>, b: vec2<f32>) -> vec2<f32> {
    let s = two_sum(a.x, b.x);
    return quick_two_sum(s.x, s.y + (a.y + b.y));
}

// Overlap ra + rb − |d| of two spheres whose centre difference is d = d_hi + d_lo
// (d_hi exact, d_lo small): R² − |d|² is formed in double-single so that the small overlap
// keeps f32 relative precision instead of losing the leading digits to cancellation;
// `dist` is |d| in f32. Needs ds_one set.
fn precise_overlap(d_hi: vec3<f32>, d_lo: vec3<f32>, ra: f32, rb: f32, dist: f32) -> f32 {
    var d2 = two_prod(d_hi.x, d_hi.x);
    d2 = ds_add(d2, two_prod(d_hi.y, d_hi.y));
    d2 = ds_add(d2, two_prod(d_hi.z, d_hi.z));
    d2 = ds_add_f32(d2, 2.0 * dot(d_hi, d_lo));
    let r = two_sum(ra, rb);
    var r2 = two_prod(r.x, r.x);
    r2 = ds_add_f32(r2, 2.0 * r.x * r.y);
    let num = ds_add(r2, vec2<f32>(-d2.x, -d2.y));
    return (num.x + num.y) / ((r.x + r.y) + dist);
}
