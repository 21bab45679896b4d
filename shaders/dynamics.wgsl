// What every system's shader shares (composed before the system's own file; mirrors
// src/system/chain.rs's `Cholesky` and `MassTerms::from_terms`): sizes, the sine and
// cosine (src/trig.rs's f32 kernel), the stack Cholesky solve, and the derivative and
// analytic-model terms from M(q) and b(q, q̇). Each system's file (chain.wgsl, linear.wgsl, rigid_body.wgsl) defines
// the same two functions, behind one signature:
//   system_derivative(y, u, ydot): ẏ = f(y, u);
//   system_mass_terms(y, mass, drift): M (row-major 8 × 8) and q̈(u = 0), the analytic
//   model's B⁺ and h;
// reading its constants from `setup.sys` (the layout its `Dynamics::gpu_params` writes).

const MAX_LINKS: u32 = 8u;
const MAX_STATE: u32 = 16u;

// (sin x, cos x): the project's f32 kernel, src/trig.rs `sin_cos_f32`, operation by
// operation (Cephes' sinf/cosf: x − n·π/2 in three parts, minimax polynomials on
// |r| ≤ π/4). Not WGSL's sin/cos: those are only bounded to 2⁻¹¹ absolute on [−π, π], and
// nothing outside.
const PIO2_1: f32 = 1.5703125;
const PIO2_2: f32 = 4.837513e-4;
const PIO2_3: f32 = 7.54979e-8;
const REDUCE_LIMIT_F32: f32 = 4096.0;
fn sin_cos(x_in: f32) -> vec2<f32> {
    var x = x_in;
    if abs(x) > REDUCE_LIMIT_F32 {
        // WGSL's % is x − y·trunc(x / y): bounded, as the CPU's exact remainder (a rollout
        // this far out is diverging).
        x = x % 6.2831855;
    }
    let n = round(x * 0.63661975);
    let r = ((x - n * PIO2_1) - n * PIO2_2) - n * PIO2_3;
    let z = r * r;
    let s = ((-1.9515296e-4 * z + 8.332161e-3) * z + -1.6666655e-1) * z * r + r;
    let c = ((2.4433157e-5 * z + -1.3887316e-3) * z + 4.1666646e-2) * z * z - 0.5 * z + 1.0;
    switch i32(n) & 3 {
        case 0: { return vec2<f32>(s, c); }
        case 1: { return vec2<f32>(c, -s); }
        case 2: { return vec2<f32>(-s, -c); }
        default: { return vec2<f32>(-c, s); }
    }
}

// Lower Cholesky factor `l` of the leading D × D block of `m` (row-major 8 × 8).
fn cholesky(m: ptr<function, array<f32, 64>>, l: ptr<function, array<f32, 64>>) {
    for (var j = 0u; j < D; j++) {
        var d = m[j * MAX_LINKS + j];
        for (var k = 0u; k < j; k++) {
            d = d - l[j * MAX_LINKS + k] * l[j * MAX_LINKS + k];
        }
        let djj = sqrt(d);
        l[j * MAX_LINKS + j] = djj;
        for (var i = j + 1u; i < D; i++) {
            var s = m[i * MAX_LINKS + j];
            for (var k = 0u; k < j; k++) {
                s = s - l[i * MAX_LINKS + k] * l[j * MAX_LINKS + k];
            }
            l[i * MAX_LINKS + j] = s / djj;
        }
    }
}

// x ← M⁻¹ x from the factor `l`.
fn cholesky_solve(l: ptr<function, array<f32, 64>>, x: ptr<function, array<f32, 8>>) {
    for (var i = 0u; i < D; i++) {
        var s = x[i];
        for (var k = 0u; k < i; k++) {
            s = s - l[i * MAX_LINKS + k] * x[k];
        }
        x[i] = s / l[i * MAX_LINKS + i];
    }
    for (var i = i32(D) - 1; i >= 0; i--) {
        let r = u32(i);
        var s = x[r];
        for (var k = r + 1u; k < D; k++) {
            s = s - l[k * MAX_LINKS + r] * x[k];
        }
        x[r] = s / l[r * MAX_LINKS + r];
    }
}

// q̈ = M⁻¹ (u − b) into ydot (ẏ = [q̇; q̈] interleaved).
fn solve_derivative(y: ptr<function, array<f32, 16>>, u: ptr<function, array<f32, 8>>, mass: ptr<function, array<f32, 64>>, bias: ptr<function, array<f32, 8>>, ydot: ptr<function, array<f32, 16>>) {
    var acc: array<f32, 8>;
    for (var i = 0u; i < D; i++) {
        acc[i] = u[i] - bias[i];
    }
    var l: array<f32, 64>;
    cholesky(mass, &l);
    cholesky_solve(&l, &acc);
    for (var i = 0u; i < D; i++) {
        ydot[2u * i] = y[2u * i + 1u];
        ydot[2u * i + 1u] = acc[i];
    }
}

// drift = −M⁻¹ b, the unforced q̈.
fn solve_drift(mass: ptr<function, array<f32, 64>>, bias: ptr<function, array<f32, 8>>, drift: ptr<function, array<f32, 8>>) {
    for (var i = 0u; i < D; i++) {
        drift[i] = -bias[i];
    }
    var l: array<f32, 64>;
    cholesky(mass, &l);
    cholesky_solve(&l, drift);
}
