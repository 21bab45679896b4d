// Rigid-body trees of revolute joints (mirrors src/system/rigid_body.rs operation by
// operation, sin/cos the project's f32 kernel): RNEA for the bias forces, CRBA for M.
// Constants per body in `setup.sys` (`RigidBody::gpu_params`), RB_STRIDE floats each: rotation E (row-major 9),
// translation p (3), axis a (3), mass m, first moment h = m c (3), inertia about the origin Ī
// (row-major 9), armature, damping, parent index (−1: the root); gravity in `setup.gravity`.

const RB_STRIDE: u32 = 31u;
const RB_P: u32 = 9u;
const RB_AXIS: u32 = 12u;
const RB_MASS: u32 = 15u;
const RB_H: u32 = 16u;
const RB_I: u32 = 19u;
const RB_ARMATURE: u32 = 28u;
const RB_DAMPING: u32 = 29u;
const RB_PARENT: u32 = 30u;

fn rb(b: u32, k: u32) -> f32 {
    return setup.sys[b * RB_STRIDE + k];
}

fn rb3(b: u32, k: u32) -> vec3<f32> {
    return vec3<f32>(rb(b, k), rb(b, k + 1u), rb(b, k + 2u));
}

fn rb_parent(b: u32) -> i32 {
    return i32(rb(b, RB_PARENT));
}

// Left to right, as the CPU sums (no fused multiply-add asked for).
fn dot3(a: vec3<f32>, b: vec3<f32>) -> f32 {
    return a.x * b.x + a.y * b.y + a.z * b.z;
}

fn cross3(a: vec3<f32>, b: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}

// M(q) (row-major 8 × 8) and b(q, q̇) at y. Matrices are kept as rows (vec3), 3 per body.
fn rb_terms(y: ptr<function, array<f32, 16>>, mass: ptr<function, array<f32, 64>>, bias: ptr<function, array<f32, 8>>) {
    // R_i = E_i Rot(a_i, q_i), child to parent.
    var rot: array<vec3<f32>, 24>;
    for (var i = 0u; i < D; i++) {
        let sc = sin_cos(y[2u * i]);
        let s = sc.x;
        let c = sc.y;
        let a = rb3(i, RB_AXIS);
        let oc = 1.0 - c;
        var r0 = vec3<f32>(oc * a.x * a.x, oc * a.x * a.y, oc * a.x * a.z);
        var r1 = vec3<f32>(oc * a.y * a.x, oc * a.y * a.y, oc * a.y * a.z);
        var r2 = vec3<f32>(oc * a.z * a.x, oc * a.z * a.y, oc * a.z * a.z);
        r0.x = r0.x + c;
        r1.y = r1.y + c;
        r2.z = r2.z + c;
        r0.y = r0.y - s * a.z;
        r0.z = r0.z + s * a.y;
        r1.x = r1.x + s * a.z;
        r1.z = r1.z - s * a.x;
        r2.x = r2.x - s * a.y;
        r2.y = r2.y + s * a.x;
        for (var r = 0u; r < 3u; r++) {
            let e = rb3(i, 3u * r);
            rot[3u * i + r] = e.x * r0 + e.y * r1 + e.z * r2;
        }
    }
    // RNEA with q̈ = 0, the base accelerated upwards by g.
    var omega: array<vec3<f32>, 8>;
    var alpha: array<vec3<f32>, 8>;
    var acc: array<vec3<f32>, 8>;
    var force: array<vec3<f32>, 8>;
    var moment: array<vec3<f32>, 8>;
    for (var i = 0u; i < D; i++) {
        var w_p = vec3<f32>(0.0);
        var al_p = vec3<f32>(0.0);
        var a_p = vec3<f32>(0.0, 0.0, setup.gravity);
        let p = rb_parent(i);
        if p >= 0 {
            w_p = omega[p];
            al_p = alpha[p];
            a_p = acc[p];
        }
        let t = rb3(i, RB_P);
        let a_o = (a_p + cross3(al_p, t)) + cross3(w_p, cross3(w_p, t));
        let spin = rb3(i, RB_AXIS) * y[2u * i + 1u];
        let w_in = rot[3u * i] * w_p.x + rot[3u * i + 1u] * w_p.y + rot[3u * i + 2u] * w_p.z;
        omega[i] = w_in + spin;
        alpha[i] = (rot[3u * i] * al_p.x + rot[3u * i + 1u] * al_p.y + rot[3u * i + 2u] * al_p.z) + cross3(w_in, spin);
        acc[i] = rot[3u * i] * a_o.x + rot[3u * i + 1u] * a_o.y + rot[3u * i + 2u] * a_o.z;
        let h = rb3(i, RB_H);
        let i0 = rb3(i, RB_I);
        let i1 = rb3(i, RB_I + 3u);
        let i2 = rb3(i, RB_I + 6u);
        let w = omega[i];
        let al = alpha[i];
        let ac = acc[i];
        force[i] = (ac * rb(i, RB_MASS) + cross3(al, h)) + cross3(w, cross3(w, h));
        let ial = vec3<f32>(dot3(i0, al), dot3(i1, al), dot3(i2, al));
        let iw = vec3<f32>(dot3(i0, w), dot3(i1, w), dot3(i2, w));
        moment[i] = (ial + cross3(w, iw)) + cross3(h, ac);
    }
    for (var k = i32(D) - 1; k >= 0; k--) {
        let i = u32(k);
        bias[i] = dot3(rb3(i, RB_AXIS), moment[i]) + rb(i, RB_DAMPING) * y[2u * i + 1u];
        let p = rb_parent(i);
        if p >= 0 {
            let f = vec3<f32>(dot3(rot[3u * i], force[i]), dot3(rot[3u * i + 1u], force[i]), dot3(rot[3u * i + 2u], force[i]));
            let rm = vec3<f32>(dot3(rot[3u * i], moment[i]), dot3(rot[3u * i + 1u], moment[i]), dot3(rot[3u * i + 2u], moment[i]));
            force[p] = force[p] + f;
            moment[p] = moment[p] + (rm + cross3(rb3(i, RB_P), f));
        }
    }
    // CRBA: composite (m, h, Ī) of every subtree, carried to the parent.
    var cm: array<f32, 8>;
    var ch: array<vec3<f32>, 8>;
    var ci: array<vec3<f32>, 24>;
    for (var i = 0u; i < D; i++) {
        cm[i] = rb(i, RB_MASS);
        ch[i] = rb3(i, RB_H);
        for (var r = 0u; r < 3u; r++) {
            ci[3u * i + r] = rb3(i, RB_I + 3u * r);
        }
    }
    for (var k = i32(D) - 1; k >= 0; k--) {
        let i = u32(k);
        let p = rb_parent(i);
        if p < 0 {
            continue;
        }
        let pu = u32(p);
        let t = rb3(i, RB_P);
        let r0 = rot[3u * i];
        let r1 = rot[3u * i + 1u];
        let r2 = rot[3u * i + 2u];
        let h = vec3<f32>(dot3(r0, ch[i]), dot3(r1, ch[i]), dot3(r2, ch[i]));
        // (R Ī) rows, then R Ī Rᵀ entry [a][b] = (R Ī)[a] · R[b].
        var ri: array<vec3<f32>, 3>;
        for (var a = 0u; a < 3u; a++) {
            let ra = rot[3u * i + a];
            ri[a] = ra.x * ci[3u * i] + ra.y * ci[3u * i + 1u] + ra.z * ci[3u * i + 2u];
        }
        let diag = 2.0 * dot3(t, h) + cm[i] * dot3(t, t);
        for (var a = 0u; a < 3u; a++) {
            var row = ci[3u * pu + a];
            for (var b = 0u; b < 3u; b++) {
                var v = dot3(ri[a], rot[3u * i + b]) - (h[a] * t[b] + t[a] * h[b] + cm[i] * t[a] * t[b]);
                if a == b {
                    v = v + diag;
                }
                row[b] = row[b] + v;
            }
            ci[3u * pu + a] = row;
        }
        ch[pu] = ch[pu] + (h + t * cm[i]);
        cm[pu] = cm[pu] + cm[i];
    }
    for (var i = 0u; i < D; i++) {
        let axis = rb3(i, RB_AXIS);
        var nn = vec3<f32>(dot3(ci[3u * i], axis), dot3(ci[3u * i + 1u], axis), dot3(ci[3u * i + 2u], axis));
        var f = cross3(axis, ch[i]);
        mass[i * MAX_LINKS + i] = dot3(axis, nn) + rb(i, RB_ARMATURE);
        var j = i;
        loop {
            let p = rb_parent(j);
            if p < 0 {
                break;
            }
            let fr = vec3<f32>(dot3(rot[3u * j], f), dot3(rot[3u * j + 1u], f), dot3(rot[3u * j + 2u], f));
            let rn = vec3<f32>(dot3(rot[3u * j], nn), dot3(rot[3u * j + 1u], nn), dot3(rot[3u * j + 2u], nn));
            nn = rn + cross3(rb3(j, RB_P), fr);
            f = fr;
            j = u32(p);
            let v = dot3(rb3(j, RB_AXIS), nn);
            mass[i * MAX_LINKS + j] = v;
            mass[j * MAX_LINKS + i] = v;
        }
    }
}

fn system_derivative(y: ptr<function, array<f32, 16>>, u: ptr<function, array<f32, 8>>, ydot: ptr<function, array<f32, 16>>) {
    var mass: array<f32, 64>;
    var bias: array<f32, 8>;
    rb_terms(y, &mass, &bias);
    solve_derivative(y, u, &mass, &bias, ydot);
}

fn system_mass_terms(y: ptr<function, array<f32, 16>>, mass: ptr<function, array<f32, 64>>, drift: ptr<function, array<f32, 8>>) {
    var bias: array<f32, 8>;
    rb_terms(y, mass, &bias);
    solve_drift(mass, &bias, drift);
}
