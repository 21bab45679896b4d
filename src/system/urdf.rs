//! The URDF reader: a robot description into a [`RigidBody`] (docs/math.md §1b).
//!
//! Read: `revolute` and `continuous` joints (origin `xyz`/`rpy`, `axis`, `limit`), `fixed`
//! joints (merged into their parent body), and each link's `inertial` (origin, mass, inertia
//! tensor). Ignored: `visual`, `collision`, meshes, materials, transmissions, `gazebo` tags,
//! and `dynamics` (MuJoCo imports its damping, Pinocchio does not: the damping and armature
//! are the explicit settings `system.damping` and `system.armature`). Everything else that
//! changes the dynamics is refused with one line naming the element and what to change.

use super::MAX_LINKS;
use super::rigid_body::{Body, RigidBody};
use roxmltree::Node;

/// Why a URDF was refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum UrdfError {
    #[error("not a URDF file: {0}")]
    Xml(String),
    /// `element` names the URDF element (`joint "j2"`), `reason` what is wrong and what to do.
    #[error("{element}: {reason}")]
    Refused { element: String, reason: String },
}

fn refuse(element: impl Into<String>, reason: impl Into<String>) -> UrdfError {
    UrdfError::Refused { element: element.into(), reason: reason.into() }
}

/// A rigid transform `x ↦ R x + p`.
#[derive(Clone, Copy, Debug)]
struct Frame {
    r: [[f64; 3]; 3],
    p: [f64; 3],
}

impl Frame {
    const IDENTITY: Frame = Frame { r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], p: [0.0; 3] };

    /// `self ∘ inner`: first `inner`, then `self`.
    fn then(&self, inner: &Frame) -> Frame {
        let r = std::array::from_fn(|i| std::array::from_fn(|k| (0..3).map(|m| self.r[i][m] * inner.r[m][k]).sum()));
        Frame { r, p: self.apply(inner.p) }
    }

    fn rotate(&self, v: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|i| (0..3).map(|k| self.r[i][k] * v[k]).sum())
    }

    fn apply(&self, v: [f64; 3]) -> [f64; 3] {
        add(self.rotate(v), self.p)
    }

    /// A symmetric tensor given in the inner axes, in the outer ones: `R I Rᵀ`.
    fn rotate_tensor(&self, m: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
        // Row i of `ri` is column i of R I; R times column i of `ri` is column i (= row i,
        // by symmetry) of R I Rᵀ.
        let ri: [[f64; 3]; 3] = std::array::from_fn(|i| self.rotate([m[0][i], m[1][i], m[2][i]]));
        std::array::from_fn(|i| self.rotate([ri[0][i], ri[1][i], ri[2][i]]))
    }
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// URDF's `rpy`: roll about x, then pitch about y, then yaw about z (fixed axes),
/// `R = Rz(y) Ry(p) Rx(r)`.
fn rpy(v: [f64; 3]) -> [[f64; 3]; 3] {
    let (sr, cr) = v[0].sin_cos();
    let (sp, cp) = v[1].sin_cos();
    let (sy, cy) = v[2].sin_cos();
    [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
}

/// The `K` numbers of attribute `attr` of `node`, or `default` when it is absent (`None`: the
/// attribute is required; `element` names the URDF element in the message).
fn numbers<const K: usize>(
    node: Node,
    attr: &str,
    element: &str,
    default: Option<[f64; K]>,
) -> Result<[f64; K], UrdfError> {
    let Some(text) = node.attribute(attr) else {
        return default
            .ok_or_else(|| refuse(element, format!("<{}> needs the attribute {attr}", node.tag_name().name())));
    };
    let parts: Vec<&str> = text.split_whitespace().collect();
    if parts.len() != K {
        return Err(refuse(element, format!("{attr}=\"{text}\" needs {K} number{}", if K == 1 { "" } else { "s" })));
    }
    let mut out = [0.0; K];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| refuse(element, format!("{attr}=\"{text}\": {p:?} is not a finite number")))?;
    }
    Ok(out)
}

fn child<'a, 'i>(node: Node<'a, 'i>, tag: &str) -> Option<Node<'a, 'i>> {
    node.children().find(|c| c.has_tag_name(tag))
}

/// An `<origin>` child of `node` (identity when absent).
fn origin(node: Node, element: &str) -> Result<Frame, UrdfError> {
    let Some(o) = child(node, "origin") else { return Ok(Frame::IDENTITY) };
    let p = numbers::<3>(o, "xyz", element, Some([0.0; 3]))?;
    let r = rpy(numbers::<3>(o, "rpy", element, Some([0.0; 3]))?);
    Ok(Frame { r, p })
}

/// A link's inertial element in the link frame: mass, centre of mass, inertia about it.
#[derive(Clone, Copy, Debug)]
struct Inertial {
    mass: f64,
    com: [f64; 3],
    inertia: [[f64; 3]; 3],
}

fn inertial(link: Node, element: &str) -> Result<Option<Inertial>, UrdfError> {
    let Some(node) = child(link, "inertial") else { return Ok(None) };
    let frame = origin(node, element)?;
    let mass_node = child(node, "mass").ok_or_else(|| refuse(element, "<inertial> has no <mass>"))?;
    let [mass] = numbers::<1>(mass_node, "value", element, None)?;
    if mass < 0.0 {
        return Err(refuse(element, format!("mass {mass} is negative")));
    }
    let t = child(node, "inertia").ok_or_else(|| refuse(element, "<inertial> has no <inertia>"))?;
    let mut v = [0.0; 6];
    for (x, attr) in v.iter_mut().zip(["ixx", "ixy", "ixz", "iyy", "iyz", "izz"]) {
        [*x] = numbers::<1>(t, attr, element, None)?;
    }
    let local = [[v[0], v[1], v[2]], [v[1], v[3], v[4]], [v[2], v[4], v[5]]];
    if mass > 0.0 && !positive_definite(&local) {
        return Err(refuse(
            element,
            format!(
                "the inertia (ixx {} ixy {} ixz {} iyy {} iyz {} izz {}) is not positive definite: \
                 give the link a physical inertia tensor",
                v[0], v[1], v[2], v[3], v[4], v[5]
            ),
        ));
    }
    Ok(Some(Inertial { mass, com: frame.p, inertia: frame.rotate_tensor(&local) }))
}

/// Sylvester's criterion on a symmetric 3 × 3 matrix.
fn positive_definite(m: &[[f64; 3]; 3]) -> bool {
    let d2 = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    let d3 = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    m[0][0] > 0.0 && d2 > 0.0 && d3 > 0.0
}

/// Accumulates inertials (already in one body's frame) into one.
#[derive(Default)]
struct Composite {
    parts: Vec<Inertial>,
    links: Vec<String>,
}

impl Composite {
    fn total(&self) -> Inertial {
        let mass: f64 = self.parts.iter().map(|p| p.mass).sum();
        let mut com = [0.0; 3];
        if mass > 0.0 {
            for p in &self.parts {
                for (c, x) in com.iter_mut().zip(p.com) {
                    *c += p.mass * x / mass;
                }
            }
        }
        let mut inertia = [[0.0; 3]; 3];
        for p in &self.parts {
            let d = [p.com[0] - com[0], p.com[1] - com[1], p.com[2] - com[2]];
            let dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            for i in 0..3 {
                for j in 0..3 {
                    inertia[i][j] += p.inertia[i][j] + p.mass * (if i == j { dd } else { 0.0 } - d[i] * d[j]);
                }
            }
        }
        Inertial { mass, com, inertia }
    }
}

/// A joint of the file, as read.
struct JointNode<'a, 'i> {
    node: Node<'a, 'i>,
    name: String,
    kind: String,
    parent: String,
    child: String,
}

/// Reads a URDF document (`text`) into a rigid-body tree under `gravity` (m/s², along the
/// root's −z). Armature and damping are 0 ([`RigidBody::with_joint_terms`] sets them).
pub fn parse(text: &str, gravity: f64) -> Result<RigidBody, UrdfError> {
    let doc =
        roxmltree::Document::parse(text.trim_start_matches('\u{feff}')).map_err(|e| UrdfError::Xml(e.to_string()))?;
    let robot = doc.root_element();
    if !robot.has_tag_name("robot") {
        return Err(UrdfError::Xml(format!("the root element is <{}>, not <robot>", robot.tag_name().name())));
    }
    let name = robot.attribute("name").unwrap_or("robot").to_string();
    let mut links: Vec<(String, Node)> = Vec::new();
    for l in robot.children().filter(|c| c.has_tag_name("link")) {
        let n = l.attribute("name").ok_or_else(|| refuse("<link>", "has no name"))?.to_string();
        if links.iter().any(|(m, _)| *m == n) {
            return Err(refuse(format!("link {n:?}"), "is defined twice"));
        }
        links.push((n, l));
    }
    let mut joints: Vec<JointNode> = Vec::new();
    for j in robot.children().filter(|c| c.has_tag_name("joint")) {
        let jname = j.attribute("name").ok_or_else(|| refuse("<joint>", "has no name"))?.to_string();
        let element = format!("joint {jname:?}");
        let kind = j.attribute("type").ok_or_else(|| refuse(&element, "has no type"))?.to_string();
        match kind.as_str() {
            "revolute" | "continuous" | "fixed" => {}
            "prismatic" | "floating" | "planar" => {
                return Err(refuse(
                    &element,
                    format!("{kind} joints are not supported (only revolute, continuous and fixed): make it fixed"),
                ));
            }
            other => return Err(refuse(&element, format!("unknown joint type {other:?}"))),
        }
        if child(j, "mimic").is_some() {
            return Err(refuse(&element, "mimic joints are not supported: remove the <mimic> element or the joint"));
        }
        let link_of = |tag: &str| -> Result<String, UrdfError> {
            let l = child(j, tag)
                .and_then(|c| c.attribute("link"))
                .ok_or_else(|| refuse(&element, format!("has no <{tag} link=\"…\"/>")))?;
            if !links.iter().any(|(n, _)| n == l) {
                return Err(refuse(&element, format!("its {tag} link {l:?} is not defined")));
            }
            Ok(l.to_string())
        };
        let (parent, child_link) = (link_of("parent")?, link_of("child")?);
        if let Some(other) = joints.iter().find(|o| o.child == child_link) {
            return Err(refuse(
                &element,
                format!(
                    "link {child_link:?} is already the child of joint {:?}: a loop (URDF describes trees)",
                    other.name
                ),
            ));
        }
        joints.push(JointNode { node: j, name: jname, kind, parent, child: child_link });
    }
    let roots: Vec<&str> =
        links.iter().map(|(n, _)| n.as_str()).filter(|n| !joints.iter().any(|j| j.child == *n)).collect();
    let root = match roots.as_slice() {
        [r] => r.to_string(),
        [] => return Err(refuse(format!("robot {name:?}"), "has no root link: its joints form a loop")),
        many => {
            return Err(refuse(
                format!("robot {name:?}"),
                format!("has several root links ({}): connect them by joints into one tree", many.join(", ")),
            ));
        }
    };
    // Depth first from the root, joints in document order: parents before children, the
    // numbering MuJoCo and Pinocchio use for a serial chain.
    let mut bodies: Vec<Body> = Vec::new();
    let mut composites: Vec<Composite> = Vec::new();
    // (link, its body (None: the fixed root), the link frame in the body frame).
    let mut stack: Vec<(String, Option<usize>, Frame)> = vec![(root.clone(), None, Frame::IDENTITY)];
    let mut visited = 0;
    while let Some((link, body, frame)) = stack.pop() {
        visited += 1;
        let node = links.iter().find(|(n, _)| *n == link).map(|(_, n)| *n).expect("links are checked");
        let element = format!("link {link:?}");
        if let (Some(b), Some(inert)) = (body, inertial(node, &element)?) {
            composites[b].parts.push(Inertial {
                mass: inert.mass,
                com: frame.apply(inert.com),
                inertia: frame.rotate_tensor(&inert.inertia),
            });
        }
        if let Some(b) = body {
            composites[b].links.push(link.clone());
        }
        let children: Vec<&JointNode> = joints.iter().filter(|j| j.parent == link).collect();
        // Pushed in reverse so that the first joint of the file is visited first.
        for j in children.into_iter().rev() {
            let element = format!("joint {:?}", j.name);
            let at = frame.then(&origin(j.node, &element)?);
            if j.kind == "fixed" {
                stack.push((j.child.clone(), body, at));
                continue;
            }
            let axis_raw = child(j.node, "axis")
                .map(|a| numbers::<3>(a, "xyz", &element, None))
                .transpose()?
                .unwrap_or([1.0, 0.0, 0.0]);
            let norm = axis_raw.iter().map(|x| x * x).sum::<f64>().sqrt();
            if norm < 1e-9 {
                return Err(refuse(&element, "its axis is zero: give <axis xyz=\"…\"/> a direction"));
            }
            let limits = match (j.kind.as_str(), child(j.node, "limit")) {
                ("revolute", Some(l)) => {
                    let [lo] = numbers::<1>(l, "lower", &element, Some([0.0]))?;
                    let [hi] = numbers::<1>(l, "upper", &element, Some([0.0]))?;
                    Some((lo, hi))
                }
                ("revolute", None) => return Err(refuse(&element, "a revolute joint needs a <limit>")),
                _ => None,
            };
            let effort = child(j.node, "limit")
                .map(|l| numbers::<1>(l, "effort", &element, Some([0.0])))
                .transpose()?
                .map_or(0.0, |[e]| e);
            bodies.push(Body {
                name: j.name.clone(),
                parent: body,
                rotation: at.r,
                translation: at.p,
                axis: axis_raw.map(|x| x / norm),
                mass: 0.0,
                com: [0.0; 3],
                inertia: [[0.0; 3]; 3],
                armature: 0.0,
                damping: 0.0,
                limits,
                effort,
            });
            composites.push(Composite::default());
            stack.push((j.child.clone(), Some(bodies.len() - 1), Frame::IDENTITY));
        }
    }
    if visited < links.len() {
        return Err(refuse(format!("robot {name:?}"), "some links are not connected to the root (a loop of joints)"));
    }
    if bodies.is_empty() {
        return Err(refuse(format!("robot {name:?}"), "has no revolute or continuous joint: nothing moves"));
    }
    if bodies.len() > MAX_LINKS {
        return Err(refuse(
            format!("robot {name:?}"),
            format!("has {} moving joints, at most {MAX_LINKS} are supported: make the others fixed", bodies.len()),
        ));
    }
    for (b, c) in bodies.iter_mut().zip(&composites) {
        let total = c.total();
        let moved = c.links.join(", ");
        if total.mass <= 0.0 {
            return Err(refuse(
                format!("joint {:?}", b.name),
                format!("moves links with no mass ({moved}): give its child link an <inertial> with a positive mass"),
            ));
        }
        if !positive_definite(&total.inertia) {
            return Err(refuse(
                format!("joint {:?}", b.name),
                format!("the inertia of the links it moves ({moved}) is not positive definite"),
            ));
        }
        (b.mass, b.com, b.inertia) = (total.mass, total.com, total.inertia);
    }
    // Depth-first order already puts parents first; the stack visits each child branch in
    // turn, so indices grow along every path from the root.
    Ok(RigidBody::new(name, bodies, gravity))
}
