//! Solving from points against solving from poses, 10 000 frames of the same generated motion
//! (human-pelvis): 25 keypoints (every joint centre and chain end, three head and three more
//! markers, 10 mm noise, 5 % dropouts) against the pose file's 15 segments (1 mm / 0.5°).
//! The target: points within 2× the poses. Run with `cargo bench --bench points`;
//! `cargo bench --bench ratios -- points` times the two interleaved, which a drifting machine
//! moves less.

#[path = "common/mod.rs"]
mod common;

use criterion::{Criterion, criterion_group, criterion_main};
use std::time::Duration;

fn bench_points(c: &mut Criterion) {
    let inputs = common::points_inputs();
    let mut group = c.benchmark_group("points_vs_poses_10k");
    group.sample_size(10).measurement_time(Duration::from_secs(10)).warm_up_time(Duration::from_secs(1));
    group.bench_function("poses_15_segments", |b| b.iter(|| common::solve_poses(&inputs)));
    group.bench_function("keypoints_25", |b| b.iter(|| common::solve_keypoints(&inputs)));
    group.finish();
}

criterion_group!(benches, bench_points);
criterion_main!(benches);
