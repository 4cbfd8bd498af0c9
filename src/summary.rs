//! The short account of a solve that `solve` prints on stderr: what was written, how well the
//! skeleton fits, and the warnings gathered by kind so that many read as a few lines.

use crate::skeleton::{Skeleton, Warning, WarningKind};
use crate::topology::JointType;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// The figures of one solve.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    pub frames: usize,
    pub segments: usize,
    pub joints: usize,
    pub revolute: usize,
    /// Joints that do not move (`--topology auto` finds them).
    pub fixed: usize,
    /// Joints with six degrees of freedom (a character's hips under a shared root, a prop).
    pub free: usize,
    /// Over all segments and frames, in metres.
    pub position_rms_m: f64,
    /// Over all segments and frames, in degrees.
    pub orientation_rms_deg: f64,
    /// The joint with the largest residual, and that residual's RMS in metres.
    pub worst_joint: Option<(String, f64)>,
    pub warnings: usize,
}

impl Summary {
    pub fn of(sk: &Skeleton) -> Summary {
        let (position_rms_m, orientation_rms_deg) = sk.overall_fit();
        let worst_joint = sk
            .joints
            .iter()
            .max_by(|a, b| a.residual_rms_m.total_cmp(&b.residual_rms_m))
            .map(|j| (j.name.clone(), j.residual_rms_m));
        Summary {
            frames: sk.frame_count,
            segments: sk.topology.segments.len(),
            joints: sk.joints.len(),
            revolute: sk.joints.iter().filter(|j| j.joint_type() == JointType::Revolute).count(),
            fixed: sk.joints.iter().filter(|j| j.joint_type() == JointType::Fixed).count(),
            free: sk.joints.iter().filter(|j| j.joint_type() == JointType::Free).count(),
            position_rms_m,
            orientation_rms_deg,
            worst_joint,
            warnings: sk.warnings.len(),
        }
    }

    /// The lines to print: the files, the fit, then the warnings grouped by kind.
    pub fn lines(&self, sk: &Skeleton, written: &[PathBuf]) -> Vec<String> {
        let mut out = Vec::new();
        if !written.is_empty() {
            let names: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
            out.push(format!("wrote {}", names.join(", ")));
        }
        let spherical = self.joints - self.revolute - self.fixed - self.free;
        let fixed = if self.fixed > 0 { format!(", {} fixed", self.fixed) } else { String::new() };
        let free = if self.free > 0 { format!(", {} free", self.free) } else { String::new() };
        out.push(format!(
            "solved {} of {}: {} ({} revolute, {} spherical{fixed}{free})",
            count(self.frames, "frame"),
            count(self.segments, "segment"),
            count(self.joints, "joint"),
            self.revolute,
            spherical
        ));
        let mut fit = format!(
            "fit: position RMS {:.2} mm, orientation RMS {:.2}°",
            self.position_rms_m * 1e3,
            self.orientation_rms_deg
        );
        if let Some((name, r)) = &self.worst_joint {
            fit.push_str(&format!("; worst joint {name} (residual RMS {:.2} mm)", r * 1e3));
        }
        out.push(fit);
        let grouped = group_warnings(&sk.warnings);
        if !grouped.is_empty() {
            out.push(format!("{}:", count(sk.warnings.len(), "warning")));
            out.extend(grouped.into_iter().map(|l| format!("  {l}")));
        }
        out
    }
}

/// `1 frame`, `3 frames`.
fn count(n: usize, word: &str) -> String {
    if n == 1 { format!("1 {word}") } else { format!("{n} {word}s") }
}

/// At most this many subjects are named in one grouped line.
const NAMED_IN_A_LINE: usize = 8;

/// Warnings of one kind in one line ("3 joints turn off their hinge axis: left_knee 3.4°, …");
/// a kind with a single warning keeps its whole sentence.
pub fn group_warnings(warnings: &[Warning]) -> Vec<String> {
    let mut by_kind: BTreeMap<WarningKind, Vec<&Warning>> = BTreeMap::new();
    for w in warnings {
        by_kind.entry(w.kind).or_default().push(w);
    }
    let mut out = Vec::new();
    for (kind, ws) in by_kind {
        let heading = match kind {
            WarningKind::Still => "joints never moved and sit at their child segment's origin",
            WarningKind::TooFewFrames => "joints have too few frames to fit and sit at their child segment's origin",
            WarningKind::OffHinge => "joints turn off their hinge axis",
            WarningKind::LooseCentre => "joint centres are poorly determined",
            WarningKind::LooseAxis => "hinge axes are poorly determined",
            WarningKind::Outliers => "segments have samples left out as outliers",
            WarningKind::Gaps => "segments were not measured in some frames (filled)",
            WarningKind::PartGaps => "parts of the skeleton were not measured in some frames (interpolated)",
            WarningKind::Unsolved | WarningKind::Other => "",
        };
        if ws.len() == 1 || heading.is_empty() {
            out.extend(ws.iter().map(|w| w.text.clone()));
            continue;
        }
        let mut named: Vec<String> = ws
            .iter()
            .take(NAMED_IN_A_LINE)
            .map(|w| if w.figure.is_empty() { w.subject.clone() } else { format!("{} {}", w.subject, w.figure) })
            .collect();
        if ws.len() > NAMED_IN_A_LINE {
            named.push(format!("and {} more", ws.len() - NAMED_IN_A_LINE));
        }
        out.push(format!("{} {heading}: {}", ws.len(), named.join(", ")));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn off(joint: &str, deg: f64) -> Warning {
        Warning::new(WarningKind::OffHinge, joint, format!("{deg:.1}°"), format!("{joint}: the capture also turns"))
    }

    #[test]
    fn warnings_of_a_kind_share_a_line() {
        let ws = vec![
            off("left_knee", 3.4),
            Warning::new(
                WarningKind::Gaps,
                "left_hand",
                "12 frames",
                "left_hand: not measured in 12 frames (3–14); filled",
            ),
            off("right_knee", 3.3),
            off("left_ankle", 3.5),
        ];
        let lines = group_warnings(&ws);
        assert_eq!(
            lines,
            vec![
                "3 joints turn off their hinge axis: left_knee 3.4°, right_knee 3.3°, left_ankle 3.5°".to_owned(),
                "left_hand: not measured in 12 frames (3–14); filled".to_owned(),
            ]
        );
    }

    /// Regression: a part interpolated beyond a free joint was counted among the segments not
    /// measured, by its joint's name ("7 segments were not measured …: base …, prop 20 frames").
    #[test]
    fn parts_interpolated_beyond_free_joints_have_a_line_of_their_own() {
        let gap = |kind, subject: &str| Warning::new(kind, subject, "20 frames", format!("{subject}: …"));
        let ws = vec![
            gap(WarningKind::Gaps, "left_hand"),
            gap(WarningKind::PartGaps, "prop"),
            gap(WarningKind::Gaps, "right_hand"),
            gap(WarningKind::PartGaps, "ball"),
        ];
        assert_eq!(
            group_warnings(&ws),
            vec![
                "2 segments were not measured in some frames (filled): left_hand 20 frames, right_hand 20 frames",
                "2 parts of the skeleton were not measured in some frames (interpolated): prop 20 frames, ball 20 frames",
            ]
        );
    }

    #[test]
    fn a_long_group_names_the_first_few() {
        let ws: Vec<Warning> = (0..11).map(|i| off(&format!("j{i}"), 4.0)).collect();
        let lines = group_warnings(&ws);
        assert_eq!(lines.len(), 1);
        assert!(lines[0].starts_with("11 joints turn off their hinge axis: j0 4.0°,"), "{}", lines[0]);
        assert!(lines[0].ends_with("j7 4.0°, and 3 more"), "{}", lines[0]);
    }
}
