// Planar serial chain of uniform thin rods (mirrors src/system/chain.rs operation by
// operation): mass matrix and bias forces in absolute angles, mapped back to relative joint
// angles by suffix sums, and a small stack Cholesky solve. Up to 8 links; the chain's
// constants S_ij, a_i, damping and gravity come from the `setup` buffer (step.wgsl).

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

// Fills `mass` with M(q) (row-major 8 × 8, leading D × D used) and `bias` with b(q, q̇).
// Pointer arguments throughout: lavapipe copies by-value arrays element by element.
fn chain_terms(y: ptr<function, array<f32, 16>>, mass: ptr<function, array<f32, 64>>, bias: ptr<function, array<f32, 8>>) {
    var theta: array<f32, 8>;
    var omega: array<f32, 8>;
    var th = 0.0;
    var om = 0.0;
    for (var i = 0u; i < D; i++) {
        th = th + y[2u * i];
        om = om + y[2u * i + 1u];
        theta[i] = th;
        omega[i] = om;
    }
    var sn: array<f32, 8>;
    var cs: array<f32, 8>;
    for (var i = 0u; i < D; i++) {
        let a = reduce_angle(theta[i]);
        sn[i] = sin(a);
        cs[i] = cos(a);
    }
    let g = setup.gravity;
    for (var i = 0u; i < D; i++) {
        var coriolis = 0.0;
        for (var j = 0u; j < D; j++) {
            let sij = setup.chain_s[i * MAX_LINKS + j];
            let c_ij = cs[i] * cs[j] + sn[i] * sn[j];
            let s_ij = sn[i] * cs[j] - cs[i] * sn[j];
            mass[i * MAX_LINKS + j] = sij * c_ij;
            coriolis = coriolis + sij * s_ij * omega[j] * omega[j];
        }
        bias[i] = coriolis + g * setup.chain_a[i] * sn[i];
    }
    // M = Lᵀ Mθ L: suffix sums over columns, then over rows.
    for (var i = 0u; i < D; i++) {
        for (var j = i32(D) - 2; j >= 0; j--) {
            let c = u32(j);
            mass[i * MAX_LINKS + c] = mass[i * MAX_LINKS + c] + mass[i * MAX_LINKS + c + 1u];
        }
    }
    for (var i = i32(D) - 2; i >= 0; i--) {
        let r = u32(i);
        for (var j = 0u; j < D; j++) {
            mass[r * MAX_LINKS + j] = mass[r * MAX_LINKS + j] + mass[(r + 1u) * MAX_LINKS + j];
        }
    }
    for (var i = i32(D) - 2; i >= 0; i--) {
        let r = u32(i);
        bias[r] = bias[r] + bias[r + 1u];
    }
    for (var i = 0u; i < D; i++) {
        bias[i] = bias[i] + setup.damping[i] * y[2u * i + 1u];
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

// ẏ = f(y, u) with q̈ = M⁻¹ (u − b).
fn chain_derivative(y: ptr<function, array<f32, 16>>, u: ptr<function, array<f32, 8>>, ydot: ptr<function, array<f32, 16>>) {
    var mass: array<f32, 64>;
    var bias: array<f32, 8>;
    chain_terms(y, &mass, &bias);
    var acc: array<f32, 8>;
    for (var i = 0u; i < D; i++) {
        acc[i] = u[i] - bias[i];
    }
    var l: array<f32, 64>;
    cholesky(&mass, &l);
    cholesky_solve(&l, &acc);
    for (var i = 0u; i < D; i++) {
        ydot[2u * i] = y[2u * i + 1u];
        ydot[2u * i + 1u] = acc[i];
    }
}
