//! The JSON skeleton report (`"format": "kinsynth-skeleton"`), written from a [`Skeleton`]
//! and read back for `evaluate`.

use crate::error::{Error, Location, Result};
use crate::skeleton::{JointKind, Skeleton};
use nalgebra::{Point3, Vector3};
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
    /// Spherical: per frame `[x, y, z, w]` relative to the reference frame, in the parent's frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotations: Option<Vec<[f64; 4]>>,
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

/// Builds the report of `sk`.
pub fn build(sk: &Skeleton) -> Report {
    let topo = &sk.topology;
    let nf = sk.frame_count;
    let mut joint_pos: Vec<Vec<Option<[f64; 3]>>> = vec![Vec::with_capacity(nf); sk.joints.len()];
    let mut end_pos: Vec<Vec<Option<[f64; 3]>>> = vec![Vec::with_capacity(nf); sk.ends.len()];
    let mut reference = None;
    let mut nearest_solved = None;
    for f in 0..nf {
        match sk.segment_poses(f) {
            Some(poses) => {
                for (j, joint) in sk.joints.iter().enumerate() {
                    joint_pos[j].push(Some(arr(&(poses[joint.parent] * Point3::from(joint.center_in_parent)).coords)));
                }
                for (e, end) in sk.ends.iter().enumerate() {
                    end_pos[e].push(Some(arr(&(poses[end.segment] * Point3::from(end.point_in_segment)).coords)));
                }
                let d = f.abs_diff(sk.reference_frame);
                if nearest_solved.is_none_or(|(bd, _)| d < bd) {
                    nearest_solved = Some((d, f));
                }
                if f == sk.reference_frame {
                    reference = Some(poses);
                }
            }
            None => {
                joint_pos.iter_mut().for_each(|p| p.push(None));
                end_pos.iter_mut().for_each(|p| p.push(None));
            }
        }
    }
    let reference = reference
        .or_else(|| nearest_solved.and_then(|(_, f)| sk.segment_poses(f)))
        .unwrap_or_else(|| vec![nalgebra::Isometry3::identity(); topo.segments.len()]);
    let joints = sk
        .joints
        .iter()
        .enumerate()
        .zip(joint_pos)
        .map(|((j, joint), positions)| {
            let parent_ref = reference[joint.parent];
            let (axis_p, axis_c) = match &joint.kind {
                JointKind::Revolute { axis_in_parent, axis_in_child, .. } => {
                    (Some(*axis_in_parent), Some(*axis_in_child))
                }
                JointKind::Spherical | JointKind::Fixed { .. } => (None, None),
            };
            let revolute = axis_p.is_some();
            let spherical = matches!(joint.kind, JointKind::Spherical);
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
                center_reference: arr(&(parent_ref * Point3::from(joint.center_in_parent)).coords),
                axis_reference: axis_p.map(|a| arr(&(parent_ref.rotation * a))),
                residual_rms_m: joint.residual_rms_m,
                angles: revolute.then(|| (0..nf).map(|f| sk.angle_from_reference(j, f)).collect()),
                rotations: spherical.then(|| {
                    (0..nf)
                        .map(|f| {
                            let q = sk.rotation_from_reference(j, f);
                            [q.i, q.j, q.k, q.w]
                        })
                        .collect()
                }),
                positions,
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
        .zip(end_pos)
        .map(|(e, positions)| ReportEnd {
            segment: topo.segments[e.segment].clone(),
            chain: e.chain.clone(),
            point_in_segment: arr(&e.point_in_segment),
            positions,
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
    }
}

/// Writes `report` as JSON.
pub fn write(report: &Report, out: &mut dyn std::io::Write) -> std::io::Result<()> {
    super::finite::check_serialized(report, "skeleton report")?;
    serde_json::to_writer(&mut *out, report).map_err(std::io::Error::other)?;
    out.write_all(b"\n")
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
