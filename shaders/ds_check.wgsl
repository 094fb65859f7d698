// Diagnostic kernel: advances double-single values by many small steps, so that tests can
// check that WGSL double-single accumulation keeps sub-ulp steps (SPEC §5). Needs ds.wgsl.

struct DsCase {
    hi: f32,
    lo: f32,
    step: f32,
    count: u32,
    // 1.0, loaded at run time into ds_one.
    one: f32,
    _pad0: f32,
    _pad1: f32,
    _pad2: f32,
}

@group(0) @binding(0) var<storage, read_write> ds_cases: array<DsCase>;

@compute @workgroup_size(64)
fn ds_advance(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= arrayLength(&ds_cases)) {
        return;
    }
    let c = ds_cases[i];
    ds_one = c.one;
    var x = vec2<f32>(c.hi, c.lo);
    // The host keeps `count` per dispatch small: llvmpipe stops any invocation after
    // 65,535 loop iterations in all.
    for (var k = 0u; k < c.count; k = k + 1u) {
        x = ds_add_f32(x, c.step);
    }
    ds_cases[i] = DsCase(x.x, x.y, c.step, c.count, c.one, 0.0, 0.0, 0.0);
}
