//! `--topology auto` on BVH files of known skeletons: generated captures solved and written as
//! BVH, then renamed, rescaled and turned Z-up. The joint types synthesized from the motion
//! are the true ones, the names are kept (made safe), units and up axis are found, and the
//! output's joints follow the input's.

mod common;

use common::kinsynth;
use std::path::Path;

fn report(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn types(rep: &serde_json::Value) -> Vec<(String, String)> {
    rep["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| (j["name"].as_str().unwrap().to_owned(), j["type"].as_str().unwrap().to_owned()))
        .collect()
}

fn notes(rep: &serde_json::Value) -> Vec<String> {
    rep["notes"].as_array().map_or(Vec::new(), |n| n.iter().map(|x| x.as_str().unwrap().to_owned()).collect())
}

/// A generated human-pelvis capture (no noise), solved and written as a BVH in centimetres.
fn generated_bvh(d: &Path) -> String {
    let r =
        kinsynth(d, &["generate", "--out", "p.json", "--frames", "240", "--seed", "5", "--topology", "human-pelvis"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let r = kinsynth(
        d,
        &["solve", "p.json", "--topology", "human-pelvis", "--bvh", "g.bvh", "--bvh-units", "cm", "--quiet"],
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    std::fs::read_to_string(d.join("g.bvh")).unwrap()
}

/// The same motion with joints renamed (`left_` → `Char 1:L `), lengths in inches and the
/// whole turned Z-up by a constant root rotation above it.
fn disguised(bvh: &str) -> String {
    let mut out = String::new();
    let mut motion = false;
    let mut after_time = false;
    for line in bvh.lines() {
        let t: Vec<&str> = line.split_whitespace().collect();
        if motion && after_time {
            // World's three rotation values, then the pelvis position in inches.
            let mut v: Vec<String> = vec!["90".into(), "0".into(), "0".into()];
            for (k, x) in t.iter().enumerate() {
                let x: f64 = x.parse().unwrap();
                v.push(if k < 3 { format!("{:.9}", x / 2.54) } else { x.to_string() });
            }
            out.push_str(&v.join(" "));
            out.push('\n');
            continue;
        }
        match t.first().copied() {
            Some("ROOT") => {
                out.push_str("ROOT World\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Xrotation Yrotation Zrotation\n");
                out.push_str(&format!("JOINT {}\n", t[1]));
            }
            Some("JOINT") => {
                let name = t[1].replace("left_", "Char 1:L ").replace("right_", "Char 1:R ");
                out.push_str(&format!("JOINT {name}\n"));
            }
            Some("OFFSET") => {
                let v: Vec<String> =
                    t[1..].iter().map(|x| format!("{:.9}", x.parse::<f64>().unwrap() / 2.54)).collect();
                out.push_str(&format!("OFFSET {}\n", v.join(" ")));
            }
            Some("MOTION") => {
                out.push_str("}\nMOTION\n");
                motion = true;
            }
            Some("Frame") => {
                out.push_str(line);
                out.push('\n');
                after_time = true;
            }
            _ => {
                out.push_str(line);
                out.push('\n');
            }
        }
    }
    out
}

#[test]
fn joint_types_names_units_and_up_are_synthesized_from_a_generated_bvh() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let bvh = generated_bvh(d);
    let r = kinsynth(d, &["solve", "g.bvh", "--report", "a.json", "--bvh", "a.bvh", "--glb", "a.glb"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stderr.contains("note: BVH units taken as cm"), "{}", r.stderr);
    let rep = report(&d.join("a.json"));
    assert_eq!(rep["root"], "pelvis");
    // The BVH joint into each segment is named after the human-pelvis joint it was: knees,
    // ankles, elbows and wrists were hinges, and only those come out revolute.
    for (name, kind) in types(&rep) {
        let hinge = ["knee", "ankle", "elbow", "wrist"].iter().any(|h| name.ends_with(h));
        assert_eq!(kind, if hinge { "revolute" } else { "spherical" }, "{name}");
    }
    for j in rep["joints"].as_array().unwrap() {
        let (off, tol) = (j["off_axis_rms_deg"].as_f64().unwrap(), j["hinge_tolerance_deg"].as_f64().unwrap());
        assert_eq!(j["type"] == "revolute", off <= tol, "{}: off-axis {off}°, tolerance {tol}°", j["name"]);
    }
    assert_eq!(rep["roles"]["left_thigh"], "left_hip");
    assert_eq!(rep["roles"]["right_forearm"], "right_elbow");

    // Disguised: inches, Z-up, names with a namespace and spaces.
    std::fs::write(d.join("z.bvh"), disguised(&bvh)).unwrap();
    let r = kinsynth(d, &["solve", "z.bvh", "--report", "z.json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let z = report(&d.join("z.json"));
    let n = notes(&z);
    assert!(n.iter().any(|x| x.starts_with("BVH units taken as in ")), "{n:?}");
    assert!(n.iter().any(|x| x.contains("stands along +Z: turned to Y-up")), "{n:?}");
    assert!(n.iter().any(|x| x.contains("World never turns")), "{n:?}");
    assert!(n.iter().any(|x| x.contains("\"Char 1:L knee\" as Char_1_L_knee")), "{n:?}");
    assert_eq!(z["roles"]["left_thigh"], "Char_1_L_hip");
    assert_eq!(z["roles"]["right_hand"], "Char_1_R_wrist");
    let joint = |rep: &serde_json::Value, name: &str| {
        rep["joints"].as_array().unwrap().iter().find(|j| j["name"] == name).cloned().unwrap()
    };
    assert_eq!(joint(&z, "Char_1_L_knee")["source_name"], "Char 1:L knee");
    // Same types, and the same joint positions: the turn and the unit undone exactly.
    for (name, kind) in types(&rep) {
        let zname = name.replace("left_", "Char_1_L_").replace("right_", "Char_1_R_");
        let zj = joint(&z, &zname);
        assert_eq!(zj["type"].as_str().unwrap(), kind, "{zname}");
        let (a, b) = (&joint(&rep, &name)["positions"], &zj["positions"]);
        for f in [0usize, 100, 239] {
            for k in 0..3 {
                let (x, y) = (a[f][k].as_f64().unwrap(), b[f][k].as_f64().unwrap());
                assert!((x - y).abs() < 1e-6, "{name} frame {f}: {x} vs {y}");
            }
        }
    }
    // Told the axes and the unit, kinsynth takes them.
    let r = kinsynth(d, &["solve", "z.bvh", "--report", "y.json", "--up", "y", "--input-units", "0.0254", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let n = notes(&report(&d.join("y.json")));
    assert!(n.iter().any(|x| x == "up axis Y as given"), "{n:?}");
    assert!(n.iter().any(|x| x.starts_with("BVH units given: 0.0254 m each")), "{n:?}");
    // human-pelvis through the roles, no --map.
    let r = kinsynth(d, &["solve", "z.bvh", "--topology", "human-pelvis", "--report", "h.json", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let h = report(&d.join("h.json"));
    assert_eq!(h["joints"].as_array().unwrap().len(), 14);
    assert!(notes(&h).iter().any(|x| x.contains("left_thigh=Char 1:L hip")), "{:?}", notes(&h));
}

#[test]
fn a_fixed_joint_is_found_and_does_not_animate() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let topo = r#"{"root": "base", "joints": [
        {"name": "shoulder", "type": "spherical", "parent": "base", "child": "arm"},
        {"name": "mount", "type": "fixed", "parent": "arm", "child": "bracket"},
        {"name": "hinge", "type": "revolute", "parent": "bracket", "child": "tool"}]}"#;
    std::fs::write(d.join("t.json"), topo).unwrap();
    let r = kinsynth(
        d,
        &["generate", "--out", "p.json", "--truth", "truth.json", "--frames", "200", "--topology", "t.json"],
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    // The pose file solves with the fixed joint as given.
    let r =
        kinsynth(d, &["solve", "p.json", "--topology", "t.json", "--report", "r.json", "--bvh", "g.bvh", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let rep = report(&d.join("r.json"));
    assert_eq!(types(&rep)[1], ("mount".to_owned(), "fixed".to_owned()));
    let r = kinsynth(d, &["evaluate", "--truth", "truth.json", "--report", "r.json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    // Its BVH, read under auto: the types come back from the motion alone.
    let r = kinsynth(d, &["solve", "g.bvh", "--report", "a.json", "--glb", "a.glb", "--bvh", "a.bvh", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let a = report(&d.join("a.json"));
    let kinds: Vec<String> = types(&a).into_iter().map(|(_, k)| k).collect();
    assert_eq!(kinds, ["spherical", "fixed", "revolute"], "{a:?}");
    assert!(a.get("roles").is_none(), "not a humanoid");
    // In the glTF the fixed joint's node has no animation channel; the others do.
    let (doc, _, _) = gltf::import(d.join("a.glb")).unwrap();
    let anim = doc.animations().next().unwrap();
    let animated: Vec<String> =
        anim.channels().map(|c| c.target().node().name().unwrap_or_default().to_owned()).collect();
    assert!(!animated.iter().any(|n| n == "mount"), "{animated:?}");
    assert!(animated.iter().any(|n| n == "hinge"), "{animated:?}");
}

#[test]
fn a_quadruped_keeps_its_skeleton_in_centimetres_and_finds_its_hinges() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Two mirrored pairs of legs, a neck and a tail: a humanoid's shape in the hierarchy, but
    // the generated layout's legs do not hang below the hips, so it is no humanoid.
    let topo = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/quadruped_topology.json");
    let topo = topo.to_str().unwrap();
    let r = kinsynth(d, &["generate", "--out", "q.json", "--frames", "200", "--seed", "2", "--topology", topo]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let r = kinsynth(d, &["solve", "q.json", "--topology", topo, "--bvh", "q.bvh", "--bvh-units", "cm", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let r = kinsynth(d, &["solve", "q.bvh", "--report", "a.json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(
        r.stderr.contains("note: BVH units taken as cm (0.01 m each): the skeleton is not a humanoid"),
        "{}",
        r.stderr
    );
    let a = report(&d.join("a.json"));
    assert!(a.get("roles").is_none());
    for (name, kind) in types(&a) {
        let hinge = name.ends_with("knee") || name.ends_with("ankle");
        assert_eq!(kind, if hinge { "revolute" } else { "spherical" }, "{name}");
    }
    assert_eq!(types(&a).len(), 15);
    // human-pelvis cannot be mapped onto it: every missing segment is named at once.
    let r = kinsynth(d, &["solve", "q.bvh", "--topology", "human-pelvis", "--report", "h.json"]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(r.stderr.contains("no BVH joint maps onto segments") && r.stderr.contains("left_thigh"), "{}", r.stderr);
}

/// `bvh` with the joints in `drop` (and all below them) taken out, their motion columns
/// with them, and the other joints renamed by `rename` (the root keeps its place).
fn cut(bvh: &str, drop: &[&str], rename: &dyn Fn(&str) -> String) -> String {
    let (mut out, mut keep_columns) = (String::new(), Vec::new());
    // Depth of braces inside a dropped joint (0: not inside one).
    let (mut skipping, mut pending_drop, mut motion) = (0usize, false, false);
    for line in bvh.lines() {
        let t: Vec<&str> = line.split_whitespace().collect();
        if motion {
            let v: Vec<&str> = line.split_whitespace().collect();
            if v.len() == keep_columns.len() {
                let kept: Vec<&str> = v.iter().zip(&keep_columns).filter(|(_, k)| **k).map(|(x, _)| *x).collect();
                out.push_str(&kept.join(" "));
            } else {
                out.push_str(line);
            }
            out.push('\n');
            continue;
        }
        match t.first().copied() {
            Some("JOINT") if skipping == 0 && drop.contains(&t[1]) => pending_drop = true,
            Some("{") if pending_drop || skipping > 0 => {
                pending_drop = false;
                skipping += 1;
            }
            Some("}") if skipping > 0 => skipping -= 1,
            Some("CHANNELS") => {
                let n: usize = t[1].parse().unwrap();
                keep_columns.extend(std::iter::repeat_n(skipping == 0, n));
                if skipping == 0 {
                    out.push_str(line);
                    out.push('\n');
                }
            }
            Some("ROOT") | Some("JOINT") if skipping == 0 => {
                out.push_str(&format!("{} {}\n", t[0], rename(t[1])));
            }
            Some("MOTION") => {
                motion = true;
                out.push_str("MOTION\n");
            }
            _ if skipping == 0 => {
                out.push_str(line);
                out.push('\n');
            }
            _ => {}
        }
    }
    // The frame count and time lines were copied through the motion branch unchanged.
    out
}

#[test]
fn partial_humanoids_get_the_roles_that_are_there() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let bvh = generated_bvh(d);
    // Names that say nothing of the role; L/R words tell the side (the generated layout has
    // no anatomical forward for geometry to go by).
    let blind = |n: &str| {
        let k = ["pelvis", "spine", "neck", "shoulder", "elbow", "wrist", "hip", "knee", "ankle"]
            .iter()
            .position(|b| n.ends_with(b))
            .unwrap();
        match n.split_once('_') {
            Some(("left", _)) => format!("L_{}", 3 * k + 1),
            Some(("right", _)) => format!("R_{}", 3 * k + 2),
            _ => format!("T{k}"),
        }
    };
    std::fs::write(d.join("legs.bvh"), cut(&bvh, &["spine"], &blind)).unwrap();
    let r = kinsynth(d, &["solve", "legs.bvh", "--report", "legs.json", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let rep = report(&d.join("legs.json"));
    let n = notes(&rep);
    assert!(n.iter().any(|x| x.starts_with("a humanoid (legs only")), "{n:?}");
    assert!(n.iter().any(|x| x.starts_with("BVH units taken as cm")), "{n:?}");
    let roles = rep["roles"].as_object().unwrap();
    let want = [
        ("pelvis", "pelvis"),
        ("left_thigh", "left_hip"),
        ("left_shank", "left_knee"),
        ("left_foot", "left_ankle"),
        ("right_thigh", "right_hip"),
        ("right_shank", "right_knee"),
        ("right_foot", "right_ankle"),
    ];
    assert_eq!(roles.len(), want.len(), "{roles:?}");
    for (role, joint) in want {
        assert_eq!(roles[role], blind(joint).as_str(), "{role}: {roles:?}");
    }
    let r = kinsynth(d, &["solve", "legs.bvh", "--topology", "human-pelvis", "--report", "lh.json", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let lh = report(&d.join("lh.json"));
    assert_eq!(lh["joints"].as_array().unwrap().len(), 6);
    assert!(
        notes(&lh).iter().any(|x| x.starts_with("topology human-pelvis cut to the 7 segments")),
        "{:?}",
        notes(&lh)
    );

    // The upper body: trunk, head and arms.
    let sided = blind;
    std::fs::write(d.join("upper.bvh"), cut(&bvh, &["left_hip", "right_hip"], &sided)).unwrap();
    let r = kinsynth(d, &["solve", "upper.bvh", "--report", "upper.json", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let rep = report(&d.join("upper.json"));
    let n = notes(&rep);
    assert!(n.iter().any(|x| x.starts_with("a humanoid (upper body only")), "{n:?}");
    assert!(n.iter().any(|x| x.starts_with("BVH units taken as cm")), "{n:?}");
    let roles = rep["roles"].as_object().unwrap();
    let want = [
        ("pelvis", "pelvis"),
        ("chest", "spine"),
        ("head", "neck"),
        ("left_upper_arm", "left_shoulder"),
        ("left_forearm", "left_elbow"),
        ("left_hand", "left_wrist"),
        ("right_upper_arm", "right_shoulder"),
        ("right_forearm", "right_elbow"),
        ("right_hand", "right_wrist"),
    ];
    assert_eq!(roles.len(), want.len(), "{roles:?}");
    for (role, joint) in want {
        assert_eq!(roles[role], sided(joint).as_str(), "{role}: {roles:?}");
    }
    let r = kinsynth(d, &["solve", "upper.bvh", "--topology", "human-pelvis", "--report", "uh.json", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let uh = report(&d.join("uh.json"));
    assert_eq!(uh["joints"].as_array().unwrap().len(), 8);
}

fn corpus_file(name: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/bvh").join(name);
    std::fs::read_to_string(path).unwrap()
}

#[test]
fn a_body_missing_an_arm_or_a_leg_gets_the_roles_that_are_there() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let same = |n: &str| n.to_owned();
    // MocapBank's 19 joints, Mixamo's 55 (fingers on the arm that is left) and lower-case CMU
    // (names that do not say the side: the geometry does), each cut by one limb's subtree;
    // each file's unit is still found from the body (CMU's lower-case file by the human prior).
    let cases = [
        (
            "mocapbank_test_mocapbank.bvh",
            "LeftCollar",
            "left_upper_arm",
            [("right_hand", "RightWrist"), ("left_foot", "LeftAnkle")],
            "cm",
        ),
        (
            "mocapbank_test_mocapbank.bvh",
            "RightHip",
            "right_thigh",
            [("left_foot", "LeftAnkle"), ("right_hand", "RightWrist")],
            "cm",
        ),
        (
            "mixamo_test_freebvh.bvh",
            "mixamorig:RightShoulder",
            "right_upper_arm",
            [("left_hand", "mixamorig_LeftHand"), ("right_foot", "mixamorig_RightFoot")],
            "cm",
        ),
        (
            "cmu_lowercase_102_01.bvh",
            "rhipjoint",
            "right_thigh",
            [("left_thigh", "lhip"), ("left_foot", "lfoot")],
            "0.0066",
        ),
    ];
    for (file, limb, lacking, want, unit) in cases {
        let name = format!("{limb}.bvh").replace(':', "_");
        std::fs::write(d.join(&name), cut(&corpus_file(file), &[limb], &same)).unwrap();
        let json = name.replace(".bvh", ".json");
        let r = kinsynth(d, &["solve", &name, "--report", &json, "--quiet"]);
        assert_eq!(r.code, 0, "{name}: {}", r.stderr);
        let rep = report(&d.join(&json));
        let n = notes(&rep);
        let roles = rep["roles"].as_object().unwrap_or_else(|| panic!("{name}: no roles: {n:?}"));
        assert_eq!(roles.len(), 12, "{name}: {roles:?}");
        assert!(!roles.contains_key(lacking), "{name}: {roles:?}");
        for (role, joint) in want {
            assert_eq!(roles[role], joint, "{name}: {roles:?}");
        }
        // The note says what is missing.
        assert!(n.iter().any(|x| x.starts_with("a humanoid (no joint plays ") && x.contains(lacking)), "{n:?}");
        let units = format!("BVH units taken as {unit}");
        assert!(n.iter().any(|x| x.starts_with(&units)), "{name}: {n:?}");
        let r = kinsynth(d, &["solve", &name, "--topology", "human-pelvis", "--report", "h.json", "--quiet"]);
        assert_eq!(r.code, 0, "{name}: {}", r.stderr);
        assert_eq!(report(&d.join("h.json"))["joints"].as_array().unwrap().len(), 11, "{name}");
    }
}

/// The hierarchies of `files` as children of one ROOT `World` (3 rotation channels, all 0),
/// each joint's name prefixed by its file's letter (`A_`, `B_`, ...), and their motion side by
/// side over the frames they all have.
fn under_one_root(files: &[&str]) -> String {
    let (mut hierarchy, mut motions, mut frame_time) = (String::new(), Vec::new(), String::new());
    for (k, file) in files.iter().enumerate() {
        let text = corpus_file(file);
        let prefix = format!("{}_", (b'A' + k as u8) as char);
        let (head, motion) = text.split_once("MOTION").unwrap();
        for line in head.lines().skip(1) {
            let t: Vec<&str> = line.split_whitespace().collect();
            match t.first().copied() {
                Some("ROOT") | Some("JOINT") => hierarchy.push_str(&format!("JOINT {prefix}{}\n", t[1..].join(" "))),
                _ => {
                    hierarchy.push_str(line.trim());
                    hierarchy.push('\n');
                }
            }
        }
        let mut lines = motion.lines().filter(|l| !l.trim().is_empty());
        lines.next(); // Frames:
        frame_time = lines.next().unwrap().to_owned();
        motions.push(lines.map(str::to_owned).collect::<Vec<_>>());
    }
    let frames = motions.iter().map(Vec::len).min().unwrap();
    let mut out = format!(
        "HIERARCHY\nROOT World\n{{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n{hierarchy}}}\nMOTION\nFrames: {frames}\n{frame_time}\n"
    );
    for f in 0..frames {
        let row: Vec<&str> = motions.iter().map(|m| m[f].trim()).collect();
        out.push_str(&format!("0 0 0 {}\n", row.join(" ")));
    }
    out
}

#[test]
fn several_characters_under_one_root_are_each_recognised() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // MocapBank's and Mixamo's characters, both in cm at 30 fps, under one root.
    std::fs::write(d.join("two.bvh"), under_one_root(&["mocapbank_test_mocapbank.bvh", "mixamo_test_freebvh.bvh"]))
        .unwrap();
    let r = kinsynth(d, &["solve", "two.bvh", "--report", "two.json", "--bvh", "two_out.bvh", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let rep = report(&d.join("two.json"));
    let n = notes(&rep);
    assert!(n.iter().any(|x| x.starts_with("BVH units taken as cm") && x.contains("the 2 characters")), "{n:?}");
    assert!(n.iter().any(|x| x.starts_with("the characters stand along +Y")), "{n:?}");
    assert!(n.iter().any(|x| x.starts_with("character 1 of 2 (from A_Hips): a humanoid by")), "{n:?}");
    assert!(n.iter().any(|x| x.starts_with("character 2 of 2 (from B_mixamorig:Hips): a humanoid by")), "{n:?}");
    // Each character walks about under World: the joint into each is free, with a note.
    assert!(
        n.iter().any(|x| x == "A_Hips, B_mixamorig:Hips translate against the joint above: the joint into each is free (three rotations and three translations)"),
        "{n:?}"
    );
    // Every joint kept, World and both characters; the hips free, no other joint.
    let t = types(&rep);
    assert_eq!(t.len(), 19 + 55);
    let free: Vec<&str> = t.iter().filter(|(_, k)| k == "free").map(|(n, _)| n.as_str()).collect();
    assert_eq!(free, ["A_Hips", "B_mixamorig_Hips"]);
    // The output's joints follow the input's as a single character's do: before free joints
    // the median was 31 mm and one character's hips 775 mm off.
    let errors = common::bvh_motion_errors(&d.join("two.bvh"), 0.01, &d.join("two_out.bvh"), 1.0);
    assert_eq!(errors.len(), 1 + 19 + 55, "every joint in both files");
    let median = common::median_error(&errors);
    let worst = errors.iter().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
    eprintln!("two characters: median motion error {:.4} mm, worst {} {:.4} mm", median * 1e3, worst.0, worst.1 * 1e3);
    assert!(median <= 1e-3, "median motion error {median} m");
    for hips in ["A_Hips", "B_mixamorig_Hips"] {
        let e = errors.iter().find(|e| e.0 == hips).unwrap().1;
        assert!(e < 1e-4, "{hips}: {e} m off");
    }
    assert!(worst.1 < 5e-3, "{worst:?}");
    // The free joints move in the report as in the files: translations per frame.
    let hips = rep["joints"].as_array().unwrap().iter().find(|j| j["name"] == "A_Hips").unwrap();
    assert_eq!(hips["translations"].as_array().unwrap().len(), hips["positions"].as_array().unwrap().len());
    assert!(hips["rotations"].is_array() && hips.get("angles").is_none());
    let chars = rep["characters"].as_array().unwrap();
    assert_eq!(chars.len(), 2);
    assert_eq!(chars[0]["root"], "A_Hips");
    assert_eq!(chars[1]["root"], "B_mixamorig_Hips");
    for (c, want) in chars.iter().zip([
        [("pelvis", "A_Hips"), ("left_thigh", "A_LeftHip"), ("right_hand", "A_RightWrist")],
        [
            ("pelvis", "B_mixamorig_Hips"),
            ("left_thigh", "B_mixamorig_LeftUpLeg"),
            ("right_hand", "B_mixamorig_RightHand"),
        ],
    ]) {
        assert_eq!(c["roles"].as_object().unwrap().len(), 15, "{c:?}");
        for (role, joint) in want {
            assert_eq!(c["roles"][role], joint, "{c:?}");
        }
    }
    // `roles` is the first character's, which human-pelvis takes, with a note.
    assert_eq!(rep["roles"], chars[0]["roles"]);
    let r = kinsynth(d, &["solve", "two.bvh", "--topology", "human-pelvis", "--report", "h.json", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let h = report(&d.join("h.json"));
    assert_eq!(h["joints"].as_array().unwrap().len(), 14);
    assert!(
        notes(&h)
            .iter()
            .any(|x| x.starts_with("2 characters under one root: topology human-pelvis takes the first, from A_Hips")),
        "{:?}",
        notes(&h)
    );
    assert!(notes(&h).iter().any(|x| x.contains("left_thigh=A_LeftHip")), "{:?}", notes(&h));
}

#[test]
fn a_hand_is_read_in_the_unit_that_gives_a_hand_length() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let hand = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/bvh/manipnet_right_hand.bvh");
    let r = kinsynth(d, &["solve", hand.to_str().unwrap(), "--report", "r.json", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let n = notes(&report(&d.join("r.json")));
    // 1.86 units from the wrist to the middle fingertip: 0.186 m in decimetres.
    assert!(
        n.iter().any(|x| x.starts_with("BVH units taken as dm (0.1 m each): a hand (WRIST with 5 fingers), 0.186 m")),
        "{n:?}"
    );
    // The same hand 10 times larger in the file: a hand in cm (18.6 units).
    let big: String = std::fs::read_to_string(&hand)
        .unwrap()
        .lines()
        .map(|l| {
            let t: Vec<&str> = l.split_whitespace().collect();
            if t.first() == Some(&"OFFSET") {
                let v: Vec<String> = t[1..].iter().map(|x| format!("{}", x.parse::<f64>().unwrap() * 10.0)).collect();
                format!("OFFSET {}\n", v.join(" "))
            } else {
                format!("{l}\n")
            }
        })
        .collect();
    std::fs::write(d.join("big.bvh"), big).unwrap();
    let r = kinsynth(d, &["solve", "big.bvh", "--report", "b.json", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let n = notes(&report(&d.join("b.json")));
    assert!(n.iter().any(|x| x.starts_with("BVH units taken as cm (0.01 m each): a hand")), "{n:?}");
}

/// Regression: two characters of one rig under a root were taken for the two legs of a
/// legs-only body (upside down, in inches) instead of two characters.
#[test]
fn two_characters_of_one_rig_are_not_taken_for_a_pair_of_legs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let two = under_one_root(&["mocapbank_test_mocapbank.bvh", "mocapbank_test_mocapbank.bvh"]);
    std::fs::write(d.join("same.bvh"), two).unwrap();
    let r = kinsynth(d, &["solve", "same.bvh", "--report", "same.json", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let rep = report(&d.join("same.json"));
    let n = notes(&rep);
    assert!(n.iter().any(|x| x.starts_with("BVH units taken as cm") && x.contains("the 2 characters")), "{n:?}");
    assert!(n.iter().any(|x| x.starts_with("the characters stand along +Y")), "{n:?}");
    let chars = rep["characters"].as_array().unwrap_or_else(|| panic!("no characters: {n:?}"));
    assert_eq!(chars.len(), 2);
    for (c, who) in chars.iter().zip(["A", "B"]) {
        assert_eq!(c["root"], format!("{who}_Hips"));
        assert_eq!(c["roles"].as_object().unwrap().len(), 15, "{c:?}");
        assert_eq!(c["roles"]["left_thigh"], format!("{who}_LeftHip"), "{c:?}");
    }
}

/// Regression: a legs-only rig whose names do not tell the side took its sides from frame 0
/// against the mean forward, so a subject facing the other way for most of the capture had
/// its legs swapped.
#[test]
fn legs_only_sides_follow_a_body_that_turns_about() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // CMU's lower-case legs, names blinded (`l…`/`left…` → `x…`), under a World that turns the
    // whole body about +Y by 180 degrees for the last two thirds of the frames.
    let blind = |n: &str| {
        let n = n.replace("left", "x").replace("right", "y");
        match (n.strip_prefix('l'), n.strip_prefix('r')) {
            (Some(rest), _) => format!("x{rest}"),
            (_, Some(rest)) => format!("y{rest}"),
            _ => n,
        }
    };
    std::fs::write(d.join("legs.bvh"), cut(&corpus_file("cmu_lowercase_102_01.bvh"), &["lowerback"], &blind)).unwrap();
    let legs = std::fs::read_to_string(d.join("legs.bvh")).unwrap();
    let (head, motion) = legs.split_once("MOTION").unwrap();
    let hierarchy = head.trim_start().strip_prefix("HIERARCHY").unwrap().replacen("ROOT", "JOINT", 1);
    let mut lines = motion.lines().filter(|l| !l.trim().is_empty());
    lines.next(); // Frames:
    let frame_time = lines.next().unwrap();
    let rows: Vec<&str> = lines.collect();
    let mut out = format!(
        "HIERARCHY\nROOT World\n{{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n{hierarchy}}}\nMOTION\nFrames: {}\n{frame_time}\n",
        3 * rows.len()
    );
    for turn in [0, 180, 180] {
        for row in &rows {
            out.push_str(&format!("0 0 {turn} {}\n", row.trim()));
        }
    }
    std::fs::write(d.join("turning.bvh"), out).unwrap();
    let r = kinsynth(d, &["convert", "turning.bvh", "--out", "p.json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stderr.contains("a humanoid (legs only"), "{}", r.stderr);
    assert!(r.stderr.contains("left_thigh=xhip,"), "{}", r.stderr);
}

/// Regression: a robot whose body carries four alike legs has a hand's shape, and was scaled
/// 4.7 times down to a hand's size with "a hand has no up"; a hand no unit makes hand-sized is
/// a rig like any other and stays in centimetres.
#[test]
fn a_four_legged_robot_is_not_scaled_to_a_hand() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut text = String::from(
        "HIERARCHY\nROOT Body\n{\n\tOFFSET 0 60 0\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n",
    );
    let corners = [(20.0, 30.0), (-20.0, 30.0), (20.0, -30.0), (-20.0, -30.0)];
    for (k, (x, z)) in corners.iter().enumerate() {
        text += &format!(
            "\tJOINT Hip{k}\n\t{{\n\t\tOFFSET {x} 0 {z}\n\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n\t\tJOINT Knee{k}\n\t\t{{\n\t\t\tOFFSET 0 -30 0\n\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n\t\t\tJOINT Ankle{k}\n\t\t\t{{\n\t\t\t\tOFFSET 0 -25 0\n\t\t\t\tCHANNELS 3 Zrotation Xrotation Yrotation\n\t\t\t\tEnd Site\n\t\t\t\t{{\n\t\t\t\t\tOFFSET 0 -5 0\n\t\t\t\t}}\n\t\t\t}}\n\t\t}}\n\t}}\n"
        );
    }
    text += "}\nMOTION\nFrames: 60\nFrame Time: 0.033333\n";
    for f in 0..60 {
        let a = (f as f64 * 0.2).sin();
        let mut line = format!("{} 60 0 0 0 {}", f as f64 * 0.5, 5.0 * a);
        for k in 0..4 {
            let s = if k % 2 == 0 { 1.0 } else { -1.0 };
            line += &format!(" {} {} 0 0 {} 0 0 {} 0", 2.0 * a, 20.0 * s * a, 30.0 * a.abs(), -10.0 * a);
        }
        text += &line;
        text += "\n";
    }
    std::fs::write(d.join("robot.bvh"), text).unwrap();
    let r = kinsynth(d, &["solve", "robot.bvh", "--report", "r.json", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let n = notes(&report(&d.join("r.json")));
    assert!(
        n.iter().any(|x| x.starts_with("BVH units taken as cm (0.01 m each): the skeleton is not a humanoid")),
        "{n:?}"
    );
    assert!(!n.iter().any(|x| x.contains("a hand")), "{n:?}");
}

/// A prop: a ball thrown about beside an arm, a BVH joint with position channels of its own.
/// Its joint is free, the arm's joints turn, and every joint of the output BVH follows the
/// input's; the output gives the ball position channels and reads back with a free ball.
#[test]
fn a_prop_with_position_channels_is_a_free_joint() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut bvh = String::from(
        "HIERARCHY\nROOT Body\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\
         \x20 JOINT Arm\n  {\n    OFFSET 20 0 0\n    CHANNELS 3 Zrotation Xrotation Yrotation\n\
         \x20   JOINT Forearm\n    {\n      OFFSET 30 0 0\n      CHANNELS 3 Zrotation Xrotation Yrotation\n\
         \x20     End Site\n      {\n        OFFSET 25 0 0\n      }\n    }\n  }\n\
         \x20 JOINT Ball\n  {\n    OFFSET 0 50 30\n    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n\
         \x20   End Site\n    {\n      OFFSET 0 10 0\n    }\n  }\n}\nMOTION\nFrames: 120\nFrame Time: 0.0333333\n",
    );
    for f in 0..120 {
        let t = f as f64 / 30.0;
        let (s, c) = ((1.3 * t).sin(), (0.7 * t).cos());
        let body = [10.0 * t, 90.0 + 2.0 * s, 5.0 * c, 10.0 * s, 5.0 * c, 40.0 * t];
        let arm = [30.0 * s, 20.0 * c, 15.0 * (2.0 * t).sin()];
        let forearm = [60.0 + 40.0 * s, 0.0, 0.0];
        // Thrown up and across, spinning.
        let ball = [40.0 * s, 50.0 + 60.0 * t - 25.0 * t * t, 30.0 + 20.0 * c, 90.0 * t, 45.0 * s, 30.0 * t];
        let row: Vec<String> =
            body.iter().chain(&arm).chain(&forearm).chain(&ball).map(|v| format!("{v:.4}")).collect();
        bvh.push_str(&row.join(" "));
        bvh.push('\n');
    }
    std::fs::write(d.join("prop.bvh"), bvh).unwrap();
    let r = kinsynth(d, &["solve", "prop.bvh", "--report", "p.json", "--bvh", "p_out.bvh", "--bvh-units", "cm"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stderr.contains("1 free)"), "{}", r.stderr);
    let rep = report(&d.join("p.json"));
    let t = types(&rep);
    assert!(t.contains(&("Ball".into(), "free".into())), "{t:?}");
    assert!(t.iter().filter(|(n, _)| n != "Ball").all(|(_, k)| k != "free"), "{t:?}");
    assert!(
        notes(&rep).iter().any(|x| x.starts_with("Ball translates against the joint above: the joint into it is free")),
        "{:?}",
        notes(&rep)
    );
    let errors = common::bvh_motion_errors(&d.join("prop.bvh"), 0.01, &d.join("p_out.bvh"), 0.01);
    assert_eq!(errors.len(), 4, "{errors:?}");
    for (name, e) in &errors {
        assert!(*e < 1e-4, "{name}: {e} m off");
    }
    let out = std::fs::read_to_string(d.join("p_out.bvh")).unwrap();
    let ball = out.lines().skip_while(|l| l.trim() != "JOINT Ball").nth(3).unwrap().trim().to_owned();
    assert_eq!(ball, "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation");
    let r = kinsynth(d, &["solve", "p_out.bvh", "--report", "again.json", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(types(&report(&d.join("again.json"))).contains(&("Ball".into(), "free".into())));
}

/// A rig whose body stays still while its head turns: the still chain from the root to the
/// head's parent is left out of the frame fit (solved from the neck down) and put back, with
/// the root's own poses, on the neck's: every joint follows the input's.
#[test]
fn a_still_body_under_a_turning_head_follows_the_input() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut bvh = String::from(
        "HIERARCHY\nROOT base\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n \
         JOINT spine\n {\n  OFFSET 0 10 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  \
         JOINT neck\n  {\n   OFFSET 0 10 0\n   CHANNELS 3 Zrotation Xrotation Yrotation\n   \
         JOINT head\n   {\n    OFFSET 0 5 0\n    CHANNELS 3 Zrotation Xrotation Yrotation\n    \
         End Site\n    {\n     OFFSET 0 5 0\n    }\n   }\n  }\n  \
         JOINT arm\n  {\n   OFFSET 5 8 0\n   CHANNELS 3 Zrotation Xrotation Yrotation\n   \
         End Site\n   {\n    OFFSET 10 0 0\n   }\n  }\n }\n}\nMOTION\nFrames: 60\nFrame Time: 0.0333333\n",
    );
    for f in 0..60 {
        let t = f as f64 * 0.1;
        let head = [20.0 * t.sin(), 15.0 * (1.3 * t).cos(), 10.0 * (2.0 * t).sin()];
        bvh.push_str(&format!(
            "12.5 90 -3 10 -5 30 4 7 -2 -3 2 5 {:.6} {:.6} {:.6} 0 0 -40\n",
            head[0], head[1], head[2]
        ));
    }
    std::fs::write(d.join("still.bvh"), bvh).unwrap();
    let r =
        kinsynth(d, &["solve", "still.bvh", "--report", "r.json", "--bvh", "out.bvh", "--bvh-units", "cm", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let rep = report(&d.join("r.json"));
    assert_eq!(
        types(&rep),
        [("spine", "fixed"), ("neck", "fixed"), ("arm", "fixed"), ("head", "spherical")]
            .map(|(n, k)| (n.to_owned(), k.to_owned()))
    );
    let errors = common::bvh_motion_errors(&d.join("still.bvh"), 0.01, &d.join("out.bvh"), 0.01);
    assert_eq!(errors.len(), 5, "{errors:?}");
    // The input is exact; the output BVH's rounding bounds it: six decimals of a degree
    // (0.5e-6° ≈ 8.7e-9 rad) over at most 30 cm of rig is 2.6e-9 m, its positions' nine
    // decimals of a centimetre far less.
    for (name, e) in &errors {
        assert!(*e < 1e-8, "{name}: {e} m from the input");
    }
}
