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

// (a − b) as one f32: (hi_a − hi_b) + (lo_a − lo_b), exact for nearby values.
fn ds_diff(a: vec2<f32>, b: vec2<f32>) -> f32 {
    return (a.x - b.x) + (a.y - b.y);
}
