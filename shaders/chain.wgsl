// Planar serial chain of uniform thin rods (mirrors src/system/chain.rs): mass matrix and
// bias forces in absolute angles, mapped back to relative joint angles by suffix sums. Up to
// 8 links. Constants in `setup.sys` (`Chain::gpu_params`): S_ij (8 × 8) at 0, a_i at 64, the
// damping at 72; gravity in `setup.gravity`.

const CHAIN_A: u32 = 64u;
const CHAIN_DAMPING: u32 = 72u;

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
        let sc = sin_cos(theta[i]);
        sn[i] = sc.x;
        cs[i] = sc.y;
    }
    let g = setup.gravity;
    for (var i = 0u; i < D; i++) {
        var coriolis = 0.0;
        for (var j = 0u; j < D; j++) {
            let sij = setup.sys[i * MAX_LINKS + j];
            let c_ij = cs[i] * cs[j] + sn[i] * sn[j];
            let s_ij = sn[i] * cs[j] - cs[i] * sn[j];
            mass[i * MAX_LINKS + j] = sij * c_ij;
            coriolis = coriolis + sij * s_ij * omega[j] * omega[j];
        }
        bias[i] = coriolis + g * setup.sys[CHAIN_A + i] * sn[i];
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
        bias[i] = bias[i] + setup.sys[CHAIN_DAMPING + i] * y[2u * i + 1u];
    }
}

fn system_derivative(y: ptr<function, array<f32, 16>>, u: ptr<function, array<f32, 8>>, ydot: ptr<function, array<f32, 16>>) {
    var mass: array<f32, 64>;
    var bias: array<f32, 8>;
    chain_terms(y, &mass, &bias);
    solve_derivative(y, u, &mass, &bias, ydot);
}

fn system_mass_terms(y: ptr<function, array<f32, 16>>, mass: ptr<function, array<f32, 64>>, drift: ptr<function, array<f32, 8>>) {
    var bias: array<f32, 8>;
    chain_terms(y, mass, &bias);
    solve_drift(mass, &bias, drift);
}
