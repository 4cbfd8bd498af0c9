//! The synthesis figures of the core issue, asserted on generated captures of known skeletons.
//! Tolerances: noise-free captures are solved to 1e-6 (metres, radians); noisy ones to the
//! issue's figures, which follow from the noise (1 mm / 0.5° per axis) and 300 frames.

mod common;

use common::{baselines, capture, noisy, solve_and_evaluate};
use kinsynth::generate::GenerateOptions;
use kinsynth::synth::{SolveOptions, solve};
use kinsynth::topology::Topology;

const SEEDS: [u64; 3] = [1, 2, 3];

fn assert_exact(topo: &Topology, opts: GenerateOptions) {
    let g = capture(topo, opts);
    let (sk, e) = solve_and_evaluate(&g, topo);
    for j in &e.joints {
        assert!(j.centre_m < 1e-6, "{}: centre off by {:.3e} m", j.name, j.centre_m);
        if let Some(a) = j.axis_rad {
            assert!(a < 1e-6, "{}: axis off by {a:.3e} rad", j.name);
            assert!(j.line_m.unwrap() < 1e-6, "{}: line off by {:.3e} m", j.name, j.line_m.unwrap());
        }
        assert!(j.position_rms_m < 1e-6, "{}: positions off by {:.3e} m", j.name, j.position_rms_m);
    }
    assert!(sk.warnings.is_empty(), "{:?}", sk.warnings);
}

#[test]
fn noise_free_fewest_frames_is_exact() {
    // Three frames fix every spherical joint (two displacements), two every revolute one; a
    // second between frames so that the three poses differ widely, as the seed's key poses.
    for topo in [Topology::human(), Topology::human_pelvis()] {
        assert_exact(&topo, GenerateOptions { frames: 3, fps: 1.0, ..Default::default() });
    }
}

#[test]
fn noise_free_300_frames_is_exact() {
    for topo in [Topology::human(), Topology::human_pelvis()] {
        assert_exact(&topo, GenerateOptions { seed: 5, ..Default::default() });
    }
}

#[test]
fn noise_free_topology_file_is_exact() {
    let value = serde_json::json!({"root": "base", "joints": [
        {"name": "j1", "type": "spherical", "parent": "base", "child": "a"},
        {"name": "j2", "type": "revolute", "parent": "a", "child": "b"},
        {"name": "j3", "type": "revolute", "parent": "b", "child": "c"},
        {"name": "j4", "type": "revolute", "parent": "base", "child": "d"},
        {"name": "j5", "type": "spherical", "parent": "d", "child": "e"}]});
    let topo = Topology::from_json(std::path::Path::new("tree.json"), &value).unwrap();
    assert_exact(&topo, GenerateOptions { seed: 9, ..Default::default() });
}

#[test]
fn noisy_full_range_meets_the_figures_and_matches_the_baselines() {
    let topo = Topology::human();
    let (mut ours, mut theirs) = ([Vec::new(), Vec::new(), Vec::new()], [Vec::new(), Vec::new(), Vec::new()]);
    for seed in SEEDS {
        let g = capture(&topo, noisy(seed));
        let (_, e) = solve_and_evaluate(&g, &topo);
        let (c, a, l, p) = (e.spherical_centre_rms(), e.axis_rms(), e.line_rms(), e.position_rms_m);
        assert!(c <= 1.0e-3, "seed {seed}: spherical centres {:.3} mm RMS", c * 1e3);
        assert!(a <= 0.5f64.to_radians(), "seed {seed}: axes {:.3} deg RMS", a.to_degrees());
        assert!(l <= 1.5e-3, "seed {seed}: true points {:.3} mm RMS from the axis lines", l * 1e3);
        assert!(p <= 2.5e-3, "seed {seed}: joint positions {:.3} mm RMS", p * 1e3);
        let b = baselines(&g, &topo);
        for (k, (x, y)) in [(c, b.0), (a, b.1), (l, b.2)].into_iter().enumerate() {
            ours[k].push(x);
            theirs[k].push(y);
        }
    }
    // Match SCoRE and SARA: over the seeds, no worse than 10 % above them.
    for (k, name) in ["SCoRE centre", "SARA axis", "SARA line"].iter().enumerate() {
        let (o, t) = (common::rms(&ours[k]), common::rms(&theirs[k]));
        assert!(o <= 1.1 * t, "{name}: kinsynth {o:.3e} against {t:.3e}");
    }
}

#[test]
fn outliers_change_the_figures_by_at_most_a_quarter_and_beat_the_baselines() {
    let topo = Topology::human();
    for seed in SEEDS {
        let (_, clean) = solve_and_evaluate(&capture(&topo, noisy(seed)), &topo);
        let g = capture(&topo, GenerateOptions { outliers: 0.02, ..noisy(seed) });
        let (sk, dirty) = solve_and_evaluate(&g, &topo);
        let figures = |e: &kinsynth::evaluate::Evaluation| {
            [e.spherical_centre_rms(), e.axis_rms(), e.line_rms(), e.position_rms_m]
        };
        for (name, (d, c)) in
            ["centres", "axes", "lines", "positions"].iter().zip(figures(&dirty).into_iter().zip(figures(&clean)))
        {
            assert!(d <= 1.25 * c, "seed {seed}: {name} {d:.3e} with outliers against {c:.3e} without");
        }
        assert!(sk.warnings.iter().any(|w| w.contains("outliers")), "{:?}", sk.warnings);
        let (score, sara_axis, sara_line) = baselines(&g, &topo);
        assert!(dirty.spherical_centre_rms() < 0.5 * score, "seed {seed}: SCoRE {score:.3e}");
        assert!(dirty.axis_rms() < sara_axis, "seed {seed}: SARA axis {sara_axis:.3e}");
        assert!(dirty.line_rms() < 0.5 * sara_line, "seed {seed}: SARA line {sara_line:.3e}");
    }
}

#[test]
fn small_range_of_motion_halves_the_score_error() {
    // Ball joints moving ±15°, 600 frames, 1 mm / 1°: the noise inside SCoRE's design
    // matrix biases it; kinsynth corrects that bias.
    let topo = Topology::human();
    for seed in SEEDS {
        let g = capture(
            &topo,
            GenerateOptions {
                seed,
                frames: 600,
                noise_mm: 1.0,
                noise_deg: 1.0,
                range_deg: Some(15.0),
                ..Default::default()
            },
        );
        let (_, e) = solve_and_evaluate(&g, &topo);
        let (score, _, _) = baselines(&g, &topo);
        let ratio = e.spherical_centre_rms() / score;
        assert!(ratio <= 0.5, "seed {seed}: kinsynth/SCoRE centre error {ratio:.2}");
    }
}

#[test]
fn gaps_are_filled_and_every_frame_is_solved() {
    let topo = Topology::human();
    let g = capture(&topo, GenerateOptions { gaps: 6, ..noisy(4) });
    let (sk, e) = solve_and_evaluate(&g, &topo);
    assert!(sk.root_poses.iter().all(Option::is_some));
    assert!(e.position_rms_m <= 2.5e-3, "positions {:.3} mm RMS", e.position_rms_m * 1e3);
    assert!(sk.warnings.iter().any(|w| w.contains("not measured")), "{:?}", sk.warnings);
}

#[test]
fn a_joint_that_never_moved_sits_at_the_child_origin_with_a_warning() {
    let topo = Topology::human();
    let mut g = capture(&topo, GenerateOptions { seed: 6, ..Default::default() });
    // Weld the head to the chest: the neck never moves.
    let chest = g.capture.segment_index("chest").unwrap();
    let head = g.capture.segment_index("head").unwrap();
    let offset =
        g.capture.segments[chest].poses.get(0).unwrap().inverse() * g.capture.segments[head].poses.get(0).unwrap();
    for f in 0..g.capture.frame_count {
        let c = *g.capture.segments[chest].poses.get(f).unwrap();
        g.capture.segments[head].poses.set(f, Some(c * offset));
    }
    let sk = solve(&g.capture, &topo, &SolveOptions::default()).unwrap();
    let neck = sk.joints.iter().find(|j| j.name == "neck").unwrap();
    assert!(neck.center_in_child.norm() < 1e-9, "{:?}", neck.center_in_child);
    assert!(sk.warnings.iter().any(|w| w.starts_with("neck: the joint never moved")), "{:?}", sk.warnings);
}

#[test]
fn a_revolute_joint_that_turns_about_other_axes_sits_at_its_centre() {
    // The neck is a ball joint; declared a hinge, its motion still fixes a centre.
    let mut value = serde_json::json!({"root": "chest", "joints": []});
    let human = Topology::human();
    let joints: Vec<serde_json::Value> = human
        .joints
        .iter()
        .map(|j| {
            let kind = if j.name == "neck" { "revolute" } else { j.kind.name() };
            serde_json::json!({"name": j.name, "type": kind, "parent": human.segments[j.parent], "child": human.segments[j.child]})
        })
        .collect();
    value["joints"] = serde_json::Value::Array(joints);
    let hinge_neck = Topology::from_json(std::path::Path::new("t.json"), &value).unwrap();
    let g = capture(&human, GenerateOptions { seed: 7, ..Default::default() });
    let sk = solve(&g.capture, &hinge_neck, &SolveOptions::default()).unwrap();
    let truth = g.truth.joints.iter().find(|j| j.name == "neck").unwrap();
    let neck = sk.joints.iter().find(|j| j.name == "neck").unwrap();
    let err = (neck.center_in_parent - truth.center_in_parent).norm();
    assert!(err < 1e-6, "neck point {err:.3e} m from the true centre");
    assert!(
        sk.warnings.iter().any(|w| w.starts_with("neck: the capture also turns about other axes")),
        "{:?}",
        sk.warnings
    );
}

#[test]
fn the_reference_frame_is_the_zero_of_every_angle() {
    let topo = Topology::human();
    let g = capture(&topo, noisy(8));
    let sk = solve(&g.capture, &topo, &SolveOptions { reference_frame: 120, ..Default::default() }).unwrap();
    for (j, joint) in sk.joints.iter().enumerate() {
        match joint.kind {
            kinsynth::JointKind::Revolute { .. } => assert_eq!(sk.angle_from_reference(j, 120), 0.0),
            kinsynth::JointKind::Spherical | kinsynth::JointKind::Fixed { .. } | kinsynth::JointKind::Free => {
                assert!(sk.rotation_from_reference(j, 120).angle() < 1e-12)
            }
        }
    }
    let r = kinsynth::export::report::build(&sk);
    assert_eq!(r.reference_frame, 120);
    let wrist = r.joints.iter().find(|j| j.name == "left_wrist").unwrap();
    let p = wrist.positions[120].unwrap();
    for (a, b) in p.iter().zip(&wrist.center_reference) {
        assert!((a - b).abs() < 1e-12);
    }
}

#[test]
fn little_motion_is_named_in_the_warnings() {
    let topo = Topology::human();
    let g = capture(&topo, GenerateOptions { range_deg: Some(3.0), ..noisy(2) });
    let sk = solve(&g.capture, &topo, &SolveOptions::default()).unwrap();
    let loose: Vec<&str> =
        sk.warnings.iter().filter(|w| w.contains("poorly determined")).map(|w| w.text.as_str()).collect();
    let loose_centre = loose.iter().filter(|w| w.contains("the centre is poorly determined")).count();
    assert!(loose_centre >= 3, "{:?}", sk.warnings);
    // ±3° explains the uncertainty, so the advice is to move more.
    assert!(loose.iter().all(|w| w.ends_with("move the joint more")), "{loose:?}");
    // With the full range nothing is poorly determined.
    let g = capture(&topo, noisy(2));
    let sk = solve(&g.capture, &topo, &SolveOptions::default()).unwrap();
    assert!(!sk.warnings.iter().any(|w| w.contains("poorly determined")), "{:?}", sk.warnings);
}

#[test]
fn noise_not_range_is_blamed_when_the_range_is_wide() {
    // Full range, but ten times the usual noise: whatever is poorly determined is so because
    // of the noise, and the advice says that rather than "move the joint more".
    let topo = Topology::human();
    let g =
        capture(&topo, GenerateOptions { seed: 2, noise_mm: 10.0, noise_deg: 5.0, frames: 120, ..Default::default() });
    let sk = solve(&g.capture, &topo, &SolveOptions::default()).unwrap();
    let loose: Vec<&str> =
        sk.warnings.iter().filter(|w| w.contains("poorly determined")).map(|w| w.text.as_str()).collect();
    assert!(!loose.is_empty(), "{:?}", sk.warnings);
    assert!(
        loose.iter().all(|w| !w.contains("move the joint more") && (w.contains("noisy") || w.contains("scatter"))),
        "{loose:?}"
    );
}
