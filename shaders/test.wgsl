// Kernel-test entry points (composed after step.wgsl only for `engine::gpu::kernels`): each
// invocation handles one item; inputs come through `ids` (u32) and `model` (f32, only read here), outputs go
// to `status` (u32) and `roll` (f32). The host poisons the outputs before each dispatch.

// Item: (seed_lo, seed_hi, stream, rollout, step, block) → 4 raw u32 and 4 normals.
@compute @workgroup_size(64)
fn test_rng(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.count {
        return;
    }
    let b = 6u * i;
    let key = vec2<u32>(ids[b], ids[b + 1u]);
    let u = rng_block(key, ids[b + 2u], ids[b + 3u], ids[b + 4u], ids[b + 5u]);
    let z = box_muller4(u);
    for (var j = 0u; j < 4u; j++) {
        status[4u * i + j] = u[j];
        roll[4u * i + j] = z[j];
    }
}

// Item: x → (sin x, cos x) of the systems' kernel.
@compute @workgroup_size(64)
fn test_sin_cos(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.count {
        return;
    }
    let sc = sin_cos(model[i]);
    roll[2u * i] = sc.x;
    roll[2u * i + 1u] = sc.y;
}

// Item: y (N), u (D) → y after one control step of RK4 (setup.substeps substeps).
@compute @workgroup_size(64)
fn test_rk4(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.count {
        return;
    }
    let b = i * (N + D);
    var y: array<f32, 16>;
    var u: array<f32, 8>;
    for (var j = 0u; j < N; j++) {
        y[j] = model[b + j];
    }
    for (var j = 0u; j < D; j++) {
        u[j] = model[b + N + j];
    }
    let out = rk4(y, u);
    for (var j = 0u; j < N; j++) {
        roll[i * N + j] = out[j];
    }
}

// Item i (also its slot): ids (k, rollout), traj floats y (N), μᶜ (N), uᶜ_{k−1} (D), p_k (N), p_{k+1} (N),
// shadow r_k (N) → u, u_MB, uᶜ, u_PD (4D), then the advanced state μᶜ (N), uᶜ (D), r (N).
@compute @workgroup_size(64)
fn test_control(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.count {
        return;
    }
    let b = i * (5u * N + D);
    var y: array<f32, 16>;
    var state: ControlState;
    for (var j = 0u; j < N; j++) {
        y[j] = traj[b + j];
        state.pd_reference[j] = traj[b + N + j];
        state.plan_now[j] = traj[b + 2u * N + D + j];
        state.plan_next[j] = traj[b + 3u * N + D + j];
        state.shadow[j] = traj[b + 4u * N + D + j];
    }
    for (var j = 0u; j < D; j++) {
        state.prev_clipped[j] = traj[b + 2u * N + j];
    }
    let c = control(ids[2u * i], ids[2u * i + 1u], i, y, &state);
    let o = (5u * D + 2u * N) * i;
    for (var j = 0u; j < D; j++) {
        roll[o + j] = c.u[j];
        roll[o + D + j] = c.u_mb[j];
        roll[o + 2u * D + j] = c.u_clipped[j];
        roll[o + 3u * D + j] = c.u_pd[j];
        roll[o + 4u * D + N + j] = state.prev_clipped[j];
    }
    for (var j = 0u; j < N; j++) {
        roll[o + 4u * D + j] = state.pd_reference[j];
        roll[o + 5u * D + N + j] = state.shadow[j];
    }
}
