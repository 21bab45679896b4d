//! The Rust mirrors of the uniform and storage structs of `shaders/step.wgsl`.
//!
//! Each struct is `#[repr(C)]` and [`bytemuck::Pod`], with the fields, names and types of its
//! WGSL declaration in order (`u32`, `f32`, `array<f32, 8>` as `[f32; 8]`, `array<f32, 64>`
//! as `[f32; 64]`), so it is uploaded with [`bytemuck::bytes_of`]. A unit test compares every
//! member's name, type, offset and size and each struct's size with naga's layout of the
//! composed shader.

use crate::control::{ControlSettings, LawKind, PdReference, TimeTerms};
use crate::system::{Dynamics, GPU_PARAMS, MAX_LINKS, System};
use bytemuck::{Pod, Zeroable};

/// `Setup` of step.wgsl: the constants of a run (storage, read-only).
///
/// System constants have the system's dimension (equal to the terms' in the engine; the
/// kernel tests pair one set of terms with several systems); unused entries are zero.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct Setup {
    pub n: u32,
    pub d: u32,
    pub steps: u32,
    pub substeps: u32,
    pub dt: f32,
    pub h: f32,
    pub half_h: f32,
    pub sixth_h: f32,
    /// [`law_code`].
    pub law: u32,
    pub pd_on: u32,
    pub clip_on: u32,
    pub seed_lo: u32,
    pub seed_hi: u32,
    /// [`pd_reference_code`].
    pub pd_reference: u32,
    /// 1: rate-limit the difference to the shadow's signal (`ClipMode::Shadow` with the
    /// shadow PD reference on), 0: the signal itself.
    pub clip_shadow: u32,
    pub gravity: f32,
    pub off_mu_dot: u32,
    pub off_gain: u32,
    pub off_cond: u32,
    pub off_noise: u32,
    pub off_init: u32,
    /// 1: each rollout draws a plan ([`ControlSettings::uses_plan`]).
    pub plan_on: u32,
    /// r, the plan's weight directions (the terms' [`crate::control::PlanTerms::rank`]).
    pub plan_rank: u32,
    pub off_plan_a: u32,
    pub off_plan_gain: u32,
    pub off_plan_factor: u32,
    /// Steps of the `corr_error` grid in `corr_steps` ([`crate::metrics::corr::CorrGrid`]).
    pub corr_count: u32,
    /// 1: exploration torque `excite_sd ⊙ ξ` on the applied signal ([`ControlSettings::excitation`]).
    pub excite_on: u32,
    pub bound: [f32; MAX_LINKS],
    pub max_step: [f32; MAX_LINKS],
    /// The system's constants ([`crate::system::Dynamics::gpu_params`]), rounded once to f32.
    pub sys: [f32; GPU_PARAMS],
    pub pd_gain_q: [f32; MAX_LINKS],
    pub pd_gain_qd: [f32; MAX_LINKS],
    /// The `corr_error` grid's steps, increasing (`corr_count` used): each slot keeps its
    /// deviations there for the cross-time sums.
    pub corr_steps: [u32; MAX_LINKS],
    /// Exploration torque sd per joint, N·m.
    pub excite_sd: [f32; MAX_LINKS],
}

/// `Params` of step.wgsl: one entry per dispatch of the uniform buffer (dynamic offset).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct Params {
    /// First step of the dispatch.
    pub k0: u32,
    /// One past its last step.
    pub k1: u32,
    /// Active slots.
    pub count: u32,
    /// Slots recording trajectories.
    pub nrec: u32,
    /// Offset (floats) of the per-step deviations in the `model` scratch buffer.
    pub dev_off: u32,
    /// Slot capacity (the row stride of the deviations).
    pub cap: u32,
    pub pad0: u32,
    pub pad1: u32,
}

/// Offsets (in floats) of the per-time terms in the packed `terms` buffer (μ starts at 0).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TermOffsets {
    pub mu_dot: u32,
    pub gain: u32,
    pub cond: u32,
    pub noise: u32,
    pub init: u32,
    pub plan_a: u32,
    pub plan_gain: u32,
    pub plan_factor: u32,
}

/// Everything [`Setup`] needs besides the term offsets.
pub struct SetupInput<'a> {
    pub system: &'a System,
    pub terms: &'a TimeTerms<f32>,
    pub control: &'a ControlSettings,
    pub key: [u32; 2],
    pub substeps: usize,
    pub bounds: &'a [f64],
}

/// `Setup::law` of a law: the value of its `LAW_*` constant in step.wgsl.
pub fn law_code(law: LawKind) -> u32 {
    match law {
        LawKind::Continuous => 0,
        LawKind::Discrete => 1,
        LawKind::Plan => 2,
    }
}

/// `Setup::pd_reference` of a PD reference: the value of its `PD_REF_*` constant in step.wgsl.
pub fn pd_reference_code(reference: PdReference) -> u32 {
    match reference {
        PdReference::Thesis => 0,
        PdReference::Shadow => 1,
        PdReference::Plan => 2,
    }
}

/// Writes `vals(i)` (rounded once to f32) to the first `len` entries of `dst`.
fn fill_vec(dst: &mut [f32; MAX_LINKS], len: usize, vals: impl Fn(usize) -> f64) {
    for (i, x) in dst.iter_mut().enumerate().take(len) {
        *x = vals(i) as f32;
    }
}

impl Setup {
    pub fn new(s: &SetupInput, off: TermOffsets) -> Self {
        let t = s.terms;
        let d = t.n / 2;
        let ds = s.system.dof();
        // RK4 constants exactly as src/system/integrate.rs forms them in f32.
        let h = (t.dt / s.substeps as f64) as f32;
        let (half_h, sixth_h) = (0.5f32 * h, h / 6.0f32);
        let gravity = s.system.gravity();
        let mut out = Setup {
            n: 2 * ds as u32,
            d: ds as u32,
            steps: t.steps as u32,
            substeps: s.substeps as u32,
            dt: t.dt as f32,
            h,
            half_h,
            sixth_h,
            law: law_code(s.control.law),
            pd_on: s.control.pd.is_some() as u32,
            clip_on: s.control.clip.is_some() as u32,
            pd_reference: pd_reference_code(s.control.pd_reference),
            clip_shadow: s.control.clips_shadow_difference() as u32,
            seed_lo: s.key[0],
            seed_hi: s.key[1],
            gravity: gravity as f32,
            off_mu_dot: off.mu_dot,
            off_gain: off.gain,
            off_cond: off.cond,
            off_noise: off.noise,
            off_init: off.init,
            plan_on: s.control.uses_plan() as u32,
            plan_rank: t.plan.rank as u32,
            off_plan_a: off.plan_a,
            off_plan_gain: off.plan_gain,
            off_plan_factor: off.plan_factor,
            ..Zeroable::zeroed()
        };
        let grid = crate::metrics::corr::CorrGrid::new(t.steps);
        out.corr_count = grid.steps.len() as u32;
        for (dst, &k) in out.corr_steps.iter_mut().zip(&grid.steps) {
            *dst = k as u32;
        }
        fill_vec(&mut out.bound, d.min(s.bounds.len()), |i| s.bounds[i]);
        if let Some(limit) = s.control.clip.as_deref() {
            // max_step = limit·dt rounded once to f32, as the CPU engine does.
            fill_vec(&mut out.max_step, d.min(limit.len()), |i| limit[i] * t.dt);
        }
        let mut sys = [0.0; GPU_PARAMS];
        s.system.gpu_params(&mut sys);
        out.sys = sys.map(|x| x as f32);
        if let Some(sd) = s.control.excitation.as_deref() {
            out.excite_on = 1;
            fill_vec(&mut out.excite_sd, d.min(sd.len()), |i| sd[i]);
        }
        if let Some(pd) = s.control.pd.as_ref() {
            fill_vec(&mut out.pd_gain_q, d.min(pd.q.len()), |i| pd.q[i]);
            fill_vec(&mut out.pd_gain_qd, d.min(pd.qd.len()), |i| pd.qd[i]);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::super::path::ModelPath;
    use super::super::pipelines::{Shader, source};
    use super::{Params, Setup};
    use crate::system::Dynamics as _;
    use bytemuck::Zeroable;
    use std::mem::{offset_of, size_of, size_of_val};

    /// One member of a struct: name, type (spelled in Rust), offset and size in bytes.
    #[derive(Debug, PartialEq, Eq)]
    struct Member {
        name: String,
        ty: String,
        offset: u32,
        size: u32,
    }

    /// The members of a Rust struct, listed in order.
    macro_rules! members {
        ($t:ty { $($f:ident),* $(,)? }) => {{
            let z = <$t>::zeroed();
            vec![$(Member {
                name: stringify!($f).to_string(),
                ty: std::any::type_name_of_val(&z.$f).to_string(),
                offset: offset_of!($t, $f) as u32,
                size: size_of_val(&z.$f) as u32,
            }),*]
        }};
    }

    /// A WGSL type spelled as its Rust mirror (`u32`, `f32`, `[f32; 8]`), else its naga form.
    fn rust_spelling(module: &naga::Module, ty: naga::Handle<naga::Type>) -> String {
        use naga::{ArraySize, ScalarKind, TypeInner};
        match &module.types[ty].inner {
            TypeInner::Scalar(s) => match (s.kind, s.width) {
                (ScalarKind::Uint, 4) => "u32".into(),
                (ScalarKind::Sint, 4) => "i32".into(),
                (ScalarKind::Float, 4) => "f32".into(),
                _ => format!("{s:?}"),
            },
            TypeInner::Array { base, size: ArraySize::Constant(len), .. } => {
                format!("[{}; {len}]", rust_spelling(module, *base))
            }
            other => format!("{other:?}"),
        }
    }

    /// One system of each kind the GPU runs: the linear system, a chain, a URDF robot.
    fn systems() -> Vec<crate::system::System> {
        use crate::system::{Chain, LinearSystem, System, urdf};
        let panda = urdf::parse(include_str!("../../../robots/panda/panda.urdf"), 9.81).expect("the vendored Panda");
        vec![
            System::Linear(LinearSystem::preset()),
            System::Chain(Chain::quad_pendulum(9.81)),
            System::RigidBody(panda),
        ]
    }

    /// naga's parse of the engine shader composed with `system`'s file.
    fn module_of(system: &crate::system::System) -> naga::Module {
        let src = source(Shader::Engine(system.gpu_shader()));
        naga::front::wgsl::parse_str(&src).unwrap_or_else(|e| panic!("{}", e.emit_to_string(&src)))
    }

    /// naga's parse of the composed engine shader (with the chain's file: the structs and
    /// constants are the same for every system, `every_system_shader_validates` checks it).
    fn engine_module() -> naga::Module {
        module_of(&systems()[1])
    }

    /// Every system's composition parses and passes naga's validation (types, uniformity,
    /// the one signature of `system_derivative` and `system_mass_terms`), with the same
    /// `Setup` layout.
    #[test]
    fn every_system_shader_validates() {
        for system in systems() {
            let module = module_of(&system);
            let mut validator =
                naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::default());
            if let Err(e) = validator.validate(&module) {
                panic!(
                    "{}: {}",
                    system.gpu_shader().name,
                    e.emit_to_string(&source(Shader::Engine(system.gpu_shader())))
                );
            }
            let setup = module.types.iter().find(|(_, t)| t.name.as_deref() == Some("Setup"));
            assert!(setup.is_some(), "{}: no Setup", system.gpu_shader().name);
        }
    }

    /// The members of the WGSL struct `name` and its size, as naga's [`naga::proc::Layouter`]
    /// lays out the composed engine shader.
    fn wgsl_struct(name: &str) -> (Vec<Member>, u32) {
        let module = engine_module();
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).expect("layout");
        let (handle, ty) =
            module.types.iter().find(|(_, t)| t.name.as_deref() == Some(name)).expect("struct in the shader");
        let naga::TypeInner::Struct { members, .. } = &ty.inner else { panic!("{name} is not a struct") };
        let list = members
            .iter()
            .map(|m| Member {
                name: m.name.clone().unwrap_or_default(),
                ty: rust_spelling(&module, m.ty),
                offset: m.offset,
                size: layouter[m.ty].size,
            })
            .collect();
        (list, layouter[handle].size)
    }

    fn assert_mirrors(name: &str, rust: Vec<Member>, rust_size: usize) {
        let (wgsl, wgsl_size) = wgsl_struct(name);
        assert_eq!(rust.len(), wgsl.len(), "{name}: number of members");
        for (r, w) in rust.iter().zip(&wgsl) {
            assert_eq!(r, w, "{name}: Rust member vs WGSL member");
        }
        assert_eq!(rust_size as u32, wgsl_size, "{name}: size");
    }

    #[test]
    fn setup_mirrors_the_shader() {
        let rust = members!(Setup {
            n,
            d,
            steps,
            substeps,
            dt,
            h,
            half_h,
            sixth_h,
            law,
            pd_on,
            clip_on,
            seed_lo,
            seed_hi,
            pd_reference,
            clip_shadow,
            gravity,
            off_mu_dot,
            off_gain,
            off_cond,
            off_noise,
            off_init,
            plan_on,
            plan_rank,
            off_plan_a,
            off_plan_gain,
            off_plan_factor,
            corr_count,
            excite_on,
            bound,
            max_step,
            sys,
            pd_gain_q,
            pd_gain_qd,
            corr_steps,
            excite_sd,
        });
        assert_mirrors("Setup", rust, size_of::<Setup>());
    }

    /// The WGSL constant of each [`ModelPath`] (a new variant fails to compile here).
    fn wgsl_constant(path: ModelPath) -> &'static str {
        match path {
            ModelPath::AnalyticInShader => "MODEL_ANALYTIC",
            ModelPath::HostModel => "MODEL_HOST",
            ModelPath::GlobalLinearInShader => "MODEL_GLOBAL_LINEAR",
            ModelPath::HostController => "MODEL_HOST_CONTROLLER",
        }
    }

    /// The shader's `MODEL_*` constants are the discriminants of [`ModelPath`], and there is
    /// no other.
    #[test]
    fn model_paths_mirror_the_shader() {
        let module = engine_module();
        let wgsl = wgsl_constants("MODEL_");
        let all = [
            ModelPath::AnalyticInShader,
            ModelPath::HostModel,
            ModelPath::GlobalLinearInShader,
            ModelPath::HostController,
        ];
        let mut rust: Vec<(String, u32)> = all.iter().map(|&p| (wgsl_constant(p).to_string(), p as u32)).collect();
        rust.sort();
        assert_eq!(wgsl, rust, "WGSL MODEL_* constants vs ModelPath");
        let over = module.overrides.iter().find(|(_, o)| o.name.as_deref() == Some("MODEL_SRC"));
        assert!(over.is_some(), "MODEL_SRC is an override of the shader");
    }

    /// The `u32` constants of the shader whose names start with `prefix`, sorted.
    fn wgsl_constants(prefix: &str) -> Vec<(String, u32)> {
        let module = engine_module();
        let mut out: Vec<(String, u32)> = module
            .constants
            .iter()
            .filter_map(|(_, c)| {
                let name = c.name.as_deref().filter(|n| n.starts_with(prefix))?;
                let naga::Expression::Literal(naga::Literal::U32(v)) = module.global_expressions[c.init] else {
                    panic!("{name} is not a u32 literal");
                };
                Some((name.to_string(), v))
            })
            .collect();
        out.sort();
        out
    }

    /// The shader's `LAW_*` and `PD_REF_*` constants are the codes `Setup` uploads, one per
    /// variant and no other.
    #[test]
    fn law_and_pd_reference_codes_mirror_the_shader() {
        use crate::control::{LawKind, PdReference};
        let upper = |s: &str| s.to_uppercase().replace('-', "_");
        let mut laws: Vec<(String, u32)> =
            LawKind::ALL.iter().map(|&l| (format!("LAW_{}", upper(l.name())), super::law_code(l))).collect();
        laws.sort();
        assert_eq!(wgsl_constants("LAW_"), laws, "WGSL LAW_* constants vs LawKind");
        let mut refs: Vec<(String, u32)> = PdReference::ALL
            .iter()
            .map(|&r| (format!("PD_REF_{}", upper(r.name())), super::pd_reference_code(r)))
            .collect();
        refs.sort();
        assert_eq!(wgsl_constants("PD_REF_"), refs, "WGSL PD_REF_* constants vs PdReference");
    }

    /// The shader's `STREAM_*` constants are the discriminants of the [`crate::rng::Stream`]s
    /// of the same name (a stream the shader draws from that is not listed here fails), and
    /// its `CORR_SLOTS` is the host's.
    #[test]
    fn streams_and_corr_slots_mirror_the_shader() {
        use crate::rng::Stream;
        let mut rust: Vec<(String, u32)> = [
            ("STREAM_INITIAL_STATE", Stream::InitialState),
            ("STREAM_CONTROL_NOISE", Stream::ControlNoise),
            ("STREAM_PLAN_SAMPLE", Stream::PlanSample),
            ("STREAM_EXCITATION", Stream::Excitation),
        ]
        .iter()
        .map(|&(name, s)| (name.to_string(), s as u32))
        .collect();
        rust.sort();
        assert_eq!(wgsl_constants("STREAM_"), rust, "WGSL STREAM_* constants vs rng::Stream");
        let slots = super::super::buffers::CORR_SLOTS as u32;
        assert_eq!(wgsl_constants("CORR_SLOTS"), vec![("CORR_SLOTS".to_string(), slots)]);
    }

    #[test]
    fn params_mirror_the_shader() {
        let rust = members!(Params { k0, k1, count, nrec, dev_off, cap, pad0, pad1 });
        assert_mirrors("Params", rust, size_of::<Params>());
    }
}
