// Bindings and entry points of the rollout engine. Composed after rng, dynamics, the
// system's own file and control (src/engine/gpu/pipelines.rs concatenates the files).
//
// `steps`: one invocation per rollout slot advances it through steps k0..k1 and writes its
// per-step deviations q − μ (zero once it has diverged) to the `model` (scratch) buffer.
// `reduce`: one invocation per (group of 64 slots, step, component) sums them in slot order
// into `partials` (Σ (q − μ), then Σ (q − μ)²). No workgroup barriers anywhere: lavapipe
// runs barrier shaders as coroutines with small stacks, which the large private arrays of
// the chain dynamics overflowed (observed as silently truncated dispatches).

// Pipeline-overridable: degrees of freedom, model source (one of the MODEL_* constants
// below). The system is the file composed with this one (src/engine/gpu/pipelines.rs).
override D: u32 = 2u;
override MODEL_SRC: u32 = MODEL_ANALYTIC;
override N: u32 = 2u * D;

// The values of MODEL_SRC: the discriminants of `ModelPath` (src/engine/gpu/path.rs; the
// layout test compares them). The analytic model in-shader; local models uploaded per slot
// by the host; the global linear model from one block the host uploads per batch; the
// signals of the host's controller per slot (the GP inverse dynamics, whose torque map
// follows the law).
const MODEL_ANALYTIC: u32 = 0u;
const MODEL_HOST: u32 = 1u;
const MODEL_GLOBAL_LINEAR: u32 = 2u;
const MODEL_HOST_CONTROLLER: u32 = 3u;

// The values of `setup.law` and `setup.pd_reference` (`layout::law_code`,
// `layout::pd_reference_code`; the layout test compares them).
const LAW_CONTINUOUS: u32 = 0u;
const LAW_DISCRETE: u32 = 1u;
const LAW_PLAN: u32 = 2u;
const PD_REF_THESIS: u32 = 0u;
const PD_REF_SHADOW: u32 = 1u;
const PD_REF_PLAN: u32 = 2u;


const WG: u32 = 64u;
const ALIVE: u32 = 0xffffffffu;

struct Setup {
    n: u32,
    d: u32,
    steps: u32,
    substeps: u32,
    dt: f32,
    h: f32,
    half_h: f32,
    sixth_h: f32,
    // One of the LAW_* constants.
    law: u32,
    pd_on: u32,
    clip_on: u32,
    seed_lo: u32,
    seed_hi: u32,
    // One of the PD_REF_* constants.
    pd_reference: u32,
    // 1: rate-limit the difference to the shadow's signal, 0: the signal itself.
    clip_shadow: u32,
    gravity: f32,
    off_mu_dot: u32,
    off_gain: u32,
    off_cond: u32,
    off_noise: u32,
    off_init: u32,
    // 1: each rollout draws a plan (the plan law, or the PD backup towards the plan).
    plan_on: u32,
    // r, the plan's weight directions; A_k (T × N × r), K₀ (r × N), L₀ (r × r) in `terms`.
    plan_rank: u32,
    off_plan_a: u32,
    off_plan_gain: u32,
    off_plan_factor: u32,
    // Steps of the corr_error grid in corr_steps.
    corr_count: u32,
    // 1: exploration torque excite_sd ⊙ ξ on the applied signal (online runs).
    excite_on: u32,
    bound: array<f32, 8>,
    max_step: array<f32, 8>,
    // The system's constants, in the layout of its own file (chain.wgsl, linear.wgsl,
    // rigid_body.wgsl; `Dynamics::gpu_params`).
    sys: array<f32, 280>,
    // PD backup gains per joint (zero when the backup is off).
    pd_gain_q: array<f32, 8>,
    pd_gain_qd: array<f32, 8>,
    // The corr_error grid's steps, increasing: each slot keeps its deviations there, so that
    // the host forms the cross-time sums of the kept rollouts.
    corr_steps: array<u32, 8>,
    // Exploration torque sd per joint (N·m).
    excite_sd: array<f32, 8>,
}

// Per dispatch (dynamic offset): steps k0..k1, active slots, slots recording trajectories,
// offset of the deviations in `model` and the slot capacity (their row stride).
struct Params {
    k0: u32,
    k1: u32,
    count: u32,
    nrec: u32,
    dev_off: u32,
    cap: u32,
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> setup: Setup;
@group(0) @binding(2) var<storage, read> terms: array<f32>;
// Rollout index of each slot.
@group(0) @binding(3) var<storage, read> ids: array<u32>;
// Per slot: y (N), μᶜ (N), uᶜ_{k−1} (D), u_k (D), Σ pd_share, Σ clipped, shadow r (N), then
// the plan: z (setup.plan_rank), p_k (N), p_{k+1} (N).
@group(0) @binding(4) var<storage, read_write> roll: array<f32>;
// Per slot: step of divergence (ALIVE if none yet), steps processed (a completion check).
@group(0) @binding(5) var<storage, read_write> status: array<u32>;
// Per group of 64 slots, step and joint: Σ (q − μ), then Σ (q − μ)² (2D floats per step).
@group(0) @binding(6) var<storage, read_write> partials: array<f32>;
// Scratch: learned local models per slot (MODEL_HOST) or the global model's block
// (MODEL_GLOBAL_LINEAR) from offset 0; per-step
// deviations from `params.dev_off`, at ((k − k0) · cap + slot) · D + i.
@group(0) @binding(7) var<storage, read_write> model: array<f32>;
// Trajectories of slots < nrec: states T × N, then controls (T − 1) × D.
@group(0) @binding(8) var<storage, read_write> traj: array<f32>;

// Grid steps a slot keeps deviations for (mirrors `buffers::CORR_SLOTS`).
const CORR_SLOTS: u32 = 5u;

fn roll_stride() -> u32 {
    return corr_offset() + CORR_SLOTS * D;
}

// Offset of the corr_error grid's deviations in a slot's `roll`.
fn corr_offset() -> u32 {
    return plan_offset() + setup.plan_rank + 2u * N;
}

// Offset of the shadow state r in a slot's `roll`.
fn shadow_offset() -> u32 {
    return 2u * N + 2u * D + 2u;
}

// Offset of the plan's z in a slot's `roll` (then p_k, then p_{k+1}).
fn plan_offset() -> u32 {
    return 3u * N + 2u * D + 2u;
}

// p_k = μ_k + A_k z of the slot whose z starts at `zb` in `roll` (mirrors `PlanTerms::point`).
fn plan_point(k: u32, zb: u32) -> array<f32, 16> {
    let r = setup.plan_rank;
    var out: array<f32, 16>;
    for (var i = 0u; i < N; i++) {
        var acc = term_mu(k, i);
        for (var j = 0u; j < r; j++) {
            acc = acc + terms[setup.off_plan_a + (k * N + i) * r + j] * roll[zb + j];
        }
        out[i] = acc;
    }
    return out;
}

// z = K₀ (y₀ − μ₀) + L₀ ξ into the slot's `roll` from `zb`, ξ the r normals of
// (PlanSample, rollout, 0) (mirrors `Controller::start`, `PlanTerms::draw`).
fn plan_draw(key: vec2<u32>, rollout: u32, y0: array<f32, 16>, zb: u32) {
    let r = setup.plan_rank;
    var dev: array<f32, 16>;
    for (var i = 0u; i < N; i++) {
        dev[i] = y0[i] - term_mu(0u, i);
    }
    for (var j = 0u; j < r; j++) {
        var acc = 0.0;
        for (var i = 0u; i < N; i++) {
            acc = acc + terms[setup.off_plan_gain + j * N + i] * dev[i];
        }
        // The normals block by block, summed in the order of m as the CPU sums them.
        for (var b = 0u; 4u * b < r; b++) {
            let xi = box_muller4(rng_block(key, STREAM_PLAN_SAMPLE, rollout, 0u, b));
            for (var l = 0u; l < 4u && 4u * b + l < r; l++) {
                acc = acc + terms[setup.off_plan_factor + j * r + 4u * b + l] * xi[l];
            }
        }
        roll[zb + j] = acc;
    }
}

fn traj_stride() -> u32 {
    return setup.steps * N + (setup.steps - 1u) * D;
}

fn is_finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) != 0x7f800000u;
}

const NAN_BITS: u32 = 0x7fc00000u;

@compute @workgroup_size(64)
fn init(@builtin(global_invocation_id) gid: vec3<u32>) {
    let slot = gid.x;
    if slot >= params.count {
        return;
    }
    let r = ids[slot];
    let key = vec2<u32>(setup.seed_lo, setup.seed_hi);
    let z = rng_normals(key, STREAM_INITIAL_STATE, r, 0u, N);
    let base = slot * roll_stride();
    for (var i = 0u; i < N; i++) {
        var acc = terms[i];
        for (var j = 0u; j <= i; j++) {
            acc = acc + terms[setup.off_init + i * N + j] * z[j];
        }
        roll[base + i] = acc;
        roll[base + N + i] = acc;
    }
    for (var j = 2u * N; j < roll_stride(); j++) {
        roll[base + j] = 0.0;
    }
    for (var i = 0u; i < N; i++) {
        roll[base + shadow_offset() + i] = roll[base + i];
    }
    if setup.plan_on != 0u {
        var y0: array<f32, 16>;
        for (var i = 0u; i < N; i++) {
            y0[i] = roll[base + i];
        }
        let zb = base + plan_offset();
        plan_draw(key, r, y0, zb);
        let now = plan_point(0u, zb);
        var next: array<f32, 16>;
        if setup.steps > 1u {
            next = plan_point(1u, zb);
        }
        for (var i = 0u; i < N; i++) {
            roll[zb + setup.plan_rank + i] = now[i];
            roll[zb + setup.plan_rank + N + i] = next[i];
        }
    }
    status[2u * slot] = ALIVE;
    status[2u * slot + 1u] = 0u;
}

// The signals the host's controller computed for `slot` (MODEL_HOST_CONTROLLER): u, u_MB, uᶜ_MB
// and u_PD, D each, at the start of the slot's upload (`HostModel::control`). The controller's
// state then lives on the host; the slot's copy in `roll` stays as `init` left it.
fn host_signals(slot: u32) -> ControlOut {
    var out: ControlOut;
    let base = slot * model_slot_stride();
    for (var j = 0u; j < D; j++) {
        out.u[j] = model[base + j];
        out.u_mb[j] = model[base + D + j];
        out.u_clipped[j] = model[base + 2u * D + j];
        out.u_pd[j] = model[base + 3u * D + j];
    }
    return out;
}

// Advances one slot through step k; returns its deviations q − μ_k (zeros unless it is
// still alive after the divergence test on y_k).
fn advance(slot: u32, k: u32) -> array<f32, 8> {
    var dev: array<f32, 8>;
    let steps = setup.steps;
    let rec = slot < params.nrec;
    let tb = slot * traj_stride();
    let cb = tb + steps * N;
    let nan = bitcast<f32>(NAN_BITS);
    if status[2u * slot] != ALIVE {
        if rec {
            for (var i = 0u; i < N; i++) {
                traj[tb + k * N + i] = nan;
            }
            if k + 1u < steps {
                for (var j = 0u; j < D; j++) {
                    traj[cb + k * D + j] = nan;
                }
            }
        }
        return dev;
    }
    let base = slot * roll_stride();
    var y: array<f32, 16>;
    for (var i = 0u; i < N; i++) {
        y[i] = roll[base + i];
    }
    // Divergence test on y_k (docs/math.md §9).
    var diverged = false;
    for (var i = 0u; i < D; i++) {
        dev[i] = y[2u * i] - term_mu(k, 2u * i);
        if !is_finite(dev[i]) || !(abs(dev[i]) <= setup.bound[i]) || !is_finite(y[2u * i + 1u]) {
            diverged = true;
        }
    }
    if rec {
        for (var i = 0u; i < N; i++) {
            traj[tb + k * N + i] = y[i];
        }
    }
    for (var g = 0u; g < setup.corr_count; g++) {
        if setup.corr_steps[g] == k {
            for (var i = 0u; i < D; i++) {
                roll[base + corr_offset() + g * D + i] = dev[i];
            }
        }
    }
    if diverged {
        status[2u * slot] = k;
        if rec && k + 1u < steps {
            for (var j = 0u; j < D; j++) {
                traj[cb + k * D + j] = nan;
            }
        }
        var zero: array<f32, 8>;
        return zero;
    }
    if k + 1u >= steps {
        return dev;
    }
    var state: ControlState;
    for (var i = 0u; i < N; i++) {
        state.pd_reference[i] = roll[base + N + i];
        state.shadow[i] = roll[base + shadow_offset() + i];
    }
    for (var j = 0u; j < D; j++) {
        state.prev_clipped[j] = roll[base + 2u * N + j];
    }
    let zb = base + plan_offset();
    let pb = zb + setup.plan_rank;
    if setup.plan_on != 0u {
        for (var i = 0u; i < N; i++) {
            state.plan_now[i] = roll[pb + i];
            state.plan_next[i] = roll[pb + N + i];
        }
    }
    var c: ControlOut;
    if MODEL_SRC == MODEL_HOST_CONTROLLER {
        c = host_signals(slot);
    } else {
        c = control(k, ids[slot], slot, y, &state);
    }
    var n_pd = 0.0;
    var n_mb = 0.0;
    var n_clip = 0.0;
    for (var j = 0u; j < D; j++) {
        n_pd = n_pd + c.u_pd[j] * c.u_pd[j];
        n_mb = n_mb + c.u_mb[j] * c.u_mb[j];
        let dc = c.u_clipped[j] - c.u_mb[j];
        n_clip = n_clip + dc * dc;
    }
    n_pd = sqrt(n_pd);
    n_mb = sqrt(n_mb);
    n_clip = sqrt(n_clip);
    let sb = base + 2u * N + 2u * D;
    if n_pd + n_mb > 0.0 {
        roll[sb] = roll[sb] + n_pd / (n_pd + n_mb);
    }
    if n_mb > 0.0 {
        roll[sb + 1u] = roll[sb + 1u] + n_clip / n_mb;
    }
    let y_next = rk4(y, c.u);
    for (var i = 0u; i < N; i++) {
        roll[base + i] = y_next[i];
    }
    if c.shadow_is_y != 0u {
        state.shadow = y_next;
    }
    for (var i = 0u; i < N; i++) {
        roll[base + N + i] = state.pd_reference[i];
        roll[base + shadow_offset() + i] = state.shadow[i];
    }
    for (var j = 0u; j < D; j++) {
        roll[base + 2u * N + j] = state.prev_clipped[j];
        roll[base + 2u * N + D + j] = c.u[j];
    }
    if setup.plan_on != 0u {
        // p_k ← p_{k+1}, p_{k+1} ← p_{k+2} (mirrors `Controller::advance_plan`).
        var next: array<f32, 16>;
        if k + 2u < steps {
            next = plan_point(k + 2u, zb);
        } else {
            next = state.plan_next;
        }
        for (var i = 0u; i < N; i++) {
            roll[pb + i] = state.plan_next[i];
            roll[pb + N + i] = next[i];
        }
    }
    if rec {
        for (var j = 0u; j < D; j++) {
            traj[cb + k * D + j] = c.u[j];
        }
    }
    return dev;
}

@compute @workgroup_size(64)
fn steps(@builtin(global_invocation_id) gid: vec3<u32>) {
    let slot = gid.x;
    if slot >= params.count {
        return;
    }
    for (var k = params.k0; k < params.k1; k++) {
        let dev = advance(slot, k);
        let o = params.dev_off + ((k - params.k0) * params.cap + slot) * D;
        for (var i = 0u; i < D; i++) {
            model[o + i] = dev[i];
        }
        status[2u * slot + 1u] = k + 1u;
    }
}

@compute @workgroup_size(64)
fn reduce(@builtin(global_invocation_id) gid: vec3<u32>) {
    let per_step = 2u * D;
    let seg = params.k1 - params.k0;
    let groups = (params.count + WG - 1u) / WG;
    let idx = gid.x;
    if idx >= groups * seg * per_step {
        return;
    }
    let j = idx % per_step;
    let kl = (idx / per_step) % seg;
    let g = idx / (per_step * seg);
    let i = j % D;
    var acc = 0.0;
    for (var l = 0u; l < WG; l++) {
        let slot = g * WG + l;
        if slot < params.count {
            let v = model[params.dev_off + (kl * params.cap + slot) * D + i];
            if j < D {
                acc = acc + v;
            } else {
                acc = acc + v * v;
            }
        }
    }
    partials[(g * setup.steps + params.k0 + kl) * per_step + j] = acc;
}
