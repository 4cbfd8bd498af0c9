//! Readers that turn an input file into a [`Capture`](crate::Capture): kinsynth pose files
//! BVH and C3D captures; and into [`Points`](points::Points): TRC, CSV and C3D point
//! trajectories.

pub mod bvh;
pub mod c3d;
pub mod c3d_guard;
pub mod point_sets;
pub mod points;
pub mod points_csv;
pub mod pose_json;
pub mod trc;

use crate::error::{Error, Location, Result};
use crate::{Capture, Topology};
use std::collections::BTreeMap;
use std::path::Path;

/// The kind of capture file, from its extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputKind {
    PoseFile,
    Bvh,
    C3d,
    /// Point trajectories: TRC or CSV.
    Points(points::PointFormat),
}

impl InputKind {
    /// The extensions kinsynth reads, as the error for any other names them.
    pub const ACCEPTED: &'static str =
        "a pose file (.json), a BVH capture (.bvh), a C3D capture (.c3d) or point trajectories (.trc, .csv)";

    /// The kind of `path` from its extension (any case), or an error naming the accepted ones.
    pub fn of(path: &Path) -> Result<InputKind> {
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("json") => Ok(InputKind::PoseFile),
            Some("bvh") => Ok(InputKind::Bvh),
            Some("c3d") => Ok(InputKind::C3d),
            Some("trc") => Ok(InputKind::Points(points::PointFormat::Trc)),
            Some("csv") => Ok(InputKind::Points(points::PointFormat::Csv)),
            other => {
                let what = match other {
                    Some(e) => format!("unknown capture type \".{e}\""),
                    None => "no extension to tell the capture type".to_owned(),
                };
                Err(Error::input(path, Location::default(), format!("{what}: kinsynth reads {}", Self::ACCEPTED)))
            }
        }
    }

    /// SPEC: `human` for a pose file, `human-pelvis` for a BVH, C3D or point capture.
    pub fn default_topology(self) -> &'static str {
        match self {
            InputKind::PoseFile => "human",
            _ => "human-pelvis",
        }
    }
}

/// `bytes` without a leading UTF-8 byte-order mark (Windows editors write one).
pub fn strip_bom(bytes: &[u8]) -> &[u8] {
    bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes)
}

/// Reads a `{"segment": "name in the capture"}` map file.
pub fn read_map(path: &Path) -> Result<BTreeMap<String, String>> {
    let bytes = std::fs::read(path).map_err(|source| Error::Read { path: path.to_owned(), source })?;
    serde_json::from_slice(strip_bom(&bytes)).map_err(|e| {
        Error::input(
            path,
            Location::default().with_line(e.line()),
            format!("not a map of segment names to capture names: {e}"),
        )
    })
}

/// Reads any supported capture for `topology`: what a BVH capture's joints were mapped onto
/// and what its units were taken as come back as notes.
pub fn read_for(
    path: &Path,
    topology: &Topology,
    map: &BTreeMap<String, String>,
    markers: Option<&str>,
    bvh_units: Option<f64>,
) -> Result<(Capture, Vec<String>)> {
    match InputKind::of(path)? {
        InputKind::PoseFile => Ok((pose_json::read(path)?, Vec::new())),
        InputKind::Bvh => {
            let mut file = bvh::read(path)?;
            file.units = bvh_units;
            let c = bvh::to_capture(path, &file, &topology.segments, map)?;
            Ok((c.capture, c.notes))
        }
        InputKind::Points(_) => Err(Error::Usage(format!(
            "{}: point trajectories are read with read_points, not as segment poses",
            path.display()
        ))),
        InputKind::C3d => {
            let Some(set) = markers else {
                return Err(Error::Usage(format!(
                    "{}: a C3D capture needs --markers art-human or a marker-set file",
                    path.display()
                )));
            };
            let set = c3d::MarkerSet::from_arg(set)?;
            c3d::to_capture(path, &c3d::read_markers(path)?, &set)
        }
    }
}

/// Reads any supported capture file, chosen by its extension, for its default topology.
pub fn read_capture(path: &Path) -> Result<Capture> {
    let topo = Topology::from_arg(InputKind::of(path)?.default_topology())?;
    read_for(path, &topo, &BTreeMap::new(), Some("art-human"), None).map(|(c, _)| c)
}

/// Reads point trajectories (TRC, CSV, or the points of a C3D file), works out what each label
/// is (`set`, a built-in name or file, else recognised from the labels) and brings the points
/// to metres and Y up. Returns the points (their notes say what was decided) and the roles.
pub fn read_points(
    path: &Path,
    set: Option<&str>,
    fps: Option<f64>,
) -> Result<(points::Points, Vec<Option<point_sets::PointRole>>)> {
    let mut pts = match InputKind::of(path)? {
        InputKind::Points(format) => points::read(path, format, fps)?,
        InputKind::C3d => {
            let m = c3d::read_markers(path)?;
            points::Points {
                source: path.to_owned(),
                labels: m.labels,
                positions: m.positions,
                frame_rate: m.frame_rate,
                frames: m.frames,
                units: Some((1.0, "m".into())),
                // POINT:Y_SCREEN is how the file is shown, not always which way is up: the
                // points themselves decide (below).
                y_up: None,
                notes: m.notes,
            }
        }
        _ => {
            return Err(Error::input(path, Location::default(), "not a point file: expected .trc, .csv or .c3d"));
        }
    };
    if pts.frames == 0 {
        return Err(Error::input(path, Location::default(), "the file holds no frames"));
    }
    let set = set.map(point_sets::PointSet::from_arg).transpose()?;
    let (roles, note) = point_sets::assign(&pts.labels, set.as_ref());
    if roles.iter().all(Option::is_none) {
        let shown = points::clip(&pts.labels.join(", "));
        return Err(Error::input(
            path,
            Location::default(),
            format!(
                "no point set names these labels ({shown}); give --points SET|FILE (or --markers for rigid clusters)"
            ),
        ));
    }
    pts.notes.push(note);
    let place = |r: &point_sets::PointRole| -> String {
        match r {
            point_sets::PointRole::Marker(s) | point_sets::PointRole::End(s) | point_sets::PointRole::Joint(s) => {
                s.clone()
            }
        }
    };
    let pick = |words: &[&str]| -> Vec<usize> {
        roles
            .iter()
            .enumerate()
            .filter(|(_, r)| r.as_ref().is_some_and(|r| words.iter().any(|w| place(r).contains(w))))
            .map(|(i, _)| i)
            .collect()
    };
    let mut upper = pick(&["head", "neck", "chest", "shoulder"]);
    let lower = pick(&["foot", "ankle", "shank", "knee"]);
    if upper.is_empty() {
        upper = pick(&["pelvis", "hip", "thigh"]);
    }
    points::orient(&mut pts, &upper, &lower)?;
    if matches!(InputKind::of(path)?, InputKind::C3d) {
        // The C3D reader has said its units (and converted them) in its own note.
        pts.notes.retain(|n| !n.starts_with("point units m,"));
    }
    Ok((pts, roles))
}
