//! Point trajectories: labelled 3D points per frame, as TRC, CSV and C3D files carry optical
//! markers and markerless keypoints. The readers ([`trc`](super::trc),
//! [`points_csv`](super::points_csv), [`c3d`](super::c3d)) fill a [`Points`]; [`orient`]
//! then brings it to metres and Y-up where the file did not say.

use crate::error::{Error, Location, Result};
use nalgebra::Vector3;
use std::path::{Path, PathBuf};

/// Coordinates beyond this (metres) are errors (SPEC: a capture far from the origin up to 1e6 m
/// still solves).
pub const MAX_COORDINATE_M: f64 = 1e6;

/// Labelled point trajectories.
#[derive(Debug, Clone)]
pub struct Points {
    /// The file, for messages.
    pub source: PathBuf,
    /// One label per point, as in the file.
    pub labels: Vec<String>,
    /// Per point, per frame: the position (metres and Y-up once [`orient`]ed; the file's own
    /// units and axes before), `None` where the point was not seen.
    pub positions: Vec<Vec<Option<Vector3<f64>>>>,
    /// Frames per second.
    pub frame_rate: f64,
    /// Number of frames; every point holds exactly this many entries.
    pub frames: usize,
    /// Metres per file unit when the file says its units.
    pub units: Option<(f64, String)>,
    /// The file's coordinates are already Y-up (the file or its format says so).
    pub y_up: Option<bool>,
    /// What reading the file decided, for `note:` lines.
    pub notes: Vec<String>,
}

/// The kind of point file, from its extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PointFormat {
    Trc,
    Csv,
}

/// Reads a TRC or CSV point file. `fps` is the frame rate for a CSV without a time column.
pub fn read(path: &Path, format: PointFormat, fps: Option<f64>) -> Result<Points> {
    let bytes = std::fs::read(path).map_err(|source| Error::Read { path: path.to_owned(), source })?;
    let text = String::from_utf8_lossy(&bytes);
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    match format {
        PointFormat::Trc => super::trc::parse(path, text),
        PointFormat::Csv => super::points_csv::parse(path, text, fps),
    }
}

/// One cell of a point file: `None` for a missing value (empty, `NaN`), an error naming the
/// place for text that is not a number or a number that is not allowed.
pub(crate) fn cell(path: &Path, line: usize, field: &str, text: &str) -> Result<Option<f64>> {
    let t = text.trim();
    if t.is_empty() || t.eq_ignore_ascii_case("nan") || t.eq_ignore_ascii_case("-nan") {
        return Ok(None);
    }
    let v: f64 = t.parse().map_err(|_| {
        Error::input(path, Location::field(field).with_line(line), format!("\"{}\" is not a number", clip(t)))
    })?;
    if !v.is_finite() {
        return Err(Error::input(path, Location::field(field).with_line(line), format!("{t} is not a finite number")));
    }
    Ok(Some(v))
}

/// A point from three cells; missing when any cell is missing or all three are exactly zero
/// (how several exporters mark a point they did not see).
pub(crate) fn point(x: Option<f64>, y: Option<f64>, z: Option<f64>) -> Option<Vector3<f64>> {
    let (x, y, z) = (x?, y?, z?);
    if x == 0.0 && y == 0.0 && z == 0.0 { None } else { Some(Vector3::new(x, y, z)) }
}

/// Quoted input text cut to about 80 characters with control bytes escaped.
pub(crate) fn clip(s: &str) -> String {
    let mut out: String = s.chars().take(80).flat_map(char::escape_default).collect();
    if s.chars().count() > 80 {
        out.push('…');
    }
    out
}

/// Which way is up and how long a unit is, judged from the points where the file did not say:
/// `upper` and `lower` are the points on the upper and the lower body (from the point set).
/// Returns the notes that say what was decided.
pub fn orient(points: &mut Points, upper: &[usize], lower: &[usize]) -> Result<()> {
    // Up: the mean direction from the lower-body points to the upper-body points.
    let mut up = Vector3::zeros();
    let mut heights = Vec::new();
    for f in 0..points.frames {
        let mean = |ids: &[usize]| -> Option<Vector3<f64>> {
            let v: Vec<Vector3<f64>> = ids.iter().filter_map(|&i| points.positions[i][f]).collect();
            (!v.is_empty()).then(|| v.iter().sum::<Vector3<f64>>() / v.len() as f64)
        };
        if let (Some(a), Some(b)) = (mean(upper), mean(lower)) {
            up += a - b;
        }
    }
    let axis = (0..3).max_by(|&a, &b| up[a].abs().total_cmp(&up[b].abs())).unwrap_or(1);
    let sign = if up[axis] < 0.0 { -1.0 } else { 1.0 };
    // A reader that knew both (a C3D's) has said them in its own notes.
    let said = points.units.is_some() && points.y_up == Some(true);
    let y_up = points.y_up.unwrap_or(false);
    type Turn = (fn(Vector3<f64>) -> Vector3<f64>, &'static str);
    let turn: Option<Turn> = if y_up || up == Vector3::zeros() {
        None
    } else {
        match (axis, sign > 0.0) {
            (1, true) => None,
            (1, false) => Some((|v| Vector3::new(v.x, -v.y, -v.z), "-Y, turned to Y up")),
            (2, true) => Some((|v| Vector3::new(v.x, v.z, -v.y), "Z, turned to Y up")),
            (2, false) => Some((|v| Vector3::new(v.x, -v.z, v.y), "-Z, turned to Y up")),
            (0, true) => Some((|v| Vector3::new(-v.y, v.x, v.z), "X, turned to Y up")),
            _ => Some((|v| Vector3::new(v.y, -v.x, v.z), "-X, turned to Y up")),
        }
    };
    match (&turn, points.y_up) {
        (Some((f, what)), _) => {
            for track in &mut points.positions {
                for p in track.iter_mut().flatten() {
                    *p = f(*p);
                }
            }
            points.notes.push(format!("points stand along {what}"));
        }
        (None, Some(true)) if said => {}
        (None, Some(true)) => points.notes.push("points are Y up, as the file says".into()),
        (None, _) => points.notes.push("points stand along Y".into()),
    }
    // Units: the file's own, else the unit that makes the body's extent human.
    let scale = match &points.units {
        Some((s, name)) => {
            if !said {
                points.notes.push(format!("point units {name}, as the file says"));
            }
            *s
        }
        None => {
            for f in (0..points.frames).step_by((points.frames / 200).max(1)) {
                let ys: Vec<f64> = points.positions.iter().filter_map(|t| t[f].map(|p| p.y)).collect();
                if ys.len() >= 2 {
                    let (lo, hi) =
                        ys.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &y| (a.min(y), b.max(y)));
                    heights.push(hi - lo);
                }
            }
            heights.sort_by(f64::total_cmp);
            let h = heights.get(heights.len() / 2).copied().unwrap_or(1.0);
            let (s, name) = super::bvh::guess_units(h);
            points.notes.push(format!("point units taken as {name}: the body spans {:.2} m", h * s));
            s
        }
    };
    for (i, track) in points.positions.iter_mut().enumerate() {
        for (f, p) in track.iter_mut().enumerate() {
            if let Some(v) = p {
                *v *= scale;
                if v.iter().any(|c| c.abs() > MAX_COORDINATE_M) {
                    return Err(Error::input(
                        &points.source,
                        Location::field(&points.labels[i]).with_frame(f),
                        format!("coordinate {:.3e} m is beyond 1e6 m", v.amax()),
                    ));
                }
            }
        }
    }
    points.units = Some((1.0, "m".into()));
    points.y_up = Some(true);
    Ok(())
}

/// The index of the point labelled `name`, exactly or after a subject prefix (`Subject:LKNE`,
/// `Subject_LKNE` is not a prefix form).
pub fn find_label(labels: &[String], name: &str) -> Option<usize> {
    labels
        .iter()
        .position(|l| l == name)
        .or_else(|| labels.iter().position(|l| l.rsplit(':').next() == Some(name)))
        .or_else(|| labels.iter().position(|l| l.rsplit(':').next().is_some_and(|b| b.eq_ignore_ascii_case(name))))
}

/// A label without a subject prefix.
pub fn plain_label(label: &str) -> &str {
    label.rsplit(':').next().unwrap_or(label).trim()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zeros_and_nan_are_missing_points() {
        assert_eq!(point(Some(0.0), Some(0.0), Some(0.0)), None);
        assert_eq!(point(Some(1.0), None, Some(0.0)), None);
        assert_eq!(point(Some(0.0), Some(1.0), Some(0.0)), Some(Vector3::new(0.0, 1.0, 0.0)));
        let p = Path::new("a.trc");
        assert_eq!(cell(p, 3, "x", " NaN ").unwrap(), None);
        assert_eq!(cell(p, 3, "x", "").unwrap(), None);
        let e = cell(p, 3, "LKNE X", "1.2.3").unwrap_err().to_string();
        assert!(e.contains("a.trc: line 3, field LKNE X"), "{e}");
        assert!(cell(p, 3, "x", "inf").is_err());
    }

    #[test]
    fn z_up_points_are_turned_and_units_guessed() {
        let mut pts = Points {
            source: "p.csv".into(),
            labels: vec!["head".into(), "foot".into()],
            positions: vec![vec![Some(Vector3::new(0.0, 0.0, 1700.0))], vec![Some(Vector3::new(100.0, 0.0, 50.0))]],
            frame_rate: 30.0,
            frames: 1,
            units: None,
            y_up: None,
            notes: Vec::new(),
        };
        orient(&mut pts, &[0], &[1]).unwrap();
        let h = pts.positions[0][0].unwrap();
        assert!((h.y - 1.7).abs() < 1e-12 && h.z.abs() < 1e-12, "{h}");
        assert!(pts.notes.iter().any(|n| n.contains("along Z, turned")), "{:?}", pts.notes);
        assert!(pts.notes.iter().any(|n| n.contains("mm")), "{:?}", pts.notes);
    }
}
