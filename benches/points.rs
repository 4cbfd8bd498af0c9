//! Solving from points against solving from poses, 10 000 frames of the same generated motion
//! (human-pelvis): 25 keypoints (every joint centre and chain end, three head and three more
//! markers, 10 mm noise, 5 % dropouts) against the pose file's 15 segments (1 mm / 0.5°).
//! The target: points within 2× the poses. Run with `cargo bench --bench points`.

use criterion::{Criterion, criterion_group, criterion_main};
use kinsynth::generate::{GenerateOptions, PointKind, generate_points};
use kinsynth::input::point_sets::assign;
use kinsynth::synth::{SolveOptions, points, solve};
use kinsynth::topology::Topology;
use std::time::Duration;

fn bench_points(c: &mut Criterion) {
    let topo = Topology::human_pelvis();
    let frames = 10_000;
    let opts = GenerateOptions { frames, seed: 11, noise_mm: 10.0, noise_deg: 0.5, ..Default::default() };
    let mut kp = generate_points(&topo, &opts, PointKind::Keypoints, 0.05).points;
    let mk = generate_points(&topo, &opts, PointKind::Markers, 0.05).points;
    for label in ["head_M1", "head_M2", "head_M3", "left_foot_M1", "right_foot_M1", "pelvis_M1"] {
        let k = mk.labels.iter().position(|l| l == label).expect("generated");
        kp.labels.push(label.to_owned());
        kp.positions.push(mk.positions[k].clone());
    }
    assert_eq!(kp.labels.len(), 25);
    let poses = generate_points(
        &topo,
        &GenerateOptions { noise_mm: 1.0, noise_deg: 0.5, ..opts.clone() },
        PointKind::Markers,
        0.0,
    )
    .poses;
    let mut group = c.benchmark_group("points_vs_poses_10k");
    group.sample_size(10).measurement_time(Duration::from_secs(10)).warm_up_time(Duration::from_secs(1));
    group.bench_function("poses_15_segments", |b| {
        b.iter(|| solve(&poses, &topo, &SolveOptions::default()).expect("solvable"))
    });
    group.bench_function("keypoints_25", |b| {
        b.iter(|| {
            let (roles, _) = assign(&kp.labels, None);
            let pc = points::to_capture(&kp, &roles, &topo).expect("posed");
            solve(&pc.capture, &pc.topology, &pc.solve_options()).expect("solvable")
        })
    });
    group.finish();
}

criterion_group!(benches, bench_points);
criterion_main!(benches);
