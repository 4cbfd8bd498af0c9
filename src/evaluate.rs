//! Comparison of a solved skeleton report against a truth file (from `generate`).

use crate::error::{Error, Location, Result};
use crate::export::report::Report;
use nalgebra::Vector3;
use serde::Serialize;
use std::path::Path;

/// How far one solved joint is from the truth.
#[derive(Debug, Clone, Serialize)]
pub struct JointError {
    pub name: String,
    #[serde(rename = "type")]
    pub kind: String,
    /// Distance between the solved and the true joint point, in the parent's frame (metres).
    pub centre_m: f64,
    /// Revolute: angle between the solved and true axis lines (radians, sign-free).
    pub axis_rad: Option<f64>,
    /// Revolute: distance of the true point from the solved axis line (metres).
    pub line_m: Option<f64>,
    /// RMS over the frames where both have a position, of the joint position error (metres).
    pub position_rms_m: f64,
    /// Free: RMS over the frames of the angle between the solved and the true rotation since
    /// the reference frame (radians). With `position_rms_m` it compares the joint's whole pose.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rotation_rms_rad: Option<f64>,
}

/// The whole comparison.
#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    pub joints: Vec<JointError>,
    /// RMS over all joints and frames of the joint position error (metres).
    pub position_rms_m: f64,
}

impl Evaluation {
    /// RMS over joints of the given figure, for the joints where it exists.
    pub fn rms(&self, pick: impl Fn(&JointError) -> Option<f64>) -> f64 {
        let v: Vec<f64> = self.joints.iter().filter_map(pick).collect();
        if v.is_empty() { 0.0 } else { (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt() }
    }

    /// RMS centre error of the spherical joints.
    pub fn spherical_centre_rms(&self) -> f64 {
        self.rms(|j| (j.kind == "spherical").then_some(j.centre_m))
    }

    /// RMS axis error of the revolute joints.
    pub fn axis_rms(&self) -> f64 {
        self.rms(|j| j.axis_rad)
    }

    /// RMS distance of the true points from the solved axis lines.
    pub fn line_rms(&self) -> f64 {
        self.rms(|j| j.line_m)
    }

    /// The table `kinsynth evaluate` prints.
    pub fn table(&self) -> String {
        let mut s = format!(
            "{:<20} {:<10} {:>10} {:>9} {:>8} {:>16}\n",
            "joint", "type", "centre_mm", "axis_deg", "line_mm", "position_rms_mm"
        );
        let opt = |v: Option<f64>, k: f64| v.map_or("-".to_string(), |x| format!("{:.3}", x * k));
        for j in &self.joints {
            s += &format!(
                "{:<20} {:<10} {:>10.3} {:>9} {:>8} {:>16.3}\n",
                j.name,
                j.kind,
                j.centre_m * 1e3,
                opt(j.axis_rad, 180.0 / std::f64::consts::PI),
                opt(j.line_m, 1e3),
                j.position_rms_m * 1e3
            );
        }
        s += &format!("position RMS over all frames: {:.3} mm\n", self.position_rms_m * 1e3);
        s
    }
}

fn v3(a: &[f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

/// Compares `report` with `truth`; `report_path` names the report in messages.
pub fn evaluate(truth: &Report, report: &Report, report_path: &Path) -> Result<Evaluation> {
    if truth.frame_count != report.frame_count {
        return Err(Error::input(
            report_path,
            Location::field("frame_count"),
            format!("is {}, the truth has {}", report.frame_count, truth.frame_count),
        ));
    }
    let mut joints = Vec::new();
    let (mut sum2, mut n) = (0.0, 0usize);
    for t in &truth.joints {
        let Some(r) = report.joints.iter().find(|r| r.name == t.name) else {
            return Err(Error::input(report_path, Location::joint(&t.name), "missing: the truth has this joint"));
        };
        let (tu, ru) = (v3(&t.center_in_parent), v3(&r.center_in_parent));
        let (axis_rad, line_m) = match (&t.axis_in_parent, &r.axis_in_parent) {
            (Some(ta), Some(ra)) => {
                let (ta, ra) = (v3(ta).normalize(), v3(ra).normalize());
                let c = ta.dot(&ra).abs().min(1.0);
                let d = tu - ru;
                (Some(c.acos()), Some((d - ra * d.dot(&ra)).norm()))
            }
            _ => (None, None),
        };
        let (mut j2, mut jn) = (0.0, 0usize);
        for (a, b) in t.positions.iter().zip(&r.positions) {
            if let (Some(a), Some(b)) = (a, b) {
                j2 += (v3(a) - v3(b)).norm_squared();
                jn += 1;
            }
        }
        sum2 += j2;
        n += jn;
        let rotation_rms_rad = match (&t.rotations, &r.rotations) {
            (Some(tr), Some(rr)) if t.kind == "free" && !tr.is_empty() => {
                let q = |c: &[f64; 4]| {
                    nalgebra::UnitQuaternion::new_normalize(nalgebra::Quaternion::new(c[3], c[0], c[1], c[2]))
                };
                let s: f64 = tr.iter().zip(rr).map(|(a, b)| q(a).angle_to(&q(b)).powi(2)).sum();
                Some((s / tr.len().min(rr.len()).max(1) as f64).sqrt())
            }
            _ => None,
        };
        joints.push(JointError {
            name: t.name.clone(),
            kind: t.kind.clone(),
            centre_m: (tu - ru).norm(),
            axis_rad,
            line_m,
            position_rms_m: if jn > 0 { (j2 / jn as f64).sqrt() } else { 0.0 },
            rotation_rms_rad,
        });
    }
    Ok(Evaluation { joints, position_rms_m: if n > 0 { (sum2 / n as f64).sqrt() } else { 0.0 } })
}
