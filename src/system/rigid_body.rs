//! Rigid-body trees of revolute joints in 3D (docs/math.md §1b): the robot arms read from
//! URDF files ([`super::urdf`]).
//!
//! Joint `i` turns body `i` about its unit axis `a_i` (body coordinates) relative to the body
//! `λ(i)` it hangs on (or the fixed root): the child frame is the parent frame moved by the
//! joint's origin, `x = E_i x_child + p_i`, then turned by `Rot(a_i, q_i)` (URDF's
//! convention). Gravity acts along the root's `−z`.
//!
//! `M(q) q̈ + b(q, q̇) = u` with `b = RNEA(q, q̇, 0) + d ∘ q̇` (viscous damping `d`) and
//! `M = CRBA(q) + diag(armature)`, so that the armature and damping conventions are MuJoCo's
//! (`dof_armature`, `dof_damping`) and Pinocchio's (`model.armature`; damping passed as
//! `u − d q̇`). Everything is generic over [`Arith`] on the stack, bodies in topological order
//! (every parent before its children): the scalar, lane and f32 paths run the same operations.

use super::MAX_LINKS;
use super::chain::Cholesky;
use crate::scalar::Arith;

/// 3-vectors and row-major 3 × 3 matrices of the dynamics.
type V3<T> = [T; 3];
type M3<T> = [[T; 3]; 3];

/// One moving body and the revolute joint that carries it (SI units, body coordinates).
#[derive(Clone, Debug, PartialEq)]
pub struct Body {
    /// The joint's name (from the URDF), for messages and outputs.
    pub name: String,
    /// Index of the body this one hangs on (a smaller index), or `None` for the fixed root.
    pub parent: Option<usize>,
    /// Rotation of the joint frame in the parent body's frame (row-major, orthonormal).
    pub rotation: [[f64; 3]; 3],
    /// Origin of the joint frame in the parent body's frame, m.
    pub translation: [f64; 3],
    /// Unit joint axis in the joint frame.
    pub axis: [f64; 3],
    /// Mass, kg (> 0), with every fixed child merged in.
    pub mass: f64,
    /// Centre of mass in the body frame, m.
    pub com: [f64; 3],
    /// Rotational inertia about the centre of mass in body axes, kg·m² (symmetric positive
    /// definite).
    pub inertia: [[f64; 3]; 3],
    /// Rotor inertia added to `M_ii`, kg·m².
    pub armature: f64,
    /// Viscous joint damping, N·m·s/rad.
    pub damping: f64,
    /// Joint position limits (rad), where the URDF gives them (`continuous`: none). Nothing
    /// enforces them in the simulation; they bound the preset movements.
    pub limits: Option<(f64, f64)>,
    /// The URDF's effort limit, N·m (0 where none is given); informative only.
    pub effort: f64,
}

/// A tree of 1 to [`MAX_LINKS`] revolute joints under gravity.
#[derive(Clone, Debug, PartialEq)]
pub struct RigidBody {
    /// The robot's name (the URDF's `robot name`).
    name: String,
    bodies: Vec<Body>,
    gravity: f64,
    /// `m c` per body (body frame): the first moment of mass.
    first_moment: Vec<[f64; 3]>,
    /// Rotational inertia about the body origin, `I_c + m(|c|² 1 − c cᵀ)`.
    origin_inertia: Vec<[[f64; 3]; 3]>,
    /// The preset movement's start and reach ([`super::Dynamics::home`], `reach`), where the
    /// robot has one; else from the joint ranges.
    movement: Option<(Vec<f64>, Vec<f64>)>,
}

impl RigidBody {
    /// Bodies must be in topological order with valid masses and inertias: the URDF reader
    /// checks both, and reports what it refuses.
    pub fn new(name: String, bodies: Vec<Body>, gravity: f64) -> Self {
        assert!((1..=MAX_LINKS).contains(&bodies.len()), "a rigid body needs 1..={MAX_LINKS} joints");
        assert!(bodies.iter().enumerate().all(|(i, b)| b.parent.is_none_or(|p| p < i)), "bodies out of order");
        let first_moment = bodies.iter().map(|b| b.com.map(|c| b.mass * c)).collect();
        let origin_inertia = bodies
            .iter()
            .map(|b| {
                let c = b.com;
                let cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2];
                std::array::from_fn(|i| {
                    std::array::from_fn(|j| b.inertia[i][j] + b.mass * (if i == j { cc } else { 0.0 } - c[i] * c[j]))
                })
            })
            .collect();
        Self { name, bodies, gravity, first_moment, origin_inertia, movement: None }
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn bodies(&self) -> &[Body] {
        &self.bodies
    }

    pub fn dof(&self) -> usize {
        self.bodies.len()
    }

    pub fn gravity(&self) -> f64 {
        self.gravity
    }

    /// The same robot with every joint's armature and damping replaced (`system.armature`,
    /// `system.damping`: one value per joint).
    pub fn with_joint_terms(mut self, armature: &[f64], damping: &[f64]) -> Self {
        for (i, b) in self.bodies.iter_mut().enumerate() {
            b.armature = armature[i];
            b.damping = damping[i];
        }
        self
    }

    /// The same robot with its preset movement: start pose and reach per joint (rad).
    pub fn with_movement(mut self, home: Vec<f64>, reach: Vec<f64>) -> Self {
        self.movement = Some((home, reach));
        self
    }

    /// Orientation `R_i = E_i Rot(a_i, q_i)` (child to parent) of every body at `q`.
    // Indexed loops: a matrix product written out, operation order fixed.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    fn rotations<T: Arith>(&self, y: &[T]) -> [M3<T>; MAX_LINKS] {
        let mut out = [[[T::zero(); 3]; 3]; MAX_LINKS];
        for (i, b) in self.bodies.iter().enumerate() {
            let (s, c) = y[2 * i].sin_cos();
            let a = b.axis.map(T::of);
            let one_c = T::one() - c;
            // Rodrigues: Rot = c 1 + s [a]× + (1 − c) a aᵀ.
            let mut rot = [[T::zero(); 3]; 3];
            for r in 0..3 {
                for k in 0..3 {
                    rot[r][k] = one_c * a[r] * a[k];
                }
                rot[r][r] += c;
            }
            rot[0][1] -= s * a[2];
            rot[0][2] += s * a[1];
            rot[1][0] += s * a[2];
            rot[1][2] -= s * a[0];
            rot[2][0] -= s * a[1];
            rot[2][1] += s * a[0];
            for r in 0..3 {
                for k in 0..3 {
                    let mut acc = T::zero();
                    for m in 0..3 {
                        acc += T::of(b.rotation[r][m]) * rot[m][k];
                    }
                    out[i][r][k] = acc;
                }
            }
        }
        out
    }

    /// `b(q, q̇) = RNEA(q, q̇, q̈ = 0)` with gravity, plus `d ∘ q̇`: the recursive Newton–Euler
    /// algorithm with the base accelerated upwards by `g` (gravity's effect on every body).
    // Indexed loops over bodies: parents are addressed by index.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    fn bias<T: Arith>(&self, y: &[T], rot: &[M3<T>; MAX_LINKS]) -> [T; MAX_LINKS] {
        let n = self.dof();
        let zero3 = [T::zero(); 3];
        let (mut omega, mut alpha, mut acc) = ([zero3; MAX_LINKS], [zero3; MAX_LINKS], [zero3; MAX_LINKS]);
        let (mut force, mut moment) = ([zero3; MAX_LINKS], [zero3; MAX_LINKS]);
        let base_acc = [T::zero(), T::zero(), T::of(self.gravity)];
        for i in 0..n {
            let b = &self.bodies[i];
            let (w_p, al_p, a_p) = match b.parent {
                Some(p) => (omega[p], alpha[p], acc[p]),
                None => (zero3, zero3, base_acc),
            };
            let p = b.translation.map(T::of);
            // Acceleration of this body's origin, parent coordinates.
            let a_o = add(add(a_p, cross(al_p, p)), cross(w_p, cross(w_p, p)));
            let axis = b.axis.map(T::of);
            let qd = y[2 * i + 1];
            let w_in = mul_t(&rot[i], w_p);
            let spin = scale(axis, qd);
            omega[i] = add(w_in, spin);
            alpha[i] = add(mul_t(&rot[i], al_p), cross(w_in, spin));
            acc[i] = mul_t(&rot[i], a_o);
            // Newton–Euler about the body origin: f = m a + α × h + ω × (ω × h),
            // n = Ī α + ω × (Ī ω) + h × a.
            let h = self.first_moment[i].map(T::of);
            let ib = mat(&self.origin_inertia[i]);
            let (w, al, a) = (omega[i], alpha[i], acc[i]);
            force[i] = add(add(scale(a, T::of(b.mass)), cross(al, h)), cross(w, cross(w, h)));
            moment[i] = add(add(mul(&ib, al), cross(w, mul(&ib, w))), cross(h, a));
        }
        let mut tau = [T::zero(); MAX_LINKS];
        for i in (0..n).rev() {
            let b = &self.bodies[i];
            tau[i] = dot(b.axis.map(T::of), moment[i]) + T::of(b.damping) * y[2 * i + 1];
            if let Some(p) = b.parent {
                let f = mul(&rot[i], force[i]);
                let m = add(mul(&rot[i], moment[i]), cross(b.translation.map(T::of), f));
                force[p] = add(force[p], f);
                moment[p] = add(moment[p], m);
            }
        }
        tau
    }

    /// `M(q)` by the composite rigid-body algorithm, plus the armature on the diagonal.
    #[allow(clippy::needless_range_loop)]
    #[inline(always)]
    fn mass<T: Arith>(&self, rot: &[M3<T>; MAX_LINKS]) -> [[T; MAX_LINKS]; MAX_LINKS] {
        let n = self.dof();
        // Composite (m, h, Ī about the origin) of each subtree, body coordinates.
        let mut cm = [T::zero(); MAX_LINKS];
        let mut ch = [[T::zero(); 3]; MAX_LINKS];
        let mut ci = [[[T::zero(); 3]; 3]; MAX_LINKS];
        for i in 0..n {
            cm[i] = T::of(self.bodies[i].mass);
            ch[i] = self.first_moment[i].map(T::of);
            ci[i] = mat(&self.origin_inertia[i]);
        }
        for i in (0..n).rev() {
            let Some(p) = self.bodies[i].parent else { continue };
            let r = &rot[i];
            let t = self.bodies[i].translation.map(T::of);
            let h = mul(r, ch[i]);
            // Ī' = R Ī Rᵀ + (2 t·h + m |t|²) 1 − (h tᵀ + t hᵀ + m t tᵀ): the parallel-axis
            // theorem from the child's origin to the parent's.
            let rir = mul_mt(&mul_m(r, &ci[i]), r);
            let diag = T::of(2.0) * dot(t, h) + cm[i] * dot(t, t);
            for a in 0..3 {
                for b in 0..3 {
                    let mut v = rir[a][b] - (h[a] * t[b] + t[a] * h[b] + cm[i] * t[a] * t[b]);
                    if a == b {
                        v += diag;
                    }
                    ci[p][a][b] += v;
                }
                ch[p][a] += h[a] + cm[i] * t[a];
            }
            cm[p] += cm[i];
        }
        let mut m = [[T::zero(); MAX_LINKS]; MAX_LINKS];
        for i in 0..n {
            let axis = self.bodies[i].axis.map(T::of);
            // The spatial force I_i^c S_i of a unit rate of joint i: (n, f) = (Ī a, a × h).
            let mut nn = mul(&ci[i], axis);
            let mut f = cross(axis, ch[i]);
            m[i][i] = dot(axis, nn) + T::of(self.bodies[i].armature);
            let mut j = i;
            while let Some(p) = self.bodies[j].parent {
                let fr = mul(&rot[j], f);
                nn = add(mul(&rot[j], nn), cross(self.bodies[j].translation.map(T::of), fr));
                f = fr;
                j = p;
                let v = dot(self.bodies[j].axis.map(T::of), nn);
                m[i][j] = v;
                m[j][i] = v;
            }
        }
        m
    }

    /// `M(q)` (leading `D × D`) and `b(q, q̇)` at the interleaved state `y`.
    #[inline(always)]
    pub fn terms<T: Arith>(&self, y: &[T]) -> ([[T; MAX_LINKS]; MAX_LINKS], [T; MAX_LINKS]) {
        let rot = self.rotations(y);
        (self.mass(&rot), self.bias(y, &rot))
    }

    /// `ẏ = f(y, u)` with `q̈ = M⁻¹ (u − b)`.
    #[inline(always)]
    pub fn derivative<T: Arith>(&self, y: &[T], u: &[T], ydot: &mut [T]) {
        let n = self.dof();
        let (mass, bias) = self.terms(y);
        let mut rhs = [T::zero(); MAX_LINKS];
        for i in 0..n {
            rhs[i] = u[i] - bias[i];
        }
        Cholesky::<T, MAX_LINKS>::new(&mass, n).solve_in_place(&mut rhs);
        for i in 0..n {
            ydot[2 * i] = y[2 * i + 1];
            ydot[2 * i + 1] = rhs[i];
        }
    }

    /// `M⁻¹`, `M` and `−M⁻¹ b` at `y` (the analytic model's `B`, `B⁺` and drift).
    #[inline(always)]
    pub fn linearisation<T: Arith>(&self, y: &[T]) -> super::MassTerms<T> {
        let (mass, bias) = self.terms(y);
        super::MassTerms::from_terms::<MAX_LINKS>(&mass, &bias, self.dof())
    }
}

#[inline(always)]
fn mat<T: Arith>(m: &[[f64; 3]; 3]) -> M3<T> {
    m.map(|r| r.map(T::of))
}

#[inline(always)]
fn add<T: Arith>(a: V3<T>, b: V3<T>) -> V3<T> {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline(always)]
fn scale<T: Arith>(a: V3<T>, s: T) -> V3<T> {
    [a[0] * s, a[1] * s, a[2] * s]
}

#[inline(always)]
fn dot<T: Arith>(a: V3<T>, b: V3<T>) -> T {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline(always)]
fn cross<T: Arith>(a: V3<T>, b: V3<T>) -> V3<T> {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// `m v`.
#[inline(always)]
fn mul<T: Arith>(m: &M3<T>, v: V3<T>) -> V3<T> {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}

/// `mᵀ v`.
#[inline(always)]
fn mul_t<T: Arith>(m: &M3<T>, v: V3<T>) -> V3<T> {
    std::array::from_fn(|k| m[0][k] * v[0] + m[1][k] * v[1] + m[2][k] * v[2])
}

/// `a b`.
#[inline(always)]
fn mul_m<T: Arith>(a: &M3<T>, b: &M3<T>) -> M3<T> {
    std::array::from_fn(|r| std::array::from_fn(|k| a[r][0] * b[0][k] + a[r][1] * b[1][k] + a[r][2] * b[2][k]))
}

/// `a bᵀ`.
#[inline(always)]
fn mul_mt<T: Arith>(a: &M3<T>, b: &M3<T>) -> M3<T> {
    std::array::from_fn(|r| std::array::from_fn(|k| dot(a[r], b[k])))
}

/// Core-µs of one 10-substep RK4 control step per joint on the lane engine: `bench --config
/// configs/panda.toml --threads 1` integrates at 10.2 µs per rollout-step, the run's RK4 and
/// the exact model's shadow RK4, so 5.1 µs per RK4 step of 7 joints.
const STEP_US_PER_JOINT: f64 = 0.73;

impl super::Dynamics for RigidBody {
    fn dof(&self) -> usize {
        self.bodies.len()
    }

    #[inline(always)]
    fn derivative<T: Arith>(&self, y: &[T], u: &[T], ydot: &mut [T]) {
        RigidBody::derivative(self, y, u, ydot)
    }

    #[inline(always)]
    fn tracking_feedforward(&self) -> bool {
        true
    }

    /// The least effective inertia of each joint along the movement through `via`: at the
    /// via-points and 7 poses on each straight segment between them.
    fn tracking_inertia(&self, via: &[Vec<f64>]) -> Vec<f64> {
        let mut least = super::Dynamics::effective_inertia(self);
        for w in via.windows(2) {
            for s in 1..=8 {
                let f = s as f64 / 8.0;
                let q: Vec<f64> = w[0].iter().zip(&w[1]).map(|(a, b)| a + f * (b - a)).collect();
                for (l, m) in least.iter_mut().zip(super::effective_inertia_at(self, &q)) {
                    *l = l.min(m);
                }
            }
        }
        least
    }

    fn mass_terms<T: Arith>(&self, y: &[T]) -> super::MassTerms<T> {
        self.linearisation(y)
    }

    /// The preset's start pose, else the middle of each joint's range (0 for a continuous
    /// joint).
    fn home(&self) -> Vec<f64> {
        if let Some((home, _)) = &self.movement {
            return home.clone();
        }
        self.bodies.iter().map(|b| b.limits.map_or(0.0, |(lo, hi)| 0.5 * (lo + hi))).collect()
    }

    /// `home + reach · STROKE`: out to `home + reach` and back.
    fn via_points(&self) -> Vec<Vec<f64>> {
        let (home, reach) = (super::Dynamics::home(self), self.reach());
        super::STROKE.iter().map(|s| home.iter().zip(&reach).map(|(h, r)| h + s * r).collect()).collect()
    }

    fn step_core_us(&self) -> f64 {
        STEP_US_PER_JOINT * self.bodies.len() as f64
    }

    fn gpu_shader(&self) -> super::GpuShader {
        super::GpuShader { name: "rigid_body", source: include_str!("../../shaders/rigid_body.wgsl") }
    }

    /// Per body, 31 floats (`GPU_STRIDE`): `E` (row-major), `p`, `a`, `m`, `h`, `Ī` (row-major),
    /// armature, damping, parent (−1: the root) (shaders/rigid_body.wgsl).
    fn gpu_params(&self, out: &mut [f64; super::GPU_PARAMS]) {
        for (i, b) in self.bodies.iter().enumerate() {
            let o = &mut out[i * GPU_STRIDE..(i + 1) * GPU_STRIDE];
            o[..9].copy_from_slice(b.rotation.as_flattened());
            o[9..12].copy_from_slice(&b.translation);
            o[12..15].copy_from_slice(&b.axis);
            o[15] = b.mass;
            o[16..19].copy_from_slice(&self.first_moment[i]);
            o[19..28].copy_from_slice(self.origin_inertia[i].as_flattened());
            o[28] = b.armature;
            o[29] = b.damping;
            o[30] = b.parent.map_or(-1.0, |p| p as f64);
        }
    }
}

/// Floats per body in the GPU's `setup.sys` (`RB_STRIDE` of shaders/rigid_body.wgsl).
const GPU_STRIDE: usize = 31;
const _: () = assert!(GPU_STRIDE * MAX_LINKS <= super::GPU_PARAMS);

impl RigidBody {
    /// How far (rad) the preset movement reaches from home per joint: the preset's, else
    /// `(−1)^i · min(0.6, range / 4)`, which stays inside every joint's range with the
    /// via-point noise.
    fn reach(&self) -> Vec<f64> {
        if let Some((_, reach)) = &self.movement {
            return reach.clone();
        }
        self.bodies
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let r = b.limits.map_or(0.6, |(lo, hi)| (0.25 * (hi - lo)).min(0.6));
                if i % 2 == 0 { r } else { -r }
            })
            .collect()
    }
}
