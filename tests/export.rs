//! The glTF and BVH files, read back by independent readers: the `gltf` crate (hierarchy
//! evaluated frame by frame from the animation samplers), `bvh_anim`'s parser with forward
//! kinematics written here, and the Khronos glTF-Validator. Joint positions must match the
//! report's within 0.1 mm in every frame.

mod common;

use common::kinsynth;
use nalgebra::{Isometry3, Matrix4, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde_json::Value;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

const TOLERANCE_M: f64 = 1e-4;

fn report(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn v3(v: &Value) -> Vector3<f64> {
    Vector3::new(v[0].as_f64().unwrap(), v[1].as_f64().unwrap(), v[2].as_f64().unwrap())
}

/// Generates a capture into `dir` and solves it with `solve_args`; returns the report.
fn solved(dir: &Path, gen_args: &[&str], solve_args: &[&str]) -> Value {
    let mut g = vec!["generate", "--out", "poses.json"];
    g.extend(gen_args);
    let r = kinsynth(dir, &g);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let mut s = vec!["solve", "poses.json", "--report", "report.json", "--quiet"];
    s.extend(solve_args);
    let r = kinsynth(dir, &s);
    assert_eq!(r.code, 0, "{}", r.stderr);
    report(&dir.join("report.json"))
}

fn iso(t: [f32; 3], r: [f32; 4]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(t[0] as f64, t[1] as f64, t[2] as f64),
        UnitQuaternion::new_normalize(Quaternion::new(r[3] as f64, r[0] as f64, r[1] as f64, r[2] as f64)),
    )
}

/// A glTF read back with the `gltf` crate: rest transforms, per-node animation keys, parents.
struct Loaded {
    names: Vec<String>,
    parent: Vec<Option<usize>>,
    rest: Vec<Isometry3<f64>>,
    times: Vec<f32>,
    translations: HashMap<usize, Vec<[f32; 3]>>,
    rotations: HashMap<usize, Vec<[f32; 4]>>,
    ibm: Vec<Matrix4<f64>>,
    skin_joints: Vec<usize>,
}

impl Loaded {
    fn read(path: &Path) -> Loaded {
        let (doc, buffers, _) = gltf::import(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let get = |b: gltf::Buffer| Some(&buffers[b.index()].0[..]);
        let n = doc.nodes().len();
        let mut parent = vec![None; n];
        for node in doc.nodes() {
            for c in node.children() {
                parent[c.index()] = Some(node.index());
            }
        }
        let rest = doc
            .nodes()
            .map(|node| {
                let (t, r, s) = node.transform().decomposed();
                assert_eq!(s, [1.0, 1.0, 1.0]);
                iso(t, r)
            })
            .collect();
        let anim = doc.animations().next().expect("one animation");
        assert_eq!(doc.animations().count(), 1);
        let (mut times, mut translations, mut rotations) = (Vec::new(), HashMap::new(), HashMap::new());
        for ch in anim.channels() {
            assert_eq!(ch.sampler().interpolation(), gltf::animation::Interpolation::Linear);
            let reader = ch.reader(get);
            times = reader.read_inputs().unwrap().collect();
            let node = ch.target().node().index();
            match reader.read_outputs().unwrap() {
                gltf::animation::util::ReadOutputs::Translations(t) => {
                    translations.insert(node, t.collect());
                }
                gltf::animation::util::ReadOutputs::Rotations(r) => {
                    rotations.insert(node, r.into_f32().collect());
                }
                _ => panic!("unexpected channel"),
            }
        }
        let skin = doc.skins().next().expect("a skin");
        let ibm = skin
            .reader(get)
            .read_inverse_bind_matrices()
            .unwrap()
            .map(|m| Matrix4::from_fn(|r, c| m[c][r] as f64))
            .collect();
        let skin_joints = skin.joints().map(|j| j.index()).collect();
        Loaded {
            names: doc.nodes().map(|n| n.name().unwrap_or("").to_owned()).collect(),
            parent,
            rest,
            times,
            translations,
            rotations,
            ibm,
            skin_joints,
        }
    }

    fn local(&self, i: usize, frame: usize) -> Isometry3<f64> {
        let mut l = self.rest[i];
        if let Some(t) = self.translations.get(&i) {
            l.translation = Translation3::new(t[frame][0] as f64, t[frame][1] as f64, t[frame][2] as f64);
        }
        if let Some(r) = self.rotations.get(&i) {
            let r = r[frame];
            l.rotation =
                UnitQuaternion::new_normalize(Quaternion::new(r[3] as f64, r[0] as f64, r[1] as f64, r[2] as f64));
        }
        l
    }

    /// World transforms of every node at `frame` (nodes are written parents first).
    fn world(&self, frame: Option<usize>) -> Vec<Isometry3<f64>> {
        let mut w: Vec<Isometry3<f64>> = Vec::with_capacity(self.rest.len());
        for i in 0..self.rest.len() {
            let l = match frame {
                Some(f) => self.local(i, f),
                None => self.rest[i],
            };
            w.push(match self.parent[i] {
                Some(p) => {
                    assert!(p < i, "parents first");
                    w[p] * l
                }
                None => l,
            });
        }
        w
    }

    fn node(&self, name: &str) -> usize {
        self.names.iter().position(|n| n == name).unwrap_or_else(|| panic!("no node {name}"))
    }
}

/// The glTF's joint positions against the report's in every frame; its bone orientations
/// against the report's axes.
fn check_gltf(path: &Path, rep: &Value) {
    let g = Loaded::read(path);
    let frames = rep["frame_count"].as_u64().unwrap() as usize;
    let rate = rep["frame_rate"].as_f64().unwrap();
    assert_eq!(g.times.len(), frames, "one key per frame");
    for (f, t) in g.times.iter().enumerate() {
        assert!((*t as f64 - f as f64 / rate).abs() < 1e-5, "frame {f} at {t}");
    }
    for rots in g.rotations.values() {
        for w in rots.windows(2) {
            assert!(w[0].iter().zip(&w[1]).map(|(a, b)| a * b).sum::<f32>() >= 0.0, "sign flip between keys");
        }
    }
    // Inverse bind matrices are the inverses of the rest global transforms written.
    let rest = g.world(None);
    for (k, &j) in g.skin_joints.iter().enumerate() {
        let err = (g.ibm[k] * rest[j].to_homogeneous() - Matrix4::identity()).abs().max();
        assert!(err < 1e-5, "{}: IBM off by {err}", g.names[j]);
    }
    let joints = rep["joints"].as_array().unwrap();
    let mut worst: f64 = 0.0;
    for f in 0..frames {
        let w = g.world(Some(f));
        for j in joints {
            let Some(p) = j["positions"][f].as_array() else { continue };
            let node = g.node(j["name"].as_str().unwrap());
            let d = (w[node].translation.vector - v3(&Value::from(p.clone()))).norm();
            worst = worst.max(d);
        }
    }
    assert!(worst <= TOLERANCE_M, "{}: joint positions off by up to {:.4} mm", path.display(), worst * 1e3);
    // Bones: a revolute joint's local X is its axis at rest and it turns about X alone.
    for j in joints.iter().filter(|j| j["type"] == "revolute") {
        let node = g.node(j["name"].as_str().unwrap());
        let x = rest[node].rotation * Vector3::x();
        let axis = v3(&j["axis_reference"]).normalize();
        let angle = x.cross(&axis).norm().atan2(x.dot(&axis));
        assert!(angle < 1e-6, "{}: local X {angle:.2e} rad off the axis", g.names[node]);
        let r0 = g.rest[node].rotation;
        for r in &g.rotations[&node] {
            let q = UnitQuaternion::new_normalize(Quaternion::new(r[3] as f64, r[0] as f64, r[1] as f64, r[2] as f64));
            let d = r0.inverse() * q;
            assert!(d.j.abs() < 1e-6 && d.k.abs() < 1e-6, "{}: turns off local X by {:?}", g.names[node], d);
        }
        // +Y is perpendicular to the axis.
        let y = rest[node].rotation * Vector3::y();
        assert!(y.dot(&axis).abs() < 1e-6);
    }
}

/// The BVH read back with `bvh_anim`, forward kinematics here, against the report.
fn check_bvh(path: &Path, rep: &Value, scale: f64) {
    let text = std::fs::read(path).unwrap();
    let frame_time = String::from_utf8_lossy(&text)
        .lines()
        .find_map(|l| l.strip_prefix("Frame Time:").map(|v| v.trim().to_owned()))
        .unwrap();
    let digits = frame_time.chars().filter(|c| c.is_ascii_digit()).collect::<String>().trim_start_matches('0').len();
    assert!(digits >= 9, "Frame Time {frame_time} has {digits} significant digits");
    let bvh = bvh_anim::from_bytes(&text).unwrap();
    let frames = rep["frame_count"].as_u64().unwrap() as usize;
    assert_eq!(bvh.frames().count(), frames);
    let joints: Vec<bvh_anim::Joint> = bvh.joints().collect();
    let joint_type = |name: &str| {
        rep["joints"].as_array().unwrap().iter().find(|x| x["name"] == name).map(|x| x["type"].as_str().unwrap())
    };
    for j in &joints {
        let n = j.data().channels().len();
        let sliding = j.data().is_root() || joint_type(&j.data().name().to_string()) == Some("free");
        assert_eq!(n, if sliding { 6 } else { 3 }, "{}: {n} channels", j.data().name());
    }
    let mut worst: f64 = 0.0;
    for (f, frame) in bvh.frames().enumerate() {
        let mut global: Vec<(Vector3<f64>, UnitQuaternion<f64>)> = Vec::with_capacity(joints.len());
        for j in &joints {
            let d = j.data();
            let mut pos = Vector3::zeros();
            let mut rot = UnitQuaternion::identity();
            for ch in d.channels() {
                let v = frame[ch] as f64;
                use bvh_anim::ChannelType as C;
                match ch.channel_type() {
                    C::PositionX => pos.x = v / scale,
                    C::PositionY => pos.y = v / scale,
                    C::PositionZ => pos.z = v / scale,
                    C::RotationX => rot *= UnitQuaternion::from_axis_angle(&Vector3::x_axis(), v.to_radians()),
                    C::RotationY => rot *= UnitQuaternion::from_axis_angle(&Vector3::y_axis(), v.to_radians()),
                    C::RotationZ => rot *= UnitQuaternion::from_axis_angle(&Vector3::z_axis(), v.to_radians()),
                }
            }
            let o = d.offset();
            let offset = Vector3::new(o.x as f64, o.y as f64, o.z as f64) / scale;
            // A joint's position channels replace its OFFSET (a free joint's); the root's add to it.
            let sliding = d.channels().len() == 6;
            let g = match d.parent_index() {
                Some(p) => (global[p].0 + global[p].1 * if sliding { pos } else { offset }, global[p].1 * rot),
                None => (offset + pos, rot),
            };
            global.push(g);
            if d.is_child() {
                let name = d.name().to_string();
                let rj = rep["joints"].as_array().unwrap().iter().find(|x| x["name"] == name.as_str()).unwrap();
                if let Some(p) = rj["positions"][f].as_array() {
                    worst = worst.max((g.0 - v3(&Value::from(p.clone()))).norm());
                }
            }
        }
    }
    assert!(worst <= TOLERANCE_M, "{}: joint positions off by up to {:.4} mm", path.display(), worst * 1e3);
}

/// Runs the Khronos glTF-Validator on `files`; every one must report no errors or warnings.
fn validate(files: &[PathBuf]) {
    let modules = std::env::var("KINSYNTH_NODE_MODULES")
        .expect("KINSYNTH_NODE_MODULES is not set: run scripts/test, which installs the Khronos glTF-Validator");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/tools/validate-gltf.js");
    let out = std::process::Command::new("node")
        .arg(script)
        .args(files)
        .env("NODE_PATH", modules)
        .output()
        .expect("node runs");
    assert!(out.status.success(), "validator failed: {}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(text.lines().count(), files.len(), "{text}");
    for line in text.lines() {
        let v: Value = serde_json::from_str(line).unwrap();
        assert_eq!(v["errors"], 0, "{line}");
        assert_eq!(v["warnings"], 0, "{line}");
    }
}

#[test]
fn human_with_and_without_mesh_in_both_containers() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let rep = solved(
        d,
        &["--noise-mm", "1", "--noise-deg", "0.5", "--outliers", "0.01"],
        &["--glb", "a.glb", "--gltf", "b.gltf", "--bvh", "a.bvh"],
    );
    let r = kinsynth(d, &["solve", "poses.json", "--glb", "bare.glb", "--no-mesh", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(d.join("b.bin").is_file());
    for f in ["a.glb", "b.gltf", "bare.glb"] {
        check_gltf(&d.join(f), &rep);
    }
    check_bvh(&d.join("a.bvh"), &rep, 1.0);
    validate(&[d.join("a.glb"), d.join("b.gltf"), d.join("bare.glb")]);
}

#[test]
fn human_pelvis_with_gaps_and_a_reference_frame() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let rep = solved(
        d,
        &["--topology", "human-pelvis", "--noise-mm", "1", "--noise-deg", "0.5", "--gaps", "5", "--seed", "3"],
        &["--topology", "human-pelvis", "--glb", "a.glb", "--bvh", "a.bvh", "--reference-frame", "50"],
    );
    check_gltf(&d.join("a.glb"), &rep);
    check_bvh(&d.join("a.bvh"), &rep, 1.0);
    let r = kinsynth(
        d,
        &["solve", "poses.json", "--topology", "human-pelvis", "--bvh", "cm.bvh", "--bvh-units", "cm", "--quiet"],
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let r = kinsynth(d, &["solve", "poses.json", "--topology", "human-pelvis", "--report", "ref0.json", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    check_bvh(&d.join("cm.bvh"), &report(&d.join("ref0.json")), 100.0);
    validate(&[d.join("a.glb")]);
}

#[test]
fn a_topology_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let topo = serde_json::json!({"root": "base", "joints": [
        {"name": "j1", "type": "spherical", "parent": "base", "child": "a"},
        {"name": "j2", "type": "revolute", "parent": "a", "child": "b", "end": [0.0, 0.1, 0.0]},
        {"name": "j3", "type": "revolute", "parent": "base", "child": "c"},
        {"name": "j4", "type": "spherical", "parent": "c", "child": "e"},
        {"name": "j5", "type": "revolute", "parent": "c", "child": "f"}]});
    std::fs::write(d.join("tree.json"), serde_json::to_vec(&topo).unwrap()).unwrap();
    let rep = solved(
        d,
        &["--topology", "tree.json", "--noise-mm", "0.5", "--noise-deg", "0.2"],
        &["--topology", "tree.json", "--glb", "t.glb", "--bvh", "t.bvh"],
    );
    check_gltf(&d.join("t.glb"), &rep);
    check_bvh(&d.join("t.bvh"), &rep, 1.0);
    validate(&[d.join("t.glb")]);
    let g = Loaded::read(&d.join("t.glb"));
    for end in ["b_end", "e_end", "f_end"] {
        g.node(end);
    }
}

/// Free joints: a prop of two segments on the root, a lone ball on a moving segment. The
/// glTF animates their nodes' translations, the BVH gives them position channels, and both
/// follow the report; `evaluate` compares them with the truth frame by frame.
#[test]
fn a_topology_file_with_free_joints() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let topo = serde_json::json!({"root": "base", "joints": [
        {"name": "j1", "type": "spherical", "parent": "base", "child": "a"},
        {"name": "j2", "type": "revolute", "parent": "a", "child": "b"},
        {"name": "prop", "type": "free", "parent": "base", "child": "stick"},
        {"name": "tip", "type": "spherical", "parent": "stick", "child": "tip_part"},
        {"name": "ball", "type": "free", "parent": "a", "child": "ball_body"}]});
    std::fs::write(d.join("free.json"), serde_json::to_vec(&topo).unwrap()).unwrap();
    let r = kinsynth(
        d,
        &["generate", "--topology", "free.json", "--out", "poses.json", "--truth", "truth.json", "--noise-mm", "0.5"],
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let truth = report(&d.join("truth.json"));
    let r = kinsynth(
        d,
        &[
            "solve",
            "poses.json",
            "--topology",
            "free.json",
            "--report",
            "report.json",
            "--glb",
            "f.glb",
            "--bvh",
            "f.bvh",
        ],
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stderr.contains("(1 revolute, 2 spherical, 2 free)"), "{}", r.stderr);
    let rep = report(&d.join("report.json"));
    for name in ["prop", "ball"] {
        let [j, t] =
            [&rep, &truth].map(|r| r["joints"].as_array().unwrap().iter().find(|j| j["name"] == name).unwrap());
        assert_eq!(j["type"], "free");
        assert_eq!(t["type"], "free");
        assert_eq!(j["center_in_child"], serde_json::json!([0.0, 0.0, 0.0]));
        // The truth slides by decimetres; the solve follows it to the noise: a lone segment's
        // measured origin is 0.87 mm RMS off, in every frame and in the reference frame that
        // translations are taken from.
        let moved = t["translations"].as_array().unwrap().iter().map(|p| v3(p).norm()).fold(0.0, f64::max);
        assert!(moved > 0.1, "{name}: the truth slides {moved} m at most");
        let (solved, truth) = (j["translations"].as_array().unwrap(), t["translations"].as_array().unwrap());
        assert_eq!(solved.len(), truth.len());
        let sum2: f64 = solved.iter().zip(truth).map(|(a, b)| (v3(a) - v3(b)).norm_squared()).sum();
        let rms = (sum2 / solved.len() as f64).sqrt();
        assert!(rms < 2.5e-3, "{name}: translations off by {rms} m RMS");
    }
    check_gltf(&d.join("f.glb"), &rep);
    check_bvh(&d.join("f.bvh"), &rep, 1.0);
    validate(&[d.join("f.glb")]);
    // The glTF's free joint nodes carry translation keys; a turning joint's do not.
    let g = Loaded::read(&d.join("f.glb"));
    for (name, moves) in [("prop", true), ("ball", true), ("j1", false), ("tip", false)] {
        assert_eq!(g.translations.contains_key(&g.node(name)), moves, "{name}");
    }
    let r = kinsynth(d, &["evaluate", "--truth", "truth.json", "--report", "report.json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let line = |name: &str| r.stdout.lines().find(|l| l.starts_with(&format!("{name} "))).unwrap().to_owned();
    for name in ["prop", "ball"] {
        let l = line(name);
        let rms_mm: f64 = l.split_whitespace().last().unwrap().parse().unwrap();
        assert!(l.contains(" free ") && rms_mm < 2.0, "{l}");
    }
    let r = kinsynth(d, &["evaluate", "--truth", "truth.json", "--report", "report.json", "--json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let e: Value = serde_json::from_str(&r.stdout).unwrap();
    for j in e["joints"].as_array().unwrap() {
        let rot = j.get("rotation_rms_rad").and_then(Value::as_f64);
        match j["type"].as_str().unwrap() {
            "free" => assert!(rot.is_some_and(|r| r < 1e-3), "{j}"),
            _ => assert!(rot.is_none(), "{j}"),
        }
    }
    // The output BVH reads back in kinsynth with the free joints sliding as in the report.
    let r = kinsynth(d, &["solve", "f.bvh", "--report", "again.json", "--quiet"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let again = report(&d.join("again.json"));
    let kinds: Vec<(String, String)> = again["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| (j["name"].as_str().unwrap().to_owned(), j["type"].as_str().unwrap().to_owned()))
        .collect();
    assert!(
        kinds.contains(&("prop".into(), "free".into())) && kinds.contains(&("ball".into(), "free".into())),
        "{kinds:?}"
    );
}

/// Free joints with a reference frame that no segment measured: the outputs' rest pose is
/// the nearest solved frame's, and a free joint's node must sit at its point in that frame,
/// not at where the joint is interpolated to in the reference frame (which left its bone a
/// constant few millimetres off its child's origin in every frame of the glTF and the BVH).
#[test]
fn free_joints_with_an_unsolved_reference_frame() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let topo = serde_json::json!({"root": "base", "joints": [
        {"name": "j1", "type": "spherical", "parent": "base", "child": "a"},
        {"name": "prop", "type": "free", "parent": "base", "child": "stick"},
        {"name": "tip", "type": "spherical", "parent": "stick", "child": "tip_part"},
        {"name": "ball", "type": "free", "parent": "a", "child": "ball_body"}]});
    std::fs::write(d.join("free.json"), serde_json::to_vec(&topo).unwrap()).unwrap();
    let r = kinsynth(d, &["generate", "--topology", "free.json", "--out", "poses.json", "--frames", "160"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let mut poses = report(&d.join("poses.json"));
    for (_, track) in poses["segments"].as_object_mut().unwrap() {
        for f in 100..105 {
            track[f] = Value::Null;
        }
    }
    std::fs::write(d.join("poses.json"), serde_json::to_vec(&poses).unwrap()).unwrap();
    let r = kinsynth(
        d,
        &[
            "solve",
            "poses.json",
            "--topology",
            "free.json",
            "--reference-frame",
            "102",
            "--report",
            "report.json",
            "--glb",
            "f.glb",
            "--bvh",
            "f.bvh",
            "--quiet",
        ],
    );
    assert_eq!(r.code, 0, "{}", r.stderr);
    let rep = report(&d.join("report.json"));
    check_gltf(&d.join("f.glb"), &rep);
    check_bvh(&d.join("f.bvh"), &rep, 1.0);
}

#[test]
fn a_failed_output_leaves_no_other_output_behind() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    assert_eq!(kinsynth(d, &["generate", "--out", "poses.json", "--frames", "40"]).code, 0);
    let r =
        kinsynth(d, &["solve", "poses.json", "--report", "ok.json", "--bvh", "ok.bvh", "--glb", "missing/dir/a.glb"]);
    assert_eq!(r.code, 1, "{}", r.stderr);
    assert!(r.stderr.contains("missing/dir/a.glb") && r.stderr.contains("cannot write"), "{}", r.stderr);
    assert_eq!(common::files(d), vec![PathBuf::from("poses.json")]);
}
