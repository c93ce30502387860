//! The URDF loader's checks of what urdf-rs accepts silently or reports poorly: a raw-XML pass
//! before urdf-rs (empty files, a wrong root element, unexpanded xacro, truncated or malformed
//! XML with the parser's position, duplicate names, omitted elements and attributes), and a pass
//! over the numbers urdf-rs read (non-finite or absurdly large values).

use std::collections::HashMap;

use crate::{Error, Result};

/// The largest magnitude accepted for any number the loader reads: origins (m, rad), axes,
/// masses (kg), inertias (kg·m²), limits (rad, N·m, rad/s) and damping. Our choice, because a
/// million of any of these units is beyond any arm by orders of magnitude (a typo or a
/// placeholder for "unlimited"), while numbers of this size keep every product the dynamics form
/// (m·l² ≤ 1e18, the mass matrix, the Newton–Euler sums) finite and far from f64 overflow;
/// `1e300` would overflow to `inf` in the first mass matrix and print as `null`.
pub const MAX_URDF_MAGNITUDE: f64 = 1e6;

/// What urdf-rs cannot tell: which child elements and attributes a `<joint>` really has.
#[derive(Debug, Default, Clone, Copy)]
pub(super) struct RawJoint {
    pub has_axis: bool,
    pub has_limit: bool,
    pub has_lower: bool,
    pub has_upper: bool,
    pub has_mimic: bool,
}

fn urdf_error(path: &str, reason: impl Into<String>) -> Error {
    Error::Urdf {
        path: path.to_owned(),
        reason: reason.into(),
    }
}

/// 1-based line of byte offset `at` in `text`.
fn line_of(text: &str, at: usize) -> usize {
    text[..at.min(text.len())].matches('\n').count() + 1
}

/// The raw-XML pass: a readable reason for every input urdf-rs would reject cryptically (or
/// accept wrongly), then what each top-level `<joint>` contains.
///
/// # Errors
/// [`Error::Urdf`] for an empty file, malformed or truncated XML, a root other than `<robot>`
/// or an unexpanded xacro file; [`Error::DuplicateName`] for two links or joints of one name.
pub(super) fn raw_joints(text: &str, path: &str) -> Result<HashMap<String, RawJoint>> {
    if text.trim_start_matches('\u{feff}').trim().is_empty() {
        return Err(urdf_error(path, "empty file"));
    }
    check_xacro(text, path)?;
    let root = parse(text, path)?;
    if root.name != "robot" {
        return Err(urdf_error(
            path,
            format!("root element is <{}>, expected <robot>", root.name),
        ));
    }
    if root.get_children("link", None).next().is_none() {
        return Err(urdf_error(path, "<robot> has no <link> elements"));
    }
    for what in ["link", "joint"] {
        let mut seen = HashMap::new();
        for element in root.get_children(what, None) {
            let name = element.get_attribute("name", None).unwrap_or_default();
            if seen.insert(name, ()).is_some() {
                return Err(Error::DuplicateName {
                    what,
                    name: name.to_owned(),
                });
            }
        }
    }
    let mut out = HashMap::new();
    for joint in root.get_children("joint", None) {
        let name = joint.get_attribute("name", None).unwrap_or_default();
        let limit = joint.get_child("limit", None);
        let has_attribute = |a: &str| limit.is_some_and(|l| l.get_attribute(a, None).is_some());
        out.insert(
            name.to_owned(),
            RawJoint {
                has_axis: joint.get_child("axis", None).is_some(),
                has_limit: limit.is_some(),
                has_lower: has_attribute("lower"),
                has_upper: has_attribute("upper"),
                has_mimic: joint.get_child("mimic", None).is_some(),
            },
        );
    }
    Ok(out)
}

/// A xacro source (macros, properties, `${…}` expressions) is not URDF: say so rather than
/// report the missing joints it would expand to. A declared but unused xacro namespace (common
/// in expanded files) is fine.
fn check_xacro(text: &str, path: &str) -> Result<()> {
    let code = without_comments(text);
    let element = code.find("<xacro:");
    let expression = code.find("${");
    let Some(at) = [element, expression].into_iter().flatten().min() else {
        return Ok(());
    };
    let what: String = code[at..]
        .chars()
        .take_while(|c| !c.is_whitespace() && *c != '>' && *c != '"')
        .take(40)
        .collect();
    Err(urdf_error(
        path,
        format!(
            "looks like an unexpanded xacro file (`{what}` at line {}): run xacro first, \
             e.g. `xacro robot.urdf.xacro > robot.urdf`",
            line_of(&code, at)
        ),
    ))
}

/// `text` with every `<!-- … -->` comment blanked out (same byte offsets, so same lines).
fn without_comments(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(start) = rest.find("<!--") {
        out.push_str(&rest[..start]);
        let end = rest[start..]
            .find("-->")
            .map_or(rest.len(), |e| start + e + 3);
        out.extend(
            rest[start..end]
                .chars()
                .map(|c| if c == '\n' { '\n' } else { ' ' }),
        );
        rest = &rest[end..];
    }
    out.push_str(rest);
    out
}

/// Parses the document with the parser urdf-rs uses, reporting where it fails.
fn parse(text: &str, path: &str) -> Result<xml::Element> {
    let mut parser = xml::Parser::new();
    let mut builder = xml::ElementBuilder::new();
    parser.feed_str(text);
    // The open elements, to say which one a truncated file leaves unclosed.
    let mut open: Vec<String> = Vec::new();
    for event in parser {
        let event = event.map_err(|e| {
            urdf_error(
                path,
                format!(
                    "malformed XML at line {}, column {}: {}",
                    e.line, e.col, e.msg
                ),
            )
        })?;
        match &event {
            xml::Event::ElementStart(tag) => open.push(tag.name.clone()),
            xml::Event::ElementEnd(tag) => {
                if open.last() != Some(&tag.name) {
                    return Err(urdf_error(
                        path,
                        format!(
                            "malformed XML: </{}> closes <{}>",
                            tag.name,
                            open.last().map_or("nothing", String::as_str)
                        ),
                    ));
                }
                open.pop();
            }
            _ => {}
        }
        if let Some(done) = builder.handle_event(Ok(event)) {
            return done.map_err(|e| urdf_error(path, format!("malformed XML: {e}")));
        }
    }
    let lines = text.lines().count();
    Err(urdf_error(
        path,
        if open.is_empty() {
            "no XML element found (expected <robot>)".to_owned()
        } else {
            format!(
                "truncated XML: the file ends at line {lines} with <{}> still open",
                open.join("> > <")
            )
        },
    ))
}

/// `Err(reason)` unless every value is finite and at most [`MAX_URDF_MAGNITUDE`] in magnitude.
fn bounded(what: &str, values: &[f64]) -> std::result::Result<(), String> {
    match values
        .iter()
        .find(|x| !(x.is_finite() && x.abs() <= MAX_URDF_MAGNITUDE))
    {
        None => Ok(()),
        Some(x) if x.is_finite() => Err(format!(
            "{what} {values:?}: {x:?} is beyond the loader's bound of ±{MAX_URDF_MAGNITUDE:e}"
        )),
        Some(x) => Err(format!("{what} {values:?}: {x:?} is not finite")),
    }
}

/// The numbers urdf-rs read: every origin, axis, limit, damping and inertial value finite and
/// within [`MAX_URDF_MAGNITUDE`].
///
/// # Errors
/// [`Error::InvalidOrigin`], [`Error::InvalidAxis`], [`Error::InvalidLimit`] naming the joint;
/// [`Error::InvalidInertial`] naming the link.
pub(super) fn check_numbers(robot: &urdf_rs::Robot) -> Result<()> {
    for joint in &robot.joints {
        let name = || joint.name.clone();
        let origin = &joint.origin;
        bounded("xyz", &origin.xyz.0)
            .and_then(|()| bounded("rpy", &origin.rpy.0))
            .map_err(|reason| Error::InvalidOrigin {
                joint: name(),
                reason,
            })?;
        if bounded("axis", &joint.axis.xyz.0).is_err() {
            return Err(Error::InvalidAxis {
                joint: name(),
                axis: joint.axis.xyz.0,
            });
        }
        let l = &joint.limit;
        let mut limits = vec![("lower", l.lower), ("upper", l.upper)];
        limits.extend([("effort", l.effort), ("velocity", l.velocity)]);
        if let Some(d) = &joint.dynamics {
            limits.extend([("damping", d.damping), ("friction", d.friction)]);
        }
        for (what, value) in limits {
            bounded(what, &[value]).map_err(|reason| Error::InvalidLimit {
                joint: name(),
                reason,
            })?;
        }
    }
    for link in &robot.links {
        let i = &link.inertial;
        let inertia = [
            i.inertia.ixx,
            i.inertia.ixy,
            i.inertia.ixz,
            i.inertia.iyy,
            i.inertia.iyz,
            i.inertia.izz,
        ];
        bounded("mass", &[i.mass.value])
            .and_then(|()| bounded("inertia", &inertia))
            .and_then(|()| bounded("origin xyz", &i.origin.xyz.0))
            .and_then(|()| bounded("origin rpy", &i.origin.rpy.0))
            .map_err(|reason| Error::InvalidInertial {
                link: link.name.clone(),
                reason,
            })?;
        if i.mass.value < 0.0 {
            return Err(Error::InvalidInertial {
                link: link.name.clone(),
                reason: format!("mass {} is negative", i.mass.value),
            });
        }
    }
    Ok(())
}
