// Exclusive prefix scan of u32 counts in place, for the bin stage (cell counts → cell starts)
// and the neighbours stage (list lengths → CSR offsets): data[0..len) becomes the exclusive
// sums and data[len] the total, counted from data[base] (the neighbours stage scans each
// chunk of the list on its own). Three passes: each workgroup scans a block of 256
// (Hillis–Steele in workgroup memory) and writes its block sum; one workgroup scans the
// block sums; every block then adds its base. Integer arithmetic: exact and repeatable.
// Needs nothing else.

struct ScanParams {
    len: u32,
    base: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> scan: ScanParams;
@group(0) @binding(1) var<storage, read_write> data: array<u32>;
@group(0) @binding(2) var<storage, read_write> block_sums: array<u32>;

var<workgroup> tile: array<u32, 256>;

// Inclusive scan of tile[0..256) (every invocation of the workgroup must call it).
fn scan_tile(t: u32) {
    for (var offset = 1u; offset < 256u; offset = offset * 2u) {
        workgroupBarrier();
        var add = 0u;
        if (t >= offset) {
            add = tile[t - offset];
        }
        workgroupBarrier();
        tile[t] = tile[t] + add;
    }
    workgroupBarrier();
}

@compute @workgroup_size(256)
fn scan_blocks(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let i = wid.x * 256u + lid.x;
    var v = 0u;
    if (i < scan.len) {
        v = data[scan.base + i];
    }
    tile[lid.x] = v;
    scan_tile(lid.x);
    if (i < scan.len) {
        data[scan.base + i] = tile[lid.x] - v;
    }
    if (lid.x == 255u) {
        block_sums[wid.x] = tile[255];
    }
}

@compute @workgroup_size(256)
fn scan_sums(@builtin(local_invocation_id) lid: vec3<u32>) {
    let blocks = (scan.len + 255u) / 256u;
    var carry = 0u;
    for (var base = 0u; base < blocks; base = base + 256u) {
        let k = base + lid.x;
        var v = 0u;
        if (k < blocks) {
            v = block_sums[k];
        }
        tile[lid.x] = v;
        scan_tile(lid.x);
        if (k < blocks) {
            block_sums[k] = carry + tile[lid.x] - v;
        }
        carry = carry + tile[255];
        workgroupBarrier();
    }
    if (lid.x == 0u) {
        data[scan.base + scan.len] = carry;
    }
}

@compute @workgroup_size(256)
fn scan_add(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let i = wid.x * 256u + lid.x;
    if (i < scan.len) {
        data[scan.base + i] = data[scan.base + i] + block_sums[wid.x];
    }
}
