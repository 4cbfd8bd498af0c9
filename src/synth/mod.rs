//! Synthesis: from a capture and a topology to a solved [`Skeleton`].
//!
//! 1. Each segment's measurement noise is estimated from the capture ([`noise`]).
//! 2. Joint by joint, outward from the root, the joint's geometry is identified from the
//!    relative displacements of its two measured segments: the seed's dual-quaternion closed
//!    form, refined robustly over all frames ([`joint`], [`screw`]). Each joint is isolated by
//!    the measured pose of its parent segment, which is the product of the solved joints
//!    before it up to the fit residual; using the measurement keeps one joint's error from
//!    leaking into the next.
//! 3. Every frame is then solved over the whole tree at once ([`frames`]): root pose and all
//!    joint angles, weighted by each segment's noise, with glitches left out.

pub mod classify;
pub mod frames;
pub mod free;
pub mod joint;
pub mod noise;
pub mod points;
pub mod prune;
pub mod refine;
pub mod screw;

use crate::capture::{Capture, Poses, Track};
use crate::error::{Error, Location, Result};
use crate::frame_set::FrameSet;
use crate::skeleton::{
    Diagnostics, JointKind, SegmentFit, Skeleton, SolvedEnd, SolvedJoint, TypeChoice, Warning, WarningKind,
};
use crate::topology::{JointType, Topology};
use frames::{FrameSolver, FrameState, JointGeometry};
use joint::JointSamples;
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use noise::Noise;
use rayon::prelude::*;
use rustc_hash::FxHashMap;

/// At most this many frames, evenly spread, take part in each joint's own fit.
const JOINT_FIT_FRAMES: usize = 600;
/// At most this many frames, evenly spread, take part in the refinement of joint points.
const REFINE_FRAMES: usize = 300;
/// Rounds of refinement (per-frame fit, then joint points).
const REFINE_ROUNDS: usize = 4;

/// Frames per chunk of the per-frame fit's first pass. Chunks are solved in parallel, each
/// warm-started on its own; fixed, so that results do not depend on the number of threads.
const FRAME_CHUNK: usize = 1024;

/// How tightly a joint into a left-out segment follows its motion interpolated from the
/// frames on either side (radians, for a single left-out frame).
const BRIDGE_SIGMA_RAD: f64 = 0.01;

/// Options of [`solve`].
#[derive(Debug, Clone, Default)]
pub struct SolveOptions {
    /// The frame whose pose is the rest pose and the zero of all angles.
    pub reference_frame: usize,
    /// The segment frames sit at their joints (a BVH's joint frames): a joint whose motion is
    /// too short to determine it is put at its child's origin, with a warning, rather than
    /// being an error.
    pub frames_at_joints: bool,
    /// Synthesize each joint's type from its motion (fixed, revolute or spherical) instead
    /// of taking the topology's.
    pub synthesize_types: bool,
    /// The tolerance of that choice, in degrees, instead of the one the noise gives.
    pub hinge_tolerance_deg: Option<f64>,
    /// Keep the per-frame figures of the fit ([`Diagnostics`]) for the fit plot.
    pub diagnostics: bool,
    /// Told the number of frames solved so far while the frames are solved.
    pub progress: Option<ProgressHook>,
    /// Per segment in topology order, the noise of the measured poses when the reader knows it
    /// better than the poses' own fourth differences tell (poses from smoothed points).
    pub noise: Option<Vec<Noise>>,
    /// Per joint in topology order, its point in the parent's and in the child's frame where
    /// the input measured it (a keypoint at the joint centre): the fit then keeps it there and
    /// finds only the joint's axis and motion.
    pub known_points: Option<Vec<Option<KnownPoint>>>,
}

/// A joint's measured point: (in the parent's frame, in the child's frame), in metres.
pub type KnownPoint = (Vector3<f64>, Vector3<f64>);

/// A callback for progress, called from the solving thread with the steps done.
#[derive(Clone)]
pub struct ProgressHook(pub std::sync::Arc<dyn Fn(u64) + Send + Sync>);

impl std::fmt::Debug for ProgressHook {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ProgressHook")
    }
}

/// Samples a joint needs at the least: a spherical centre is fixed by two displacements with
/// different axes (three frames), a revolute axis by one displacement (two frames).
fn min_frames(kind: JointType) -> usize {
    match kind {
        JointType::Spherical => 3,
        JointType::Revolute => 2,
        JointType::Fixed | JointType::Free => 1,
    }
}

/// `1 sample`, `3 samples`.
fn plural(n: usize, word: &str) -> String {
    if n == 1 { format!("1 {word}") } else { format!("{n} {word}s") }
}

/// Frame numbers as short ranges: `3, 10–14, 20`, at most `max` items.
pub fn frame_ranges(frames: &[usize], max: usize) -> String {
    let mut items = Vec::new();
    let mut i = 0;
    while i < frames.len() {
        let mut j = i;
        while j + 1 < frames.len() && frames[j + 1] == frames[j] + 1 {
            j += 1;
        }
        items.push(if j > i { format!("{}–{}", frames[i], frames[j]) } else { frames[i].to_string() });
        i = j + 1;
    }
    let more = items.len() > max;
    items.truncate(max);
    let mut s = items.join(", ");
    if more {
        s.push_str(", …");
    }
    s
}

/// The warning for a segment's samples left out as outliers in `frames`.
fn outlier_warning(segment: &str, frames: &[usize]) -> Warning {
    let (what, which) = match frames.len() {
        1 => ("1 sample treated as an outlier".to_owned(), "frame"),
        n => (format!("{n} samples treated as outliers"), "frames"),
    };
    Warning::new(
        WarningKind::Outliers,
        segment,
        plural(frames.len(), "sample"),
        format!("{segment}: {what} and left out ({which} {})", frame_ranges(frames, 6)),
    )
}

/// The warning for the frames in `unsolved` (none when it is empty).
fn unsolved_warning(unsolved: &[usize]) -> Option<Warning> {
    let verb = if unsolved.len() == 1 { "was" } else { "were" };
    (!unsolved.is_empty()).then(|| {
        Warning::new(
            WarningKind::Unsolved,
            "",
            plural(unsolved.len(), "frame"),
            format!(
                "{} could not be solved: no segment {verb} measured ({})",
                plural(unsolved.len(), "frame"),
                frame_ranges(unsolved, 6)
            ),
        )
    })
}

/// Solves the skeleton of `topo` from `capture`.
pub fn solve(capture: &Capture, topo: &Topology, opts: &SolveOptions) -> Result<Skeleton> {
    crate::on_pool(|| {
        capture.validate()?;
        solve_valid(capture, topo, opts)
    })
}

/// [`solve`] of a capture already validated.
fn solve_valid(capture: &Capture, topo: &Topology, opts: &SolveOptions) -> Result<Skeleton> {
    let path = &capture.source;
    let nf = capture.frame_count;
    if opts.reference_frame >= nf {
        return Err(Error::input(
            path,
            Location::field("reference_frame").with_frame(opts.reference_frame),
            format!("the reference frame is past the end: the capture has {nf} frames (0–{})", nf - 1),
        ));
    }
    // The measured poses in topology order.
    let mut meas: Vec<Track> = Vec::with_capacity(topo.segments.len());
    let segment = capture.segment_finder();
    for name in &topo.segments {
        let Some(track) = segment(name) else {
            let have: Vec<&str> = capture.segments.iter().map(|s| s.name.as_str()).collect();
            return Err(Error::input(
                path,
                Location::segment(name),
                format!("missing: topology {} needs it; the file has {}", topo.source, have.join(", ")),
            ));
        };
        meas.push(track.poses.track());
    }
    // Solve about the capture's own centre: a capture 1e5 m from the origin then loses
    // nothing to rounding (squared distances of 1e10 m² would swamp millimetres), and the
    // centre goes back onto the root poses at the end.
    let centre = capture_centre(&meas);
    let centred: Vec<Poses> = if centre == Vector3::zeros() {
        Vec::new()
    } else {
        meas.iter().map(|m| m.iter().map(|p| p.map(|p| shifted(p, &-centre))).collect()).collect()
    };
    if !centred.is_empty() {
        meas = centred.iter().map(Poses::track).collect();
    }
    let given_noise = opts.noise.as_deref().filter(|n| n.len() == meas.len());
    let mut warnings = Vec::new();
    let mut choices: Vec<Option<TypeChoice>> = vec![None; topo.joints.len()];
    let synthesized;
    let (topo, noise): (&Topology, Vec<Noise>) = if opts.synthesize_types {
        let typed = classify::synthesize(topo, &meas, given_noise, opts.hinge_tolerance_deg);
        // The rest of a segment's noise, where the frame fit needs it.
        let noise_of = |s: usize| match given_noise {
            Some(n) => n[s],
            None => {
                Noise { translation_m: noise::estimate_translation(meas[s]), rotation_rad: typed.rotation_noise[s] }
            }
        };
        choices = typed.choices;
        synthesized = typed.topology;
        let throughout = |s: usize| meas[s].iter().all(|p| p.is_some());
        if let Some(keep) = prune::moving_part(&synthesized, throughout) {
            let (reduced, _) = synthesized.restricted_to(&keep)?;
            let index: FxHashMap<&str, usize> =
                synthesized.segments.iter().enumerate().map(|(s, n)| (n.as_str(), s)).collect();
            let kept_noise = reduced.segments.par_iter().map(|n| noise_of(index[n.as_str()])).collect();
            let inner = SolveOptions { synthesize_types: false, noise: Some(kept_noise), ..opts.clone() };
            // The left-out part needs nothing of the moving part's solution: its joints' fits
            // and where its segments hang take the other core while it is solved.
            let tracks = prune::tracks(&synthesized, capture);
            let (solved, left_out) = rayon::join(
                || solve_valid(capture, &reduced, &inner),
                || prune::left_out(&synthesized, &reduced, &choices, &tracks, nf),
            );
            return prune::graft(solved?, synthesized, left_out, &choices, &tracks);
        }
        (&synthesized, (0..meas.len()).into_par_iter().map(noise_of).collect())
    } else {
        let noise = match given_noise {
            Some(n) => n.to_vec(),
            None => meas.par_iter().map(|m| noise::estimate(*m)).collect(),
        };
        (topo, noise)
    };
    if free::any(topo) {
        return free::solve(capture, topo, &noise, &choices, opts, |part, part_opts| {
            solve_valid(capture, part, part_opts)
        });
    }

    // A joint's relative displacements over the frames `pick` keeps of those where both its
    // segments are measured: the child's pose in the parent's frame.
    let displacements = |tj: &crate::topology::TopoJoint, pick: &dyn Fn(usize) -> bool| {
        let (mut frames, mut relative) = (Vec::new(), Vec::new());
        let mut both = 0;
        for f in 0..nf {
            if let (Some(p), Some(c)) = (meas[tj.parent].get(f), meas[tj.child].get(f)) {
                if pick(both) {
                    frames.push(f);
                    relative.push(p.inverse() * c);
                }
                both += 1;
            }
        }
        (frames, relative)
    };
    // The joint's own fit is the start of the whole-skeleton refinement; a few hundred frames
    // spread over the capture fix it as well as all of them, at a fraction of the cost. Every
    // frame is classified against it after: where the fit took every frame, from its own
    // displacements, else from displacements made one at a time. (Whether it took every one.)
    let spread: Vec<(Vec<usize>, Vec<Isometry3<f64>>, bool)> = topo
        .joints
        .par_iter()
        .map(|tj| {
            let both = (0..nf).filter(|&f| meas[tj.parent].is_measured(f) && meas[tj.child].is_measured(f)).count();
            let every = both.div_ceil(JOINT_FIT_FRAMES).max(1);
            let (frames, relative) = displacements(tj, &|k| k % every == 0);
            (frames, relative, every == 1)
        })
        .collect();
    // Joint by joint, outward from the root.
    let mut fits: Vec<joint::JointFit> = Vec::with_capacity(topo.joints.len());
    // Per joint, whether its frames are to be classified (below), and where its fit took every
    // frame, its displacements for that.
    let mut classify: Vec<bool> = Vec::with_capacity(topo.joints.len());
    let mut kept: Vec<Option<JointSamples>> = Vec::with_capacity(topo.joints.len());
    for ((j, tj), (frames, relative, every_frame)) in topo.joints.iter().enumerate().zip(spread) {
        let owned = JointSamples::new(frames, relative);
        let samples = &owned;
        let need = min_frames(tj.kind);
        if samples.frames.len() < need && opts.frames_at_joints && !samples.frames.is_empty() {
            let fit = joint::at_child_origin(&tj.name, &topo.segments[tj.child], samples, tj.kind);
            warnings.extend(fit.warnings.iter().cloned());
            fits.push(fit);
            classify.push(false);
            kept.push(None);
            continue;
        }
        if samples.frames.len() < need {
            return Err(Error::unsolvable(
                path,
                Location::joint(&tj.name),
                format!(
                    "{} frames have both {} and {} measured; a {} joint needs at least {need}",
                    samples.frames.len(),
                    topo.segments[tj.parent],
                    topo.segments[tj.child],
                    tj.kind.name()
                ),
            ));
        }
        let child_name = &topo.segments[tj.child];
        let fit = match tj.kind {
            JointType::Spherical => {
                joint::fit_spherical(&tj.name, child_name, samples, noise[tj.parent], noise[tj.child])
            }
            JointType::Revolute => {
                let previous = topo.previous_joint(j).map(|p| fits[p].v).unwrap_or_else(Vector3::zeros);
                joint::fit_revolute(
                    &tj.name,
                    child_name,
                    samples,
                    noise[tj.parent],
                    noise[tj.child],
                    &previous,
                    opts.frames_at_joints,
                )
            }
            JointType::Fixed => joint::fit_fixed(samples),
            JointType::Free => unreachable!("a topology with free joints is solved part by part"),
        };
        warnings.extend(fit.warnings.iter().cloned());
        fits.push(fit);
        classify.push(true);
        kept.push(every_frame.then(|| {
            let JointSamples { frames, relative, .. } = owned;
            JointSamples::without_matrices(frames, relative)
        }));
    }
    fits.par_iter_mut().zip(&topo.joints).zip(classify).zip(kept).for_each(|(((fit, tj), classify), kept)| {
        if let Some(JointSamples { frames, relative, .. }) = kept {
            fit.outlier_frames = fit.outliers_among(frames.into_iter().zip(relative));
        } else if classify {
            let both = (0..nf).filter_map(|f| match (meas[tj.parent].get(f), meas[tj.child].get(f)) {
                (Some(p), Some(c)) => Some((f, p.inverse() * c)),
                _ => None,
            });
            fit.outlier_frames = fit.outliers_among(both);
        }
    });
    let geom: Vec<JointGeometry> =
        fits.iter().map(|f| JointGeometry { kind: f.kind.clone(), u: f.u, v: f.v }).collect();

    let mut geom = geom;
    if let Some(known) = &opts.known_points {
        for (j, k) in known.iter().enumerate().take(geom.len()) {
            if let Some((u, v)) = k {
                geom[j].u = *u;
                geom[j].v = *v;
                fits[j].fixed = true;
            }
        }
    }
    let flagged = joint_flags(&fits, nf);
    let jumps = jump_flags(&meas, &flagged, topo.joints.len());
    let exact = opts.frames_at_joints;
    let input = FrameInput {
        meas: &meas,
        noise: &noise,
        flagged: &flagged,
        jumps: &jumps,
        frame_step: 1,
        progress: None,
        exact,
    };
    // A BVH's segment frames are its joints' own frames, known to the sample: refining them
    // through a model that cannot follow it (spines of several joints, 3-DOF elbows) would
    // only move them. Refinement is for noisy marker and tracker frames.
    if !opts.frames_at_joints {
        refine::refine_points(topo, &mut geom, &fits, &input, REFINE_FRAMES, REFINE_ROUNDS);
    }
    let progress = opts.progress.as_ref().map(|p| &*p.0 as &(dyn Fn(u64) + Sync));
    let input =
        FrameInput { meas: &meas, noise: &noise, flagged: &flagged, jumps: &jumps, frame_step: 1, progress, exact };
    let mut motion = solve_frames(topo, &geom, &input);

    // Segment fit statistics and warnings on gaps and outliers.
    let ns = topo.segments.len();
    // Per segment on all cores: its fit (sums in frame order, as ever), the frames it was an
    // outlier in and those it was not measured in.
    let per_segment: Vec<(SegmentFit, Vec<usize>, Vec<usize>)> = (0..ns)
        .into_par_iter()
        .map(|s| {
            let mut fit = SegmentFit::default();
            let (mut pos2, mut rot2) = (0.0f64, 0.0f64);
            for f in motion.used[s].frames() {
                let (dp, dr) = motion.errors[f * ns + s];
                let (dp, dr) = (f64::from(dp), f64::from(dr));
                pos2 += dp * dp;
                rot2 += dr * dr;
                fit.samples += 1;
            }
            if fit.samples > 0 {
                fit.position_rms_m = (pos2 / fit.samples as f64).sqrt();
                fit.orientation_rms_deg = (rot2 / fit.samples as f64).sqrt().to_degrees();
            }
            let outliers: Vec<usize> = motion.outlier[s].frames().collect();
            fit.outliers = outliers.len();
            let missing: Vec<usize> = (0..nf).filter(|&f| !meas[s].is_measured(f)).collect();
            (fit, outliers, missing)
        })
        .collect();
    // The errors are in the figures now; the skeleton takes the rest of the motion.
    motion.errors = Vec::new();
    let mut segment_fit = Vec::with_capacity(ns);
    for (s, (fit, outliers, missing)) in per_segment.into_iter().enumerate() {
        let name = &topo.segments[s];
        if !outliers.is_empty() {
            warnings.push(outlier_warning(name, &outliers));
        }
        if !missing.is_empty() {
            warnings.push(Warning::new(
                WarningKind::Gaps,
                name,
                plural(missing.len(), "frame"),
                format!(
                    "{name}: not measured in {} ({}); filled from the rest of the skeleton and by interpolation",
                    plural(missing.len(), "frame"),
                    frame_ranges(&missing, 6)
                ),
            ));
        }
        segment_fit.push(fit);
    }
    if motion.capped_fits > 0 {
        warnings.push(Warning::new(
            WarningKind::Other,
            "",
            plural(motion.capped_fits, "frame"),
            format!(
                "{} stopped at the limit of {} steps before converging; {} may be off by more than the fit's tolerance",
                plural(motion.capped_fits, "frame fit"),
                frames::FIT_MAX_STEPS,
                if motion.capped_fits == 1 { "its pose" } else { "their poses" }
            ),
        ));
    }
    let unsolved: Vec<usize> = (0..nf).filter(|&f| motion.root[f].is_none()).collect();
    warnings.extend(unsolved_warning(&unsolved));
    let diagnostics = if opts.diagnostics { diagnostics(topo, &geom, &meas, &motion) } else { Diagnostics::default() };

    let chains = topo.chain_names();
    let joints: Vec<SolvedJoint> = topo
        .joints
        .iter()
        .enumerate()
        .map(|(j, tj)| SolvedJoint {
            name: tj.name.clone(),
            parent: tj.parent,
            child: tj.child,
            chain: chains[j].to_owned(),
            kind: fits[j].kind.clone(),
            center_in_parent: geom[j].u,
            center_in_child: geom[j].v,
            residual_rms_m: fits[j].residual_rms_m,
            relative_rotations: match &mut motion.joints[j] {
                frames::JointMotion::Rotations(r) => std::mem::take(r),
                _ => Vec::new(),
            },
            relative_translations: Vec::new(),
            type_choice: choices[j],
            hinge_angles: match &mut motion.joints[j] {
                frames::JointMotion::Angles { angles, .. } => std::mem::take(angles),
                _ => Vec::new(),
            },
        })
        .collect();
    let ends = SolvedEnd::of_topology(topo);
    let skeleton = Skeleton {
        topology: topo.clone(),
        frame_rate: capture.frame_rate,
        frame_count: nf,
        reference_frame: opts.reference_frame,
        joints,
        ends,
        root_poses: {
            let mut root = std::mem::take(&mut motion.root);
            for p in root.iter_mut().flatten() {
                *p = shifted(p, &centre);
            }
            root
        },
        segment_fit,
        warnings,
        notes: Vec::new(),
        diagnostics,
        roles: Default::default(),
        characters: Vec::new(),
        source_names: Default::default(),
    };
    check_finite(&skeleton, path)?;
    Ok(skeleton)
}

/// Every number of a solved skeleton is finite, or the capture could not be solved: no
/// writer is ever handed a NaN or an infinity.
fn check_finite(sk: &Skeleton, path: &std::path::Path) -> Result<()> {
    let bad = |at: Location, what: &str| {
        Error::unsolvable(path, at, format!("the solution holds a non-finite {what}; the capture is degenerate"))
    };
    let finite_pose =
        |p: &Isometry3<f64>| p.translation.vector.iter().chain(p.rotation.coords.iter()).all(|v| v.is_finite());
    for (f, p) in sk.root_poses.iter().enumerate() {
        if p.is_some_and(|p| !finite_pose(&p)) {
            return Err(bad(Location::segment(&sk.topology.segments[0]).with_frame(f), "root pose"));
        }
    }
    for j in &sk.joints {
        let at = || Location::joint(&j.name);
        if !(j.center_in_parent.iter().chain(j.center_in_child.iter()).all(|v| v.is_finite())
            && j.residual_rms_m.is_finite())
        {
            return Err(bad(at(), "joint point"));
        }
        if let JointKind::Revolute { axis_in_parent, axis_in_child, .. } = &j.kind
            && !axis_in_parent.iter().chain(axis_in_child.iter()).all(|v| v.is_finite())
        {
            return Err(bad(at(), "axis"));
        }
        if let Some(f) = j.relative_rotations.iter().position(|q| !q.coords.iter().all(|v| v.is_finite())) {
            return Err(bad(at().with_frame(f), "rotation"));
        }
        if let Some(f) = j.hinge_angles.iter().position(|a| !a.is_finite()) {
            return Err(bad(at().with_frame(f), "angle"));
        }
        if let Some(f) = j.relative_translations.iter().position(|t| !t.iter().all(|v| v.is_finite())) {
            return Err(bad(at().with_frame(f), "translation"));
        }
    }
    for (s, fit) in sk.segment_fit.iter().enumerate() {
        if !(fit.position_rms_m.is_finite() && fit.orientation_rms_deg.is_finite()) {
            return Err(bad(Location::segment(&sk.topology.segments[s]), "fit residual"));
        }
    }
    Ok(())
}

/// Centres are whole multiples of this (metres): a capture near the origin is solved where it
/// is (no copy), one far away is brought within this of it, and the same capture moved by a
/// multiple of it gets the same centre moved by as much.
const CENTRE_STEP_M: f64 = 1000.0;

/// The mean measured position over all segments and frames, rounded to [`CENTRE_STEP_M`].
fn capture_centre(meas: &[Track]) -> Vector3<f64> {
    let (mut sum, mut n) = (Vector3::zeros(), 0usize);
    for p in meas.iter().flat_map(|m| m.iter().flatten()) {
        sum += p.translation.vector;
        n += 1;
    }
    if n == 0 { sum } else { (sum / n as f64 / CENTRE_STEP_M).map(|x| x.round() * CENTRE_STEP_M) }
}

/// `pose` moved by `by` in world.
fn shifted(pose: &Isometry3<f64>, by: &Vector3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(nalgebra::Translation3::from(pose.translation.vector + by), pose.rotation)
}

/// The figures of the fit plot: each joint's disagreement between its measured segments and
/// each hinge's turn off its axis (the peak of each bin of frames), and per segment the
/// frames it was an outlier in or not measured in.
fn diagnostics(topo: &Topology, geom: &[JointGeometry], meas: &[Track], motion: &frames::Motion) -> Diagnostics {
    let nf = meas.first().map_or(0, |m| m.len());
    // Joint by joint on all cores.
    // Per joint: (residual per bin, turn off the hinge per bin).
    type JointFigures = (Vec<Option<f32>>, Vec<Option<f32>>);
    let per_joint: Vec<JointFigures> = topo
        .joints
        .par_iter()
        .zip(geom)
        .map(|(tj, g)| {
            let pairs = (0..nf).map(|f| meas[tj.parent].get(f).zip(meas[tj.child].get(f)));
            let residual = pairs.clone().map(|pc| {
                pc.map(|(p, c)| ((p * nalgebra::Point3::from(g.u)) - (c * nalgebra::Point3::from(g.v))).norm() as f32)
            });
            let residual = Diagnostics::peaks(residual, nf);
            let off_axis = match &g.kind {
                JointKind::Spherical | JointKind::Fixed { .. } | JointKind::Free => Vec::new(),
                JointKind::Revolute { axis_in_parent, zero_rotation, .. } => {
                    let off = pairs.map(|pc| {
                        pc.map(|(p, c)| {
                            let q = p.rotation.inverse() * c.rotation * zero_rotation.inverse();
                            let twist = joint::twist_about(&q, axis_in_parent);
                            let hinge =
                                UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_unchecked(*axis_in_parent), twist);
                            (hinge.inverse() * q).angle().to_degrees() as f32
                        })
                    });
                    Diagnostics::peaks(off, nf)
                }
            };
            (residual, off_axis)
        })
        .collect();
    let (joint_residual_m, off_axis_deg): (Vec<_>, Vec<_>) = per_joint.into_iter().unzip();
    Diagnostics {
        frames_per_bin: Diagnostics::frames_per_bin(nf),
        joint_residual_m,
        off_axis_deg,
        outlier: motion.outlier.clone(),
        missing: meas.iter().map(|m| m.iter().map(|p| p.is_none()).collect()).collect(),
    }
}

/// A state to start from before any frame was solved: each joint's first measured relative
/// rotation, the first measured root pose.
fn first_state(topo: &Topology, geom: &[JointGeometry], meas: &[Track]) -> FrameState {
    let nf = meas[0].len();
    let mut st = FrameState {
        root: meas[0].iter().flatten().next().copied().unwrap_or_else(Isometry3::identity),
        rotations: Vec::with_capacity(topo.joints.len()),
        angles: vec![0.0; topo.joints.len()],
    };
    for (j, tj) in topo.joints.iter().enumerate() {
        let rel = (0..nf)
            .find_map(|f| match (meas[tj.parent].get(f), meas[tj.child].get(f)) {
                (Some(p), Some(c)) => Some(p.rotation.inverse() * c.rotation),
                _ => None,
            })
            .unwrap_or_else(UnitQuaternion::identity);
        match &geom[j].kind {
            JointKind::Spherical | JointKind::Free => st.rotations.push(rel),
            JointKind::Fixed { rotation } => st.rotations.push(*rotation),
            JointKind::Revolute { axis_in_parent, zero_rotation, .. } => {
                let a = joint::twist_about(&(rel * zero_rotation.inverse()), axis_in_parent);
                st.angles[j] = a;
                st.rotations.push(
                    UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_unchecked(*axis_in_parent), a) * zero_rotation,
                );
            }
        }
    }
    st
}

/// `flagged[f * joints + j]`: joint j's two segments disagree in frame f.
fn joint_flags(fits: &[joint::JointFit], nf: usize) -> Vec<bool> {
    let nj = fits.len();
    let mut flagged = vec![false; nf * nj];
    for (j, fit) in fits.iter().enumerate() {
        for &f in &fit.outlier_frames {
            flagged[f * nj + j] = true;
        }
    }
    flagged
}

/// What the frame solver works from.
#[derive(Clone, Copy)]
pub(crate) struct FrameInput<'a> {
    /// Measured poses, per segment (topology order) and frame.
    pub meas: &'a [Track<'a>],
    pub noise: &'a [Noise],
    /// `flagged[f * joints + j]`: joint j's two segments disagree in frame f.
    pub flagged: &'a [bool],
    /// `jumps[f * segments + s]`: segment s's sample jumps away from its neighbours.
    pub jumps: &'a [bool],
    /// Capture frames between consecutive frames here (1, or the stride of a subsample).
    pub frame_step: usize,
    /// Told the number of frames solved so far.
    pub progress: Option<&'a (dyn Fn(u64) + Sync)>,
    /// The measured frames are the joints' own and near-exact (a BVH's): the first pass may
    /// then start fits from the measurement and reuse factored matrices (see
    /// [`frames::FrameSolver::near_exact`]).
    pub exact: bool,
}

/// `jumps[f * segments + s]`: segment s's sample jumps away from its neighbours in frame f,
/// judged where it matters: in the frames where some joint's two segments disagree.
fn jump_flags(meas: &[Track], flagged: &[bool], nj: usize) -> Vec<bool> {
    let ns = meas.len();
    let nf = meas[0].len();
    let wanted: Vec<bool> = (0..nf).map(|f| flagged[f * nj..(f + 1) * nj].iter().any(|&x| x)).collect();
    let per_segment: Vec<Vec<bool>> = meas.par_iter().map(|m| noise::jumps(*m, &wanted)).collect();
    let mut out = vec![false; nf * ns];
    for (s, jumps) in per_segment.into_iter().enumerate() {
        for (f, j) in jumps.into_iter().enumerate() {
            out[f * ns + s] = j;
        }
    }
    out
}

/// Keeps frame `f`'s solved state and which segments it used.
fn store_frame(motion: &mut frames::Motion, f: usize, st: &FrameState, used: &[bool]) {
    motion.store(f, st);
    for (s, &u) in used.iter().enumerate() {
        motion.used[s].set(f, u);
    }
}

/// Solves every frame over the whole tree, leaves out glitches, fills what no segment shows.
pub(crate) fn solve_frames(topo: &Topology, geom: &[JointGeometry], input: &FrameInput) -> frames::Motion {
    let FrameInput { meas, noise, flagged, jumps, frame_step, progress, exact } = *input;
    let nf = meas[0].len();
    let ns = topo.segments.len();
    let nj = topo.joints.len();
    // The first pass, in fixed chunks of frames: each chunk warm-starts on its own, so the
    // result is the same however many threads share the chunks.
    let solved = std::sync::atomic::AtomicU64::new(0);
    let first_pass_of = |c: usize| {
        let range = c * FRAME_CHUNK..((c + 1) * FRAME_CHUNK).min(nf);
        let sub: Vec<Track> = meas.iter().map(|m| m.slice(range.clone())).collect();
        let part = FrameInput {
            meas: &sub,
            noise,
            flagged: &flagged[range.start * nj..range.end * nj],
            jumps: &jumps[range.start * ns..range.end * ns],
            frame_step,
            progress: None,
            exact,
        };
        first_pass(topo, geom, &part, progress.map(|tell| (tell, &solved)))
    };
    // A few chunks per thread at a time, each appended as soon as its window is done: the
    // chunks' own copies of the motion never add up to a second copy of the whole. A capture
    // of one chunk is that chunk's motion.
    let chunks = nf.div_ceil(FRAME_CHUNK);
    let mut motion = if chunks == 1 {
        first_pass_of(0)
    } else {
        let mut motion = frames::Motion::with_capacity(geom, ns, nf);
        let window = 4 * rayon::current_num_threads().max(1);
        for first in (0..chunks).step_by(window) {
            let parts: Vec<frames::Motion> =
                (first..(first + window).min(chunks)).into_par_iter().map(first_pass_of).collect();
            for part in parts {
                motion.append(&part);
            }
        }
        motion
    };
    second_look(topo, geom, noise, meas, &mut motion);
    bridge_left_out(topo, geom, noise, meas, &mut motion, frame_step);
    // Which solved frames observe each joint (a segment at or beyond it is used): from the
    // leaves in, each joint's frames are its child's used ones and those of the joints beyond
    // (joints come after the joint into their parent segment).
    let solved: FrameSet = motion.root.iter().map(Option::is_some).collect();
    let mut observed: Vec<FrameSet> = vec![FrameSet::new(0); nj];
    for j in (0..nj).rev() {
        let child = topo.joints[j].child;
        let mut seen = FrameSet::new(nf);
        seen.or(&motion.used[child]);
        for &k in &topo.child_joints[child] {
            debug_assert!(k > j, "a joint comes after the joint into its parent segment");
            seen.or(&observed[k]);
        }
        seen.and(&solved);
        observed[j] = seen;
    }
    motion.observed = observed;
    fill_unobserved(&mut motion);
    motion
}

/// The least cost (squared residual in units of the noise) of a sample the second look of
/// [`solve_frames`] leaves out.
const LEAST_GLITCH_COST: f64 = 100.0;

/// The second look of [`solve_frames`] over the first pass's `motion`: a used sample far
/// outside its segment's usual residual is a glitch the joint fits did not see; it is left
/// out and its frame solved again.
fn second_look(topo: &Topology, geom: &[JointGeometry], noise: &[Noise], meas: &[Track], motion: &mut frames::Motion) {
    let nf = motion.root.len();
    let ns = topo.segments.len();
    // A sample is left out only where its cost is over LEAST_GLITCH_COST: where none is (a BVH's
    // exact frames, most noisy ones), there is nothing to look at again.
    let over = |s: usize| {
        motion.used[s].frames().any(|f| frames::cost_of(&noise[s], motion.errors[f * ns + s]) > LEAST_GLITCH_COST)
    };
    if !(0..ns).any(over) {
        return;
    }
    let mut solver = FrameSolver::new(topo, geom, noise);
    let mut held = first_state(topo, geom, meas);
    let mut st = held.clone();
    let mut frame_meas: Vec<Option<Isometry3<f64>>> = vec![None; ns];
    let mut used = vec![false; ns];
    // Judged on the first pass's residuals (from its errors), also where the frame before
    // was solved again.
    let typical: Vec<f64> = (0..ns)
        .map(|s| {
            let mut e: Vec<f64> =
                motion.used[s].frames().map(|f| frames::cost_of(&noise[s], motion.errors[f * ns + s])).collect();
            noise::median(&mut e)
        })
        .collect();
    // The first pass's costs of the frames before, at and after `f`, each taken before
    // that frame may be solved again.
    let first_costs = |motion: &frames::Motion, g: usize, out: &mut [f64]| {
        if g < nf {
            for s in 0..ns {
                out[s] = frames::cost_of(&noise[s], motion.errors[g * ns + s]);
            }
        }
    };
    let (mut before, mut here, mut after) = (vec![0.0; ns], vec![0.0; ns], vec![0.0; ns]);
    first_costs(motion, 0, &mut after);
    for f in 0..nf {
        std::mem::swap(&mut before, &mut here);
        std::mem::swap(&mut here, &mut after);
        first_costs(motion, f + 1, &mut after);
        if motion.root[f].is_none() {
            continue;
        }
        let mut changed = false;
        for s in 0..ns {
            used[s] = motion.used[s].get(f);
            let c = here[s];
            if !(used[s] && c > (25.0 * typical[s]).max(LEAST_GLITCH_COST)) {
                continue;
            }
            // A glitch is sudden: far above the same segment's cost in a frame next to it.
            let around = |g: Option<usize>, cost: &[f64]| {
                g.filter(|&g| g < nf && motion.used[s].get(g) && motion.root[g].is_some()).map(|_| cost[s])
            };
            let calm = [around(f.checked_sub(1), &before), around(Some(f + 1), &after)]
                .into_iter()
                .flatten()
                .fold(f64::INFINITY, f64::min);
            if !calm.is_finite() || c > 5.0 * calm {
                used[s] = false;
                changed = true;
            }
        }
        if !changed || !used.iter().any(|&u| u) {
            continue;
        }
        for s in 0..ns {
            frame_meas[s] = meas[s].get(f).copied();
        }
        // Start from, and pull left-out joints towards, the frame before: this frame's own
        // first solution was pulled by the glitch.
        let from = if f > 0 && motion.root[f - 1].is_some() { f - 1 } else { f };
        held.root = motion.root[from].unwrap();
        motion.load_joints(from, &mut held);
        if solver.initial_state(&frame_meas, &used, &held, &mut st) {
            solver.fit(&mut st, &frame_meas, &used);
            solver.errors(&mut motion.errors[f * ns..(f + 1) * ns]);
            for s in 0..ns {
                if motion.used[s].get(f) && !used[s] {
                    motion.outlier[s].set(f, true);
                }
            }
            store_frame(motion, f, &st, &used);
        }
    }
    motion.capped_fits += solver.capped_fits;
}

/// The first pass of [`solve_frames`] over the frames of `input`: every frame fitted in turn,
/// each started from the motion of the two frames before it, with the segments that the joint
/// fits flagged left out. `progress` is told the frames solved so far by all passes that
/// share its counter. The motion comes without `observed`.
fn first_pass(
    topo: &Topology,
    geom: &[JointGeometry],
    input: &FrameInput,
    progress: Option<(&(dyn Fn(u64) + Sync), &std::sync::atomic::AtomicU64)>,
) -> frames::Motion {
    let FrameInput { meas, noise, flagged, jumps, .. } = *input;
    let nf = meas[0].len();
    let ns = topo.segments.len();
    let nj = topo.joints.len();
    let mut motion = frames::Motion::unsolved(geom, ns, nf);
    let mut solver = FrameSolver::new(topo, geom, noise);
    // Consecutive frames of near-exact data: each fit may start from the normal matrix of the
    // one before, and from the measurement rather than a prediction that strays from it.
    solver.near_exact(input.exact);
    let mut held = first_state(topo, geom, meas);
    let mut held2 = held.clone();
    let mut st = held.clone();
    let mut frame_meas: Vec<Option<Isometry3<f64>>> = vec![None; ns];
    let mut measured = vec![false; ns];
    let mut used = vec![false; ns];
    // Where a frame's closed form can be exact (a BVH's joints), it is tried first; after a
    // frame where it is not, the next try waits twice as long as the last (up to 64 frames).
    let may_be_exact = solver.may_be_exact();
    let (mut next_try, mut wait) = (0usize, 1usize);
    for f in 0..nf {
        if let Some((tell, solved)) = progress
            && f % 256 == 255
        {
            tell(solved.fetch_add(256, std::sync::atomic::Ordering::Relaxed) + 256);
        }
        for s in 0..ns {
            frame_meas[s] = meas[s].get(f).copied();
            measured[s] = frame_meas[s].is_some();
        }
        used.copy_from_slice(&measured);
        let flags = &flagged[f * nj..(f + 1) * nj];
        let jump = &jumps[f * ns..(f + 1) * ns];
        if may_be_exact && f >= next_try && !flags.iter().any(|&x| x) {
            if solver.exact_state(&frame_meas, &held, &mut st) {
                solver.errors(&mut motion.errors[f * ns..(f + 1) * ns]);
                store_frame(&mut motion, f, &st, &used);
                std::mem::swap(&mut held, &mut held2);
                held.clone_from(&st);
                wait = 1;
                continue;
            }
            next_try = f + wait;
            wait = (2 * wait).min(64);
        }
        if flags.iter().any(|&x| x) {
            for s in frames::blame(topo, &measured, flags, jump) {
                used[s] = false;
                motion.outlier[s].set(f, true);
            }
        }
        let before = (f >= 2 && motion.root[f - 1].is_some() && motion.root[f - 2].is_some()).then_some(&held2);
        if solver.initial_state_with(&frame_meas, &used, &held, before, &mut st) {
            solver.fit(&mut st, &frame_meas, &used);
            solver.errors(&mut motion.errors[f * ns..(f + 1) * ns]);
            store_frame(&mut motion, f, &st, &used);
            std::mem::swap(&mut held, &mut held2);
            held.clone_from(&st);
        }
    }
    motion.capped_fits = solver.capped_fits;
    motion
}

/// Re-solves the frames where a segment was left out (a glitch or a gap), pulling the joint
/// into that segment towards its motion interpolated from the nearest frames that saw the
/// segment: with the segment gone, the rest of the chain may pin that joint only loosely.
/// Every frame is re-solved from the motion as it was before (in fixed chunks of frames, in
/// parallel), so the result does not depend on the order or the number of threads.
fn bridge_left_out(
    topo: &Topology,
    geom: &[JointGeometry],
    noise: &[Noise],
    meas: &[Track],
    motion: &mut frames::Motion,
    frame_step: usize,
) {
    let ns = meas.len();
    let nj = geom.len();
    let children: Vec<usize> = topo.joints.iter().map(|j| j.child).collect();
    // For each joint, the frames where its child segment took part.
    let solved: FrameSet = motion.root.iter().map(Option::is_some).collect();
    let seen: Vec<FrameSet> = children
        .iter()
        .map(|&c| {
            let mut seen = motion.used[c].clone();
            seen.and(&solved);
            seen
        })
        .collect();
    // The solved frames where some joint's child is left out.
    let mut all_children = solved.clone();
    for &c in &children {
        all_children.and(&motion.used[c]);
    }
    let mut todo_set = all_children.not();
    todo_set.and(&solved);
    let todo: Vec<usize> = todo_set.frames().collect();
    let before = &*motion;
    let solved: Vec<(Vec<Bridged>, usize)> = todo
        .par_chunks(FRAME_CHUNK / 4)
        .map(|chunk| {
            let mut solver = FrameSolver::new(topo, geom, noise);
            let mut frame_meas: Vec<Option<Isometry3<f64>>> = vec![None; ns];
            let mut used = vec![false; ns];
            let mut target = FrameState {
                root: Isometry3::identity(),
                rotations: vec![UnitQuaternion::identity(); nj],
                angles: vec![0.0; nj],
            };
            let mut out = Vec::new();
            for &f in chunk {
                let Some(root) = before.root[f] else { continue };
                let Some(span) = bridge_target(&children, &seen, before, f, frame_step, root, &mut target) else {
                    continue;
                };
                for s in 0..ns {
                    frame_meas[s] = meas[s].get(f).copied();
                    used[s] = before.used[s].get(f);
                }
                let mut st = target.clone();
                if solver.initial_state(&frame_meas, &used, &target, &mut st) {
                    // Interpolation is good for a glitch between two frames; over a longer gap
                    // its error grows with the square of the span, and so does the pull's spread.
                    solver.set_prior_sigma(BRIDGE_SIGMA_RAD * (0.5 * span.max(2) as f64).powi(2));
                    solver.fit(&mut st, &frame_meas, &used);
                    solver.set_prior_sigma(frames::PRIOR_SIGMA_RAD);
                    let mut errors = vec![(0.0, 0.0); ns];
                    solver.errors(&mut errors);
                    out.push((f, st, errors));
                }
            }
            (out, solver.capped_fits)
        })
        .collect();
    for (part, capped) in solved {
        motion.capped_fits += capped;
        for (f, st, errors) in part {
            motion.errors[f * ns..(f + 1) * ns].copy_from_slice(&errors);
            motion.store(f, &st);
        }
    }
}

/// A frame re-solved by [`bridge_left_out`]: its number, state and segment errors.
type Bridged = (usize, FrameState, Vec<(f32, f32)>);

/// The state frame `f` is pulled towards: its own motion, with each joint into a left-out
/// segment interpolated from the nearest frames that saw that segment. Gives the longest span
/// interpolated over (capture frames), or `None` when no joint could be interpolated.
fn bridge_target(
    children: &[usize],
    seen: &[FrameSet],
    motion: &frames::Motion,
    f: usize,
    frame_step: usize,
    root: Isometry3<f64>,
    target: &mut FrameState,
) -> Option<usize> {
    target.root = root;
    motion.load_joints(f, target);
    let mut any = false;
    let mut span = 0usize;
    for (j, jm) in motion.joints.iter().enumerate() {
        if motion.used[children[j]].get(f) {
            continue;
        }
        let (a, b) = match (seen[j].last_before(f), seen[j].first_from(f)) {
            (Some(a), Some(b)) => (a, b),
            (Some(a), None) => (a, a),
            (None, Some(b)) => (b, b),
            (None, None) => continue,
        };
        any = true;
        span = span.max((b - a) * frame_step);
        let t = if b > a { (f - a) as f64 / (b - a) as f64 } else { 0.0 };
        match jm {
            frames::JointMotion::Rotations(r) => {
                let (qa, qb) = (r[a], r[b]);
                target.rotations[j] = qa.try_slerp(&qb, t, 1e-9).unwrap_or(qa);
            }
            frames::JointMotion::Angles { axis, zero, angles } => {
                let th = angles[a] * (1.0 - t) + angles[b] * t;
                target.angles[j] = th;
                target.rotations[j] = UnitQuaternion::from_axis_angle(axis, th) * zero;
            }
            frames::JointMotion::Fixed(_) => {}
        }
    }
    any.then_some(span)
}

/// Interpolates each joint's motion across the frames where nothing beyond it was measured
/// (linear in angle, spherical-linear in rotation); holds the nearest value at the ends.
fn fill_unobserved(motion: &mut frames::Motion) {
    for (obs, jm) in motion.observed.iter().zip(&mut motion.joints) {
        let nf = obs.len();
        let known: Vec<usize> = obs.frames().collect();
        if known.is_empty() || known.len() == nf {
            continue;
        }
        let mut k = 0;
        for f in 0..nf {
            if obs.get(f) {
                continue;
            }
            while k + 1 < known.len() && known[k + 1] < f {
                k += 1;
            }
            let (a, b) = if f < known[0] {
                (known[0], known[0])
            } else if f > *known.last().unwrap() {
                (*known.last().unwrap(), *known.last().unwrap())
            } else {
                (known[k], known[k + 1])
            };
            let t = if b > a { (f - a) as f64 / (b - a) as f64 } else { 0.0 };
            match jm {
                frames::JointMotion::Rotations(r) => {
                    let (qa, qb) = (r[a], r[b]);
                    r[f] = qa.try_slerp(&qb, t, 1e-9).unwrap_or(qa);
                }
                frames::JointMotion::Angles { angles, .. } => {
                    angles[f] = angles[a] * (1.0 - t) + angles[b] * t;
                }
                frames::JointMotion::Fixed(_) => {}
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outlier_warnings_agree_in_number() {
        assert_eq!(outlier_warning("head", &[7]).text, "head: 1 sample treated as an outlier and left out (frame 7)");
        assert_eq!(
            outlier_warning("head", &[3, 4, 5, 9]).text,
            "head: 4 samples treated as outliers and left out (frames 3–5, 9)"
        );
        assert_eq!(outlier_warning("head", &[7]).figure, "1 sample");
    }
}
