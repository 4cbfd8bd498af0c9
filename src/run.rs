//! What each subcommand does, between the parsed command line and the library.

use crate::cli::{BvhUnits, Cli, Command, ConvertArgs, EvaluateArgs, GenerateArgs, SolveArgs};
use crate::error::Location;
use crate::error::{Error, Result};
use crate::export::gltf::{self, GltfOptions};
use crate::export::rig::Rig;
use crate::export::{Staged, bvh, report};
use crate::generate::{GenerateOptions, generate};
use crate::input::InputKind;
use crate::synth::{SolveOptions, solve};
use crate::topology::Topology;
use std::io::IsTerminal;
use std::path::PathBuf;

/// Runs one command; `Ok` carries what to print on stdout.
pub fn run(cli: Cli) -> Result<String> {
    let quiet = cli.quiet;
    match cli.command {
        Command::Solve(a) => run_solve(a, quiet),
        Command::Generate(a) => run_generate(a, quiet),
        Command::Evaluate(a) => run_evaluate(a),
        Command::Convert(a) => run_convert(a, quiet),
    }
}

fn progress(quiet: bool, message: &str) {
    if !quiet && std::io::stderr().is_terminal() {
        eprintln!("{message}");
    }
}

fn run_solve(a: SolveArgs, quiet: bool) -> Result<String> {
    let explicit = a.report.is_some() || a.glb.is_some() || a.gltf.is_some() || a.bvh.is_some();
    let (mut report_path, mut glb, gltf, mut bvh) = (a.report.clone(), a.glb.clone(), a.gltf.clone(), a.bvh.clone());
    let mut default_dir = None;
    if !explicit {
        let dir = a.out_dir.clone().unwrap_or_else(|| PathBuf::from("kinsynth-out"));
        report_path = Some(dir.join("skeleton.json"));
        glb = Some(dir.join("animation.glb"));
        bvh = Some(dir.join("animation.bvh"));
        default_dir = Some(dir);
    }
    let kind = InputKind::of(&a.input);
    let topology = Topology::from_arg(a.topology.as_deref().unwrap_or(kind.default_topology()))?;
    let map = match &a.capture.map {
        Some(m) => crate::input::read_map(m)?,
        None => Default::default(),
    };
    progress(quiet, &format!("reading {}", a.input.display()));
    let units = a.capture.input_units.map(|u| u.metres());
    let (capture, notes) = crate::input::read_for(&a.input, &topology, &map, a.capture.markers.as_deref(), units)?;
    progress(quiet, &format!("solving {} frames of {} segments", capture.frame_count, capture.segments.len()));
    let opts = SolveOptions { reference_frame: a.reference_frame, frames_at_joints: kind == InputKind::Bvh };
    let mut skeleton = solve(&capture, &topology, &opts)?;
    skeleton.notes = notes;
    if let Some(dir) = &default_dir {
        std::fs::create_dir_all(dir).map_err(|source| Error::Write { path: dir.clone(), source })?;
    }
    progress(quiet, "writing");
    let mut staged = Staged::new();
    if let Some(p) = &report_path {
        let r = report::build(&skeleton);
        staged.write(p, |w| report::write(&r, w))?;
    }
    let opts = GltfOptions { mesh: !a.no_mesh };
    if glb.is_some() || gltf.is_some() || bvh.is_some() {
        let rig = Rig::new(&skeleton);
        if let Some(p) = &glb {
            staged.write(p, |w| gltf::write_glb(&skeleton, &rig, opts, w))?;
        }
        if let Some(p) = &gltf {
            let bin_path = p.with_extension("bin");
            let bin_name = bin_path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            let (json, bin) = gltf::gltf_and_bin(&skeleton, &rig, opts, &uri_escape(&bin_name))
                .map_err(|source| Error::Write { path: p.clone(), source })?;
            staged.write(p, |w| w.write_all(&json))?;
            staged.write(&bin_path, |w| w.write_all(&bin))?;
        }
        if let Some(p) = &bvh {
            let units = match a.bvh_units {
                BvhUnits::M => bvh::BvhUnits::Metres,
                BvhUnits::Cm => bvh::BvhUnits::Centimetres,
            };
            staged.write(p, |w| bvh::write(&skeleton, &rig, units, w))?;
        }
    }
    staged.commit()?;
    if !quiet {
        for w in &skeleton.warnings {
            eprintln!("warning: {w}");
        }
    }
    Ok(String::new())
}

/// A file name as a relative URI: everything but unreserved characters percent-encoded.
fn uri_escape(name: &str) -> String {
    name.bytes()
        .map(|b| match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'.' | b'_' | b'~' => (b as char).to_string(),
            _ => format!("%{b:02X}"),
        })
        .collect()
}

fn run_generate(a: GenerateArgs, quiet: bool) -> Result<String> {
    let check = |ok: bool, what: &str| if ok { Ok(()) } else { Err(Error::Usage(what.to_owned())) };
    check(a.frames >= 1, "--frames must be at least 1")?;
    check(a.fps.is_finite() && a.fps > 0.0, "--fps must be a positive number")?;
    check(a.noise_mm.is_finite() && a.noise_mm >= 0.0, "--noise-mm must be zero or more")?;
    check(a.noise_deg.is_finite() && a.noise_deg >= 0.0, "--noise-deg must be zero or more")?;
    check((0.0..=1.0).contains(&a.outliers), "--outliers must be a fraction between 0 and 1")?;
    check(a.range_deg.is_none_or(|r| r.is_finite() && r > 0.0), "--range-deg must be a positive number")?;
    let topology = Topology::from_arg(&a.topology)?;
    let opts = GenerateOptions {
        frames: a.frames,
        fps: a.fps,
        seed: a.seed,
        noise_mm: a.noise_mm,
        noise_deg: a.noise_deg,
        outliers: a.outliers,
        gaps: a.gaps,
        range_deg: a.range_deg,
    };
    progress(quiet, &format!("generating {} frames", a.frames));
    let g = generate(&topology, &opts);
    let mut staged = Staged::new();
    staged.write(&a.out, |w| crate::input::pose_json::write_json(&g.capture, w))?;
    if let Some(t) = &a.truth {
        let r = report::build(&g.truth);
        staged.write(t, |w| report::write(&r, w))?;
    }
    staged.commit()?;
    Ok(String::new())
}

fn run_convert(a: ConvertArgs, quiet: bool) -> Result<String> {
    let map = match &a.capture.map {
        Some(m) => crate::input::read_map(m)?,
        None => Default::default(),
    };
    let capture = match InputKind::of(&a.input) {
        InputKind::Bvh => {
            let mut file = crate::input::bvh::read(&a.input)?;
            file.units = a.capture.input_units.map(|u| u.metres());
            // The human-pelvis segments, and whatever else the map names.
            let mut segments = Topology::human_pelvis().segments;
            if !map.is_empty() {
                let have = crate::input::bvh::map_segments(&file, &segments, &Default::default(), &a.input);
                if have.is_err() {
                    segments.retain(|s| map.contains_key(s));
                }
                let extra: Vec<String> = map.keys().filter(|k| !segments.contains(k)).cloned().collect();
                segments.extend(extra);
            }
            let c = crate::input::bvh::to_capture(&a.input, &file, &segments, &map)?;
            if !quiet {
                for n in &c.notes {
                    eprintln!("note: {n}");
                }
            }
            c.capture
        }
        InputKind::C3d => {
            let Some(set) = &a.capture.markers else {
                return Err(Error::Usage(format!(
                    "{}: a C3D capture needs --markers art-human or a marker-set file",
                    a.input.display()
                )));
            };
            let set = crate::input::c3d::MarkerSet::from_arg(set)?;
            let markers = crate::input::c3d::read_markers(&a.input)?;
            let (capture, notes) = crate::input::c3d::to_capture(&a.input, &markers, &set)?;
            if !quiet {
                for n in &notes {
                    eprintln!("note: {n}");
                }
            }
            capture
        }
        InputKind::PoseFile => {
            return Err(Error::input(
                &a.input,
                Location::default(),
                "convert reads BVH (.bvh) and C3D (.c3d) captures",
            ));
        }
    };
    let mut staged = Staged::new();
    staged.write(&a.out, |w| crate::input::pose_json::write_json(&capture, w))?;
    staged.commit()?;
    Ok(String::new())
}

fn run_evaluate(a: EvaluateArgs) -> Result<String> {
    let truth = report::read(&a.truth)?;
    let rep = report::read(&a.report)?;
    let e = crate::evaluate::evaluate(&truth, &rep, &a.report)?;
    if a.json { Ok(serde_json::to_string_pretty(&e).expect("plain data serializes") + "\n") } else { Ok(e.table()) }
}
