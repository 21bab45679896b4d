//! The URDF robots against MuJoCo and Pinocchio (values checked in by
//! `benches/urdf_reference.py`), a planar chain written as a URDF against `system::Chain`,
//! and the refusals of bad URDF files.

mod common;

use promp_rollout::config::{Config, SystemKind};
use promp_rollout::system::{Chain, Dynamics, Link, RigidBody, System, rk4, urdf};
use serde_json::Value;

fn reference(robot: &str) -> Value {
    let path = format!("{}/tests/data/urdf_reference/{robot}.json", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn robot(robot: &str) -> RigidBody {
    let path = format!("{}/robots/{robot}/{robot}.urdf", env!("CARGO_MANIFEST_DIR"));
    urdf::parse(&std::fs::read_to_string(path).unwrap(), 9.81).unwrap()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn state(q: &[f64], qd: &[f64]) -> Vec<f64> {
    q.iter().zip(qd).flat_map(|(a, b)| [*a, *b]).collect()
}

/// Largest `|a − b| / max(1, |b|)` over the entries.
fn rel(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs() / y.abs().max(1.0)).fold(0.0, f64::max)
}

/// q̈, M and b at the checked-in states (inside and outside the joint ranges, one beyond
/// ±π) to 1e-9 relative, and with armature 0.1 and damping 0.5 (the convention
/// `(M + diag(a)) q̈ = u − d q̇ − b` of both references). Negative control: the Panda's
/// values do not fit the UR5 (or a Panda with its damping left out).
#[test]
fn robots_match_mujoco_and_pinocchio() {
    for name in ["panda", "ur5"] {
        let data = reference(name);
        let body = robot(name);
        let d = body.dof();
        assert_eq!(d, data["metadata"]["nq"].as_u64().unwrap() as usize);
        let sys = System::RigidBody(body.clone());
        let mut worst = 0.0f64;
        for s in data["states"].as_array().unwrap() {
            let (q, qd, tau) = (floats(&s["q"]), floats(&s["qd"]), floats(&s["tau"]));
            let y = state(&q, &qd);
            let mut ydot = vec![0.0; 2 * d];
            sys.derivative(&y, &tau, &mut ydot);
            let qdd: Vec<f64> = (0..d).map(|i| ydot[2 * i + 1]).collect();
            worst = worst.max(rel(&qdd, &floats(&s["qdd"])));
            let (mass, bias) = body.terms(&y);
            let m_ref: Vec<Vec<f64>> = s["M"].as_array().unwrap().iter().map(floats).collect();
            for i in 0..d {
                worst = worst.max(rel(&mass[i][..d], &m_ref[i]));
            }
            worst = worst.max(rel(&bias[..d], &floats(&s["b"])));
            // MuJoCo's own q̈ too (the reference above is Pinocchio's).
            assert!(rel(&qdd, &floats(&s["qdd_mujoco"])) < 1e-9);
        }
        eprintln!("{name}: q̈, M, b worst relative error {worst:e}");
        assert!(worst < 1e-9, "{name}: worst relative error {worst:e}");
        let ad = &data["armature_damping"];
        let (arm, damp) = (ad["armature"].as_f64().unwrap(), ad["damping"].as_f64().unwrap());
        let with = System::RigidBody(body.clone().with_joint_terms(&vec![arm; d], &vec![damp; d]));
        for s in ad["states"].as_array().unwrap() {
            let (q, qd, tau) = (floats(&s["q"]), floats(&s["qd"]), floats(&s["tau"]));
            let y = state(&q, &qd);
            let (mut ydot, mut plain) = (vec![0.0; 2 * d], vec![0.0; 2 * d]);
            with.derivative(&y, &tau, &mut ydot);
            sys.derivative(&y, &tau, &mut plain);
            let qdd: Vec<f64> = (0..d).map(|i| ydot[2 * i + 1]).collect();
            let e = rel(&qdd, &floats(&s["qdd"]));
            assert!(e < 1e-9, "{name} with armature and damping: {e:e}");
            let control: Vec<f64> = (0..d).map(|i| plain[2 * i + 1]).collect();
            assert!(rel(&control, &floats(&s["qdd"])) > 1e-3, "the control must differ");
        }
    }
    // The control: the UR5 at the Panda's first state (its first 6 joints) is far off.
    let (panda, ur5) = (reference("panda"), reference("ur5"));
    let s = &panda["states"][0];
    let ur = System::RigidBody(robot("ur5"));
    let (q, qd, tau) = (floats(&s["q"]), floats(&s["qd"]), floats(&s["tau"]));
    let mut ydot = vec![0.0; 12];
    ur.derivative(&state(&q[..6], &qd[..6]), &tau[..6], &mut ydot);
    let qdd: Vec<f64> = (0..6).map(|i| ydot[2 * i + 1]).collect();
    assert!(rel(&qdd, &floats(&s["qdd"])[..6]) > 1e-2);
    assert!(ur5["states"].as_array().unwrap().len() >= 12);
}

/// RK4 at 1 ms over 1 s from the checked-in start under a constant torque against MuJoCo's
/// RK4 (`mj_step`): every state entry to 1e-6 (measured 1e-13).
#[test]
fn simulated_robots_follow_mujoco() {
    for name in ["panda", "ur5"] {
        let data = reference(name);
        let tr = &data["trajectory"];
        let sys = System::RigidBody(robot(name));
        let d = sys.dof();
        let mut y = state(&floats(&tr["q0"]), &floats(&tr["qd0"]));
        let tau = floats(&tr["tau"]);
        let every = tr["sample_every"].as_u64().unwrap() as usize;
        let dt = tr["dt"].as_f64().unwrap();
        let mut worst = 0.0f64;
        for (k, row) in tr["state"].as_array().unwrap().iter().enumerate() {
            // MuJoCo's rows are [q, q̇]; ours interleave them.
            let want = floats(row);
            let ours: Vec<f64> = (0..d).map(|i| y[2 * i]).chain((0..d).map(|i| y[2 * i + 1])).collect();
            worst = worst.max(ours.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max));
            if k + 1 < tr["state"].as_array().unwrap().len() {
                rk4(&sys, &mut y, &tau, dt * every as f64, every);
            }
        }
        eprintln!("{name}: RK4 1 ms over 1 s, max state difference to MuJoCo {worst:e}");
        assert!(worst < 1e-6, "{name}: max state difference {worst:e}");
    }
}

/// A planar chain of rods written as a URDF (joints about y, rods hanging along −z) has the
/// derivative of `system::Chain` to 1e-12 relative. Negative control: a different rod mass
/// in the file does not.
#[test]
fn planar_chain_as_urdf_equals_the_chain() {
    let links: Vec<Link> =
        (0..4).map(|i| Link { mass: 0.5 + 0.3 * i as f64, length: 1.0 - 0.1 * i as f64, damping: 0.0 }).collect();
    let chain = System::Chain(Chain::new(links.clone(), 9.81));
    let as_urdf = |mass_scale: f64| {
        let mut x = String::from("<robot name=\"chain\"><link name=\"base\"/>");
        for (i, l) in links.iter().enumerate() {
            let (m, len) = (l.mass * if i == 2 { mass_scale } else { 1.0 }, l.length);
            let i_rod = m * len * len / 12.0;
            let z = if i == 0 { 0.0 } else { -links[i - 1].length };
            let parent = if i == 0 { "base".to_string() } else { format!("rod{}", i - 1) };
            x += &format!(
                "<link name=\"rod{i}\"><inertial><origin xyz=\"0 0 {}\"/><mass value=\"{m}\"/>\
                 <inertia ixx=\"{i_rod}\" ixy=\"0\" ixz=\"0\" iyy=\"{i_rod}\" iyz=\"0\" izz=\"1e-9\"/></inertial>\
                 <visual><geometry><mesh filename=\"ignored.stl\"/></geometry></visual></link>\
                 <joint name=\"j{i}\" type=\"continuous\"><parent link=\"{parent}\"/><child link=\"rod{i}\"/>\
                 <origin xyz=\"0 0 {z}\"/><axis xyz=\"0 1 0\"/></joint>",
                -len / 2.0
            );
        }
        System::RigidBody(urdf::parse(&(x + "</robot>"), 9.81).unwrap())
    };
    let (same, other) = (as_urdf(1.0), as_urdf(1.3));
    let mut rng = 7u64;
    let mut next = || {
        rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (rng >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let (mut worst, mut control) = (0.0f64, 0.0f64);
    for _ in 0..100 {
        let y: Vec<f64> = (0..8).map(|_| 3.0 * next()).collect();
        let u: Vec<f64> = (0..4).map(|_| 5.0 * next()).collect();
        let (mut a, mut b, mut c) = (vec![0.0; 8], vec![0.0; 8], vec![0.0; 8]);
        chain.derivative(&y, &u, &mut a);
        same.derivative(&y, &u, &mut b);
        other.derivative(&y, &u, &mut c);
        worst = worst.max(rel(&b, &a));
        control = control.max(rel(&c, &a));
    }
    eprintln!("URDF chain vs Chain: {worst:e}, control {control:e}");
    assert!(worst < 1e-12, "URDF chain vs Chain: {worst:e}");
    assert!(control > 1e-3, "the control: {control:e}");
    // The analytic model's inputs: M and the drift agree too.
    let y = [0.3, -0.2, 1.0, 0.5, -0.7, 0.1, 0.2, 0.4];
    let (ta, tb) = (chain.mass_terms(&y), same.mass_terms(&y));
    for i in 0..4 {
        assert!(rel(&tb.mass[i][..4], &ta.mass[i][..4]) < 1e-12);
        assert!((tb.drift[i] - ta.drift[i]).abs() < 1e-12 * ta.drift[i].abs().max(1.0));
    }
}

/// A two-joint arm's URDF with `patch` applied to it: `(from, to)` replacements.
fn two_joint_urdf(patch: &[(&str, &str)]) -> String {
    let link = |name: &str| {
        format!(
            "<link name=\"{name}\"><inertial><origin xyz=\"0 0 0.2\" rpy=\"0 0 0\"/><mass value=\"1.0\"/>\
             <inertia ixx=\"0.02\" ixy=\"0\" ixz=\"0\" iyy=\"0.02\" iyz=\"0\" izz=\"0.001\"/></inertial></link>"
        )
    };
    let mut x = format!(
        "<?xml version=\"1.0\"?>\n<robot name=\"arm\"><link name=\"base\"/>{}{}\
         <joint name=\"shoulder\" type=\"revolute\"><parent link=\"base\"/><child link=\"upper\"/>\
         <origin xyz=\"0 0 0.1\" rpy=\"0 0 0\"/><axis xyz=\"0 1 0\"/><limit lower=\"-2\" upper=\"2\" effort=\"50\" velocity=\"2\"/></joint>\
         <joint name=\"elbow\" type=\"revolute\"><parent link=\"upper\"/><child link=\"fore\"/>\
         <origin xyz=\"0 0 0.4\" rpy=\"0 0 0\"/><axis xyz=\"0 1 0\"/><limit lower=\"-2\" upper=\"2\" effort=\"20\" velocity=\"2\"/></joint>\
         </robot>",
        link("upper"),
        link("fore")
    );
    for (from, to) in patch {
        assert!(x.contains(from), "{from}");
        x = x.replacen(from, to, 1);
    }
    x
}

/// `batch-eval` of 8 analytic rollouts with `system_args`, into `out_dir`.
fn quick_run(system_args: &[&str], out_dir: &std::path::Path) -> std::process::Output {
    let mut args = vec!["batch-eval"];
    args.extend_from_slice(system_args);
    args.extend_from_slice(&["--model", "analytic", "--rollouts", "8", "--out", out_dir.to_str().unwrap()]);
    common::run(&args)
}

/// Every refusal of a URDF: one line on stderr that names the element, exit 2, nothing
/// written. The unpatched file runs (the control).
#[test]
fn bad_urdfs_are_refused_in_one_line() {
    let dir = common::tmp("bad-urdf");
    let eight: String = (0..9)
        .map(|i| {
            format!(
                "<link name=\"l{i}\"><inertial><mass value=\"1\"/><inertia ixx=\"1\" ixy=\"0\" ixz=\"0\" iyy=\"1\" iyz=\"0\" izz=\"1\"/></inertial></link>\
                 <joint name=\"k{i}\" type=\"continuous\"><parent link=\"{}\"/><child link=\"l{i}\"/></joint>",
                if i == 0 { "fore".to_string() } else { format!("l{}", i - 1) }
            )
        })
        .collect::<String>()
        + "</robot>";
    // (file, its patches (from, to), what the message names).
    type Case<'a> = (&'a str, Vec<(&'a str, &'a str)>, &'a str);
    let cases: Vec<Case> = vec![
        (
            "prismatic",
            vec![("\"elbow\" type=\"revolute\"", "\"elbow\" type=\"prismatic\"")],
            "joint \"elbow\": prismatic",
        ),
        ("floating", vec![("\"elbow\" type=\"revolute\"", "\"elbow\" type=\"floating\"")], "floating joints"),
        ("planar", vec![("\"elbow\" type=\"revolute\"", "\"elbow\" type=\"planar\"")], "planar joints"),
        (
            "mimic",
            vec![(
                "<axis xyz=\"0 1 0\"/><limit lower=\"-2\" upper=\"2\" effort=\"20\"",
                "<mimic joint=\"shoulder\"/><axis xyz=\"0 1 0\"/><limit lower=\"-2\" upper=\"2\" effort=\"20\"",
            )],
            "mimic",
        ),
        (
            "loop",
            vec![("<parent link=\"upper\"/><child link=\"fore\"/>", "<parent link=\"fore\"/><child link=\"upper\"/>")],
            "loop",
        ),
        ("roots", vec![("<link name=\"base\"/>", "<link name=\"base\"/><link name=\"stray\"/>")], "several root links"),
        ("nine", vec![("</robot>", &eight)], "at most 8"),
        (
            "missing-inertia",
            vec![
                ("<link name=\"fore\"><inertial>", "<link name=\"fore\"><nothing>"),
                ("</inertial></link><joint", "</nothing></link><joint"),
            ],
            "no mass",
        ),
        (
            "not-pd",
            vec![(
                "iyy=\"0.02\" iyz=\"0\" izz=\"0.001\"/></inertial></link><joint",
                "iyy=\"-0.02\" iyz=\"0\" izz=\"0.001\"/></inertial></link><joint",
            )],
            "not positive definite",
        ),
        ("zero-mass", vec![("<mass value=\"1.0\"/>", "<mass value=\"0\"/>")], "no mass"),
        ("number", vec![("<origin xyz=\"0 0 0.4\"", "<origin xyz=\"0 0 0.4m\"")], "\"0.4m\" is not a finite number"),
        ("xml", vec![("</robot>", "")], "not a URDF file"),
    ];
    for (name, patch, needle) in cases {
        let file = dir.join(format!("{name}.urdf"));
        std::fs::write(&file, two_joint_urdf(&patch)).unwrap();
        let out_dir = dir.join(format!("out-{name}"));
        let system = format!("system.urdf={}", file.display());
        let out = quick_run(&["--set", "system.kind=urdf", "--set", &system], &out_dir);
        common::assert_bad_input(&out, needle);
        assert!(!out_dir.exists(), "{name}: something was written");
    }
    // The control: the unpatched arm, from a config file that names it relative to itself.
    std::fs::write(dir.join("arm.urdf"), two_joint_urdf(&[])).unwrap();
    std::fs::write(dir.join("arm.toml"), "[system]\nkind = \"urdf\"\nurdf = \"arm.urdf\"\n").unwrap();
    let out_dir = dir.join("out-arm");
    let out = quick_run(&["--config", dir.join("arm.toml").to_str().unwrap()], &out_dir);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(out_dir.join("summary.json").exists());
}

/// An inertial turned by `rpy` (a quarter turn about z, then a pitch) is the same body as the
/// tensor turned by hand: `R diag(a, b, c) Rᵀ` written out. Negative control: the unturned
/// tensor is another body.
#[test]
fn inertial_origin_rotates_the_tensor() {
    let one = |rpy: &str, ixx: f64, iyy: f64, izz: f64, ixz: f64| {
        let x = format!(
            "<robot name=\"r\"><link name=\"base\"/><link name=\"b\"><inertial><origin xyz=\"0.1 0 0.2\" rpy=\"{rpy}\"/>\
             <mass value=\"2\"/><inertia ixx=\"{ixx}\" ixy=\"0\" ixz=\"{ixz}\" iyy=\"{iyy}\" iyz=\"0\" izz=\"{izz}\"/></inertial></link>\
             <joint name=\"j\" type=\"continuous\"><parent link=\"base\"/><child link=\"b\"/><axis xyz=\"1 0.3 0.2\"/></joint></robot>"
        );
        System::RigidBody(urdf::parse(&x, 9.81).unwrap())
    };
    // rpy = (0, 0, π/2) swaps x and y: diag(0.1, 0.3, 0.5) becomes diag(0.3, 0.1, 0.5).
    let turned = one("0 0 1.5707963267948966", 0.1, 0.3, 0.5, 0.0);
    let by_hand = one("0 0 0", 0.3, 0.1, 0.5, 0.0);
    let unturned = one("0 0 0", 0.1, 0.3, 0.5, 0.0);
    // A pitch of π/4 about y mixes x and z: diag(a, b, c) → xx = zz = (a + c)/2, xz = (c − a)/2.
    let pitched = one("0 0.7853981633974483 0", 0.1, 0.3, 0.5, 0.0);
    let pitched_by_hand = one("0 0 0", 0.3, 0.3, 0.3, 0.2);
    let qdd = |s: &System| -> f64 {
        let mut ydot = [0.0; 2];
        s.derivative(&[0.7, 0.4], &[0.3], &mut ydot);
        ydot[1]
    };
    assert!((qdd(&turned) - qdd(&by_hand)).abs() < 1e-12 * qdd(&by_hand).abs());
    assert!((qdd(&pitched) - qdd(&pitched_by_hand)).abs() < 1e-12 * qdd(&pitched_by_hand).abs());
    assert!((qdd(&turned) - qdd(&unturned)).abs() > 1e-3 * qdd(&unturned).abs());
}

/// The robots' tracking gains hold the sampled PD loop at `eig(M⁻¹ K_d)·dt ≤ 1` all along
/// the preset movement (`Dynamics::tracking_inertia`); negative control: the Panda's gains
/// sized at its start pose alone exceed 2 there (joint 3's inertia falls 30-fold where its
/// axis lines up with joint 1's), where the held-signal loop is unstable.
#[test]
fn tracking_gains_keep_the_sampled_loop_stable_along_the_movement() {
    use nalgebra::{DMatrix, SymmetricEigen};
    let worst = |system: &System, kd: &[f64]| -> f64 {
        let d = system.dof();
        let via = system.via_points();
        let mut worst = 0.0f64;
        for w in via.windows(2) {
            for s in 0..=20 {
                let q: Vec<f64> = w[0].iter().zip(&w[1]).map(|(a, b)| a + s as f64 / 20.0 * (b - a)).collect();
                let terms = system.mass_terms(&state(&q, &vec![0.0; d]));
                // eig(M⁻¹ K_d) = eig(K_d^½ M⁻¹ K_d^½), symmetric.
                let sym = DMatrix::from_fn(d, d, |i, j| kd[i].sqrt() * terms.mass_inv[i][j] * kd[j].sqrt());
                worst = worst.max(SymmetricEigen::new(sym).eigenvalues.max());
            }
        }
        worst * 0.01
    };
    for kind in [SystemKind::Panda, SystemKind::Ur5] {
        let mut c = Config::embedded();
        c.system.kind = kind;
        let v = c.validate().unwrap();
        let system = v.system();
        let tracked = worst(system, &v.demo_gains().qd);
        eprintln!("{kind:?}: eig(M⁻¹ K_d)·dt ≤ {tracked:.3} along the movement");
        assert!(tracked <= 1.0, "{kind:?}: {tracked}");
        if kind == SystemKind::Panda {
            let omega = 0.5 / (7.0 * 0.01);
            let at_home: Vec<f64> = system.effective_inertia().iter().map(|m| 2.0 * omega * m).collect();
            let home = worst(system, &at_home);
            assert!(home > 2.0, "gains sized at home: {home}");
        }
    }
}

/// The tracking gains follow the configured movement, not the preset's: a user's
/// `demos.via_points` that stay at the Panda's start pose give the gains sized there (larger
/// on joint 3, whose inertia falls along the preset reach), the preset's give the least along
/// the reach.
#[test]
fn tracking_gains_follow_the_configured_via_points() {
    let mut c = Config::embedded();
    c.system.kind = SystemKind::Panda;
    let preset = c.validate().unwrap();
    let home = preset.system().home();
    c.demos.via_points = Some(vec![home.clone(), home.iter().map(|q| q + 0.01).collect(), home.clone()]);
    c.demos.via_noise = Some(vec![0.05; 3]);
    let still = c.validate().unwrap();
    let kd_at = |v: &promp_rollout::config::ValidConfig| v.demo_gains().qd.clone();
    let (a, b) = (kd_at(&preset), kd_at(&still));
    eprintln!("K_d along the preset reach {a:.3?}, at the start pose {b:.3?}");
    assert!(b[2] > 3.0 * a[2], "joint 3: {} vs {}", b[2], a[2]);
    // The control PD follows the demonstrations' gains.
    assert_eq!(still.pd_gains().qd, b.iter().map(|g| g * c.control.pd_gain_scale).collect::<Vec<_>>());
}

/// The arms' demonstrations stay on their movement: within a few via-point noises of it, at
/// arm-like speeds and torques. Negative control: the Panda tracked with the PD alone, gains
/// sized at its start pose (the first version), leaves it within a second.
#[test]
fn arm_demonstrations_follow_their_movement() {
    use promp_rollout::control::JointGains;
    use promp_rollout::demo::{DemoSpec, Demonstrations};
    use promp_rollout::rng::Rng;
    // (largest sd of a joint over the demonstrations at any time, rad; peak |q̇|, rad/s; peak |u|, N·m)
    let spread = |demos: &Demonstrations| -> (f64, f64, f64) {
        let d = demos.dof;
        let (mut sd, mut qd, mut u) = (0.0f64, 0.0f64, 0.0f64);
        for k in 0..demos.times.len() {
            for i in 0..d {
                let x: Vec<f64> = demos.demos.iter().map(|m| m.states[k][2 * i]).collect();
                let mean = x.iter().sum::<f64>() / x.len() as f64;
                let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / x.len() as f64;
                sd = sd.max(var.sqrt());
            }
        }
        for m in &demos.demos {
            qd = m.states.iter().flat_map(|y| y.iter().skip(1).step_by(2)).fold(qd, |a, v| a.max(v.abs()));
            u = m.controls.iter().flatten().fold(u, |a, v| a.max(v.abs()));
        }
        (sd, qd, u)
    };
    for kind in [SystemKind::Panda, SystemKind::Ur5] {
        let mut c = Config::embedded();
        (c.system.kind, c.demos.n) = (kind, 20);
        let v = c.validate().unwrap();
        let demos = promp_rollout::eval::generate_demos(&v);
        let (sd, qd, u) = spread(&demos);
        eprintln!("{kind:?}: sd ≤ {sd:.3} rad, |q̇| ≤ {qd:.2} rad/s, |u| ≤ {u:.1} N·m");
        // The via-point noise is 0.05–0.15 rad.
        assert!(sd <= 0.3 && qd <= 5.0 && u <= 150.0, "{kind:?}: sd {sd}, q̇ {qd}, u {u}");
        if kind == SystemKind::Panda {
            let system = v.system();
            let omega = 0.5 / (7.0 * 0.01);
            let m = system.effective_inertia();
            let times = v.time.times();
            let spec = DemoSpec {
                via_points: v.via_points(),
                via_noise: v.via_noise(),
                gains: JointGains {
                    q: m.iter().map(|m| omega * omega * m).collect(),
                    qd: m.iter().map(|m| 2.0 * omega * m).collect(),
                },
                feedforward: false,
                torque_noise: m.iter().map(|m| 2.0 * m).collect(),
                times: &times,
                dt: 0.01,
                substeps: 10,
            };
            let old = Demonstrations::generate(system, &spec, 20, Rng::new(1));
            let (sd, qd, _) = spread(&old);
            assert!(sd > 1.0 && qd > 50.0, "PD alone at home gains: sd {sd}, q̇ {qd}");
        }
    }
}
