// What every system's shader shares (composed before the system's own file; mirrors
// src/system/chain.rs's `Cholesky` and `MassTerms::from_terms`): sizes, the angle reduction
// for sin/cos, the stack Cholesky solve, and the derivative and analytic-model terms from
// M(q) and b(q, q̇). Each system's file (chain.wgsl, linear.wgsl, rigid_body.wgsl) defines
// the same two functions, behind one signature:
//   system_derivative(y, u, ydot): ẏ = f(y, u);
//   system_mass_terms(y, mass, drift): M (row-major 8 × 8) and q̈(u = 0), the analytic
//   model's B⁺ and h;
// reading its constants from `setup.sys` (the layout its `Dynamics::gpu_params` writes).

const MAX_LINKS: u32 = 8u;
const MAX_STATE: u32 = 16u;

// 2π split for Cody–Waite reduction: TWO_PI_HI has 8 significant bits, so k · TWO_PI_HI is
// exact for |k| < 2^16.
const TWO_PI_HI: f32 = 6.28125;
const TWO_PI_LO: f32 = 0.0019353071795864769;
const PI_F: f32 = 3.14159265358979;

// x reduced to about (−π, π] for sin/cos: GPU sin/cos are only accurate there (lavapipe's
// lose ~1e-5 at |x| ≈ 10, and WGSL only promises 2⁻¹¹ absolute on [−π, π]). Arguments
// already inside pass unchanged, so the common case stays bit-identical to the CPU.
fn reduce_angle(x: f32) -> f32 {
    if abs(x) <= PI_F {
        return x;
    }
    let k = round(x * 0.15915494309189535);
    return (x - k * TWO_PI_HI) - k * TWO_PI_LO;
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
