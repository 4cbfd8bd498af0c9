//! The JSON skeleton report (`"format": "kinsynth-skeleton"`), written from a [`Skeleton`]
//! and read back for `evaluate`.

use crate::error::{Error, Location, Result};
use crate::skeleton::{JointKind, Skeleton};
use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Report {
    pub format: String,
    pub version: u32,
    pub units: String,
    pub up: String,
    pub frame_rate: f64,
    pub frame_count: usize,
    pub reference_frame: usize,
    pub root: String,
    pub joints: Vec<ReportJoint>,
    pub ends: Vec<ReportEnd>,
    pub chains: Vec<ReportChain>,
    pub fit: ReportFit,
    pub warnings: Vec<String>,
    /// What reading the input established (a BVH's units and joint mapping, say).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub notes: Vec<String>,
    /// For a humanoid capture, the segment playing each `human-pelvis` segment.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub roles: BTreeMap<String, String>,
    /// For several characters in one capture, in file order: each one's first segment and
    /// roles (`roles` repeats the first one's).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub characters: Vec<ReportCharacter>,
}

/// One of several characters: the segment it starts at and the segment playing each
/// `human-pelvis` segment.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
pub struct ReportCharacter {
    pub root: String,
    pub roles: BTreeMap<String, String>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ReportJoint {
    pub name: String,
    #[serde(rename = "type")]
    pub kind: String,
    pub parent: String,
    pub child: String,
    pub chain: String,
    pub center_in_parent: [f64; 3],
    pub center_in_child: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis_in_parent: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis_in_child: Option<[f64; 3]>,
    pub center_reference: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub axis_reference: Option<[f64; 3]>,
    pub residual_rms_m: f64,
    /// Revolute: per frame, radians from the reference frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angles: Option<Vec<f64>>,
    /// Spherical and free: per frame `[x, y, z, w]` relative to the reference frame, in the
    /// parent's frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotations: Option<Vec<[f64; 4]>>,
    /// Free: per frame, in metres in the parent's frame, where the joint point (the child's
    /// origin) is from where it was at the reference frame (`center_in_parent`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub translations: Option<Vec<[f64; 3]>>,
    pub positions: Vec<Option<[f64; 3]>>,
    /// The child segment's name in the input where kinsynth had to change it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source_name: Option<String>,
    /// Where the type was synthesized from the motion (`--topology auto`): the RMS rotation
    /// from the mean (degrees; at most the tolerance makes it fixed), the RMS rotation off the
    /// best hinge axis (degrees; at most the tolerance makes it revolute) and the tolerance.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation_rms_deg: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub off_axis_rms_deg: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hinge_tolerance_deg: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ReportEnd {
    pub segment: String,
    pub chain: String,
    pub point_in_segment: [f64; 3],
    pub positions: Vec<Option<[f64; 3]>>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ReportChain {
    pub name: String,
    pub joints: Vec<String>,
    pub end: String,
    pub links: Vec<ReportLink>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ReportLink {
    pub from: String,
    pub to: String,
    pub length: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub common_normal: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub twist_deg: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<f64>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct ReportFit {
    pub position_rms_m: f64,
    pub orientation_rms_deg: f64,
    pub segments: BTreeMap<String, ReportSegmentFit>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct ReportSegmentFit {
    pub position_rms_m: f64,
    pub orientation_rms_deg: f64,
    /// Samples left out of the fit as outliers.
    #[serde(default)]
    pub outliers: usize,
}

fn arr(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// Denavit–Hartenberg parameters between two axis lines (point, unit direction) in one frame:
/// the common normal length `a`, the twist from the first axis to the second about the
/// common normal (degrees), and the offset `d`: along the second axis, from the foot of the
/// common normal to the second point.
pub fn dh_parameters(p1: &Vector3<f64>, a1: &Vector3<f64>, p2: &Vector3<f64>, a2: &Vector3<f64>) -> (f64, f64, f64) {
    let w = p2 - p1;
    let cross = a1.cross(a2);
    let sin = cross.norm();
    if sin < 1e-9 {
        let perp = w - a1 * w.dot(a1);
        let twist = if a1.dot(a2) >= 0.0 { 0.0 } else { 180.0 };
        return (perp.norm(), twist, w.dot(a2));
    }
    // Closest points p1 + t1 a1 and p2 + t2 a2.
    let b = a1.dot(a2);
    let (d1, d2) = (a1.dot(&w), a2.dot(&w));
    let den = 1.0 - b * b;
    let t1 = (d1 - b * d2) / den;
    let t2 = (b * d1 - d2) / den;
    let f1 = p1 + a1 * t1;
    let f2 = p2 + a2 * t2;
    let normal = f2 - f1;
    let a = normal.norm();
    let n_hat = if a > 1e-12 { normal / a } else { cross / sin };
    let twist = cross.dot(&n_hat).atan2(a1.dot(a2)).to_degrees();
    (a, twist, (p2 - f2).dot(a2))
}

/// The frame whose segment poses place the report's reference points: the reference frame,
/// or the solved frame nearest it (the earlier on a tie); `None` when no frame was solved.
fn placing_frame(sk: &Skeleton) -> Option<usize> {
    let solved = |f: usize| sk.root_poses.get(f).is_some_and(Option::is_some);
    let r = sk.reference_frame;
    (0..sk.frame_count.max(r + 1)).find_map(|d| {
        let before = r.checked_sub(d).filter(|&f| solved(f));
        before.or_else(|| Some(r + d).filter(|&f| solved(f)))
    })
}

/// Per segment, the joint whose child it is (topology order of the skeleton's joints).
fn joints_into(sk: &Skeleton) -> Vec<Option<usize>> {
    let mut into = vec![None; sk.topology.segments.len()];
    for (j, joint) in sk.joints.iter().enumerate() {
        into[joint.child] = Some(j);
    }
    into
}

/// The world pose of segment `seg` at `frame`, by forward kinematics along its joints from
/// the root (the same products, in the same order, as [`Skeleton::segment_poses`]).
/// Iterative: a chain thousands of joints deep must not overflow the stack of the thread
/// writing it.
fn segment_pose(sk: &Skeleton, into: &[Option<usize>], seg: usize, frame: usize) -> Option<Isometry3<f64>> {
    // The joints up to the root, the nearest first: the first 32 in place, any beyond on the heap.
    let (mut near, mut n, mut far) = ([0usize; 32], 0, Vec::new());
    let mut s = seg;
    while let Some(j) = into[s] {
        if n < near.len() {
            near[n] = j;
            n += 1;
        } else {
            far.push(j);
        }
        s = sk.joints[j].parent;
    }
    let mut pose = sk.root_poses[frame]?;
    for &j in far.iter().rev().chain(near[..n].iter().rev()) {
        pose *= sk.joints[j].relative_pose(frame);
    }
    Some(pose)
}

/// Joint `j`'s world position at `frame` (`None` where the frame is unsolved).
fn joint_position(sk: &Skeleton, into: &[Option<usize>], j: usize, frame: usize) -> Option<[f64; 3]> {
    let joint = &sk.joints[j];
    segment_pose(sk, into, joint.parent, frame).map(|p| arr(&(p * Point3::from(joint.point_in_parent(frame))).coords))
}

/// End `e`'s world position at `frame` (`None` where the frame is unsolved).
fn end_position(sk: &Skeleton, into: &[Option<usize>], e: usize, frame: usize) -> Option<[f64; 3]> {
    let end = &sk.ends[e];
    segment_pose(sk, into, end.segment, frame).map(|p| arr(&(p * Point3::from(end.point_in_segment)).coords))
}

/// `[x, y, z, w]` of joint `j`'s rotation at `frame` relative to the reference frame.
fn rotation_coords(sk: &Skeleton, j: usize, frame: usize) -> [f64; 4] {
    let q = sk.rotation_from_reference(j, frame);
    [q.i, q.j, q.k, q.w]
}

/// Builds the report of `sk`.
pub fn build(sk: &Skeleton) -> Report {
    let mut report = build_frameless(sk);
    let into = joints_into(sk);
    let nf = sk.frame_count;
    for (j, rj) in report.joints.iter_mut().enumerate() {
        rj.positions = (0..nf).map(|f| joint_position(sk, &into, j, f)).collect();
        if let Some(angles) = &mut rj.angles {
            *angles = (0..nf).map(|f| sk.angle_from_reference(j, f)).collect();
        }
        if let Some(rotations) = &mut rj.rotations {
            *rotations = (0..nf).map(|f| rotation_coords(sk, j, f)).collect();
        }
        if let Some(translations) = &mut rj.translations {
            *translations = (0..nf).map(|f| arr(&sk.translation_from_reference(j, f))).collect();
        }
    }
    for (e, re) in report.ends.iter_mut().enumerate() {
        re.positions = (0..nf).map(|f| end_position(sk, &into, e, f)).collect();
    }
    report
}

/// The report of `sk` with every per-frame list empty (`angles` and `rotations` present but
/// empty where the joint has them).
fn build_frameless(sk: &Skeleton) -> Report {
    let topo = &sk.topology;
    let nf = sk.frame_count;
    let placing = placing_frame(sk);
    let reference = placing
        .and_then(|f| sk.segment_poses(f))
        .unwrap_or_else(|| vec![nalgebra::Isometry3::identity(); topo.segments.len()]);
    let joints = sk
        .joints
        .iter()
        .map(|joint| {
            let parent_ref = reference[joint.parent];
            let (axis_p, axis_c) = match &joint.kind {
                JointKind::Revolute { axis_in_parent, axis_in_child, .. } => {
                    (Some(*axis_in_parent), Some(*axis_in_child))
                }
                JointKind::Spherical | JointKind::Fixed { .. } | JointKind::Free => (None, None),
            };
            let revolute = axis_p.is_some();
            let free = matches!(joint.kind, JointKind::Free);
            let spherical = matches!(joint.kind, JointKind::Spherical);
            let point_in_parent = joint.point_in_parent(placing.unwrap_or(sk.reference_frame));
            let choice = joint.type_choice;
            ReportJoint {
                name: joint.name.clone(),
                kind: joint.joint_type().name().into(),
                parent: topo.segments[joint.parent].clone(),
                child: topo.segments[joint.child].clone(),
                chain: joint.chain.clone(),
                center_in_parent: arr(&joint.center_in_parent),
                center_in_child: arr(&joint.center_in_child),
                axis_in_parent: axis_p.as_ref().map(arr),
                axis_in_child: axis_c.as_ref().map(arr),
                center_reference: arr(&(parent_ref * Point3::from(point_in_parent)).coords),
                axis_reference: axis_p.map(|a| arr(&(parent_ref.rotation * a))),
                residual_rms_m: joint.residual_rms_m,
                angles: revolute.then(Vec::new),
                rotations: (spherical || free).then(Vec::new),
                translations: free.then(Vec::new),
                positions: Vec::new(),
                source_name: sk.source_names.get(&topo.segments[joint.child]).cloned(),
                rotation_rms_deg: choice.map(|c| c.rotation_rms_deg),
                off_axis_rms_deg: choice.map(|c| c.off_axis_rms_deg),
                hinge_tolerance_deg: choice.map(|c| c.tolerance_deg),
            }
        })
        .collect();
    let ends = sk
        .ends
        .iter()
        .map(|e| ReportEnd {
            segment: topo.segments[e.segment].clone(),
            chain: e.chain.clone(),
            point_in_segment: arr(&e.point_in_segment),
            positions: Vec::new(),
        })
        .collect();
    let chains = topo
        .chains
        .iter()
        .map(|c| {
            let mut links = Vec::new();
            for pair in c.joints.windows(2) {
                let (j1, j2) = (&sk.joints[pair[0]], &sk.joints[pair[1]]);
                let (p1, p2) = (j1.center_in_child, j2.center_in_parent);
                let mut link = ReportLink {
                    from: j1.name.clone(),
                    to: j2.name.clone(),
                    length: (p2 - p1).norm(),
                    common_normal: None,
                    twist_deg: None,
                    offset: None,
                };
                if let (JointKind::Revolute { axis_in_child: a1, .. }, JointKind::Revolute { axis_in_parent: a2, .. }) =
                    (&j1.kind, &j2.kind)
                {
                    let (a, twist, d) = dh_parameters(&p1, a1, &p2, a2);
                    link.common_normal = Some(a);
                    link.twist_deg = Some(twist);
                    link.offset = Some(d);
                }
                links.push(link);
            }
            let last = &sk.joints[*c.joints.last().expect("a chain has joints")];
            links.push(ReportLink {
                from: last.name.clone(),
                to: topo.segments[c.end_segment].clone(),
                length: (topo.end_points[c.end_segment] - last.center_in_child).norm(),
                common_normal: None,
                twist_deg: None,
                offset: None,
            });
            ReportChain {
                name: c.name.clone(),
                joints: c.joints.iter().map(|&j| sk.joints[j].name.clone()).collect(),
                end: topo.segments[c.end_segment].clone(),
                links,
            }
        })
        .collect();
    let mut fit = ReportFit::default();
    (fit.position_rms_m, fit.orientation_rms_deg) = sk.overall_fit();
    for (s, f) in sk.segment_fit.iter().enumerate() {
        fit.segments.insert(
            topo.segments[s].clone(),
            ReportSegmentFit {
                position_rms_m: f.position_rms_m,
                orientation_rms_deg: f.orientation_rms_deg,
                outliers: f.outliers,
            },
        );
    }
    Report {
        format: "kinsynth-skeleton".into(),
        version: 1,
        units: "m".into(),
        up: "y".into(),
        frame_rate: sk.frame_rate,
        frame_count: nf,
        reference_frame: sk.reference_frame,
        root: topo.segments[0].clone(),
        joints,
        ends,
        chains,
        fit,
        warnings: sk.warnings.iter().map(|w| w.text.clone()).collect(),
        notes: sk.notes.clone(),
        roles: sk.roles.clone(),
        characters: sk
            .characters
            .iter()
            .map(|c| ReportCharacter { root: c.root.clone(), roles: c.roles.clone() })
            .collect(),
    }
}

/// Writes `report` as JSON.
pub fn write(report: &Report, out: &mut dyn std::io::Write) -> std::io::Result<()> {
    super::finite::check_serialized(report, "skeleton report")?;
    serde_json::to_writer(&mut *out, report).map_err(std::io::Error::other)?;
    out.write_all(b"\n")
}

/// Writes the report of `sk` as JSON: the same bytes as `write(&build(sk), out)`, without
/// holding its per-frame lists. Each list is formatted when it is reached, in parallel chunks
/// of frames written in order.
pub fn write_skeleton(sk: &Skeleton, out: &mut dyn std::io::Write) -> std::io::Result<()> {
    let r = build_frameless(sk);
    super::finite::check_serialized(&r, "skeleton report")?;
    let into = joints_into(sk);
    let nf = sk.frame_count;
    let mut o = JsonObject::start(out)?;
    o.field("format", &r.format)?;
    o.field("version", &r.version)?;
    o.field("units", &r.units)?;
    o.field("up", &r.up)?;
    o.field("frame_rate", &r.frame_rate)?;
    o.field("frame_count", &r.frame_count)?;
    o.field("reference_frame", &r.reference_frame)?;
    o.field("root", &r.root)?;
    o.key("joints")?;
    o.out.write_all(b"[")?;
    for (j, rj) in r.joints.iter().enumerate() {
        if j > 0 {
            o.out.write_all(b",")?;
        }
        let mut jo = JsonObject::start(&mut *o.out)?;
        jo.field("name", &rj.name)?;
        jo.field("type", &rj.kind)?;
        jo.field("parent", &rj.parent)?;
        jo.field("child", &rj.child)?;
        jo.field("chain", &rj.chain)?;
        jo.field("center_in_parent", &rj.center_in_parent)?;
        jo.field("center_in_child", &rj.center_in_child)?;
        jo.optional("axis_in_parent", &rj.axis_in_parent)?;
        jo.optional("axis_in_child", &rj.axis_in_child)?;
        jo.field("center_reference", &rj.center_reference)?;
        jo.optional("axis_reference", &rj.axis_reference)?;
        jo.field("residual_rms_m", &rj.residual_rms_m)?;
        if rj.angles.is_some() {
            jo.key("angles")?;
            frame_list(jo.out, nf, |f| sk.angle_from_reference(j, f))?;
        }
        if rj.rotations.is_some() {
            jo.key("rotations")?;
            frame_list(jo.out, nf, |f| rotation_coords(sk, j, f))?;
        }
        if rj.translations.is_some() {
            jo.key("translations")?;
            frame_list(jo.out, nf, |f| arr(&sk.translation_from_reference(j, f)))?;
        }
        jo.key("positions")?;
        frame_list(jo.out, nf, |f| joint_position(sk, &into, j, f))?;
        jo.optional("source_name", &rj.source_name)?;
        jo.optional("rotation_rms_deg", &rj.rotation_rms_deg)?;
        jo.optional("off_axis_rms_deg", &rj.off_axis_rms_deg)?;
        jo.optional("hinge_tolerance_deg", &rj.hinge_tolerance_deg)?;
        jo.end()?;
    }
    o.out.write_all(b"]")?;
    o.key("ends")?;
    o.out.write_all(b"[")?;
    for (e, re) in r.ends.iter().enumerate() {
        if e > 0 {
            o.out.write_all(b",")?;
        }
        let mut eo = JsonObject::start(&mut *o.out)?;
        eo.field("segment", &re.segment)?;
        eo.field("chain", &re.chain)?;
        eo.field("point_in_segment", &re.point_in_segment)?;
        eo.key("positions")?;
        frame_list(eo.out, nf, |f| end_position(sk, &into, e, f))?;
        eo.end()?;
    }
    o.out.write_all(b"]")?;
    o.field("chains", &r.chains)?;
    o.field("fit", &r.fit)?;
    o.field("warnings", &r.warnings)?;
    if !r.notes.is_empty() {
        o.field("notes", &r.notes)?;
    }
    if !r.roles.is_empty() {
        o.field("roles", &r.roles)?;
    }
    if !r.characters.is_empty() {
        o.field("characters", &r.characters)?;
    }
    o.out.write_all(b"}\n")
}

/// A JSON object being written field by field, as serde_json's compact writer does.
struct JsonObject<'w> {
    out: &'w mut dyn std::io::Write,
    first: bool,
}

impl<'w> JsonObject<'w> {
    fn start(out: &'w mut dyn std::io::Write) -> std::io::Result<Self> {
        out.write_all(b"{")?;
        Ok(JsonObject { out, first: true })
    }

    /// Writes `"name":` (names are plain identifiers: nothing to escape).
    fn key(&mut self, name: &str) -> std::io::Result<()> {
        if !self.first {
            self.out.write_all(b",")?;
        }
        self.first = false;
        write!(self.out, "\"{name}\":")
    }

    fn field<T: Serialize + ?Sized>(&mut self, name: &str, value: &T) -> std::io::Result<()> {
        self.key(name)?;
        serde_json::to_writer(&mut *self.out, value).map_err(std::io::Error::other)
    }

    /// A field left out when `None` (`skip_serializing_if = "Option::is_none"`).
    fn optional<T: Serialize>(&mut self, name: &str, value: &Option<T>) -> std::io::Result<()> {
        match value {
            Some(v) => self.field(name, v),
            None => Ok(()),
        }
    }

    fn end(self) -> std::io::Result<()> {
        self.out.write_all(b"}")
    }
}

/// Writes `[item(0),item(1),…]` over `frames` frames, formatting chunks of frames in
/// parallel; fails rather than write a non-finite number.
fn frame_list<T: Serialize>(
    out: &mut dyn std::io::Write,
    frames: usize,
    item: impl Fn(usize) -> T + Sync,
) -> std::io::Result<()> {
    out.write_all(b"[")?;
    let chunk = super::FRAME_CHUNK;
    super::write_chunks(out, frames.div_ceil(chunk), |c, buf| {
        for f in c * chunk..((c + 1) * chunk).min(frames) {
            if f > 0 {
                buf.push(b',');
            }
            let value = item(f);
            super::finite::check_serialized(&value, "skeleton report")?;
            serde_json::to_writer(&mut *buf, &value).map_err(std::io::Error::other)?;
        }
        Ok(())
    })?;
    out.write_all(b"]")
}

/// Reads a skeleton report (or a truth file).
pub fn read(path: &Path) -> Result<Report> {
    let bytes = std::fs::read(path).map_err(|source| Error::Read { path: path.to_owned(), source })?;
    let report: Report = serde_json::from_slice(&bytes).map_err(|e| {
        Error::input(path, Location::default().with_line(e.line()), format!("not a kinsynth skeleton report: {e}"))
    })?;
    if report.format != "kinsynth-skeleton" {
        return Err(Error::input(
            path,
            Location::field("format"),
            format!("is \"{}\", expected \"kinsynth-skeleton\"", report.format),
        ));
    }
    if report.version != 1 {
        return Err(Error::input(
            path,
            Location::field("version"),
            format!("is {}, this kinsynth reads version 1", report.version),
        ));
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::SolvedJoint;
    use crate::topology::Topology;
    use nalgebra::UnitQuaternion;

    /// A chain 20 000 joints deep (a user's BVH nested so): its last segment's pose is found on
    /// a thread of 256 KiB of stack, and it is the one `Skeleton::segment_poses` gives.
    #[test]
    fn a_deep_chain_is_posed_without_recursion() {
        let depth = 20_000;
        let turn = UnitQuaternion::from_euler_angles(1e-4, 2e-4, -3e-4);
        let joints: Vec<SolvedJoint> = (0..depth)
            .map(|j| SolvedJoint {
                name: format!("j{j}"),
                parent: j,
                child: j + 1,
                chain: "c".into(),
                kind: JointKind::Fixed { rotation: turn },
                center_in_parent: Vector3::new(0.0, 0.01, 0.0),
                center_in_child: Vector3::zeros(),
                residual_rms_m: 0.0,
                relative_rotations: Vec::new(),
                relative_translations: Vec::new(),
                hinge_angles: Vec::new(),
                type_choice: None,
            })
            .collect();
        let topology = Topology { segments: (0..=depth).map(|s| format!("s{s}")).collect(), ..Default::default() };
        let sk = Skeleton {
            topology,
            frame_rate: 30.0,
            frame_count: 1,
            reference_frame: 0,
            joints,
            ends: Vec::new(),
            root_poses: vec![Some(Isometry3::translation(1.0, 2.0, 3.0))],
            segment_fit: Vec::new(),
            warnings: Vec::new(),
            notes: Vec::new(),
            roles: Default::default(),
            characters: Vec::new(),
            source_names: Default::default(),
            diagnostics: Default::default(),
        };
        let expected = sk.segment_poses(0).expect("solved")[depth];
        let got = std::thread::Builder::new()
            .stack_size(256 * 1024)
            .spawn(move || segment_pose(&sk, &joints_into(&sk), depth, 0))
            .expect("a thread")
            .join()
            .expect("posed");
        assert_eq!(got, Some(expected));
    }
}
