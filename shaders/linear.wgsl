// The linear benchmark system q̈ = Aq q + Ad q̇ + Bu u + c (mirrors src/system/linear.rs).
// Constants in `setup.sys` (`LinearSystem::gpu_params`), row-major D × D with stride 8: Aq at
// 0, Ad at 64, Bu at 128, Bu⁻¹ at 192, then c at 256.

const LIN_AD: u32 = 64u;
const LIN_BU: u32 = 128u;
const LIN_BU_INV: u32 = 192u;
const LIN_C: u32 = 256u;

fn system_derivative(y: ptr<function, array<f32, 16>>, u: ptr<function, array<f32, 8>>, ydot: ptr<function, array<f32, 16>>) {
    for (var i = 0u; i < D; i++) {
        var acc = setup.sys[LIN_C + i];
        for (var j = 0u; j < D; j++) {
            let e = i * MAX_LINKS + j;
            acc = acc + (setup.sys[e] * y[2u * j] + setup.sys[LIN_AD + e] * y[2u * j + 1u] + setup.sys[LIN_BU + e] * u[j]);
        }
        ydot[2u * i] = y[2u * i + 1u];
        ydot[2u * i + 1u] = acc;
    }
}

// M = Bu⁻¹ (so B = [0; Bu]), drift = Aq q + Ad q̇ + c: the derivative at u = 0.
fn system_mass_terms(y: ptr<function, array<f32, 16>>, mass: ptr<function, array<f32, 64>>, drift: ptr<function, array<f32, 8>>) {
    for (var i = 0u; i < D; i++) {
        for (var j = 0u; j < D; j++) {
            mass[i * MAX_LINKS + j] = setup.sys[LIN_BU_INV + i * MAX_LINKS + j];
        }
    }
    var zero: array<f32, 8>;
    var ydot: array<f32, 16>;
    system_derivative(y, &zero, &ydot);
    for (var i = 0u; i < D; i++) {
        drift[i] = ydot[2u * i + 1u];
    }
}
