// One pair or wall contact: geometry, the Luding normal force, tangential spring with the
// Coulomb cap, damping and torques. The f32 twin of physics::contact (pair_contact,
// wall_contact), physics::friction and physics::geometry. Needs types.wgsl, ds.wgsl (with
// ds_one set), luding.wgsl.

struct Body {
    radius: f32,
    vel: vec3<f32>,
    omega: vec3<f32>,
}

struct PairOut {
    force_a: vec3<f32>,
    torque_a: vec3<f32>,
    torque_b: vec3<f32>,
}

// The change that rotates the stored tangential force s into the plane of n keeping its
// magnitude (physics::friction's rotation, minus s): with d = n·s and p = s − n·d,
// p·|s|/|p| − s = −n·d + p·(|s| − |p|)/|p|, and |s| − |p| = d²/(|s| + |p|). Formed so, the
// change keeps f32 relative precision however small it is (a sticking contact turns its
// spring by a tiny angle a step), where the rotated spring minus s would cancel.
fn rotation_change(s: vec3<f32>, n: vec3<f32>) -> vec3<f32> {
    let d = dot(n, s);
    let projected = s - n * d;
    let len_p = length(projected);
    if (len_p > 0.0) {
        return projected * (d * d / ((length(s) + len_p) * len_p)) - n * d;
    }
    return -s;
}

// Tangential update: writes the new spring into e, returns the total tangential force.
// The spring is stored double-single (shear + shear_lo): the step's change — the rotation
// into the plane and −ks·slip·dt — is added with the error-free TwoSum (ds.wgsl), so that
// increments far below one ulp of a loaded spring accumulate as in the f64 reference
// (issue 23: at dt = 1e-8 s and 1 mm/s of slip a step adds 2e-8 N to a 0.4 N spring whose
// f32 ulp is 3e-8 N). Needs ds_one set.
fn tangential(e: ptr<function, Entry>, n: vec3<f32>, slip: vec3<f32>, p: PairParams, fnormal: f32, dt: f32) -> vec3<f32> {
    let hi = vec3<f32>((*e).shear_x, (*e).shear_y, (*e).shear_z);
    let lo = vec3<f32>((*e).shear_lo_x, (*e).shear_lo_y, (*e).shear_lo_z);
    let change = rotation_change(hi + lo, n) - slip * (p.ks * dt);
    let sx = ds_add_f32(vec2<f32>(hi.x, lo.x), change.x);
    let sy = ds_add_f32(vec2<f32>(hi.y, lo.y), change.y);
    let sz = ds_add_f32(vec2<f32>(hi.z, lo.z), change.z);
    var spring_hi = vec3<f32>(sx.x, sy.x, sz.x);
    var spring_lo = vec3<f32>(sx.y, sy.y, sz.y);
    var spring = spring_hi + spring_lo;
    let cap = p.mu * abs(fnormal);
    let len = length(spring);
    var total: vec3<f32>;
    if (len > cap) {
        if (len > 0.0) {
            spring = spring * (cap / len);
        } else {
            spring = vec3<f32>(0.0);
        }
        spring_hi = spring;
        spring_lo = vec3<f32>(0.0);
        total = spring;
    } else {
        total = spring - slip * p.g0;
    }
    (*e).shear_x = spring_hi.x;
    (*e).shear_y = spring_hi.y;
    (*e).shear_z = spring_hi.z;
    (*e).shear_lo_x = spring_lo.x;
    (*e).shear_lo_y = spring_lo.y;
    (*e).shear_lo_z = spring_lo.z;
    return total;
}

fn normal_history(e: Entry) -> NormalHistory {
    return NormalHistory(e.delta_max, e.delta0, e.delta_prev, 0.0);
}

fn set_normal_history(e: ptr<function, Entry>, h: NormalHistory) {
    (*e).delta_max = h.delta_max;
    (*e).delta0 = h.delta0;
    (*e).delta_prev = h.delta_prev;
}

fn reset_history(e: ptr<function, Entry>) {
    (*e).in_contact = 0u;
    (*e).delta_max = 0.0;
    (*e).delta0 = 0.0;
    (*e).delta_prev = 0.0;
    (*e).shear_x = 0.0;
    (*e).shear_y = 0.0;
    (*e).shear_z = 0.0;
    (*e).shear_lo_x = 0.0;
    (*e).shear_lo_y = 0.0;
    (*e).shear_lo_z = 0.0;
}

// Pair a–b with rel = xb − xa, known to touch (|rel| > 0), and its overlap (m).
fn pair_contact(rel: vec3<f32>, overlap: f32, a: Body, b: Body, p: PairParams, e: ptr<function, Entry>, dt: f32, mode: u32) -> PairOut {
    let dist = length(rel);
    let n = rel / dist;
    let r_star = 2.0 * a.radius * b.radius / (a.radius + b.radius);
    var arm_a: f32;
    if (mode == 0u) {
        arm_a = (dist * dist + a.radius * a.radius - b.radius * b.radius) / (2.0 * dist);
    } else {
        arm_a = a.radius - 0.5 * (a.radius + b.radius - dist);
    }
    let arm_b = dist - arm_a;
    var h = normal_history(*e);
    let fnormal = luding_normal_force(overlap, r_star, p, &h);
    set_normal_history(e, h);
    let lever_a = n * arm_a;
    let lever_b = -n * arm_b;
    let vrel = (a.vel + cross(a.omega, lever_a)) - (b.vel + cross(b.omega, lever_b));
    let approach = dot(vrel, n);
    let slip = vrel - n * approach;
    let t = tangential(e, n, slip, p, fnormal, dt);
    (*e).in_contact = 1u;
    return PairOut(
        -n * (fnormal + p.g0 * approach) + t,
        cross(lever_a, t),
        cross(lever_b, -t),
    );
}

// Overlap with a wall and the unit normal from the centre towards it; w < 0 when the wall
// is off or not touched (mirrors engine::state::Wall::overlap). Positions are
// double-single (x_hi + x_lo), and the differences that decide the overlap are formed so
// that it keeps f32 relative precision (a plain f32 x would carry 1e-10 m of error at
// 1 mm). Needs ds.wgsl with ds_one set.
fn wall_overlap(wall: Wall, x_hi: vec3<f32>, x_lo: vec3<f32>, r: f32) -> vec4<f32> {
    if (wall.enabled == 0u) {
        return vec4<f32>(0.0, 0.0, 0.0, -1.0);
    }
    if (wall.shape == 0u) {
        return vec4<f32>(0.0, 0.0, -1.0, r - ((x_hi.z - wall.position) + (x_lo.z - wall.position_lo)));
    }
    if (wall.shape == 1u) {
        return vec4<f32>(0.0, 0.0, 1.0, r - ((wall.position - x_hi.z) + (wall.position_lo - x_lo.z)));
    }
    // Cylinder: r + ρ − R = r − (R² − ρ²)/(R + ρ), with R² − ρ² in double-single.
    var rho2 = two_prod(x_hi.x, x_hi.x);
    rho2 = ds_add(rho2, two_prod(x_hi.y, x_hi.y));
    rho2 = ds_add_f32(rho2, 2.0 * (x_hi.x * x_lo.x + x_hi.y * x_lo.y));
    var big2 = two_prod(wall.position, wall.position);
    big2 = ds_add_f32(big2, 2.0 * wall.position * wall.position_lo);
    let rho = sqrt(rho2.x + rho2.y);
    if (rho <= 0.0) {
        return vec4<f32>(1.0, 0.0, 0.0, r - wall.position);
    }
    let num = ds_add(big2, vec2<f32>(-rho2.x, -rho2.y));
    let x = x_hi + x_lo;
    return vec4<f32>(x.x / rho, x.y / rho, 0.0, r - (num.x + num.y) / ((wall.position + wall.position_lo) + rho));
}

struct WallOut {
    force: vec3<f32>,
    torque: vec3<f32>,
}

fn wall_contact(overlap: f32, n: vec3<f32>, body: Body, wall_vel: vec3<f32>, p: PairParams, law: u32, e: ptr<function, Entry>, dt: f32, mode: u32) -> WallOut {
    var fnormal: f32;
    if (law == 0u) {
        fnormal = p.kp * overlap;
    } else {
        var h = normal_history(*e);
        fnormal = luding_normal_force(overlap, 2.0 * body.radius, p, &h);
        set_normal_history(e, h);
    }
    var arm: f32;
    if (mode == 0u) {
        arm = body.radius - overlap;
    } else {
        arm = body.radius - 0.5 * overlap;
    }
    let lever = n * arm;
    let vrel = body.vel + cross(body.omega, lever) - wall_vel;
    let approach = dot(vrel, n);
    let slip = vrel - n * approach;
    let t = tangential(e, n, slip, p, fnormal, dt);
    (*e).in_contact = 1u;
    return WallOut(-n * (fnormal + p.g0 * approach) + t, cross(lever, t));
}
