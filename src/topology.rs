//! The joint tree: segments connected by spherical, revolute, fixed and free joints, with the built-in
//! skeletons `human` (the seed's five chains from the chest) and `human-pelvis`.

use crate::capture::MAX_COORDINATE_M;
use crate::error::{Error, Location, Result};
use nalgebra::Vector3;
use rustc_hash::{FxHashMap, FxHashSet};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// The kind of a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointType {
    /// Three rotational degrees of freedom about a point (the joint centre).
    Spherical,
    /// One rotational degree of freedom about an axis.
    Revolute,
    /// No degree of freedom: the child moves with the parent; its point is the child's origin.
    Fixed,
    /// Six degrees of freedom (three rotations, three translations): the child's whole pose
    /// relative to the parent, per frame; its point is the child's origin.
    Free,
}

impl JointType {
    /// The name used in topology files and reports.
    pub fn name(self) -> &'static str {
        match self {
            JointType::Spherical => "spherical",
            JointType::Revolute => "revolute",
            JointType::Fixed => "fixed",
            JointType::Free => "free",
        }
    }
}

/// One joint of the tree; `parent` and `child` index [`Topology::segments`].
#[derive(Debug, Clone)]
pub struct TopoJoint {
    pub name: String,
    pub kind: JointType,
    pub parent: usize,
    pub child: usize,
    /// The chain name the topology gives this joint, if any.
    pub chain: Option<String>,
}

/// A serial chain from the root to a leaf segment.
#[derive(Debug, Clone)]
pub struct Chain {
    pub name: String,
    /// Joint indices, root outward.
    pub joints: Vec<usize>,
    /// The chain's last segment (a leaf).
    pub end_segment: usize,
}

/// A validated joint tree. Segments are ordered parents before children (the root first) and
/// so are joints; joint `j` moves segment `joints[j].child`.
#[derive(Debug, Clone, Default)]
pub struct Topology {
    /// Where the topology came from (`human`, `human-pelvis` or a file), for messages.
    pub source: String,
    pub segments: Vec<String>,
    pub joints: Vec<TopoJoint>,
    /// For each segment, the joint that attaches it to its parent (`None` for the root).
    pub parent_joint: Vec<Option<usize>>,
    /// For each segment, the joints that hang from it.
    pub child_joints: Vec<Vec<usize>>,
    /// For each leaf segment, the chain's end point in that segment's frame, in metres.
    pub end_points: Vec<Vector3<f64>>,
    pub chains: Vec<Chain>,
}

/// A joint as written in a topology description, before validation.
struct JointSpec {
    name: String,
    kind: JointType,
    parent: String,
    child: String,
    chain: Option<String>,
}

fn spec(name: &str, kind: JointType, parent: &str, child: &str, chain: Option<&str>) -> JointSpec {
    JointSpec { name: name.into(), kind, parent: parent.into(), child: child.into(), chain: chain.map(str::to_owned) }
}

fn limb_specs(root: &str, hips_on: &str) -> Vec<JointSpec> {
    use JointType::{Revolute as R, Spherical as S};
    let mut v = vec![spec("neck", S, root, "head", Some("head"))];
    for side in ["left", "right"] {
        let arm = format!("{side}_arm");
        let leg = format!("{side}_leg");
        let a = Some(arm.as_str());
        let l = Some(leg.as_str());
        let s = |x: &str| format!("{side}_{x}");
        v.push(spec(&s("shoulder"), S, root, &s("upper_arm"), a));
        v.push(spec(&s("elbow"), R, &s("upper_arm"), &s("forearm"), a));
        v.push(spec(&s("wrist"), R, &s("forearm"), &s("hand"), a));
        v.push(spec(&s("hip"), S, hips_on, &s("thigh"), l));
        v.push(spec(&s("knee"), R, &s("thigh"), &s("shank"), l));
        v.push(spec(&s("ankle"), R, &s("shank"), &s("foot"), l));
    }
    v
}

impl Topology {
    /// The seed's skeleton: root `chest`; neck (S); arms and legs S-R-R.
    pub fn human() -> Topology {
        Self::build("human".into(), "chest", limb_specs("chest", "chest"), Vec::new(), Path::new("human"))
            .expect("the built-in topology is valid")
    }

    /// `human` with root `pelvis`, a spherical `spine` joint to the chest, hips on the pelvis.
    pub fn human_pelvis() -> Topology {
        let mut joints = vec![spec("spine", JointType::Spherical, "pelvis", "chest", None)];
        joints.extend(limb_specs("chest", "pelvis"));
        Self::build("human-pelvis".into(), "pelvis", joints, Vec::new(), Path::new("human-pelvis"))
            .expect("the built-in topology is valid")
    }

    /// `human`, `human-pelvis`, or the path of a topology file.
    pub fn from_arg(arg: &str) -> Result<Topology> {
        match arg {
            "human" => Ok(Self::human()),
            "human-pelvis" => Ok(Self::human_pelvis()),
            path => Self::read(Path::new(path)),
        }
    }

    /// Reads a topology file: `{ "root": ..., "joints": [ {name, type, parent, child}, ... ] }`.
    pub fn read(path: &Path) -> Result<Topology> {
        let text = std::fs::read(path).map_err(|source| Error::Read { path: path.to_owned(), source })?;
        // A UTF-8 byte-order mark (Windows editors write one) is not part of the JSON.
        let text = text.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(&text);
        let value: Value = serde_json::from_slice(text)
            .map_err(|e| Error::input(path, Location::default().with_line(e.line()), format!("not valid JSON: {e}")))?;
        Self::from_json(path, &value)
    }

    /// Builds a topology from a parsed topology file.
    pub fn from_json(path: &Path, value: &Value) -> Result<Topology> {
        let bad = |at: Location, m: String| Error::input(path, at, m);
        let obj =
            value.as_object().ok_or_else(|| bad(Location::default(), "a topology file is a JSON object".into()))?;
        let root = obj
            .get("root")
            .and_then(Value::as_str)
            .ok_or_else(|| bad(Location::field("root"), "missing or not a string".into()))?;
        let joints = obj
            .get("joints")
            .and_then(Value::as_array)
            .ok_or_else(|| bad(Location::field("joints"), "missing or not a list".into()))?;
        let mut specs = Vec::new();
        let mut ends = Vec::new();
        for (i, j) in joints.iter().enumerate() {
            let field = format!("joints[{i}]");
            let at = || Location::field(&field);
            let j = j.as_object().ok_or_else(|| bad(at(), "is not an object".into()))?;
            let text = |key: &str| -> Result<String> {
                j.get(key)
                    .and_then(Value::as_str)
                    .map(str::to_owned)
                    .ok_or_else(|| bad(Location::field(&format!("{field}.{key}")), "missing or not a string".into()))
            };
            let name = text("name")?;
            let kind = match text("type")?.as_str() {
                "spherical" => JointType::Spherical,
                "revolute" => JointType::Revolute,
                "fixed" => JointType::Fixed,
                "free" => JointType::Free,
                other => {
                    return Err(bad(
                        Location::joint(&name).with_field("type"),
                        format!(
                            "unknown joint type \"{other}\", expected \"spherical\", \"revolute\", \"fixed\" or \"free\""
                        ),
                    ));
                }
            };
            let parent = text("parent")?;
            let child = text("child")?;
            let chain = j.get("chain").and_then(Value::as_str).map(str::to_owned);
            if let Some(end) = j.get("end") {
                ends.push((child.clone(), parse_point(path, &format!("{field}.end"), end)?));
            }
            specs.push(JointSpec { name, kind, parent, child, chain });
        }
        if let Some(e) = obj.get("ends") {
            let e = e.as_object().ok_or_else(|| bad(Location::field("ends"), "is not an object".into()))?;
            for (seg, p) in e {
                ends.push((seg.clone(), parse_point(path, &format!("ends.{seg}"), p)?));
            }
        }
        Self::build(path.display().to_string(), root, specs, ends, path)
    }

    fn build(
        source: String,
        root: &str,
        specs: Vec<JointSpec>,
        ends: Vec<(String, Vector3<f64>)>,
        path: &Path,
    ) -> Result<Topology> {
        let path: PathBuf = path.to_owned();
        let bad = |at: Location, m: String| Error::input(&path, at, m);
        check_name(root).map_err(|m| bad(Location::field("root"), format!("segment name \"{root}\" {m}")))?;
        if specs.is_empty() {
            return Err(bad(Location::field("joints"), "is empty: a skeleton needs at least one joint".into()));
        }
        // Lookups by name (a BVH rig may have hundreds of joints): each segment name gets a
        // number once, and the tree is walked by number.
        let mut names: FxHashSet<&str> = FxHashSet::with_capacity_and_hasher(specs.len(), Default::default());
        let mut id: FxHashMap<&str, usize> = FxHashMap::with_capacity_and_hasher(specs.len() + 1, Default::default());
        id.insert(root, 0);
        fn number<'a>(id: &mut FxHashMap<&'a str, usize>, name: &'a str) -> usize {
            let next = id.len();
            *id.entry(name).or_insert(next)
        }
        // Per spec, its parent's and child's numbers; per number, the spec that moves it.
        let mut ends_of: Vec<(usize, usize)> = Vec::with_capacity(specs.len());
        let mut moved_by: Vec<Option<usize>> = vec![None; specs.len() + 1];
        for (i, s) in specs.iter().enumerate() {
            check_name(&s.name).map_err(|m| bad(Location::joint(&s.name), format!("joint name {m}")))?;
            for seg in [&s.parent, &s.child] {
                check_name(seg).map_err(|m| bad(Location::joint(&s.name), format!("segment name \"{seg}\" {m}")))?;
            }
            if !names.insert(&s.name) {
                return Err(bad(Location::joint(&s.name), "joint name appears twice".into()));
            }
            if s.parent == s.child {
                return Err(bad(Location::joint(&s.name), format!("joins segment {} to itself", s.parent)));
            }
            if s.child == root {
                return Err(bad(
                    Location::joint(&s.name),
                    format!("has the root segment {root} as its child: the root has no parent"),
                ));
            }
            let (p, c) = (number(&mut id, &s.parent), number(&mut id, &s.child));
            if moved_by.len() <= p.max(c) {
                moved_by.resize(p.max(c) + 1, None);
            }
            if let Some(o) = moved_by[c] {
                return Err(bad(
                    Location::segment(&s.child),
                    format!("has two parents: joints {} and {} both move it", specs[o].name, s.name),
                ));
            }
            moved_by[c] = Some(i);
            ends_of.push((p, c));
        }
        // Walk the tree from the root: parents before children. Each number's specs, in spec
        // order, as one list cut at `first` (no list per segment).
        let n = moved_by.len();
        let mut first = vec![0usize; n + 1];
        for &(p, _) in &ends_of {
            first[p + 1] += 1;
        }
        for k in 0..n {
            first[k + 1] += first[k];
        }
        let mut hanging = vec![0usize; specs.len()];
        let mut next = first.clone();
        for (i, &(p, _)) in ends_of.iter().enumerate() {
            hanging[next[p]] = i;
            next[p] += 1;
        }
        // Per number, the segment's place in the walk; the specs in walk order (`order[k]`
        // moves segment k + 1).
        let mut place = vec![usize::MAX; n];
        place[0] = 0;
        let mut walked = vec![0usize];
        let mut order: Vec<usize> = Vec::with_capacity(specs.len());
        let mut k = 0;
        while k < walked.len() {
            let at = walked[k];
            for &i in &hanging[first[at]..first[at + 1]] {
                order.push(i);
                let c = ends_of[i].1;
                place[c] = order.len();
                walked.push(c);
            }
            k += 1;
        }
        if order.len() != specs.len() {
            let mut walked_spec = vec![false; specs.len()];
            for &i in &order {
                walked_spec[i] = true;
            }
            let lost: Vec<&str> =
                specs.iter().enumerate().filter(|(i, _)| !walked_spec[*i]).map(|(_, s)| s.name.as_str()).collect();
            return Err(bad(
                Location::joint(lost[0]),
                format!(
                    "is not connected to the root segment {root}: joints {} form a cycle or a separate tree",
                    lost.join(", ")
                ),
            ));
        }
        let ns = order.len() + 1;
        let ends_at: Vec<(usize, usize)> = order.iter().map(|&i| (place[ends_of[i].0], place[ends_of[i].1])).collect();
        let mut parent_joint = vec![None; ns];
        let mut child_joints = vec![Vec::new(); ns];
        for (j, &(p, c)) in ends_at.iter().enumerate() {
            parent_joint[c] = Some(j);
            child_joints[p].push(j);
        }
        let mut end_points = vec![Vector3::zeros(); ns];
        for (seg, p) in ends {
            let Some(i) = id.get(seg.as_str()).map(|&n| place[n]).filter(|&p| p != usize::MAX) else {
                return Err(bad(Location::segment(&seg), "has an end point but is not in the tree".into()));
            };
            if !child_joints[i].is_empty() {
                return Err(bad(
                    Location::segment(&seg),
                    "has an end point but is not the last segment of a chain".into(),
                ));
            }
            end_points[i] = p;
        }
        // The names move from the specs into the topology (the lookups by name are done).
        drop((id, names));
        let mut specs = specs;
        let mut segments = Vec::with_capacity(ns);
        segments.push(root.to_owned());
        segments.extend(order.iter().map(|&i| std::mem::take(&mut specs[i].child)));
        let joints: Vec<TopoJoint> = order
            .iter()
            .zip(&ends_at)
            .map(|(&i, &(parent, child))| {
                let s = &mut specs[i];
                TopoJoint { name: std::mem::take(&mut s.name), kind: s.kind, parent, child, chain: s.chain.take() }
            })
            .collect();
        let mut chains = Vec::new();
        for (leaf, _) in segments.iter().enumerate().filter(|(i, _)| child_joints[*i].is_empty() && *i != 0) {
            let mut path_joints = Vec::new();
            let mut s = leaf;
            while let Some(j) = parent_joint[s] {
                path_joints.push(j);
                s = joints[j].parent;
            }
            path_joints.reverse();
            let last = *path_joints.last().expect("a leaf has a parent joint");
            let name = joints[last].chain.clone().unwrap_or_else(|| segments[leaf].clone());
            chains.push(Chain { name, joints: path_joints, end_segment: leaf });
        }
        Ok(Topology { source, segments, joints, parent_joint, child_joints, end_points, chains })
    }

    /// A topology from its parts: `joints` as (name, type, parent segment, child segment),
    /// `ends` as (leaf segment, end point in its frame in metres); `path` names it in messages.
    pub fn from_parts(
        source: &str,
        root: &str,
        joints: Vec<(String, JointType, String, String)>,
        ends: Vec<(String, Vector3<f64>)>,
        path: &Path,
    ) -> Result<Topology> {
        let specs = joints
            .into_iter()
            .map(|(name, kind, parent, child)| JointSpec { name, kind, parent, child, chain: None })
            .collect();
        Self::build(source.to_owned(), root, specs, ends, path)
    }

    /// This topology cut to the segments in `present`: the largest connected part of the tree
    /// they form (the one nearer the root on a tie), rooted at its topmost segment. The note
    /// says what was left out; `None` when nothing was. An error when fewer than two
    /// connected segments are present.
    pub fn restricted_to(&self, present: &[String]) -> Result<(Topology, Option<String>)> {
        let ns = self.segments.len();
        let present: FxHashSet<&str> = present.iter().map(String::as_str).collect();
        let keep: Vec<bool> = self.segments.iter().map(|s| present.contains(s.as_str())).collect();
        if keep.iter().all(|&k| k) {
            return Ok((self.clone(), None));
        }
        // Each kept segment's topmost kept ancestor reached through kept segments.
        let mut top = vec![usize::MAX; ns];
        for s in 0..ns {
            if !keep[s] {
                continue;
            }
            top[s] = match self.parent_joint[s] {
                Some(j) if keep[self.joints[j].parent] => top[self.joints[j].parent],
                _ => s,
            };
        }
        let mut best: Option<(usize, usize)> = None;
        for s in 0..ns {
            if keep[s] && top[s] == s {
                let size = top.iter().filter(|&&t| t == s).count();
                if best.is_none_or(|(b, _)| size > b) {
                    best = Some((size, s));
                }
            }
        }
        let path = Path::new(&self.source);
        let Some((_, root)) = best.filter(|(size, _)| *size >= 2) else {
            return Err(Error::input(
                path,
                Location::default(),
                format!("the input has no two connected segments of topology {}", self.source),
            ));
        };
        let inside: Vec<bool> = (0..ns).map(|s| keep[s] && top[s] == root).collect();
        let cut = self.part(root, &inside)?;
        let left_out: Vec<&str> = (0..ns).filter(|&s| !inside[s]).map(|s| self.segments[s].as_str()).collect();
        let note = format!(
            "topology {} cut to the {} segments the input has (root {}): without {}",
            self.source,
            cut.segments.len(),
            cut.segments[0],
            left_out.join(", ")
        );
        Ok((cut, Some(note)))
    }

    /// The part of this topology rooted at segment `root` that holds the segments `inside`
    /// marks (a connected part: each one's parent joint, but the root's, joins it to another
    /// inside), with their joints, chain names and end points. An error when it has no joint.
    pub fn part(&self, root: usize, inside: &[bool]) -> Result<Topology> {
        let specs: Vec<JointSpec> = self
            .joints
            .iter()
            .filter(|j| inside[j.parent] && inside[j.child] && j.child != root)
            .map(|j| JointSpec {
                name: j.name.clone(),
                kind: j.kind,
                parent: self.segments[j.parent].clone(),
                child: self.segments[j.child].clone(),
                chain: j.chain.clone(),
            })
            .collect();
        let ends: Vec<(String, Vector3<f64>)> = (0..self.segments.len())
            .filter(|&s| inside[s] && self.child_joints[s].is_empty())
            .map(|s| (self.segments[s].clone(), self.end_points[s]))
            .collect();
        Self::build(self.source.clone(), &self.segments[root], specs, ends, Path::new(&self.source))
    }

    /// [`chain_of`](Self::chain_of) of every joint, in one pass over the chains.
    pub fn chain_names(&self) -> Vec<&str> {
        let mut first: Vec<Option<&str>> = vec![None; self.joints.len()];
        for c in &self.chains {
            for &j in &c.joints {
                first[j].get_or_insert(c.name.as_str());
            }
        }
        self.joints.iter().zip(first).map(|(j, f)| j.chain.as_deref().or(f).unwrap_or("")).collect()
    }

    /// The chain a joint is reported in: its own `chain` name, or the first chain through it.
    pub fn chain_of(&self, joint: usize) -> &str {
        if let Some(c) = &self.joints[joint].chain {
            return c;
        }
        self.chains.iter().find(|c| c.joints.contains(&joint)).map(|c| c.name.as_str()).unwrap_or("")
    }

    /// The joints from the root to `segment`, root outward.
    pub fn path_to(&self, segment: usize) -> Vec<usize> {
        let mut depth = 0;
        let mut s = segment;
        while let Some(j) = self.parent_joint[s] {
            depth += 1;
            s = self.joints[j].parent;
        }
        let mut v = Vec::with_capacity(depth);
        let mut s = segment;
        while let Some(j) = self.parent_joint[s] {
            v.push(j);
            s = self.joints[j].parent;
        }
        v.reverse();
        v
    }

    /// The joint before `joint` along its chain (the parent segment's own parent joint).
    pub fn previous_joint(&self, joint: usize) -> Option<usize> {
        self.parent_joint[self.joints[joint].parent]
    }
}

/// Joint and segment names: `[A-Za-z0-9_]`, 1 to 63 bytes.
fn check_name(name: &str) -> std::result::Result<(), String> {
    if name.is_empty() {
        return Err("is empty".into());
    }
    if name.len() > 63 {
        return Err(format!("is {} bytes long, at most 63 are allowed", name.len()));
    }
    // Byte by byte: the first byte outside the set starts the character to name (the bytes
    // before it are ASCII).
    if let Some(i) = name.bytes().position(|b| !(b.is_ascii_alphanumeric() || b == b'_')) {
        let c = name[i..].chars().next().expect("a character starts there");
        return Err(format!("\"{name}\" holds '{c}': only letters, digits and _ are allowed"));
    }
    Ok(())
}

fn parse_point(path: &Path, field: &str, v: &Value) -> Result<Vector3<f64>> {
    let a = v.as_array().filter(|a| a.len() == 3);
    let nums: Option<Vec<f64>> = a.map(|a| a.iter().filter_map(Value::as_f64).collect());
    match nums {
        Some(n) if n.len() == 3 && n.iter().all(|x| x.abs() <= MAX_COORDINATE_M) => Ok(Vector3::new(n[0], n[1], n[2])),
        Some(n) if n.len() == 3 => Err(Error::input(
            path,
            Location::field(field),
            format!("is more than {MAX_COORDINATE_M:e} m from the segment's origin"),
        )),
        _ => Err(Error::input(path, Location::field(field), "is not a point [x, y, z] of three numbers")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn human_has_five_chains_from_the_chest() {
        let t = Topology::human();
        assert_eq!(t.segments[0], "chest");
        assert_eq!(t.joints.len(), 13);
        let names: Vec<&str> = t.chains.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["head", "left_arm", "left_leg", "right_arm", "right_leg"]);
        let arm = t.chains.iter().find(|c| c.name == "left_arm").unwrap();
        let joints: Vec<&str> = arm.joints.iter().map(|&j| t.joints[j].name.as_str()).collect();
        assert_eq!(joints, ["left_shoulder", "left_elbow", "left_wrist"]);
        assert_eq!(t.segments[arm.end_segment], "left_hand");
    }

    #[test]
    fn human_pelvis_puts_the_spine_first() {
        let t = Topology::human_pelvis();
        assert_eq!(t.segments[0], "pelvis");
        let arm = t.chains.iter().find(|c| c.name == "left_arm").unwrap();
        assert_eq!(t.joints[arm.joints[0]].name, "spine");
        let leg = t.chains.iter().find(|c| c.name == "left_leg").unwrap();
        assert_eq!(t.joints[leg.joints[0]].name, "left_hip");
        assert_eq!(t.chain_of(0), "head");
    }

    #[test]
    fn a_topology_is_cut_to_the_segments_present() {
        let t = Topology::human_pelvis();
        let legs: Vec<String> = ["pelvis", "left_thigh", "left_shank", "left_foot", "right_thigh", "right_shank"]
            .map(String::from)
            .to_vec();
        let (cut, note) = t.restricted_to(&legs).unwrap();
        assert_eq!(cut.segments.len(), 6);
        assert_eq!(cut.segments[0], "pelvis");
        let note = note.unwrap();
        assert!(note.contains("without chest") && note.contains("right_foot"), "{note}");
        // The right leg's chain now ends at the shank, at its origin.
        assert!(cut.chains.iter().any(|c| cut.segments[c.end_segment] == "right_shank"));
        // Upper body only: the chest becomes the root.
        let upper: Vec<String> = t
            .segments
            .iter()
            .filter(|s| !s.contains("thigh") && !s.contains("shank") && !s.contains("foot") && *s != "pelvis")
            .cloned()
            .collect();
        let (cut, _) = t.restricted_to(&upper).unwrap();
        assert_eq!(cut.segments[0], "chest");
        assert_eq!(cut.joints.len(), 7);
        // Everything present: unchanged, no note.
        assert!(t.restricted_to(&t.segments).unwrap().1.is_none());
        // Nothing connected: an error.
        assert!(t.restricted_to(&["head".to_string(), "left_foot".to_string()]).is_err());
    }

    #[test]
    fn cycles_and_two_parents_are_rejected() {
        let cyc = serde_json::json!({"root": "a", "joints": [
            {"name": "j1", "type": "spherical", "parent": "a", "child": "b"},
            {"name": "j2", "type": "spherical", "parent": "c", "child": "d"},
            {"name": "j3", "type": "spherical", "parent": "d", "child": "c"}]});
        let e = Topology::from_json(Path::new("t.json"), &cyc).unwrap_err().to_string();
        assert!(e.contains("cycle"), "{e}");
        let two = serde_json::json!({"root": "a", "joints": [
            {"name": "j1", "type": "spherical", "parent": "a", "child": "b"},
            {"name": "j2", "type": "revolute", "parent": "a", "child": "b"}]});
        let e = Topology::from_json(Path::new("t.json"), &two).unwrap_err().to_string();
        assert!(e.contains("two parents"), "{e}");
    }

    /// Regression: a long name with a multi-byte character across byte 20 panicked while the
    /// error message was being cut.
    #[test]
    fn a_long_name_with_multibyte_characters_is_an_error() {
        let name = format!("{}{}", "a".repeat(19), "é".repeat(30));
        let t = serde_json::json!({"root": "chest", "joints": [
            {"name": "j", "type": "spherical", "parent": "chest", "child": name}]});
        let e = Topology::from_json(Path::new("t.json"), &t).unwrap_err().to_string();
        assert!(e.contains("bytes long"), "{e}");
    }

    #[test]
    fn an_end_point_far_away_is_an_error() {
        let t = serde_json::json!({"root": "a", "joints": [
            {"name": "j", "type": "spherical", "parent": "a", "child": "b", "end": [1e308, 0, 0]}]});
        let e = Topology::from_json(Path::new("t.json"), &t).unwrap_err().to_string();
        assert!(e.contains("joints[0].end") && e.contains("from the segment's origin"), "{e}");
    }
}
