//! What kinsynth decides for a BVH capture (SPEC "Real captures"): the topology (the file's
//! own hierarchy under `auto`, or a given one mapped through the humanoid roles, the names
//! and `--map`), the units, the up axis. Every decision comes back as a note.

use super::Bvh;
use crate::capture::{Capture, Character, Poses, SegmentTrack};
use crate::error::{Error, Location, Result};
use crate::input::humanoid::{self, Humanoid, Posed, RestTree};
use crate::topology::{JointType, Topology};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rustc_hash::FxHashMap;
use std::collections::BTreeMap;
use std::path::Path;

/// Where a capture's up axis comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum UpAxis {
    /// A humanoid's own stance (along ±X, ±Y or ±Z); anything else is taken as Y-up.
    #[default]
    Auto,
    Y,
    /// Z-up, converted as SPEC's pose files are: (x, y, z) → (x, z, −y).
    Z,
}

/// How to read a BVH capture.
#[derive(Debug, Clone, Default)]
pub struct BvhOptions {
    /// Metres per file unit; `None` decides from the skeleton.
    pub units: Option<f64>,
    pub up: UpAxis,
    /// `{"segment": "BVH joint"}`: overrides for a given topology.
    pub map: BTreeMap<String, String>,
}

/// A BVH capture read for a topology.
#[derive(Debug, Clone)]
pub struct BvhRead {
    pub capture: Capture,
    /// The topology to solve: the file's own (`auto`), or the given one cut to what the file has.
    pub topology: Topology,
    pub notes: Vec<String>,
    /// For a humanoid under `auto`: `human-pelvis` segment → segment name.
    pub roles: BTreeMap<String, String>,
    /// For several characters under one root under `auto`: each one's first segment and roles
    /// (`roles` holds the first one's).
    pub characters: Vec<Character>,
    /// Segment names that differ from the file's joint names: segment → BVH joint name.
    pub source_names: BTreeMap<String, String>,
    /// The units the file was read in, metres per unit.
    pub units_m: f64,
}

/// Standard units, metres per unit, tried in this order for a humanoid's height.
const UNITS: [(&str, f64); 6] =
    [("cm", 0.01), ("in", 0.0254), ("m", 1.0), ("mm", 0.001), ("ft", 0.3048), ("CMU's 1/0.45 in", 0.0254 / 0.45)];
/// A humanoid's height range in metres that a standard unit must give.
const HUMAN_HEIGHT_M: (f64, f64) = (1.4, 2.1);
/// How far outside that range a skeleton's joint extent may fall for a unit to count.
const UNIT_SLACK: f64 = 1.15;
/// The height a humanoid no standard unit fits is scaled to.
const HUMAN_PRIOR_M: f64 = 1.7;
/// At most this many joint names are quoted in a message.
const NAMES_QUOTED: usize = 24;

/// The standard unit that makes a body `height` units tall a person (1.4–2.1 m, 15 % either
/// way), else the one that comes nearest: (metres per unit, name).
pub fn guess_units(height: f64) -> (f64, &'static str) {
    let outside = |m: f64| {
        let t = height * m;
        (HUMAN_HEIGHT_M.0 / t).max(t / HUMAN_HEIGHT_M.1).max(1.0)
    };
    let (name, m) = UNITS.iter().min_by(|a, b| outside(a.1).total_cmp(&outside(b.1))).expect("units listed");
    (*m, name)
}

/// Joint and segment names as SPEC allows them (`[A-Za-z0-9_]`, 1–63 bytes), unique: other
/// characters become `_`, long names are cut, repeats get `_2`, `_3`, ….
pub fn sanitized_names(names: &[String]) -> Vec<String> {
    let mut out: Vec<String> = Vec::with_capacity(names.len());
    for n in names {
        let mut s: String = n.chars().map(|c| if c.is_ascii_alphanumeric() || c == '_' { c } else { '_' }).collect();
        if s.is_empty() {
            s = "joint".into();
        }
        s.truncate(63);
        let mut candidate = s.clone();
        let mut k = 2;
        while out.contains(&candidate) {
            let tail = format!("_{k}");
            let mut base = s.clone();
            base.truncate(63 - tail.len());
            candidate = base + &tail;
            k += 1;
        }
        out.push(candidate);
    }
    out
}

/// A hand's length from the wrist to the middle fingertip that a standard unit must give, in
/// metres (adults' hand lengths, 5th to 95th percentile, with some room).
const HAND_LENGTH_M: (f64, f64) = (0.15, 0.23);
/// The hand length the nearest of two fitting units is judged against.
const HAND_PRIOR_M: f64 = 0.19;

/// The units of a hand: the standard unit (decimetres too) that makes it [`HAND_LENGTH_M`]
/// long, the nearest to [`HAND_PRIOR_M`]. `None` when no unit does: then the rig only has a
/// hand's shape (a robot's four legs from one body, say) and is not scaled as one.
fn hand_units(hand: &humanoid::Hand, names: &[String], notes: &mut Vec<String>) -> Option<f64> {
    let off = |m: f64| (hand.length * m / HAND_PRIOR_M).ln().abs();
    let (name, m) = UNITS
        .iter()
        .chain(&[("dm", 0.1)])
        .filter(|(_, m)| (HAND_LENGTH_M.0..=HAND_LENGTH_M.1).contains(&(hand.length * m)))
        .min_by(|a, b| off(a.1).total_cmp(&off(b.1)))?;
    notes.push(format!(
        "BVH units taken as {name} ({m} m each): a hand ({} with {} fingers), {:.3} m from the wrist to the middle fingertip",
        names[hand.wrist],
        hand.fingers,
        hand.length * m
    ));
    Some(*m)
}

/// The note on a humanoid's roles: what of a body it is, how left was told from right, and
/// which joint plays each role.
fn roles_note(h: &Humanoid, names: &[String]) -> String {
    let mut list: Vec<String> = h.roles.iter().map(|(r, &j)| format!("{r}={}", names[j])).collect();
    list.sort();
    let part = match h.part {
        humanoid::Part::Whole => {
            let lacking: Vec<&str> = humanoid::ROLES.iter().copied().filter(|r| !h.roles.contains_key(r)).collect();
            if lacking.is_empty() { String::new() } else { format!(" (no joint plays {})", lacking.join(", ")) }
        }
        humanoid::Part::Legs => {
            format!(" ({}: its height taken as the hips' height over {})", h.part.name(), humanoid::HIP_HEIGHT)
        }
        humanoid::Part::UpperBody => {
            format!(" ({}: its height taken as shoulder to wrist over {})", h.part.name(), humanoid::ARM_LENGTH)
        }
    };
    format!("a humanoid{part} by the hierarchy's shape (left and right from the {}): {}", h.sides_from, list.join(", "))
}

/// Joint names for a message: the first [`NAMES_QUOTED`], then how many more.
fn quoted(names: &[&str]) -> String {
    let mut s = names.iter().take(NAMES_QUOTED).copied().collect::<Vec<_>>().join(", ");
    if names.len() > NAMES_QUOTED {
        s.push_str(&format!(" and {} more", names.len() - NAMES_QUOTED));
    }
    s
}

impl Bvh {
    /// Rest positions of every joint (offsets only) and of their End Sites, in file units.
    pub fn rest(&self) -> (Vec<Vector3<f64>>, Vec<Option<Vector3<f64>>>) {
        let mut pos: Vec<Vector3<f64>> = Vec::with_capacity(self.joints.len());
        for j in &self.joints {
            pos.push(j.parent.map(|p| pos[p]).unwrap_or_else(Vector3::zeros) + j.offset);
        }
        let ends = self.joints.iter().zip(&pos).map(|(j, p)| j.end_site.map(|e| p + e)).collect();
        (pos, ends)
    }

    /// Up to 64 frames spread over the capture, with every joint and End Site placed (file
    /// units and axes), for judging the rig's shape.
    fn posed_frames(&self) -> Vec<Posed> {
        let every = (self.frames / 64).max(1);
        (0..self.frames)
            .step_by(every)
            .map(|f| {
                let w = self.world(f);
                Posed {
                    joints: w.iter().map(|x| x.translation.vector).collect(),
                    end_sites: self
                        .joints
                        .iter()
                        .zip(&w)
                        .map(|(j, x)| j.end_site.map(|e| (x * Point3::from(e)).coords))
                        .collect(),
                }
            })
            .collect()
    }

    /// The rig's shape: a humanoid if its hierarchy shows one, else several characters, a
    /// hand or a rig on legs.
    fn shape(&self) -> Shape {
        let names: Vec<String> = self.joints.iter().map(|j| j.name.clone()).collect();
        let parents: Vec<Option<usize>> = self.joints.iter().map(|j| j.parent).collect();
        let (positions, end_sites) = self.rest();
        let poses = self.posed_frames();
        let tree = RestTree { names: &names, parents: &parents, positions: &positions, end_sites: &end_sites };
        let human = humanoid::find(&tree, &poses);
        // Two characters of one rig are a mirrored pair to the hierarchy, which passes for the
        // legs of a legs-only body: short of a whole body, several characters come first.
        let characters = match &human {
            Some(h) if h.part == humanoid::Part::Whole => Vec::new(),
            _ => humanoid::find_characters(&tree, &poses),
        };
        let human = if characters.is_empty() { human } else { None };
        let mut shape = Shape { human, characters, hand: None, legged: None };
        if let Some((_, first)) = shape.characters.first() {
            // Units from the characters' mean height, up from their mean stance; the roles
            // (and `human-pelvis`) the first character's.
            let n = shape.characters.len() as f64;
            let up: Vector3<f64> = shape.characters.iter().map(|(_, h)| h.up).sum();
            let mut all = first.clone();
            all.up = up.try_normalize(1e-12).unwrap_or(first.up);
            all.height = shape.characters.iter().map(|(_, h)| h.height).sum::<f64>() / n;
            shape.human = Some(all);
        }
        if shape.human.is_none() {
            shape.hand = humanoid::find_hand(&tree);
            shape.legged = humanoid::find_legged(&tree, &poses);
        }
        shape
    }
}

/// What a rig's hierarchy showed.
struct Shape {
    /// A humanoid; with several characters, the first one's roles with their mean height and
    /// stance.
    human: Option<Humanoid>,
    /// Several characters under one root: the joint each starts at, and its humanoid.
    characters: Vec<(usize, Humanoid)>,
    hand: Option<humanoid::Hand>,
    legged: Option<humanoid::Legged>,
}

/// The world rotation that turns `up` (a unit axis, ±X, ±Y or ±Z) to +Y, and its name.
fn turn_to_y(up: &Vector3<f64>) -> (UnitQuaternion<f64>, &'static str) {
    let half = std::f64::consts::FRAC_PI_2;
    let k = up.iamax();
    let s = up[k].signum();
    match (k, s > 0.0) {
        (0, true) => (UnitQuaternion::from_axis_angle(&Vector3::z_axis(), half), "+X"),
        (0, false) => (UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -half), "-X"),
        (1, true) => (UnitQuaternion::identity(), "+Y"),
        (1, false) => (UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI), "-Y"),
        (_, true) => (UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -half), "+Z"),
        (_, false) => (UnitQuaternion::from_axis_angle(&Vector3::x_axis(), half), "-Z"),
    }
}

/// Reads `bvh` for `topology` (`None`: `auto`, the file's own hierarchy).
pub fn read_bvh(path: &Path, bvh: &Bvh, topology: Option<&Topology>, opts: &BvhOptions) -> Result<BvhRead> {
    if bvh.frames == 0 {
        return Err(Error::input(path, Location::default(), "the MOTION section holds no frames"));
    }
    // What the parser accepted leniently comes first.
    let mut notes = bvh.notes.clone();
    let Shape { human, characters, mut hand, legged } = bvh.shape();
    let names: Vec<String> = bvh.joints.iter().map(|j| j.name.clone()).collect();
    // Who the unit notes speak of, and how its height is meant.
    let (who, mean) = match characters.len() {
        0 | 1 => ("the humanoid".to_owned(), ""),
        n => {
            let firsts: Vec<&str> = characters.iter().map(|(j, _)| names[*j].as_str()).collect();
            (format!("the {n} characters ({})", quoted(&firsts)), " on average")
        }
    };
    let is = if characters.len() >= 2 { "are" } else { "is" };
    let (positions, ends) = bvh.rest();
    let extent = {
        let all: Vec<&Vector3<f64>> = positions.iter().chain(ends.iter().flatten()).collect();
        let lo = all.iter().fold(Vector3::repeat(f64::INFINITY), |m, p| m.inf(p));
        let hi = all.iter().fold(Vector3::repeat(f64::NEG_INFINITY), |m, p| m.sup(p));
        (hi - lo).max()
    };

    // Units.
    let scale = match (opts.units, &human) {
        (Some(s), _) => {
            let size = human.as_ref().map_or(extent, |h| h.height) * s;
            notes.push(format!("BVH units given: {s} m each; the skeleton is {size:.2} m tall"));
            s
        }
        (None, Some(h)) => {
            // A skeleton's joints span a little less than the person (the soles and the
            // crown lie beyond them): a unit within 15 % of the range still counts.
            let outside = |m: f64| {
                let t = h.height * m;
                (HUMAN_HEIGHT_M.0 / t).max(t / HUMAN_HEIGHT_M.1).max(1.0)
            };
            let fits = UNITS
                .iter()
                .filter(|(_, m)| outside(*m) < UNIT_SLACK)
                .min_by(|a, b| outside(a.1).total_cmp(&outside(b.1)));
            match fits {
                Some((name, m)) => {
                    notes.push(format!(
                        "BVH units taken as {name} ({m} m each): {who} {is}{mean} {:.2} m tall",
                        h.height * m
                    ));
                    *m
                }
                None => {
                    let m = HUMAN_PRIOR_M / h.height.max(1e-12);
                    notes.push(format!(
                        "BVH units taken as {m:.6} m each (a human prior): no standard unit makes {who}, {:.4} units tall{mean}, 1.4-2.1 m; it is scaled to {HUMAN_PRIOR_M} m",
                        h.height
                    ));
                    m
                }
            }
        }
        (None, None) => match hand.as_ref().and_then(|h| hand_units(h, &names, &mut notes)) {
            Some(m) => m,
            None => {
                // A hand's shape that no unit makes hand-sized is a rig like any other.
                hand = None;
                notes.push(format!(
                    "BVH units taken as cm (0.01 m each): the skeleton is not a humanoid, so its size says nothing; it spans {:.2} m (--input-units to change)",
                    extent * 0.01
                ));
                0.01
            }
        },
    };

    // Up axis.
    let (turn, up_note) = match (opts.up, &human) {
        (UpAxis::Y, _) => (UnitQuaternion::identity(), "up axis Y as given".to_owned()),
        (UpAxis::Z, _) => (turn_to_y(&Vector3::z()).0, "up axis Z as given: turned to Y-up".to_owned()),
        (UpAxis::Auto, Some(h)) => {
            let (turn, name) = turn_to_y(&h.up);
            let stand = if characters.len() >= 2 { "the characters stand" } else { "the humanoid stands" };
            let note = if name == "+Y" {
                format!("{stand} along +Y: kept Y-up")
            } else {
                format!("{stand} along {name}: turned to Y-up (--up y to keep the file's axes)")
            };
            (turn, note)
        }
        (UpAxis::Auto, None) => match &legged {
            Some(l) => {
                let (turn, name) = turn_to_y(&l.up);
                let note = if name == "+Y" {
                    format!("the rig stands on {} legs along +Y: kept Y-up", l.legs)
                } else {
                    format!(
                        "the rig stands on {} legs along {name}: turned to Y-up (--up y to keep the file's axes)",
                        l.legs
                    )
                };
                (turn, note)
            }
            None if hand.is_some() => {
                (UnitQuaternion::identity(), "up axis taken as Y (a hand has no up; --up z for Z-up)".to_owned())
            }
            None => (UnitQuaternion::identity(), "up axis taken as Y (not a humanoid; --up z for Z-up)".to_owned()),
        },
    };
    notes.push(up_note);

    let safe = sanitized_names(&names);
    let source_names: BTreeMap<String, String> =
        safe.iter().zip(&names).filter(|(s, n)| s != n).map(|(s, n)| (s.clone(), n.clone())).collect();
    let named_roles = |h: &Humanoid| -> BTreeMap<String, String> {
        h.roles.iter().map(|(r, &j)| (r.to_string(), safe[j].clone())).collect()
    };
    let roles: BTreeMap<String, String> = human.as_ref().map(named_roles).unwrap_or_default();
    let characters_roles: Vec<Character> =
        characters.iter().map(|(first, h)| Character { root: safe[*first].clone(), roles: named_roles(h) }).collect();
    if characters.len() >= 2 {
        for (k, (first, h)) in characters.iter().enumerate() {
            notes.push(format!(
                "character {} of {} (from {}): {}",
                k + 1,
                characters.len(),
                names[*first],
                roles_note(h, &names)
            ));
        }
    } else if let Some(h) = &human {
        notes.push(roles_note(h, &names));
    }
    let humans: Vec<&Humanoid> =
        if characters.is_empty() { human.iter().collect() } else { characters.iter().map(|(_, h)| h).collect() };
    for h in humans {
        if h.mirrored {
            let role = |r: &str| h.roles.get(r).map_or("?", |&j| names[j].as_str());
            notes.push(format!(
                "warning: the capture looks mirrored: by the facing direction (from the feet to the toes) the left leg and arm, {} and {}, are on the body's right; left and right follow the names",
                role("left_thigh"),
                role("left_upper_arm")
            ));
        }
    }

    // The topology and which BVH joint each of its segments is; for the file's own hierarchy,
    // its joints' poses too, made while the topology is built.
    let many = bvh.joints.len() > 1;
    let mut posed: Vec<Poses> = Vec::new();
    let (topology, joints_of) = match topology {
        None => {
            if !source_names.is_empty() {
                let l: Vec<String> = source_names.iter().take(8).map(|(s, n)| format!("\"{n}\" as {s}")).collect();
                let more = source_names.len().saturating_sub(8);
                notes.push(format!(
                    "joint names changed to letters, digits and _: {}{}",
                    l.join(", "),
                    if more > 0 { format!(" and {more} more") } else { String::new() }
                ));
            }
            let t = if many {
                let every: Vec<usize> = (0..bvh.joints.len()).collect();
                let (t, all) =
                    rayon::join(|| own_topology(path, bvh, &safe, scale), || posed_joints(bvh, &every, scale, turn));
                posed = all;
                t?
            } else {
                own_topology(path, bvh, &safe, scale)?
            };
            // The topology orders segments from the root outwards, breadth first; a single
            // body's End Site segment is the root's frame carried to the End Site.
            // The sanitized names are unique: each segment is the one joint of its name.
            let joint_of: FxHashMap<&str, usize> = safe.iter().enumerate().map(|(k, n)| (n.as_str(), k)).collect();
            let joints = t.segments.iter().map(|s| joint_of.get(s.as_str()).copied().unwrap_or(0)).collect();
            if bvh.joints.len() == 1 {
                notes.push(format!(
                    "a single rigid body: its End Site is segment {} on a joint of its own",
                    site_name(&safe)
                ));
            }
            let root = moving_root(bvh);
            if root != 0 {
                let above: Vec<&str> = (0..bvh.joints.len())
                    .filter(|&k| !t.segments.contains(&safe[k]))
                    .map(|k| bvh.joints[k].name.as_str())
                    .collect();
                notes.push(format!(
                    "{} never turns and {} translates below it: the skeleton starts at {}",
                    above.join(", "),
                    names[root],
                    names[root]
                ));
            }
            let sliding: Vec<&str> = t
                .joints
                .iter()
                .filter(|j| j.kind == JointType::Free)
                .filter_map(|j| joint_of.get(t.segments[j.child].as_str()).map(|&k| names[k].as_str()))
                .collect();
            if !sliding.is_empty() {
                notes.push(format!(
                    "{} {} against the joint above: the joint into {} is free (three rotations and three translations)",
                    quoted(&sliding),
                    if sliding.len() == 1 { "translates" } else { "translate" },
                    if sliding.len() == 1 { "it" } else { "each" }
                ));
            }
            (t, joints)
        }
        Some(t) => {
            if characters.len() >= 2 {
                notes.push(format!(
                    "{} characters under one root: topology {} takes the first, from {} (--topology auto keeps them all; --map picks another's joints)",
                    characters.len(),
                    t.source,
                    names[characters[0].0]
                ));
            }
            map_topology(path, bvh, t, &safe, &human, opts, &mut notes)?
        }
    };
    if topology.source != "auto" {
        let mapping: Vec<String> =
            topology.segments.iter().zip(&joints_of).map(|(s, &j)| format!("{s}={}", names[j])).collect();
        notes.push(format!("BVH joints: {}", mapping.join(", ")));
    }

    // The own hierarchy's segments are its joints, each once: their poses move over (a joint's
    // last segment takes them, any before it a copy).
    let poses: Vec<Poses> = if posed.is_empty() {
        posed_joints(bvh, &joints_of, scale, turn)
    } else {
        let mut uses = vec![0usize; posed.len()];
        for &j in &joints_of {
            uses[j] += 1;
        }
        joints_of
            .iter()
            .map(|&j| {
                uses[j] -= 1;
                if uses[j] == 0 { std::mem::take(&mut posed[j]) } else { posed[j].clone() }
            })
            .collect()
    };
    let tracks: Vec<SegmentTrack> =
        topology.segments.iter().zip(poses).map(|(s, poses)| SegmentTrack { name: s.clone(), poses }).collect();
    let auto = topology.source == "auto";
    Ok(BvhRead {
        capture: Capture {
            source: path.to_owned(),
            frame_rate: 1.0 / bvh.frame_time,
            frame_count: bvh.frames,
            segments: tracks,
        },
        topology,
        notes,
        roles: if auto { roles } else { BTreeMap::new() },
        characters: if auto && characters_roles.len() >= 2 { characters_roles } else { Vec::new() },
        source_names: if auto { source_names } else { BTreeMap::new() },
        units_m: scale,
    })
}

/// The world poses of BVH joints `joints` in every frame, at `scale` metres per unit and
/// turned by `turn`. In a file of one joint, the second is its End Site's (the segment that
/// its topology gives it).
fn posed_joints(bvh: &Bvh, joints: &[usize], scale: f64, turn: UnitQuaternion<f64>) -> Vec<Poses> {
    let mut poses: Vec<Poses> = joints.iter().map(|_| Poses::with_capacity(bvh.frames)).collect();
    let turn_iso = Isometry3::from_parts(Translation3::identity(), turn);
    // A file kept as it stands (most are Y-up) is not turned at all: the same poses, without a
    // product per joint and frame (a rig of 160 joints has 11 times the tracks of a mapped one).
    let turned = turn != UnitQuaternion::identity();
    for f in 0..bvh.frames {
        let world = bvh.world(f);
        for (k, (p, &j)) in poses.iter_mut().zip(joints).enumerate() {
            let mut w = world[j];
            if bvh.joints.len() == 1 && k == 1 {
                w *= Translation3::from(bvh.joints[0].end_site.unwrap_or_else(Vector3::zeros));
            }
            let scaled = Isometry3::from_parts(Translation3::from(w.translation.vector * scale), w.rotation);
            p.push(Some(if turned { turn_iso * scaled } else { scaled }));
        }
    }
    poses
}

/// The file's own hierarchy as a topology: every joint a segment, the joint into it named
/// after it (types decided later from the motion), End Sites as chain ends, in metres.
fn own_topology(path: &Path, bvh: &Bvh, names: &[String], scale: f64) -> Result<Topology> {
    if bvh.joints.len() < 2 {
        // A single rigid body (a prop): its End Site becomes a segment of its own on a
        // joint that the motion will find fixed, so that the body has a chain to show.
        let site = site_name(names);
        return Topology::from_parts(
            "auto",
            &names[0],
            vec![(site.clone(), JointType::Spherical, names[0].clone(), site)],
            Vec::new(),
            path,
        );
    }
    let root = moving_root(bvh);
    let inside = |mut i: usize| loop {
        if i == root {
            return true;
        }
        match bvh.joints[i].parent {
            Some(p) => i = p,
            None => return false,
        }
    };
    let joints: Vec<(String, JointType, String, String)> = bvh
        .joints
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != root && inside(*i))
        .filter_map(|(i, j)| {
            // A joint whose position channels move it slides against its parent: a character's
            // hips under a shared root, a prop. The others only turn (their types come from
            // the motion).
            let kind = if slides(bvh, i, scale) { JointType::Free } else { JointType::Spherical };
            j.parent.map(|p| (names[i].clone(), kind, names[p].clone(), names[i].clone()))
        })
        .collect();
    let has_children: Vec<bool> = {
        let mut v = vec![false; bvh.joints.len()];
        for j in &bvh.joints {
            if let Some(p) = j.parent {
                v[p] = true;
            }
        }
        v
    };
    let ends: Vec<(String, Vector3<f64>)> = bvh
        .joints
        .iter()
        .enumerate()
        .filter(|(i, _)| !has_children[*i])
        .filter_map(|(i, j)| j.end_site.map(|e| (i, names[i].clone(), e * scale)))
        .map(|(i, n, e)| {
            // An End Site is a chain's end in the outputs: as far from the origin as a pose may be.
            if e.iter().all(|v| v.is_finite() && v.abs() <= crate::capture::MAX_COORDINATE_M) {
                Ok((n, e))
            } else {
                Err(Error::input(
                    path,
                    Location::default().with_line(bvh.joints[i].line),
                    format!(
                        "joint {}: its End Site lies {:.3e} m out along an axis, beyond the {:.0e} m any coordinate may be",
                        bvh.joints[i].name,
                        e.amax(),
                        crate::capture::MAX_COORDINATE_M
                    ),
                ))
            }
        })
        .collect::<Result<_>>()?;
    Topology::from_parts("auto", &names[root], joints, ends, path)
}

/// The joint the file's motion starts from: the root, or below a root that never turns (a
/// `joint_Root` that only slides, above `Hips` with position channels of their own) its only
/// child, where that child has position channels: a joint that translates relative to its
/// parent is no rotational joint, and a root that never turns loses no rotation.
pub fn moving_root(bvh: &Bvh) -> usize {
    let mut root = 0;
    loop {
        let kids: Vec<usize> = (0..bvh.joints.len()).filter(|&k| bvh.joints[k].parent == Some(root)).collect();
        let j = &bvh.joints[root];
        let still = (0..j.channels.len()).filter(|&c| matches!(j.channels[c], super::Channel::Rotation(_))).all(|c| {
            let v0 = bvh.motion[j.first_channel + c];
            (0..bvh.frames).all(|f| bvh.motion[f * bvh.channels + j.first_channel + c] == v0)
        });
        let translates = |k: usize| bvh.joints[k].channels.iter().any(|c| matches!(c, super::Channel::Position(_)));
        match kids.as_slice() {
            [k] if still && translates(*k) => root = *k,
            _ => return root,
        }
    }
}

/// A joint whose position in its parent (from its position channels) strays further than this
/// from its mean (metres) slides against the parent: a turning joint could not follow it
/// within the millimetre the output's joints keep to. Less is an exporter's rounding (Blender
/// writes position channels for every joint, 1e-5 units apart) or a twitch a turning joint
/// follows closely enough.
pub const FREE_SLIDE_M: f64 = 1e-3;

/// Whether joint `j`, at `scale` metres per unit, slides against its parent: its position
/// channels move it more than [`FREE_SLIDE_M`] from its mean position in some frame.
fn slides(bvh: &Bvh, j: usize, scale: f64) -> bool {
    let joint = &bvh.joints[j];
    let axes: Vec<(usize, usize)> = joint
        .channels
        .iter()
        .enumerate()
        .filter_map(|(c, ch)| match ch {
            super::Channel::Position(a) => Some((c, *a)),
            super::Channel::Rotation(_) => None,
        })
        .collect();
    if axes.is_empty() || bvh.frames == 0 {
        return false;
    }
    let position = |f: usize| {
        let mut p = Vector3::zeros();
        for &(c, a) in &axes {
            p[a] = bvh.motion[f * bvh.channels + joint.first_channel + c];
        }
        p
    };
    let mean = (0..bvh.frames).map(position).sum::<Vector3<f64>>() / bvh.frames as f64;
    (0..bvh.frames).any(|f| (position(f) - mean).norm() * scale > FREE_SLIDE_M)
}

/// The name of a single-joint file's End Site segment.
fn site_name(names: &[String]) -> String {
    let mut base = names[0].clone();
    base.truncate(58);
    base + "_site"
}

/// A given topology's segments as BVH joints: `--map` first, then the humanoid roles, then a
/// joint of the same name. Segments the file lacks are cut away (with a note) as long as a
/// connected part is left; otherwise the error lists every segment that is missing.
fn map_topology(
    path: &Path,
    bvh: &Bvh,
    topology: &Topology,
    safe: &[String],
    human: &Option<Humanoid>,
    opts: &BvhOptions,
    notes: &mut Vec<String>,
) -> Result<(Topology, Vec<usize>)> {
    let find =
        |name: &str| bvh.joints.iter().position(|j| j.name == name).or_else(|| safe.iter().position(|s| s == name));
    let mut found: BTreeMap<String, usize> = BTreeMap::new();
    let mut missing = Vec::new();
    for seg in &topology.segments {
        let j = if let Some(b) = opts.map.get(seg) {
            match find(b) {
                Some(j) => Some(j),
                None => {
                    let have: Vec<&str> = bvh.joints.iter().map(|j| j.name.as_str()).collect();
                    return Err(Error::input(
                        path,
                        Location::segment(seg),
                        format!(
                            "the map names BVH joint \"{b}\", which the file does not have; it has {}",
                            quoted(&have)
                        ),
                    ));
                }
            }
        } else {
            human.as_ref().and_then(|h| h.roles.get(seg.as_str()).copied()).or_else(|| find(seg))
        };
        match j {
            Some(j) => {
                found.insert(seg.clone(), j);
            }
            None => missing.push(seg.clone()),
        }
    }
    let present: Vec<String> = found.keys().cloned().collect();
    let cut = if missing.is_empty() { Ok((topology.clone(), None)) } else { topology.restricted_to(&present) };
    match cut {
        Ok((t, note)) => {
            if let Some(n) = note {
                notes.push(n);
            }
            let joints = t.segments.iter().map(|s| found[s]).collect();
            Ok((t, joints))
        }
        Err(_) => {
            let have: Vec<&str> = bvh.joints.iter().map(|j| j.name.as_str()).collect();
            Err(Error::input(
                path,
                Location::default(),
                format!(
                    "no BVH joint maps onto segments {}; give them with --map '{{\"{}\": \"JOINT\", ...}}' (a file or inline JSON). The file has {}",
                    missing.join(", "),
                    missing[0],
                    quoted(&have)
                ),
            ))
        }
    }
}
