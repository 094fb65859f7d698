// Control stage, one invocation at the end of every step: the upper punch's force control
// (SPEC §7) and the rebuild criterion, on the device so that no step needs a read-back.
// From the reduce stage's totals it raises the events of the compaction protocol (target
// pressure reached: the punch turns; punch out of contact; stroke end without the target),
// sets the punch speed of the next step from the profile, decides whether the next step
// rebuilds the neighbour list (a particle moved more than half the skin), and writes the
// indirect dispatch arguments of the next step. An event halts the device: every later
// step of the submission dispatches nothing, so the host sees the state of exactly the
// step that raised it. The twin of engine::cpu::control. Needs types.wgsl.

const PI: f32 = 3.14159265358979;

@group(0) @binding(0) var<uniform> cp: ControlParams;
@group(0) @binding(1) var<storage, read_write> ctrl: Control;
@group(0) @binding(2) var<storage, read> result: array<Reduction, 1>;
@group(0) @binding(3) var<storage, read_write> walls: array<Wall, 3>;
@group(0) @binding(4) var<storage, read_write> args: array<u32>;

// Punch speed (≥ 0) at time t since the start of loading (PunchProfile::speed).
fn punch_speed(t: f32) -> f32 {
    let v = cp.mean_speed;
    var raw = v;
    if (cp.profile == 1u) {
        raw = 0.0;
        if (t >= 0.0 && t <= cp.stroke_time) {
            raw = 0.5 * PI * v * sin(PI * t / cp.stroke_time);
        }
    }
    return max(raw, cp.floor_fraction * v);
}

fn set_arg(slot: u32, groups: u32) {
    args[3u * slot] = groups;
    args[3u * slot + 1u] = 1u;
    args[3u * slot + 2u] = 1u;
}

@compute @workgroup_size(1)
fn control() {
    if (ctrl.halted != 0u) {
        return;
    }
    let r = result[0];
    // Steps of the current phase before this one.
    let t_phase = ctrl.step - ctrl.phase_start;
    ctrl.step = ctrl.step + 1u;
    if (cp.punch != 0u) {
        let pressure = r.wall[1].z / cp.area;
        ctrl.pressure = pressure;
        if (ctrl.phase == 0u) {
            ctrl.peak_pressure = max(ctrl.peak_pressure, pressure);
            if (pressure >= cp.target_pa) {
                ctrl.event = 1u;
                ctrl.phase = 1u;
                ctrl.turn_steps = t_phase;
                ctrl.phase_start = ctrl.step;
            } else if (walls[1].position + walls[1].position_lo <= cp.stroke_end) {
                ctrl.event = 3u;
            }
        } else if (ctrl.phase == 1u) {
            if (r.wall[1].w == 0.0) {
                ctrl.event = 2u;
            }
        }
        let into_phase = ctrl.step - ctrl.phase_start;
        var v = 0.0;
        if (ctrl.phase == 0u) {
            v = -punch_speed(f32(into_phase) * cp.dt);
        } else if (ctrl.phase == 1u) {
            v = punch_speed(f32(i32(ctrl.turn_steps) - i32(into_phase)) * cp.dt);
        }
        walls[1].velocity = v;
    }
    ctrl.rebuild = select(0u, 1u, r.max_displacement > cp.half_skin);
    if (ctrl.event != 0u) {
        ctrl.halted = 1u;
        for (var k = 0u; k < ARG_SLOTS; k = k + 1u) {
            set_arg(k, 0u);
        }
        return;
    }
    set_arg(ARG_STEP, cp.groups_n);
    set_arg(ARG_ONE, 1u);
    var rebuild = 0u;
    if (ctrl.rebuild != 0u) {
        rebuild = 1u;
    }
    set_arg(ARG_CELLS, rebuild * cp.groups_cells);
    set_arg(ARG_REBUILD_N, rebuild * cp.groups_n);
    set_arg(ARG_SCAN_CELLS, rebuild * cp.blocks_cells);
    set_arg(ARG_SCAN_ONE, rebuild);
    set_arg(ARG_SCAN_N, rebuild * cp.blocks_n);
    set_arg(ARG_COMMIT, rebuild * cp.groups_commit);
}
