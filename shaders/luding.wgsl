// The Luding elasto-plastic-adhesive normal law (article Eq. 1–3), as SPEC §4 orders it;
// the f32 twin of physics::luding::luding_normal_force. Needs types.wgsl.

fn luding_delta_lim(p: PairParams, r_star: f32) -> f32 {
    return p.kp / (p.kp - p.k1) * p.phi_f * r_star;
}

fn luding_k2(p: PairParams, delta_max: f32, r_star: f32) -> f32 {
    let lim = luding_delta_lim(p, r_star);
    if (delta_max >= lim) {
        return p.kp;
    }
    return p.k1 + (p.kp - p.k1) * delta_max / lim;
}

// Normal force (N, positive repulsive) for overlap delta ≥ 0; updates h (steps 1–4).
fn luding_normal_force(delta: f32, r_star: f32, p: PairParams, h: ptr<function, NormalHistory>) -> f32 {
    let lim = luding_delta_lim(p, r_star);
    let d0_lim = p.phi_f * r_star;
    // 1. k2 from the δmax reached before this step.
    let k2 = luding_k2(p, (*h).delta_max, r_star);
    // 2. A new maximum moves the plastic overlap.
    if (delta > (*h).delta_max) {
        (*h).delta_max = delta;
        (*h).delta0 = min((1.0 - p.k1 / k2) * delta, d0_lim);
    }
    // 3. The three branches of Eq. 1.
    let f_star = k2 * (delta - (*h).delta0);
    var force: f32;
    if (f_star >= p.k1 * delta) {
        if (delta < lim) {
            force = p.k1 * delta;
        } else {
            force = f_star;
        }
    } else if (f_star > -p.kc * delta) {
        force = f_star;
    } else if (delta < (*h).delta_prev && k2 > p.k1) {
        // Still separating on the adhesive branch: move the history onto it.
        (*h).delta_max = delta * (k2 + p.kc) / (k2 - p.k1);
        (*h).delta0 = min((1.0 - p.k1 / k2) * (*h).delta_max, d0_lim);
        force = -p.kc * delta;
    } else {
        force = f_star;
    }
    // 4. Remember this overlap.
    (*h).delta_prev = delta;
    return force;
}
