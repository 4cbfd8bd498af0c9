//! Writing the glTF (.glb) and the BVH of the solved human skeleton for 1k, 10k and 100k
//! frames (`cargo bench --bench export`); the target is both for 10k frames in
//! ≤ 100 ms. The file sizes are printed once per size.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use kinsynth::export::bvh::{self, BvhUnits};
use kinsynth::export::gltf::{GltfOptions, write_glb};
use kinsynth::export::rig::Rig;
use kinsynth::generate::{GenerateOptions, generate};
use kinsynth::synth::{SolveOptions, solve};
use kinsynth::topology::Topology;
use std::time::Duration;

fn bench_export(c: &mut Criterion) {
    let topo = Topology::human();
    let mut group = c.benchmark_group("export_human");
    group.sample_size(10).measurement_time(Duration::from_secs(5)).warm_up_time(Duration::from_secs(1));
    for frames in [1_000usize, 10_000, 100_000] {
        let g =
            generate(&topo, &GenerateOptions { frames, noise_mm: 1.0, noise_deg: 0.5, seed: 11, ..Default::default() });
        let sk = solve(&g.capture, &topo, &SolveOptions::default()).expect("solvable");
        let (mut glb, mut text) = (Vec::new(), Vec::new());
        let rig = Rig::new(&sk);
        write_glb(&sk, &rig, GltfOptions { mesh: true }, &mut glb).unwrap();
        bvh::write(&sk, &rig, BvhUnits::Metres, &mut text).unwrap();
        let mut report = Vec::new();
        kinsynth::export::report::write(&kinsynth::export::report::build(&sk), &mut report).unwrap();
        eprintln!("{frames} frames: glb {} bytes, bvh {} bytes, report {} bytes", glb.len(), text.len(), report.len());
        group.bench_with_input(BenchmarkId::from_parameter(frames), &sk, |b, sk| {
            b.iter(|| {
                let rig = Rig::new(sk);
                let (mut glb, mut text) = (Vec::with_capacity(1 << 20), Vec::with_capacity(1 << 20));
                write_glb(sk, &rig, GltfOptions { mesh: true }, &mut glb).unwrap();
                bvh::write(sk, &rig, BvhUnits::Metres, &mut text).unwrap();
                (glb.len(), text.len())
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_export);
criterion_main!(benches);
