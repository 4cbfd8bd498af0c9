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
use std::path::{Path, PathBuf};

/// Runs one command; `Ok` carries what to print on stdout.
pub fn run(cli: Cli) -> Result<String> {
    let quiet = cli.quiet;
    match cli.command {
        Command::Solve(a) => run_solve(a, quiet),
        Command::Generate(a) => run_generate(a, quiet),
        Command::Evaluate(a) => run_evaluate(a),
        Command::Convert(a) => run_convert(a, quiet),
        Command::Summarize(a) => crate::batch::summarize(&a.records, &a.out_dir),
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
pub(crate) struct SolveOutputs {
    pub report: Option<PathBuf>,
    pub glb: Option<PathBuf>,
    pub gltf: Option<PathBuf>,
    pub bvh: Option<PathBuf>,
    pub plot: Option<PathBuf>,
    /// The folder to create, with whether it is the default one.
    pub dir: Option<(PathBuf, bool)>,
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
        match &a.out_dir {
            Some(d) => SolveOutputs::in_folder(d),
            None => SolveOutputs {
                dir: Some((PathBuf::from("kinsynth-out"), true)),
                ..Self::in_folder(Path::new("kinsynth-out"))
            },
        }
    }

    /// `DIR/skeleton.json`, `DIR/animation.glb`, `DIR/animation.bvh` and `DIR/fit.svg`.
    pub fn in_folder(dir: &Path) -> SolveOutputs {
        SolveOutputs {
            report: Some(dir.join("skeleton.json")),
            glb: Some(dir.join("animation.glb")),
            gltf: None,
            bvh: Some(dir.join("animation.bvh")),
            plot: Some(dir.join("fit.svg")),
            dir: Some((dir.to_owned(), false)),
        }
    }

    /// Every file these outputs name (a glTF's .bin aside).
    pub fn paths(&self) -> impl Iterator<Item = &PathBuf> {
        [&self.report, &self.glb, &self.gltf, &self.bvh, &self.plot].into_iter().flatten()
    }
}

fn run_solve(a: SolveArgs, quiet: bool) -> Result<String> {
    if crate::batch::is_batch(&a) {
        return with_threads(a.jobs, || crate::batch::run(&a, quiet));
    }
    let out = SolveOutputs::of(&a);
    check_solve_outputs(&a, &out)?;
    let (skeleton, written) = with_threads(a.jobs, || solve_file(&a, &a.input, &out, quiet))?;
    if !quiet {
        for line in Summary::of(&skeleton).lines(&skeleton, &written) {
            eprintln!("{line}");
        }
    }
    Ok(String::new())
}

/// Runs `work` on a pool of `jobs` threads, or on rayon's default pool (one thread a core).
fn with_threads<T: Send>(jobs: Option<u16>, work: impl FnOnce() -> Result<T> + Send) -> Result<T> {
    match jobs {
        None => crate::on_pool(work),
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n as usize)
            .build()
            .map_err(|e| Error::Usage(format!("--jobs {n}: cannot start the threads: {e}")))?
            .install(work),
    }
}

/// Reads and solves `input` with the options of `a` and writes `out` (all or none of them);
/// gives the skeleton and the files written. Notes and progress go to stderr unless `quiet`.
pub(crate) fn solve_file(
    a: &SolveArgs,
    input: &Path,
    out: &SolveOutputs,
    quiet: bool,
) -> Result<(crate::Skeleton, Vec<PathBuf>)> {
    let kind = InputKind::of(input)?;
    if a.hinge_tolerance_deg.is_some_and(|t| !(t.is_finite() && t >= 0.0)) {
        return Err(Error::Usage("--hinge-tolerance-deg must be zero or more".into()));
    }
    let progress = Progress::new(!quiet);
    progress.stage(&format!("reading {}", input.display()), None);
    let points = matches!(kind, InputKind::Points(_)) || (kind == InputKind::C3d && a.capture.markers.is_none());
    let (capture, topology, notes, roles, characters, source_names, mut opts) = if points {
        let topology = Topology::from_arg(a.topology.as_deref().unwrap_or(kind.default_topology()))?;
        let (pts, roles) = crate::input::read_points(input, a.capture.points.as_deref(), a.capture.fps)?;
        let pc = crate::synth::points::to_capture(&pts, &roles, &topology)?;
        let opts = pc.solve_options();
        let notes: Vec<String> = pts.notes.into_iter().chain(pc.notes).collect();
        (pc.capture, pc.topology, notes, Default::default(), Vec::new(), Default::default(), opts)
    } else {
        let input = crate::input::read_input(input, &read_options(&a.capture, a.topology.clone())?)?;
        let opts = SolveOptions {
            frames_at_joints: kind == InputKind::Bvh,
            synthesize_types: input.topology.source == "auto",
            hinge_tolerance_deg: a.hinge_tolerance_deg,
            ..Default::default()
        };
        (input.capture, input.topology, input.notes, input.roles, input.characters, input.source_names, opts)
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
    // The writers read the skeleton only: the measured poses go before they start.
    drop(capture);
    skeleton.notes = notes;
    skeleton.roles = roles;
    skeleton.characters = characters;
    skeleton.source_names = source_names;
    if let Some((dir, _)) = &out.dir {
        std::fs::create_dir_all(dir).map_err(|source| Error::Write { path: dir.clone(), source })?;
    }
    progress.stage("writing", None);
    // The outputs are independent: each is written on a core of its own where there are cores.
    let sk = &skeleton;
    let opts = GltfOptions { mesh: !a.no_mesh };
    let rig = (out.glb.is_some() || out.gltf.is_some() || out.bvh.is_some()).then(|| Rig::new(sk));
    let rig = rig.as_ref();
    let report_file = |staged: &mut Staged, p: &Path| staged.write(p, |w| report::write_skeleton(sk, w));
    let glb_file = |staged: &mut Staged, p: &Path| match rig {
        Some(rig) => staged.write(p, |w| gltf::write_glb(sk, rig, opts, w)),
        None => Ok(()),
    };
    let gltf_file = |staged: &mut Staged, p: &Path| {
        let Some(rig) = rig else { return Ok(()) };
        let bin_path = p.with_extension("bin");
        let bin_name = bin_path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let (json, bin) = gltf::gltf_and_bin(sk, rig, opts, &uri_escape(&bin_name))
            .map_err(|source| Error::Write { path: p.to_owned(), source })?;
        staged.write(p, |w| w.write_all(&json))?;
        staged.write(&bin_path, |w| w.write_all(&bin))
    };
    let bvh_file = |staged: &mut Staged, p: &Path| {
        let units = match a.bvh_units {
            BvhUnits::M => bvh::BvhUnits::Metres,
            BvhUnits::Cm => bvh::BvhUnits::Centimetres,
        };
        match rig {
            Some(rig) => staged.write(p, |w| bvh::write(sk, rig, units, w)),
            None => Ok(()),
        }
    };
    let plot_file = |staged: &mut Staged, p: &Path| {
        let title = input.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        staged.write(p, |w| plot::write_svg(sk, &title, w))
    };
    let one = |path: &Option<PathBuf>, write: &(dyn Fn(&mut Staged, &Path) -> Result<()> + Sync)| {
        let mut staged = Staged::new();
        if let Some(p) = path {
            write(&mut staged, p)?;
        }
        Ok::<_, Error>(staged)
    };
    let ((report_s, glb_s), ((gltf_s, bvh_s), plot_s)) = rayon::join(
        || rayon::join(|| one(&out.report, &report_file), || one(&out.glb, &glb_file)),
        || {
            rayon::join(
                || rayon::join(|| one(&out.gltf, &gltf_file), || one(&out.bvh, &bvh_file)),
                || one(&out.plot, &plot_file),
            )
        },
    );
    let mut staged = Staged::new();
    for part in [report_s, glb_s, gltf_s, bvh_s, plot_s] {
        staged.append(part?);
    }
    let written = staged.paths();
    staged.commit()?;
    Ok((skeleton, written))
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
            staged.write(t, |w| report::write_skeleton(&g.truth, w))?;
        }
        staged.commit()?;
        return Ok(String::new());
    }
    let g = generate(&topology, &opts);
    progress.stage("writing", None);
    let mut staged = Staged::new();
    staged.write(&a.out, |w| crate::input::pose_json::write_json(&g.capture, w))?;
    if let Some(t) = &a.truth {
        staged.write(t, |w| report::write_skeleton(&g.truth, w))?;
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
