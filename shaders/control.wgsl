// The ProMP controller per rollout: `control()` mirrors `Controller` of
// src/control/controller.rs one to one (law, pd and clip of src/control/), with the analytic
// model of src/model/analytic.rs and RK4 of src/system/integrate.rs. Per-time terms come from
// the `terms` buffer in the `TimeTerms::cast::<f32>()` layout (offsets in `setup`).

// Classical RK4 over one control step in `setup.substeps` substeps, u held.
fn rk4(y_in: array<f32, 16>, u_in: array<f32, 8>) -> array<f32, 16> {
    var y = y_in;
    var u = u_in;
    let h = setup.h;
    let half = setup.half_h;
    let sixth = setup.sixth_h;
    var tmp: array<f32, 16>;
    var k1: array<f32, 16>;
    var k2: array<f32, 16>;
    var k3: array<f32, 16>;
    var k4: array<f32, 16>;
    for (var s = 0u; s < setup.substeps; s++) {
        system_derivative(&y, &u, &k1);
        for (var i = 0u; i < N; i++) {
            tmp[i] = y[i] + half * k1[i];
        }
        system_derivative(&tmp, &u, &k2);
        for (var i = 0u; i < N; i++) {
            tmp[i] = y[i] + half * k2[i];
        }
        system_derivative(&tmp, &u, &k3);
        for (var i = 0u; i < N; i++) {
            tmp[i] = y[i] + h * k3[i];
        }
        system_derivative(&tmp, &u, &k4);
        for (var i = 0u; i < N; i++) {
            y[i] = y[i] + sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
    return y;
}

// B⁺ (row-major D × N, row stride 16) and h of the local model ẏ ≈ B u + h.
struct Local {
    bp: array<f32, 128>,
    h: array<f32, 16>,
}

// The analytic model of every system: B⁺ = M(q) in the q̈ columns, h = [q̇; q̈(u = 0)]
// (`system_mass_terms` of the system's file; for the linear system M = Bu⁻¹).
fn analytic_local(y_in: array<f32, 16>, lm: ptr<function, Local>) {
    var y = y_in;
    var mass: array<f32, 64>;
    var drift: array<f32, 8>;
    system_mass_terms(&y, &mass, &drift);
    for (var j = 0u; j < D; j++) {
        for (var i = 0u; i < D; i++) {
            lm.bp[j * MAX_STATE + 2u * i + 1u] = mass[j * MAX_LINKS + i];
        }
    }
    for (var i = 0u; i < D; i++) {
        lm.h[2u * i] = y[2u * i + 1u];
        lm.h[2u * i + 1u] = drift[i];
    }
}

fn shadow_on() -> bool {
    return setup.pd_on != 0u && setup.pd_reference == PD_REF_SHADOW;
}

// The plan law has no motor noise: the rollout's spread is its plan's.
fn noisy() -> bool {
    return setup.law != LAW_PLAN;
}

// Floats per slot of the host's uploads (mirrors `buffers::model_stride`): B⁺ and h at y,
// and with the shadow reference B⁺, h and B at the shadow state.
fn model_slot_stride() -> u32 {
    if shadow_on() {
        return 3u * N * D + 2u * N;
    }
    return N * D + N;
}

// B⁺ (row-major D × N) of an upload starting at `base`.
fn uploaded_local_bp(base: u32, lm: ptr<function, Local>) {
    for (var j = 0u; j < D; j++) {
        for (var i = 0u; i < N; i++) {
            lm.bp[j * MAX_STATE + i] = model[base + j * N + i];
        }
    }
}

// B⁺ (row-major D × N) and h of an upload starting at `base`.
fn uploaded_local(base: u32, lm: ptr<function, Local>) {
    uploaded_local_bp(base, lm);
    for (var i = 0u; i < N; i++) {
        lm.h[i] = model[base + N * D + i];
    }
}

// The global linear model (MODEL_GLOBAL_LINEAR) at `q`, from the block at the start of `model`
// (mirrors `GlobalModel::device_block`: B⁺ (D × N), A (N × N), c (N), B (N × D), row-major):
// B⁺ constant, h = c + A q summed in that order as the f32 `GlobalModel::local_model` does;
// a non-finite h becomes 0.
fn global_local(q: array<f32, 16>, lm: ptr<function, Local>) {
    uploaded_local_bp(0u, lm);
    let a = N * D;
    let c = a + N * N;
    var ok = true;
    for (var i = 0u; i < N; i++) {
        var acc = model[c + i];
        for (var k = 0u; k < N; k++) {
            acc = acc + model[a + i * N + k] * q[k];
        }
        lm.h[i] = acc;
        ok = ok && is_finite(acc);
    }
    if !ok {
        for (var i = 0u; i < N; i++) {
            lm.h[i] = 0.0;
        }
    }
}

// The local model at `q`: computed in-shader (analytic, global linear) or uploaded by the
// host per slot. `lm` must be zero-initialised (only the model's entries are written).
fn local_at(q: array<f32, 16>, slot: u32, lm: ptr<function, Local>) {
    if MODEL_SRC == MODEL_ANALYTIC {
        analytic_local(q, lm);
        return;
    }
    if MODEL_SRC == MODEL_GLOBAL_LINEAR {
        global_local(q, lm);
        return;
    }
    uploaded_local(slot * model_slot_stride(), lm);
}

// The local model at the shadow state's query point `q`, and for host models its B
// (row-major N × D, `b`; only the learned shadow step needs it).
fn shadow_local_at(q: array<f32, 16>, slot: u32, lm: ptr<function, Local>, b: ptr<function, array<f32, 128>>) {
    if MODEL_SRC == MODEL_ANALYTIC {
        analytic_local(q, lm);
        return;
    }
    if MODEL_SRC == MODEL_GLOBAL_LINEAR {
        global_local(q, lm);
        let base = N * D + N * N + N;
        for (var i = 0u; i < N * D; i++) {
            b[i] = model[base + i];
        }
        return;
    }
    let base = slot * model_slot_stride() + N * D + N;
    uploaded_local(base, lm);
    for (var i = 0u; i < N * D; i++) {
        b[i] = model[base + N * D + N + i];
    }
}

// One step dt of ẏ = B u + h (mirrors `model::advance_by_local_model`): q̇ by the predicted
// q̈, positions by the trapezoid rule.
fn advance_by_local(r_in: array<f32, 16>, u: array<f32, 8>, lm: ptr<function, Local>, b: ptr<function, array<f32, 128>>) -> array<f32, 16> {
    var r = r_in;
    for (var i = 0u; i < D; i++) {
        let row = 2u * i + 1u;
        var qdd = lm.h[row];
        for (var j = 0u; j < D; j++) {
            qdd = qdd + b[row * D + j] * u[j];
        }
        let qd = r[row];
        let qd_next = r[row] + setup.dt * qdd;
        r[2u * i] = r[2u * i] + setup.dt * 0.5 * (qd + qd_next);
        r[row] = qd_next;
    }
    return r;
}

// out = B⁺ v.
fn apply_pinv(lm: ptr<function, Local>, v: ptr<function, array<f32, 16>>) -> array<f32, 8> {
    var out: array<f32, 8>;
    for (var j = 0u; j < D; j++) {
        var acc = 0.0;
        for (var i = 0u; i < N; i++) {
            acc = acc + lm.bp[j * MAX_STATE + i] * v[i];
        }
        out[j] = acc;
    }
    return out;
}

fn term_mu(k: u32, i: u32) -> f32 {
    return terms[k * N + i];
}

fn term_mu_dot(k: u32, i: u32) -> f32 {
    return terms[setup.off_mu_dot + k * N + i];
}

fn term_gain(k: u32, i: u32, j: u32) -> f32 {
    return terms[setup.off_gain + (k * N + i) * N + j];
}

fn term_cond(k: u32, i: u32, j: u32) -> f32 {
    return terms[setup.off_cond + (k * N + i) * N + j];
}

fn term_noise(k: u32, i: u32, j: u32) -> f32 {
    return terms[setup.off_noise + (k * N + i) * N + j];
}

// Continuous law u_MB = B⁺ (μ̇_k + G_k (y − μ_k) − h).
fn model_based_signal(k: u32, lm: ptr<function, Local>, y: array<f32, 16>) -> array<f32, 8> {
    var dev: array<f32, 16>;
    for (var i = 0u; i < N; i++) {
        dev[i] = y[i] - term_mu(k, i);
    }
    var v: array<f32, 16>;
    for (var i = 0u; i < N; i++) {
        var acc = term_mu_dot(k, i) - lm.h[i];
        for (var j = 0u; j < N; j++) {
            acc = acc + term_gain(k, i, j) * dev[j];
        }
        v[i] = acc;
    }
    return apply_pinv(lm, &v);
}

// The ProMP's conditional mean of the next state, μ_{k+1} + H_k (x − μ_k) (mirrors
// `StepTerms::conditional_mean`): the discrete law's target and the thesis' PD reference.
fn conditional_mean(k: u32, x: array<f32, 16>) -> array<f32, 16> {
    var now: array<f32, 16>;
    var next: array<f32, 16>;
    for (var i = 0u; i < N; i++) {
        now[i] = term_mu(k, i);
        next[i] = term_mu(k + 1u, i);
    }
    return conditional_about(k, now, next, x);
}

// next + H_k (x − now) (mirrors `StepTerms::conditional_about`): about the ProMP's mean, or
// under the plan law about the rollout's plan.
fn conditional_about(k: u32, now: array<f32, 16>, next: array<f32, 16>, x: array<f32, 16>) -> array<f32, 16> {
    var dev: array<f32, 16>;
    for (var i = 0u; i < N; i++) {
        dev[i] = x[i] - now[i];
    }
    var out: array<f32, 16>;
    for (var i = 0u; i < N; i++) {
        var acc = next[i];
        for (var j = 0u; j < N; j++) {
            acc = acc + term_cond(k, i, j) * dev[j];
        }
        out[i] = acc;
    }
    return out;
}

// Where the model is queried and the discrete law's goal (mirrors `Aim`).
struct Aim {
    query: array<f32, 16>,
    goal: array<f32, 16>,
}

// Continuous law: the query is y. Discrete law: y* = μ_{k+1} + H_k (y − μ_k); plan law:
// y* = p_{k+1} + H_k (y − p_k); the query is the mid-step point (y + y*)/2 (mirrors
// `Controller::aim`, `law::midpoint`).
fn aim(k: u32, y: array<f32, 16>, state: ptr<function, ControlState>) -> Aim {
    var a: Aim;
    if setup.law == LAW_CONTINUOUS {
        a.query = y;
        return a;
    }
    if setup.law == LAW_PLAN {
        a.goal = conditional_about(k, (*state).plan_now, (*state).plan_next, y);
    } else {
        a.goal = conditional_mean(k, y);
    }
    // The global linear model is learned from forward differences: it predicts the step
    // average from y itself (`Prediction::StepAverage`); the analytic model is queried at
    // the mid-step point. (Host-path models are queried where the host's `aim` says.)
    if MODEL_SRC == MODEL_GLOBAL_LINEAR {
        a.query = y;
        return a;
    }
    for (var i = 0u; i < N; i++) {
        a.query[i] = 0.5 * (y[i] + a.goal[i]);
    }
    return a;
}

// Discrete law, step 2: u = B⁺ ((y* − y)/dt − h).
fn discrete_signal(lm: ptr<function, Local>, y: array<f32, 16>, goal: array<f32, 16>) -> array<f32, 8> {
    var v: array<f32, 16>;
    for (var i = 0u; i < N; i++) {
        v[i] = (goal[i] - y[i]) / setup.dt - lm.h[i];
    }
    return apply_pinv(lm, &v);
}

// Motor noise ε = B⁺ L_k ξ.
fn motor_noise(k: u32, lm: ptr<function, Local>, xi: array<f32, 16>) -> array<f32, 8> {
    var v: array<f32, 16>;
    for (var i = 0u; i < N; i++) {
        var acc = 0.0;
        for (var j = 0u; j < N; j++) {
            acc = acc + term_noise(k, i, j) * xi[j];
        }
        v[i] = acc;
    }
    return apply_pinv(lm, &v);
}

// uᶜ = prev + clamp(u_MB − prev, ±max_step); within the limit u_MB passes unchanged, NaN too.
fn rate_clip(prev: array<f32, 8>, u_mb: array<f32, 8>) -> array<f32, 8> {
    var out: array<f32, 8>;
    for (var i = 0u; i < D; i++) {
        let delta = u_mb[i] - prev[i];
        let lim = setup.max_step[i];
        if delta > lim {
            out[i] = prev[i] + lim;
        } else if delta < -lim {
            out[i] = prev[i] - lim;
        } else {
            out[i] = u_mb[i];
        }
    }
    return out;
}

// u_PD = G_pd (μᶜ − y).
fn pd_signal(mu_c: array<f32, 16>, y: array<f32, 16>) -> array<f32, 8> {
    var out: array<f32, 8>;
    for (var i = 0u; i < D; i++) {
        out[i] = setup.pd_gain_q[i] * (mu_c[2u * i] - y[2u * i]) + setup.pd_gain_qd[i] * (mu_c[2u * i + 1u] - y[2u * i + 1u]);
    }
    return out;
}

// The per-rollout state the controller carries (mirrors `ControlState`).
struct ControlState {
    // The thesis' PD reference μᶜ_k.
    pd_reference: array<f32, 16>,
    // The shadow rollout r_k of the shadow PD reference.
    shadow: array<f32, 16>,
    // uᶜ_{k−1}, the previous rate-clipped model-based signal.
    prev_clipped: array<f32, 8>,
    // The plan p_k and p_{k+1} (with a plan; its z stays in `roll`).
    plan_now: array<f32, 16>,
    plan_next: array<f32, 16>,
}

struct ControlOut {
    // Applied u = uᶜ_MB + u_PD + ε.
    u: array<f32, 8>,
    u_mb: array<f32, 8>,
    u_clipped: array<f32, 8>,
    u_pd: array<f32, 8>,
    // 1: the shadow is the rollout itself and steps with it (`shadow_follows`); the caller
    // sets the shadow to the rollout's next state.
    shadow_is_y: u32,
}

// The shadow's next state and its model-based signal u_MB(r).
struct ShadowStep {
    r: array<f32, 16>,
    u_mb: array<f32, 8>,
}

// r ← Φ̂(r, u_MB(r) + ε(r)) with the same normals `xi`, no PD, no clipping (mirrors
// `Controller::advance_shadow`): the simulator's RK4 for the analytic model, the learned
// step for host models.
fn advance_shadow(k: u32, slot: u32, r: array<f32, 16>, xi: array<f32, 16>, state: ptr<function, ControlState>) -> ShadowStep {
    var lm: Local;
    var b: array<f32, 128>;
    let a = aim(k, r, state);
    shadow_local_at(a.query, slot, &lm, &b);
    var out: ShadowStep;
    if setup.law == LAW_CONTINUOUS {
        out.u_mb = model_based_signal(k, &lm, r);
    } else {
        out.u_mb = discrete_signal(&lm, r, a.goal);
    }
    var u = out.u_mb;
    if noisy() {
        let eps = motor_noise(k, &lm, xi);
        for (var j = 0u; j < D; j++) {
            u[j] = u[j] + eps[j];
        }
    }
    if MODEL_SRC == MODEL_ANALYTIC {
        out.r = rk4(r, u);
    } else {
        out.r = advance_by_local(r, u, &lm, &b);
    }
    return out;
}

// Whether the shadow r is the rollout y to the bit and would take the rollout's own step: the
// analytic model (the shadow steps by the simulator's RK4) with the same applied signal (no
// clipping, or clipping of the difference to the shadow, which is then zero). Then the shadow's
// step is the rollout's, taken once: computed twice, the two copies are left to the shader
// compiler's contractions, which need not agree to the bit. The CPU computes both and gets the
// same bits (it never contracts).
fn shadow_follows(r: array<f32, 16>, y: array<f32, 16>) -> bool {
    if MODEL_SRC != MODEL_ANALYTIC || (setup.clip_on != 0u && setup.clip_shadow == 0u) {
        return false;
    }
    for (var i = 0u; i < N; i++) {
        if bitcast<u32>(r[i]) != bitcast<u32>(y[i]) {
            return false;
        }
    }
    return true;
}

// One controller evaluation of rollout `r` (held in `slot`) at step k; advances `state`.
// Mirrors `Controller::step`: aim, local model, law, clip, PD, noise, sum.
fn control(k: u32, r: u32, slot: u32, y: array<f32, 16>, state: ptr<function, ControlState>) -> ControlOut {
    var out: ControlOut;
    var lm: Local;
    let a = aim(k, y, state);
    local_at(a.query, slot, &lm);
    if setup.law == LAW_CONTINUOUS {
        out.u_mb = model_based_signal(k, &lm, y);
    } else {
        out.u_mb = discrete_signal(&lm, y, a.goal);
    }
    let key = vec2<u32>(setup.seed_lo, setup.seed_hi);
    var xi: array<f32, 16>;
    if noisy() {
        xi = rng_normals(key, STREAM_CONTROL_NOISE, r, k, N);
    }
    var base: array<f32, 8>;
    if setup.pd_on != 0u {
        if setup.pd_reference == PD_REF_THESIS {
            out.u_pd = pd_signal((*state).pd_reference, y);
            (*state).pd_reference = conditional_mean(k, (*state).pd_reference);
        } else if setup.pd_reference == PD_REF_PLAN {
            out.u_pd = pd_signal((*state).plan_now, y);
        } else if shadow_follows((*state).shadow, y) {
            out.u_pd = pd_signal((*state).shadow, y);
            base = out.u_mb;
            out.shadow_is_y = 1u;
        } else {
            out.u_pd = pd_signal((*state).shadow, y);
            let sh = advance_shadow(k, slot, (*state).shadow, xi, state);
            (*state).shadow = sh.r;
            base = sh.u_mb;
        }
    }
    if setup.clip_shadow != 0u {
        // Rate-limit the difference to the shadow's signal: zero for an exact model.
        var diff: array<f32, 8>;
        for (var j = 0u; j < D; j++) {
            diff[j] = out.u_mb[j] - base[j];
        }
        var clipped = diff;
        if k > 0u {
            clipped = rate_clip((*state).prev_clipped, diff);
        }
        for (var j = 0u; j < D; j++) {
            out.u_clipped[j] = base[j] + clipped[j];
        }
        (*state).prev_clipped = clipped;
    } else {
        if k > 0u && setup.clip_on != 0u {
            out.u_clipped = rate_clip((*state).prev_clipped, out.u_mb);
        } else {
            out.u_clipped = out.u_mb;
        }
        (*state).prev_clipped = out.u_clipped;
    }
    var eps: array<f32, 8>;
    if noisy() {
        eps = motor_noise(k, &lm, xi);
    }
    for (var j = 0u; j < D; j++) {
        out.u[j] = out.u_clipped[j] + out.u_pd[j] + eps[j];
    }
    if setup.excite_on != 0u {
        // Exploration on the robot only (mirrors `Controller::excitation`): the shadow and
        // the plan do not follow it.
        let x = rng_normals(key, STREAM_EXCITATION, r, k, D);
        for (var j = 0u; j < D; j++) {
            out.u[j] = out.u[j] + x[j] * setup.excite_sd[j];
        }
    }
    return out;
}
