//! What each subcommand does, between the parsed command line and the library.

use crate::cli::{
    BvhUnits, CaptureArgs, Cli, Command, ConvertArgs, EvaluateArgs, GenerateArgs, GeneratePoints, SolveArgs, Up,
};
use crate::error::Location;
use crate::error::{Error, Result};
use crate::export::gltf::{self, GltfOptions};
use crate::export::rig::Rig;
use crate::export::{Staged, bvh, plot, report};
use crate::generate::{GenerateOptions, PointKind, generate, generate_points};
use crate::input::InputKind;
use crate::input::points::PointFormat;
use crate::progress::Progress;
use crate::summary::Summary;
use crate::synth::{ProgressHook, SolveOptions, solve};
use crate::topology::Topology;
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

/// Prints what reading the input decided, terminal or not (SPEC), unless `--quiet`.
fn print_notes(quiet: bool, notes: &[String]) {
    if !quiet {
        for n in notes {
            // Names from the file may hold control characters: keep each note on its line.
            eprintln!("note: {}", crate::error::escape_controls(n));
        }
    }
}

/// The files `solve` writes, from its options: with none at all, `kinsynth-out/`.
struct SolveOutputs {
    report: Option<PathBuf>,
    glb: Option<PathBuf>,
    gltf: Option<PathBuf>,
    bvh: Option<PathBuf>,
    plot: Option<PathBuf>,
    /// The folder to create, with whether it is the default one.
    dir: Option<(PathBuf, bool)>,
}

impl SolveOutputs {
    fn of(a: &SolveArgs) -> SolveOutputs {
        let explicit = a.report.is_some() || a.glb.is_some() || a.gltf.is_some() || a.bvh.is_some() || a.plot.is_some();
        if explicit {
            return SolveOutputs {
                report: a.report.clone(),
                glb: a.glb.clone(),
                gltf: a.gltf.clone(),
                bvh: a.bvh.clone(),
                plot: a.plot.clone(),
                dir: None,
            };
        }
        let (dir, default) = match &a.out_dir {
            Some(d) => (d.clone(), false),
            None => (PathBuf::from("kinsynth-out"), true),
        };
        SolveOutputs {
            report: Some(dir.join("skeleton.json")),
            glb: Some(dir.join("animation.glb")),
            gltf: None,
            bvh: Some(dir.join("animation.bvh")),
            plot: Some(dir.join("fit.svg")),
            dir: Some((dir, default)),
        }
    }
}

fn run_solve(a: SolveArgs, quiet: bool) -> Result<String> {
    let out = SolveOutputs::of(&a);
    check_solve_outputs(&a, &out)?;
    let kind = InputKind::of(&a.input)?;
    if a.hinge_tolerance_deg.is_some_and(|t| !(t.is_finite() && t >= 0.0)) {
        return Err(Error::Usage("--hinge-tolerance-deg must be zero or more".into()));
    }
    let progress = Progress::new(!quiet);
    progress.stage(&format!("reading {}", a.input.display()), None);
    let points = matches!(kind, InputKind::Points(_)) || (kind == InputKind::C3d && a.capture.markers.is_none());
    let (capture, topology, notes, roles, source_names, mut opts) = if points {
        let topology = Topology::from_arg(a.topology.as_deref().unwrap_or(kind.default_topology()))?;
        let (pts, roles) = crate::input::read_points(&a.input, a.capture.points.as_deref(), a.capture.fps)?;
        let pc = crate::synth::points::to_capture(&pts, &roles, &topology)?;
        let opts = pc.solve_options();
        let notes: Vec<String> = pts.notes.into_iter().chain(pc.notes).collect();
        (pc.capture, pc.topology, notes, Default::default(), Default::default(), opts)
    } else {
        let input = crate::input::read_input(&a.input, &read_options(&a.capture, a.topology.clone())?)?;
        let opts = SolveOptions {
            frames_at_joints: kind == InputKind::Bvh,
            synthesize_types: input.topology.source == "auto",
            hinge_tolerance_deg: a.hinge_tolerance_deg,
            ..Default::default()
        };
        (input.capture, input.topology, input.notes, input.roles, input.source_names, opts)
    };
    print_notes(quiet, &notes);
    if let Some((dir, true)) = &out.dir {
        print_notes(quiet, &[format!("no output option given: writing into {}/", dir.display())]);
    }
    progress.stage(
        &format!("solving {} frames of {} segments", capture.frame_count, topology.segments.len()),
        Some(capture.frame_count as u64),
    );
    opts.reference_frame = a.reference_frame;
    opts.diagnostics = out.plot.is_some();
    opts.progress = progress.hook().map(|h| ProgressHook(std::sync::Arc::new(h)));
    let mut skeleton = solve(&capture, &topology, &opts)?;
    skeleton.notes = notes;
    skeleton.roles = roles;
    skeleton.source_names = source_names;
    if let Some((dir, _)) = &out.dir {
        std::fs::create_dir_all(dir).map_err(|source| Error::Write { path: dir.clone(), source })?;
    }
    progress.stage("writing", None);
    let mut staged = Staged::new();
    let mut written = Vec::new();
    if let Some(p) = &out.report {
        let r = report::build(&skeleton);
        staged.write(p, |w| report::write(&r, w))?;
        written.push(p.clone());
    }
    let opts = GltfOptions { mesh: !a.no_mesh };
    if out.glb.is_some() || out.gltf.is_some() || out.bvh.is_some() {
        let rig = Rig::new(&skeleton);
        if let Some(p) = &out.glb {
            staged.write(p, |w| gltf::write_glb(&skeleton, &rig, opts, w))?;
            written.push(p.clone());
        }
        if let Some(p) = &out.gltf {
            let bin_path = p.with_extension("bin");
            let bin_name = bin_path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            let (json, bin) = gltf::gltf_and_bin(&skeleton, &rig, opts, &uri_escape(&bin_name))
                .map_err(|source| Error::Write { path: p.clone(), source })?;
            staged.write(p, |w| w.write_all(&json))?;
            staged.write(&bin_path, |w| w.write_all(&bin))?;
            written.push(p.clone());
            written.push(bin_path);
        }
        if let Some(p) = &out.bvh {
            let units = match a.bvh_units {
                BvhUnits::M => bvh::BvhUnits::Metres,
                BvhUnits::Cm => bvh::BvhUnits::Centimetres,
            };
            staged.write(p, |w| bvh::write(&skeleton, &rig, units, w))?;
            written.push(p.clone());
        }
    }
    if let Some(p) = &out.plot {
        let title = a.input.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        staged.write(p, |w| plot::write_svg(&skeleton, &title, w))?;
        written.push(p.clone());
    }
    staged.commit()?;
    drop(progress);
    if !quiet {
        for line in Summary::of(&skeleton).lines(&skeleton, &written) {
            eprintln!("{line}");
        }
    }
    Ok(String::new())
}

/// SPEC: outputs that would destroy an input or each other are usage errors, before reading.
fn check_solve_outputs(a: &SolveArgs, out: &SolveOutputs) -> Result<()> {
    let paths = [
        ("--report", &out.report),
        ("--glb", &out.glb),
        ("--gltf", &out.gltf),
        ("--bvh", &out.bvh),
        ("--plot", &out.plot),
    ];
    let mut outs: Vec<(&str, PathBuf)> =
        paths.iter().filter_map(|(f, p)| p.as_ref().map(|p| (*f, p.clone()))).collect();
    if let Some(g) = &out.gltf {
        if crate::export::outputs::is_stdout(g) {
            return Err(Error::Usage("--gltf writes a .gltf and a .bin; use --glb - for standard output".into()));
        }
        outs.push(("--gltf's buffer", g.with_extension("bin")));
    }
    let mut inputs = vec![a.input.clone()];
    inputs.extend(a.topology.iter().chain(&a.capture.markers).map(PathBuf::from));
    inputs.extend(a.capture.map.iter().filter(|m| !m.trim_start().starts_with('{')).map(PathBuf::from));
    let inputs: Vec<&std::path::Path> = inputs.iter().map(PathBuf::as_path).collect();
    let outs: Vec<(&str, &std::path::Path)> = outs.iter().map(|(f, p)| (*f, p.as_path())).collect();
    crate::export::outputs::check(&inputs, &outs)
}

/// What the command line says about reading a capture.
fn read_options(c: &CaptureArgs, topology: Option<String>) -> Result<crate::input::ReadOptions> {
    use crate::input::bvh::UpAxis;
    Ok(crate::input::ReadOptions {
        topology,
        map: match &c.map {
            Some(m) => crate::input::read_map(m)?,
            None => Default::default(),
        },
        markers: c.markers.clone(),
        units: c.input_units,
        up: match c.up {
            Up::Auto => UpAxis::Auto,
            Up::Y => UpAxis::Y,
            Up::Z => UpAxis::Z,
        },
    })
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
    check(crate::capture::check_frame_rate(a.fps).is_ok(), "--fps must be a number from 1e-3 to 1e6")?;
    check(a.noise_mm.is_finite() && a.noise_mm >= 0.0, "--noise-mm must be zero or more")?;
    check(a.noise_deg.is_finite() && a.noise_deg >= 0.0, "--noise-deg must be zero or more")?;
    check((0.0..=1.0).contains(&a.outliers), "--outliers must be a fraction between 0 and 1")?;
    check(a.range_deg.is_none_or(|r| r.is_finite() && r > 0.0), "--range-deg must be a positive number")?;
    check((0.0..=1.0).contains(&a.dropouts), "--dropouts must be a fraction between 0 and 1")?;
    let default_topology = if a.points.is_some() { "human-pelvis" } else { "human" };
    let topology_arg = a.topology.as_deref().unwrap_or(default_topology);
    let outs: Vec<(&str, &std::path::Path)> = [("--out", Some(&a.out)), ("--truth", a.truth.as_ref())]
        .into_iter()
        .filter_map(|(f, p)| Some((f, p?.as_path())))
        .collect();
    crate::export::outputs::check(&[std::path::Path::new(topology_arg)], &outs)?;
    let topology = Topology::from_arg(topology_arg)?;
    let opts = GenerateOptions {
        frames: a.frames,
        fps: a.fps,
        seed: a.seed,
        noise_mm: a.noise_mm,
        noise_deg: a.noise_deg,
        outliers: a.outliers,
        gaps: a.gaps,
        range_deg: a.range_deg,
        planar_hinges: false,
    };
    let progress = Progress::new(!quiet);
    progress.stage(&format!("generating {} frames", a.frames), None);
    if let Some(kind) = a.points {
        let kind = match kind {
            GeneratePoints::Keypoints => PointKind::Keypoints,
            GeneratePoints::Markers => PointKind::Markers,
        };
        let g = generate_points(&topology, &opts, kind, a.dropouts);
        let mut pts = g.points;
        pts.source = a.out.clone();
        let mut staged = Staged::new();
        match InputKind::of(&a.out) {
            Ok(InputKind::Points(PointFormat::Trc)) => staged.write(&a.out, |w| crate::input::trc::write(&pts, w))?,
            Ok(InputKind::Points(PointFormat::Csv)) => {
                staged.write(&a.out, |w| crate::input::points_csv::write(&pts, w))?
            }
            _ => return Err(Error::Usage(format!("{}: --points writes a .trc or .csv file", a.out.display()))),
        }
        if let Some(t) = &a.truth {
            let r = report::build(&g.truth);
            staged.write(t, |w| report::write(&r, w))?;
        }
        staged.commit()?;
        return Ok(String::new());
    }
    let g = generate(&topology, &opts);
    progress.stage("writing", None);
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
    let mut inputs = vec![a.input.clone()];
    inputs.extend(a.capture.markers.iter().map(PathBuf::from));
    inputs.extend(a.capture.map.iter().filter(|m| !m.trim_start().starts_with('{')).map(PathBuf::from));
    let inputs: Vec<&std::path::Path> = inputs.iter().map(PathBuf::as_path).collect();
    crate::export::outputs::check(&inputs, &[("--out", &a.out)])?;
    if matches!(InputKind::of(&a.input)?, InputKind::PoseFile | InputKind::Points(_)) {
        return Err(Error::input(&a.input, Location::default(), "convert reads BVH (.bvh) and C3D (.c3d) captures"));
    }
    let input = crate::input::read_input(&a.input, &read_options(&a.capture, a.topology.clone())?)?;
    print_notes(quiet, &input.notes);
    let capture = input.capture;
    capture.validate()?;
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
