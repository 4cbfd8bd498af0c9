//! Readers that turn an input file into a [`Capture`](crate::Capture): kinsynth pose files
//! BVH and C3D captures; and into [`Points`](points::Points): TRC, CSV and C3D point
//! trajectories.

pub mod bvh;
pub mod c3d;
pub mod c3d_guard;
pub mod humanoid;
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

    /// SPEC: `human` for a pose file, `auto` for a BVH, `human-pelvis` for a C3D or point capture.
    pub fn default_topology(self) -> &'static str {
        match self {
            InputKind::PoseFile => "human",
            InputKind::Bvh => "auto",
            _ => "human-pelvis",
        }
    }
}

/// `bytes` without a leading UTF-8 byte-order mark (Windows editors write one).
pub fn strip_bom(bytes: &[u8]) -> &[u8] {
    bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes)
}

/// Reads a `{"segment": "name in the capture"}` map: inline JSON (text starting with `{`) or
/// the path of a file holding it.
pub fn read_map(arg: &str) -> Result<BTreeMap<String, String>> {
    let inline = arg.trim_start().starts_with('{');
    let (path, bytes) = if inline {
        (Path::new("--map"), arg.as_bytes().to_vec())
    } else {
        let path = Path::new(arg);
        (path, std::fs::read(path).map_err(|source| Error::Read { path: path.to_owned(), source })?)
    };
    serde_json::from_slice(strip_bom(&bytes)).map_err(|e| {
        Error::input(
            path,
            Location::default().with_line(e.line()),
            format!("not a JSON object of segment names to capture names: {e}"),
        )
    })
}

/// How to read a capture: what the command line says.
#[derive(Debug, Clone, Default)]
pub struct ReadOptions {
    /// `auto`, `human`, `human-pelvis` or a topology file; `None` for the input's default.
    pub topology: Option<String>,
    /// `{"segment": "name in the capture"}` overrides.
    pub map: BTreeMap<String, String>,
    /// C3D: the marker set.
    pub markers: Option<String>,
    /// BVH: metres per unit, when given.
    pub units: Option<f64>,
    /// BVH: the up axis.
    pub up: bvh::UpAxis,
}

/// A capture read for solving: the capture, the topology to solve it with and what reading
/// decided.
#[derive(Debug, Clone)]
pub struct Input {
    pub capture: Capture,
    pub topology: Topology,
    pub notes: Vec<String>,
    /// For a humanoid BVH under `auto`: `human-pelvis` segment → segment name.
    pub roles: BTreeMap<String, String>,
    /// For several characters in a BVH under `auto`: each one's first segment and roles
    /// (`roles` holds the first one's); empty otherwise.
    pub characters: Vec<crate::capture::Character>,
    /// Segment names that differ from the input's: segment → the input's name.
    pub source_names: BTreeMap<String, String>,
    /// A BVH's units as read, metres per unit.
    pub units_m: Option<f64>,
}

/// Reads any supported capture, chosen by its extension, with the topology it is to be
/// solved with: a BVH's own hierarchy under `auto`, any topology cut to the segments the
/// input has (with a note).
pub fn read_input(path: &Path, opts: &ReadOptions) -> Result<Input> {
    crate::on_pool(|| read_input_here(path, opts))
}

/// [`read_input`] on the thread it is called on.
fn read_input_here(path: &Path, opts: &ReadOptions) -> Result<Input> {
    let kind = InputKind::of(path)?;
    let arg = opts.topology.as_deref().unwrap_or(kind.default_topology());
    if arg == "auto" && kind != InputKind::Bvh {
        return Err(Error::Usage(format!(
            "{}: --topology auto takes the skeleton from a BVH file's hierarchy; give human, human-pelvis or a topology file",
            path.display()
        )));
    }
    if kind == InputKind::Bvh {
        let mut file = bvh::read(path)?;
        let topology = if arg == "auto" { None } else { Some(Topology::from_arg(arg)?) };
        let options = bvh::BvhOptions { units: opts.units.or(file.units), up: opts.up, map: opts.map.clone() };
        file.units = options.units;
        let r = bvh::read_bvh(path, &file, topology.as_ref(), &options)?;
        return Ok(Input {
            capture: r.capture,
            topology: r.topology,
            notes: r.notes,
            roles: r.roles,
            characters: r.characters,
            source_names: r.source_names,
            units_m: Some(r.units_m),
        });
    }
    let topology = Topology::from_arg(arg)?;
    let (capture, mut notes) = match kind {
        InputKind::C3d => {
            let Some(set) = opts.markers.as_deref() else {
                return Err(Error::Usage(format!(
                    "{}: a C3D capture needs --markers art-human or a marker-set file",
                    path.display()
                )));
            };
            let set = c3d::MarkerSet::from_arg(set)?;
            c3d::to_capture(path, &c3d::read_markers(path)?, &set)?
        }
        InputKind::Points(_) => {
            return Err(Error::Usage(format!(
                "{}: point trajectories are read with read_points, not as segment poses",
                path.display()
            )));
        }
        _ => (pose_json::read(path)?, Vec::new()),
    };
    // Cut to what is measured; where too little is for any cut, the solve names what is missing.
    let present: Vec<String> =
        capture.segments.iter().filter(|s| s.poses.iter().any(|p| p.is_some())).map(|s| s.name.clone()).collect();
    let topology = match topology.restricted_to(&present) {
        Ok((t, note)) => {
            notes.extend(note);
            t
        }
        Err(_) => topology,
    };
    Ok(Input {
        capture,
        topology,
        notes,
        roles: BTreeMap::new(),
        characters: Vec::new(),
        source_names: BTreeMap::new(),
        units_m: None,
    })
}

/// Reads any supported capture file, chosen by its extension, for its default topology.
pub fn read_capture(path: &Path) -> Result<Capture> {
    let opts = ReadOptions { markers: Some("art-human".into()), ..Default::default() };
    read_input(path, &opts).map(|i| i.capture)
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
