//! BVH captures: a reader of our own (names with `:` or spaces, CRLF, tabs, blank lines, six
//! channels on any joint, any rotation order, motion in f64) that reports the line of any
//! problem, and the mapping of BVH joints onto a topology's segments.
//!
//! Each segment's pose is the world frame of the BVH joint mapped to it: its origin the
//! joint's position, its axes the joint's rotated axes.

use crate::capture::{Capture, SegmentTrack};
use crate::error::{Error, Location, Result};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::collections::BTreeMap;
use std::path::Path;

/// One BVH channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    Position(usize),
    Rotation(usize),
}

/// One BVH joint (ROOT or JOINT); End Sites are not joints.
#[derive(Debug, Clone)]
pub struct BvhJoint {
    pub name: String,
    pub parent: Option<usize>,
    /// In the file's units.
    pub offset: Vector3<f64>,
    pub channels: Vec<Channel>,
    /// Index of this joint's first channel in a motion line.
    pub first_channel: usize,
    pub line: usize,
}

/// A parsed BVH file.
#[derive(Debug, Clone)]
pub struct Bvh {
    pub joints: Vec<BvhJoint>,
    pub frame_time: f64,
    pub frames: usize,
    /// `frames × channels` values, row by row.
    pub motion: Vec<f64>,
    pub channels: usize,
    /// Metres per file unit when the user says (otherwise guessed from the skeleton's size).
    pub units: Option<f64>,
    /// What the parser accepted leniently (a byte-order mark, CR line ends, lines after the
    /// frames), for the user's notes.
    pub notes: Vec<String>,
}

/// The file's non-blank lines, tokenised one at a time (a whole file of tokens at once would
/// take several times the file's size).
struct Lines<'a> {
    path: &'a Path,
    text: &'a str,
    iter: Box<dyn Iterator<Item = (usize, &'a str)> + 'a>,
    /// The number of the last non-blank line returned.
    last: usize,
    /// Bytes of `text` up to the end of the last line returned.
    consumed: usize,
}

impl<'a> Lines<'a> {
    fn next(&mut self) -> Option<(usize, Vec<&'a str>)> {
        for (n, l) in &mut self.iter {
            let t: Vec<&str> = l.split_whitespace().collect();
            if !t.is_empty() {
                self.last = n;
                self.consumed = l.as_ptr() as usize - self.text.as_ptr() as usize + l.len();
                return Some((n, t));
            }
        }
        None
    }
    fn err(&self, line: usize, message: impl Into<String>) -> Error {
        Error::input(self.path, Location::default().with_line(line), message)
    }
    fn last_line(&self) -> usize {
        self.last.max(1)
    }
    /// Bytes after the last line returned.
    fn remaining(&self) -> usize {
        self.text.len() - self.consumed
    }
}

fn number(lines: &Lines, line: usize, token: &str, what: &str) -> Result<f64> {
    match token.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(lines.err(line, format!("{what} \"{token}\" is not a number"))),
    }
}

/// Reads a BVH file.
pub fn read(path: &Path) -> Result<Bvh> {
    let bytes = std::fs::read(path).map_err(|source| Error::Read { path: path.to_owned(), source })?;
    let text = String::from_utf8_lossy(&bytes);
    parse(path, &text)
}

/// Parses BVH text; `path` only names the file in messages. Lenient where nothing is lost,
/// each time with a note: a byte-order mark, CR-only line ends (old Mac exporters), and lines
/// after the declared frames (keyframe lists that Second Life exporters append).
pub fn parse(path: &Path, text: &str) -> Result<Bvh> {
    let mut notes = Vec::new();
    let text = match text.strip_prefix('\u{feff}') {
        Some(rest) => {
            notes.push("BVH file starts with a byte-order mark; skipped".to_owned());
            rest
        }
        None => text,
    };
    let cr_only = !text.contains('\n') && text.contains('\r');
    let iter: Box<dyn Iterator<Item = (usize, &str)>> = if cr_only {
        notes.push("BVH lines end in CR alone (old Mac line ends); read as lines".to_owned());
        Box::new(text.split('\r').enumerate().map(|(i, l)| (i + 1, l)))
    } else {
        Box::new(text.lines().enumerate().map(|(i, l)| (i + 1, l)))
    };
    let mut lines = Lines { path, text, iter, last: 0, consumed: 0 };
    match lines.next() {
        Some((_, t)) if t[0].eq_ignore_ascii_case("HIERARCHY") => {}
        Some((n, _)) => return Err(lines.err(n, "expected HIERARCHY: not a BVH file")),
        None => return Err(lines.err(1, "the file is empty")),
    }
    let mut joints: Vec<BvhJoint> = Vec::new();
    // Stack of open blocks: Some(joint) or None for an End Site.
    let mut stack: Vec<Option<usize>> = Vec::new();
    let mut pending: Option<(Option<usize>, bool)> = None; // a JOINT/End Site awaiting its `{`
    let mut channels = 0usize;
    let mut root_seen = false;
    loop {
        let Some((n, t)) = lines.next() else {
            return Err(lines.err(lines.last_line(), "the file ends inside the HIERARCHY: no MOTION section"));
        };
        let key = t[0];
        match key {
            "ROOT" | "JOINT" => {
                if key == "ROOT" && (root_seen || !stack.is_empty()) {
                    return Err(lines.err(n, "a second ROOT: kinsynth reads one skeleton per file"));
                }
                if key == "JOINT" && stack.is_empty() {
                    return Err(lines.err(n, "JOINT outside the hierarchy (no open ROOT or JOINT)"));
                }
                if key == "JOINT" && matches!(stack.last(), Some(None)) {
                    return Err(lines.err(n, "JOINT inside an End Site"));
                }
                if t.len() < 2 {
                    return Err(lines.err(n, format!("{key} without a name")));
                }
                root_seen = true;
                let name = t[1..].join(" ");
                let parent = stack.last().copied().flatten();
                joints.push(BvhJoint {
                    name,
                    parent,
                    offset: Vector3::zeros(),
                    channels: Vec::new(),
                    first_channel: 0,
                    line: n,
                });
                pending = Some((Some(joints.len() - 1), false));
            }
            "End" => {
                if stack.is_empty() || matches!(stack.last(), Some(None)) {
                    return Err(lines.err(n, "End Site outside a joint"));
                }
                pending = Some((None, true));
            }
            "{" => {
                let Some((j, _)) = pending.take() else {
                    return Err(lines.err(n, "'{' without a ROOT, JOINT or End Site before it"));
                };
                stack.push(j);
            }
            "}" => {
                if stack.pop().is_none() {
                    return Err(lines.err(n, "'}' without an open block"));
                }
            }
            "OFFSET" => {
                if t.len() != 4 {
                    return Err(lines.err(n, format!("OFFSET has {} numbers, expected 3", t.len() - 1)));
                }
                let v = Vector3::new(
                    number(&lines, n, t[1], "OFFSET value")?,
                    number(&lines, n, t[2], "OFFSET value")?,
                    number(&lines, n, t[3], "OFFSET value")?,
                );
                match stack.last() {
                    Some(Some(j)) => joints[*j].offset = v,
                    Some(None) => {}
                    None => return Err(lines.err(n, "OFFSET outside a joint")),
                }
            }
            "CHANNELS" => {
                let Some(Some(j)) = stack.last().copied() else {
                    return Err(lines.err(n, "CHANNELS outside a joint"));
                };
                let Some(count) = t.get(1).and_then(|c| c.parse::<usize>().ok()) else {
                    return Err(lines.err(n, "CHANNELS without a channel count"));
                };
                if t.len() - 2 != count {
                    return Err(lines.err(n, format!("CHANNELS declares {count} channels but names {}", t.len() - 2)));
                }
                let mut list = Vec::with_capacity(count);
                for name in &t[2..] {
                    let lower = name.to_ascii_lowercase();
                    let axis = match lower.chars().next() {
                        Some('x') => 0,
                        Some('y') => 1,
                        Some('z') => 2,
                        _ => return Err(lines.err(n, format!("unknown channel \"{name}\""))),
                    };
                    list.push(match &lower[1..] {
                        "position" => Channel::Position(axis),
                        "rotation" => Channel::Rotation(axis),
                        _ => return Err(lines.err(n, format!("unknown channel \"{name}\""))),
                    });
                }
                joints[j].first_channel = channels;
                channels += count;
                joints[j].channels = list;
            }
            "MOTION" => {
                if !stack.is_empty() {
                    return Err(lines.err(n, "MOTION before the hierarchy's blocks are closed"));
                }
                break;
            }
            "HIERARCHY" => return Err(lines.err(n, "a second HIERARCHY")),
            other => return Err(lines.err(n, format!("unexpected \"{other}\" in the HIERARCHY"))),
        }
    }
    if joints.is_empty() {
        return Err(lines.err(lines.last_line(), "the hierarchy has no ROOT"));
    }
    // "Frames: N" and "Frame Time: t", with or without spaces after the colon.
    let header = |lines: &mut Lines, want: &str| -> Result<(usize, String)> {
        let Some((n, t)) = lines.next() else {
            return Err(lines.err(lines.last_line(), format!("the file ends before \"{want}\"")));
        };
        let joined = t.join(" ");
        let Some(rest) = joined.strip_prefix(want) else {
            return Err(lines.err(n, format!("expected \"{want}\", found \"{joined}\"")));
        };
        Ok((n, rest.trim().to_owned()))
    };
    let (n, frames_text) = header(&mut lines, "Frames:")?;
    let frames: usize = frames_text
        .parse()
        .map_err(|_| lines.err(n, format!("frame count \"{frames_text}\" is not a whole number")))?;
    let (n, time_text) = header(&mut lines, "Frame Time:")?;
    let frame_time = number(&lines, n, &time_text, "frame time")?;
    if frame_time <= 0.0 {
        return Err(lines.err(n, format!("frame time {frame_time} is not positive")));
    }
    crate::capture::check_frame_rate(1.0 / frame_time)
        .map_err(|m| lines.err(n, format!("frame time {frame_time:e} s: {m}")))?;
    // Every value takes two bytes at the least (a digit and a separator): a frame count the
    // rest of the file cannot hold is refused before anything is allocated for it.
    let values = frames.checked_mul(channels.max(1)).filter(|&v| v <= lines.remaining().div_ceil(2));
    let Some(values) = values else {
        return Err(lines.err(
            n,
            format!(
                "the header declares {frames} frames of {channels} channels, more than the rest of the file ({} bytes) can hold: the file is truncated or corrupt",
                lines.remaining()
            ),
        ));
    };
    let mut motion = Vec::with_capacity(values.min(frames * channels));
    for f in 0..frames {
        let Some((n, t)) = lines.next() else {
            return Err(lines.err(
                lines.last_line(),
                format!("the motion ends after {f} frames, but the header says {frames}: the file is truncated"),
            ));
        };
        if t.len() != channels {
            return Err(
                lines.err(n, format!("frame {f} has {} values, the hierarchy declares {channels} channels", t.len()))
            );
        }
        for tok in t {
            motion.push(number(&lines, n, tok, &format!("frame {f} value"))?);
        }
    }
    if let Some((first, _)) = lines.next() {
        let mut count = 1usize;
        while lines.next().is_some() {
            count += 1;
        }
        notes.push(format!(
            "BVH: {} after the {frames} declared frames ignored (lines {first}–{})",
            if count == 1 { "1 line".to_owned() } else { format!("{count} lines") },
            lines.last_line()
        ));
    }
    Ok(Bvh { joints, frame_time, frames, motion, channels, units: None, notes })
}

impl Bvh {
    /// World frames of every joint at `frame`, in the file's units. A joint's position
    /// channels, where it has them, replace its OFFSET's components (as Blender reads them).
    pub fn world(&self, frame: usize) -> Vec<Isometry3<f64>> {
        let row = &self.motion[frame * self.channels..(frame + 1) * self.channels];
        let mut out: Vec<Isometry3<f64>> = Vec::with_capacity(self.joints.len());
        for j in &self.joints {
            let mut t = j.offset;
            let mut r = UnitQuaternion::identity();
            for (k, c) in j.channels.iter().enumerate() {
                let v = row[j.first_channel + k];
                match *c {
                    Channel::Position(a) => t[a] = v,
                    Channel::Rotation(a) => {
                        let axis = match a {
                            0 => Vector3::x_axis(),
                            1 => Vector3::y_axis(),
                            _ => Vector3::z_axis(),
                        };
                        r *= UnitQuaternion::from_axis_angle(&axis, v.to_radians());
                    }
                }
            }
            let local = Isometry3::from_parts(Translation3::from(t), r);
            out.push(match j.parent {
                Some(p) => out[p] * local,
                None => local,
            });
        }
        out
    }

    /// The skeleton's height at rest (offsets only), in the file's units.
    pub fn rest_height(&self) -> f64 {
        let mut pos: Vec<Vector3<f64>> = Vec::with_capacity(self.joints.len());
        for j in &self.joints {
            let p = j.parent.map(|p| pos[p]).unwrap_or_else(Vector3::zeros) + j.offset;
            pos.push(p);
        }
        let ys = pos.iter().map(|p| p.y);
        let (lo, hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| (a.min(y), b.max(y)));
        let extent = pos.iter().fold(0.0f64, |m, p| m.max((p - pos[0]).norm()));
        (hi - lo).max(extent)
    }
}

/// The units a BVH skeleton's size suggests, as (metres per unit, name): a person is 1–2.2 m.
pub fn guess_units(height: f64) -> (f64, &'static str) {
    if height > 40.0 && height < 260.0 {
        (0.01, "cm")
    } else if height > 15.0 && height <= 40.0 {
        (0.0254, "inches")
    } else if height >= 260.0 {
        (0.001, "mm")
    } else {
        (1.0, "m")
    }
}

/// A joint name without a namespace or Mixamo prefix, lower case: `mixamorig:LeftArm`,
/// `mixamorig_LeftArm`, `Human1:LeftArm` all become `leftarm`.
pub fn plain_name(name: &str) -> String {
    let base = name.rsplit(':').next().unwrap_or(name);
    let lower = base.to_ascii_lowercase();
    let lower = lower.strip_prefix("mixamorig_").map(str::to_owned).unwrap_or(lower);
    lower.replace([' ', '-', '.'], "_")
}

/// Candidate BVH names (plain, lower case) per human-pelvis segment, most specific first.
fn candidates(segment: &str) -> Vec<String> {
    let side = if segment.starts_with("left_") {
        Some("left")
    } else if segment.starts_with("right_") {
        Some("right")
    } else {
        None
    };
    let limb = segment.trim_start_matches("left_").trim_start_matches("right_");
    let (s, l) = match side {
        Some("left") => ("left", "l"),
        _ => ("right", "r"),
    };
    let names: Vec<String> = match (side, limb) {
        (None, "pelvis") => vec!["hips".into(), "hip".into(), "pelvis".into(), "root".into()],
        (None, "head") => vec!["head".into()],
        (Some(_), "upper_arm") => vec![
            format!("{s}arm"),
            format!("{s}uparm"),
            format!("{s}upperarm"),
            format!("upperarm_{l}"),
            format!("{l}_upperarm"),
            format!("{s}shoulder"),
        ],
        (Some(_), "forearm") => vec![
            format!("{s}forearm"),
            format!("{s}lowarm"),
            format!("{s}lowerarm"),
            format!("{s}elbow"),
            format!("lowerarm_{l}"),
            format!("{l}_forearm"),
        ],
        (Some(_), "hand") => vec![format!("{s}hand"), format!("{s}wrist"), format!("hand_{l}"), format!("{l}_hand")],
        (Some(_), "thigh") => vec![
            format!("{s}upleg"),
            format!("{s}upperleg"),
            format!("{s}thigh"),
            format!("{s}hip"),
            format!("thigh_{l}"),
            format!("{l}_thigh"),
        ],
        (Some(_), "shank") => vec![
            format!("{s}leg"),
            format!("{s}lowleg"),
            format!("{s}lowerleg"),
            format!("{s}shin"),
            format!("{s}knee"),
            format!("calf_{l}"),
            format!("{l}_calf"),
        ],
        (Some(_), "foot") => vec![format!("{s}foot"), format!("{s}ankle"), format!("foot_{l}"), format!("{l}_foot")],
        _ => vec![segment.replace('_', "")],
    };
    names
}

/// Maps the segments of a topology onto BVH joints: an explicit `{"segment": "BVH joint"}`
/// map first, then the built-in spellings; `chest` is the joint the arms hang from.
pub fn map_segments(
    bvh: &Bvh,
    segments: &[String],
    explicit: &BTreeMap<String, String>,
    path: &Path,
) -> Result<Vec<usize>> {
    let plain: Vec<String> = bvh.joints.iter().map(|j| plain_name(&j.name)).collect();
    let find = |name: &str| plain.iter().position(|p| p == name);
    let mut out = Vec::with_capacity(segments.len());
    for seg in segments {
        let found = if let Some(b) = explicit.get(seg) {
            match bvh.joints.iter().position(|j| &j.name == b).or_else(|| find(&plain_name(b))) {
                Some(i) => Some(i),
                None => {
                    return Err(Error::input(
                        path,
                        Location::segment(seg),
                        format!("the map names BVH joint \"{b}\", which the file does not have"),
                    ));
                }
            }
        } else if seg == "chest" {
            chest(bvh, &plain)
        } else {
            candidates(seg).iter().find_map(|c| find(c))
        };
        match found {
            Some(i) => out.push(i),
            None => {
                let have: Vec<&str> = bvh.joints.iter().map(|j| j.name.as_str()).collect();
                return Err(Error::input(
                    path,
                    Location::segment(seg),
                    format!(
                        "no BVH joint maps onto it; give one with --map {{\"{seg}\": \"JOINT\"}}. The file has {}",
                        have.join(", ")
                    ),
                ));
            }
        }
    }
    Ok(out)
}

/// The chest: the nearest ancestor of the left upper arm that is not a collar or clavicle
/// (nor, where the upper arm is `LeftArm`, the `LeftShoulder` clavicle).
fn chest(bvh: &Bvh, plain: &[String]) -> Option<usize> {
    let arm = candidates("left_upper_arm").iter().find_map(|c| plain.iter().position(|p| p == c))?;
    let mut j = bvh.joints[arm].parent?;
    loop {
        let p = &plain[j];
        let clavicle = p.contains("collar") || p.contains("clavicle") || p.ends_with("shoulder");
        if !clavicle {
            return Some(j);
        }
        j = bvh.joints[j].parent?;
    }
}

/// What reading a BVH capture told the user.
pub struct BvhCapture {
    pub capture: Capture,
    pub notes: Vec<String>,
}

/// A capture of `segments` from a BVH file: each segment the world frame of its joint.
pub fn to_capture(
    path: &Path,
    bvh: &Bvh,
    segments: &[String],
    explicit: &BTreeMap<String, String>,
) -> Result<BvhCapture> {
    if bvh.frames == 0 {
        return Err(Error::input(path, Location::default(), "the MOTION section holds no frames"));
    }
    let map = map_segments(bvh, segments, explicit, path)?;
    let (scale, unit) = match bvh.units {
        Some(s) => (s, "given"),
        None => guess_units(bvh.rest_height()),
    };
    let mut tracks: Vec<SegmentTrack> =
        segments.iter().map(|s| SegmentTrack { name: s.clone(), poses: Vec::with_capacity(bvh.frames) }).collect();
    for f in 0..bvh.frames {
        let world = bvh.world(f);
        for (t, &j) in tracks.iter_mut().zip(&map) {
            let w = world[j];
            t.poses.push(Some(Isometry3::from_parts(Translation3::from(w.translation.vector * scale), w.rotation)));
        }
    }
    let mapping: Vec<String> = segments.iter().zip(&map).map(|(s, &j)| format!("{s}={}", bvh.joints[j].name)).collect();
    Ok(BvhCapture {
        capture: Capture {
            source: path.to_owned(),
            frame_rate: 1.0 / bvh.frame_time,
            frame_count: bvh.frames,
            segments: tracks,
        },
        notes: bvh
            .notes
            .iter()
            .cloned()
            .chain([
                format!("BVH units taken as {unit} ({scale} m each; skeleton {:.3} units tall)", bvh.rest_height()),
                format!("BVH joints: {}", mapping.join(", ")),
            ])
            .collect(),
    })
}
