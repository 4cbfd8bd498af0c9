//! Solving the human skeleton over seeded synthetic captures of 1k, 10k and 100k frames
//! (noise 1 mm / 0.5°) on one thread. Run with `cargo bench --bench solve`; the target
//! is 10k frames in ≤ 100 ms on one core, growing linearly. `solve_threads` solves 100k frames
//! on 1 and 2 threads (issue 13: 2 threads in ≤ 0.6× the time of 1, with the same result).

#[path = "common/mod.rs"]
mod common;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use kinsynth::generate::{GenerateOptions, generate};
use kinsynth::synth::{SolveOptions, solve};
use kinsynth::topology::Topology;
use std::time::Duration;

fn bench_solve(c: &mut Criterion) {
    let topo = Topology::human();
    let one = pool(1);
    let mut group = c.benchmark_group("solve_human");
    group.sample_size(10).measurement_time(Duration::from_secs(8)).warm_up_time(Duration::from_secs(1));
    for frames in [1_000usize, 10_000, 100_000] {
        let g =
            generate(&topo, &GenerateOptions { frames, noise_mm: 1.0, noise_deg: 0.5, seed: 11, ..Default::default() });
        group.throughput(Throughput::Elements(frames as u64));
        group.bench_with_input(BenchmarkId::from_parameter(frames), &g.capture, |b, capture| {
            b.iter(|| one.install(|| solve(capture, &topo, &SolveOptions::default()).expect("solvable")))
        });
    }
    group.finish();
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("a thread pool")
}

/// 100k frames (with outliers and gaps) on 1 and 2 threads; checks first that both give the
/// same report, byte for byte.
fn bench_threads(c: &mut Criterion) {
    let topo = Topology::human();
    let opts = GenerateOptions {
        frames: 100_000,
        noise_mm: 1.0,
        noise_deg: 0.5,
        outliers: 0.01,
        gaps: 20,
        seed: 7,
        ..Default::default()
    };
    let g = generate(&topo, &opts);
    let report = |threads: usize| {
        let sk = pool(threads).install(|| solve(&g.capture, &topo, &SolveOptions::default())).expect("solvable");
        let mut bytes = Vec::new();
        kinsynth::export::report::write(&kinsynth::export::report::build(&sk), &mut bytes).expect("writes");
        bytes
    };
    assert!(report(1) == report(2), "1 and 2 threads give different reports");
    let mut group = c.benchmark_group("solve_threads_100k");
    group.sample_size(10).measurement_time(Duration::from_secs(15)).warm_up_time(Duration::from_secs(1));
    for threads in [1usize, 2] {
        let p = pool(threads);
        group.bench_with_input(BenchmarkId::from_parameter(threads), &g.capture, |b, capture| {
            b.iter(|| p.install(|| solve(capture, &topo, &SolveOptions::default()).expect("solvable")))
        });
    }
    group.finish();
}

/// Reading and solving the CMU capture in tests/data/bvh (278 frames at 120 fps); the issue's
/// target is under 0.2 s.
fn bench_cmu(c: &mut Criterion) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/bvh/cmu_deepmotion_example.bvh");
    if !path.is_file() {
        eprintln!("skipping the CMU bench: {} is not there", path.display());
        return;
    }
    let topo = Topology::human_pelvis();
    c.bench_function("cmu_bvh_read_and_solve", |b| {
        b.iter(|| {
            let file = kinsynth::input::bvh::read(&path).expect("readable");
            let cap = kinsynth::input::bvh::read_bvh(&path, &file, Some(&topo), &Default::default()).expect("maps");
            solve(&cap.capture, &cap.topology, &SolveOptions { frames_at_joints: true, ..Default::default() })
                .expect("solvable")
        })
    });
}

/// Every corpus BVH (tests/data/bvh/corpus.json) read and solved under `auto` (the file's own
/// skeleton, joint types synthesized) and, for humanoids, under `human-pelvis` (the roles):
/// issue 10 asks the first to stay within 1.5× of the second. `cargo bench --bench solve --
/// bvh_corpus` runs these alone; `cargo bench --bench ratios` times each pair interleaved,
/// which a drifting machine moves less.
fn bench_corpus(c: &mut Criterion) {
    let mut group = c.benchmark_group("bvh_corpus");
    group.sample_size(10).measurement_time(Duration::from_secs(3)).warm_up_time(Duration::from_millis(500));
    for f in common::bvh_corpus() {
        for topology in ["auto", "human-pelvis"] {
            if topology == "human-pelvis" && !f.humanoid {
                continue;
            }
            group.bench_function(format!("{}/{topology}", f.name), |b| b.iter(|| common::solve_bvh(&f.path, topology)));
        }
    }
    group.finish();
}

criterion_group!(benches, bench_solve, bench_threads, bench_cmu, bench_corpus);
criterion_main!(benches);
