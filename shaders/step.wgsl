// Bindings and entry points of the rollout engine. Composed after rng, chain, linear and
// control (src/engine/gpu/pipelines.rs concatenates the files).
//
// `steps`: one invocation per rollout slot advances it through steps k0..k1 and writes its
// per-step deviations q − μ (zero once it has diverged) to the `model` (scratch) buffer.
// `reduce`: one invocation per (group of 64 slots, step, component) sums them in slot order
// into `partials` (Σ (q − μ), then Σ (q − μ)²). No workgroup barriers anywhere: lavapipe
// runs barrier shaders as coroutines with small stacks, which the large private arrays of
// the chain dynamics overflowed (observed as silently truncated dispatches).

// Pipeline-overridable: degrees of freedom, system (0 linear, 1 chain), model source (one of
// the MODEL_* constants below).
override D: u32 = 2u;
override SYS: u32 = 0u;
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
    law: u32,
    pd_on: u32,
    clip_on: u32,
    seed_lo: u32,
    seed_hi: u32,
    // 0: the thesis' PD reference, 1: the shadow rollout.
    pd_reference: u32,
    // 1: rate-limit the difference to the shadow's signal, 0: the signal itself.
    clip_shadow: u32,
    gravity: f32,
    off_mu_dot: u32,
    off_gain: u32,
    off_cond: u32,
    off_noise: u32,
    off_init: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
    bound: array<f32, 8>,
    max_step: array<f32, 8>,
    damping: array<f32, 8>,
    chain_a: array<f32, 8>,
    lin_c: array<f32, 8>,
    chain_s: array<f32, 64>,
    lin_aq: array<f32, 64>,
    lin_ad: array<f32, 64>,
    lin_bu: array<f32, 64>,
    lin_bu_inv: array<f32, 64>,
    // PD backup gains per joint (zero when the backup is off).
    pd_gain_q: array<f32, 8>,
    pd_gain_qd: array<f32, 8>,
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
// Per slot: y (N), μᶜ (N), uᶜ_{k−1} (D), u_k (D), Σ pd_share, Σ clipped, shadow r (N).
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

fn roll_stride() -> u32 {
    return 3u * N + 2u * D + 2u;
}

// Offset of the shadow state r in a slot's `roll`.
fn shadow_offset() -> u32 {
    return 2u * N + 2u * D + 2u;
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
    for (var i = 0u; i < N; i++) {
        roll[base + N + i] = state.pd_reference[i];
        roll[base + shadow_offset() + i] = state.shadow[i];
    }
    for (var j = 0u; j < D; j++) {
        roll[base + 2u * N + j] = state.prev_clipped[j];
        roll[base + 2u * N + D + j] = c.u[j];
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
