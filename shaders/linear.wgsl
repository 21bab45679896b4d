// The linear benchmark system q̈ = Aq q + Ad q̇ + Bu u + c (mirrors src/system/linear.rs);
// matrices row-major D × D (stride 8) in the `setup` buffer (step.wgsl).

fn linear_derivative(y: ptr<function, array<f32, 16>>, u: ptr<function, array<f32, 8>>, ydot: ptr<function, array<f32, 16>>) {
    for (var i = 0u; i < D; i++) {
        var acc = setup.lin_c[i];
        for (var j = 0u; j < D; j++) {
            let e = i * MAX_LINKS + j;
            acc = acc + (setup.lin_aq[e] * y[2u * j] + setup.lin_ad[e] * y[2u * j + 1u] + setup.lin_bu[e] * u[j]);
        }
        ydot[2u * i] = y[2u * i + 1u];
        ydot[2u * i + 1u] = acc;
    }
}
