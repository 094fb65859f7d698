// Diagnostic kernel: evaluates the normal law for a table of (overlap, R*, history) cases,
// so that tests compare the WGSL law with the Rust law case by case. Needs types.wgsl and
// luding.wgsl.

struct LawCase {
    delta: f32,
    r_star: f32,
    pair: u32,
    _pad: u32,
    history: NormalHistory,
}

struct LawResult {
    force: f32,
    _pad0: f32,
    _pad1: f32,
    _pad2: f32,
    history: NormalHistory,
}

@group(0) @binding(0) var<storage, read> cases: array<LawCase>;
@group(0) @binding(1) var<storage, read> pairs: array<PairParams>;
@group(0) @binding(2) var<storage, read_write> results: array<LawResult>;

@compute @workgroup_size(64)
fn law_table(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= arrayLength(&cases)) {
        return;
    }
    let c = cases[i];
    var h = c.history;
    let f = luding_normal_force(c.delta, c.r_star, pairs[c.pair], &h);
    results[i] = LawResult(f, 0.0, 0.0, 0.0, h);
}
