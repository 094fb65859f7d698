// Control stage, one invocation at the end of every step: the upper punch's force control
// (SPEC §7) and the rebuild criterion, on the device so that no step needs a read-back.
// From the reduce stage's totals it raises the events of the compaction protocol (target
// pressure reached: the punch turns; punch out of contact; stroke end without the target),
// sets the punch speed of the next step from the profile, decides whether the next step
// rebuilds the neighbour list (a particle moved more than half the skin), and writes the
// indirect dispatch arguments of the next step. An event halts the device: every later
// step of the submission dispatches nothing, so the host sees the state of exactly the
// step that raised it. In a batch (SPEC §11) each tablet has its own punch, parameters,
// state and totals; an event of any tablet halts them all, so the host sees every tablet
// at that step, and the rebuild is decided over all of them (a rebuild changes no
// contact, so a tablet's trajectory does not depend on its batch). The twin of
// engine::cpu::control. Needs types.wgsl.

const PI: f32 = 3.14159265358979;

@group(0) @binding(0) var<storage, read> cp: array<ControlParams>;
@group(0) @binding(1) var<storage, read_write> ctrl: array<Control>;
@group(0) @binding(2) var<storage, read> result: array<Reduction>;
@group(0) @binding(3) var<storage, read_write> walls: array<Wall>;
@group(0) @binding(4) var<storage, read_write> args: array<u32>;

// Punch speed (≥ 0) at time t since the start of loading (PunchProfile::speed), for the
// punch of tablet b.
fn punch_speed(b: u32, t: f32) -> f32 {
    let v = cp[b].mean_speed;
    var raw = v;
    if (cp[b].profile == 1u) {
        raw = 0.0;
        if (t >= 0.0 && t <= cp[b].stroke_time) {
            raw = 0.5 * PI * v * sin(PI * t / cp[b].stroke_time);
        }
    }
    return max(raw, cp[0].floor_fraction * v);
}

fn set_arg(slot: u32, groups: u32) {
    args[3u * slot] = groups;
    args[3u * slot + 1u] = 1u;
    args[3u * slot + 2u] = 1u;
}

// The force control of tablet b's upper punch for the step just done (the step counter
// has been advanced); returns its event code.
fn punch_control(b: u32, step: u32) -> u32 {
    let r = result[b];
    let up = 3u * b + 1u;
    // Steps of the current phase before this one.
    let t_phase = step - 1u - ctrl[b].phase_start;
    let pressure = r.wall[1].z / cp[b].area;
    ctrl[b].pressure = pressure;
    if (ctrl[b].phase == 0u) {
        ctrl[b].peak_pressure = max(ctrl[b].peak_pressure, pressure);
        if (pressure >= cp[b].target_pa) {
            ctrl[b].event = 1u;
            ctrl[b].phase = 1u;
            ctrl[b].turn_steps = t_phase;
            ctrl[b].phase_start = step;
        } else if (walls[up].position + walls[up].position_lo <= cp[b].stroke_end) {
            ctrl[b].event = 3u;
        }
    } else if (ctrl[b].phase == 1u) {
        if (r.wall[1].w == 0.0) {
            ctrl[b].event = 2u;
        }
    }
    let into_phase = step - ctrl[b].phase_start;
    var v = 0.0;
    if (ctrl[b].phase == 0u) {
        v = -punch_speed(b, f32(into_phase) * cp[0].dt);
    } else if (ctrl[b].phase == 1u) {
        v = punch_speed(b, f32(i32(ctrl[b].turn_steps) - i32(into_phase)) * cp[0].dt);
    }
    walls[up].velocity = v;
    return ctrl[b].event;
}

@compute @workgroup_size(1)
fn control() {
    if (ctrl[0].halted != 0u) {
        return;
    }
    let step = ctrl[0].step + 1u;
    ctrl[0].step = step;
    var event = 0u;
    var max_displacement = 0.0;
    for (var b = 0u; b < cp[0].n_tablets; b = b + 1u) {
        if (cp[b].punch != 0u) {
            event = max(event, punch_control(b, step));
        }
        max_displacement = max(max_displacement, result[b].max_displacement);
    }
    ctrl[0].rebuild = select(0u, 1u, max_displacement > cp[0].half_skin);
    if (event != 0u) {
        ctrl[0].halted = 1u;
        for (var k = 0u; k < ARG_SLOTS; k = k + 1u) {
            set_arg(k, 0u);
        }
        return;
    }
    let c = cp[0];
    set_arg(ARG_STEP, c.groups_n);
    set_arg(ARG_ONE, c.n_tablets);
    var rebuild = 0u;
    if (ctrl[0].rebuild != 0u) {
        rebuild = 1u;
    }
    set_arg(ARG_CELLS, rebuild * c.groups_cells);
    set_arg(ARG_REBUILD_N, rebuild * c.groups_n);
    set_arg(ARG_SCAN_CELLS, rebuild * c.blocks_cells);
    set_arg(ARG_SCAN_ONE, rebuild);
    set_arg(ARG_SCAN_N, rebuild * c.blocks_chunk);
    set_arg(ARG_COMMIT, rebuild * c.groups_commit);
    set_arg(ARG_CHUNK, c.groups_chunk);
    set_arg(ARG_REBUILD_CHUNK, rebuild * c.groups_chunk);
}
