//! One long capture on all cores: the per-frame fit runs in fixed chunks of frames, so the
//! solved skeleton (and every output written from it) is the same byte for byte whatever the
//! number of threads.

use kinsynth::export::gltf::{self, GltfOptions};
use kinsynth::export::rig::Rig;
use kinsynth::export::{bvh, report};
use kinsynth::generate::{GenerateOptions, generate};
use kinsynth::synth::{SolveOptions, solve};
use kinsynth::topology::Topology;

/// The report, glTF and BVH of `capture` solved and written on a pool of `threads` threads
/// (the writers format their frames in parallel chunks too).
fn outputs_on(threads: usize, capture: &kinsynth::Capture, topo: &Topology) -> Vec<Vec<u8>> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("a thread pool");
    pool.install(|| {
        let sk = solve(capture, topo, &SolveOptions::default()).expect("solvable");
        let rig = Rig::new(&sk);
        let (mut rep, mut glb, mut bv) = (Vec::new(), Vec::new(), Vec::new());
        report::write_skeleton(&sk, &mut rep).unwrap();
        // The streamed report is the serialized `Report` that `evaluate` reads back.
        let mut built = Vec::new();
        report::write(&report::build(&sk), &mut built).unwrap();
        assert!(rep == built, "the streamed report differs from the built one");
        gltf::write_glb(&sk, &rig, GltfOptions { mesh: true }, &mut glb).unwrap();
        bvh::write(&sk, &rig, bvh::BvhUnits::Metres, &mut bv).unwrap();
        vec![rep, glb, bv]
    })
}

#[test]
fn outputs_do_not_depend_on_the_number_of_threads() {
    // Several chunks of frames, with glitches and gaps that cross chunk boundaries.
    let topo = Topology::human_pelvis();
    let g = generate(
        &topo,
        &GenerateOptions {
            frames: 4500,
            noise_mm: 1.0,
            noise_deg: 0.5,
            outliers: 0.01,
            gaps: 12,
            seed: 5,
            ..Default::default()
        },
    );
    let one = outputs_on(1, &g.capture, &topo);
    for threads in [2, 8] {
        let many = outputs_on(threads, &g.capture, &topo);
        for (k, name) in ["report", "glb", "bvh"].iter().enumerate() {
            assert!(one[k] == many[k], "{name} differs between 1 and {threads} threads");
        }
    }
}

/// A BVH whose auto topology has free joints (rocketbox_biped_idle: thighs, clavicles and
/// eyelids slide), so that its parts between them are solved side by side: its report, glTF
/// and BVH are the same byte for byte on 1, 2 and 8 threads.
#[test]
fn parts_between_free_joints_do_not_depend_on_the_number_of_threads() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/bvh/rocketbox_biped_idle.bvh");
    let input = kinsynth::input::read_input(&path, &Default::default()).expect("readable");
    let free = input.topology.joints.iter().filter(|j| j.kind == kinsynth::topology::JointType::Free).count();
    assert!(free >= 2, "{free} free joints: the test needs several parts");
    let opts = SolveOptions { frames_at_joints: true, synthesize_types: true, ..Default::default() };
    let on = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("a thread pool");
        pool.install(|| {
            let sk = solve(&input.capture, &input.topology, &opts).expect("solvable");
            let rig = Rig::new(&sk);
            let (mut rep, mut glb, mut bv) = (Vec::new(), Vec::new(), Vec::new());
            report::write_skeleton(&sk, &mut rep).unwrap();
            gltf::write_glb(&sk, &rig, GltfOptions { mesh: true }, &mut glb).unwrap();
            bvh::write(&sk, &rig, bvh::BvhUnits::Metres, &mut bv).unwrap();
            vec![rep, glb, bv]
        })
    };
    let one = on(1);
    for threads in [2, 8] {
        let many = on(threads);
        for (k, name) in ["report", "glb", "bvh"].iter().enumerate() {
            assert!(one[k] == many[k], "{name} differs between 1 and {threads} threads");
        }
    }
}
