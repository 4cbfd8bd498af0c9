//! Identification of one joint from the measured poses of its two segments.
//!
//! The closed-form start is the seed's: the screw axes of the relative displacements (eq. 4,
//! 10–13) all pass through a spherical joint's centre and all coincide with a revolute joint's
//! axis. It is then refined over every frame by iteratively reweighted least squares on the
//! linear design equations `R_rel(f)·v + t_rel(f) = u` (the joint point carried by both
//! segments) and `R_rel(f)·a_c = a_p` (the axis carried by both):
//!
//! * Least squares over all frames rather than the seed's averaging of few-frame solutions,
//!   because with thousands of noisy frames one well-posed normal system per joint is both
//!   cheaper and statistically better than averaging many ill-posed small ones.
//! * Huber then Tukey weights on each frame's residual, so that a swapped marker or a tracker
//!   glitch gets zero weight instead of pulling the joint.
//! * The rotation noise inside the design matrix biases the normal matrix by `2σ²·I` per
//!   segment and frame (errors in variables); that term is subtracted, with σ estimated from
//!   the capture and capped by what the residuals allow. At small ranges of motion this bias,
//!   not the noise itself, dominates the plain (SCoRE) estimate.

use super::noise::Noise;
use super::screw::{nearest_point_to_lines, principal_direction, screw_of};
use crate::skeleton::{JointKind, Warning, WarningKind};
use nalgebra::{Isometry3, Matrix3, Matrix6, SMatrix, SVector, SymmetricEigen, Unit, UnitQuaternion, Vector3, Vector6};

/// The measured poses of a joint's parent and child in the frames where both exist.
pub struct JointSamples {
    pub frames: Vec<usize>,
    /// Child pose in the parent's frame, `M_P⁻¹ · M_C`.
    pub relative: Vec<Isometry3<f64>>,
    /// The rotation matrices of `relative`, computed once for the many passes over them.
    pub matrices: Vec<Matrix3<f64>>,
}

impl JointSamples {
    pub fn new(frames: Vec<usize>, relative: Vec<Isometry3<f64>>) -> Self {
        let matrices = relative.iter().map(|r| r.rotation.to_rotation_matrix().into_inner()).collect();
        JointSamples { frames, relative, matrices }
    }

    /// Samples only classified, never fitted: no rotation matrices.
    pub fn without_matrices(frames: Vec<usize>, relative: Vec<Isometry3<f64>>) -> Self {
        JointSamples { frames, relative, matrices: Vec::new() }
    }
}

/// What the joint estimator found.
#[derive(Debug, Clone)]
pub struct JointFit {
    pub kind: JointKind,
    /// Joint point in the parent's frame.
    pub u: Vector3<f64>,
    /// Joint point in the child's frame.
    pub v: Vector3<f64>,
    pub residual_rms_m: f64,
    /// Frames (capture indices) whose sample is a glitch by this fit: left empty by the
    /// fitting functions and filled by [`JointFit::outliers_among`] over every frame.
    pub outlier_frames: Vec<usize>,
    /// The robust scales of the final fit: of the point residual (metres) and, for a revolute
    /// joint, of the axis residual (radians).
    pub scales: (f64, Option<f64>),
    /// The joint was placed, not fitted (too few frames): refinement leaves it alone.
    pub fixed: bool,
    /// Revolute: the motion itself fixed the point along the axis (it turns about other axes).
    /// Spherical: always true, unless the joint never moved.
    pub point_from_motion: bool,
    pub warnings: Vec<Warning>,
}

/// Below this rotation range a joint counts as never moved.
const STILL_DEG: f64 = 0.5;
/// A revolute axis whose standard error exceeds this (radians) gets a warning.
const LOOSE_AXIS_RAD: f64 = 0.5 * std::f64::consts::PI / 180.0;
/// A centre whose standard error exceeds this gets a warning.
const LOOSE_CENTRE_M: f64 = 0.005;
/// A rotation range that any joint worth fitting reaches; a loose estimate whose uncertainty
/// would fall within bounds at this range is blamed on the range ("move the joint more"),
/// otherwise on the noise.
const GOOD_RANGE_DEG: f64 = 60.0;

impl JointFit {
    /// The frames whose sample this fit rejects (zero Tukey weight), of `samples` (frame,
    /// child pose in the parent's frame) in frame order: the point carried by the two
    /// segments, or for a hinge the axis, disagrees by more than the cut-off.
    pub fn outliers_among(&self, samples: impl Iterator<Item = (usize, Isometry3<f64>)>) -> Vec<usize> {
        let (pos, axis) = self.scales;
        let hinge = match (&self.kind, axis) {
            (JointKind::Revolute { axis_in_parent, axis_in_child, .. }, Some(sa)) => {
                Some((axis_in_parent, axis_in_child, sa))
            }
            _ => None,
        };
        // Each sample's residuals in units of the cut-off (≥ 1 is rejected).
        let per_point = 1.0 / (TUKEY_C * pos);
        let hinge = hinge.map(|(ap, ac, sa)| (ap, ac, 1.0 / (TUKEY_C * sa)));
        // Per sample its frame and badness: a pose per frame of a long capture would take four
        // times the room.
        let (frames, badness): (Vec<usize>, Vec<f64>) = samples
            .map(|(f, rel)| {
                let r = rel.rotation;
                let point = (self.u - r * self.v - rel.translation.vector).norm() * per_point;
                let axis = hinge.map_or(0.0, |(ap, ac, per_axis)| (r * ac - ap).norm() * per_axis);
                (f, point.max(axis))
            })
            .unzip();
        // A glitch is sudden: a capture the model cannot follow (a twisting "hinge", a spine of
        // several joints) disagrees smoothly, and is not an outlier.
        let mut out = Vec::new();
        for (k, &b) in badness.iter().enumerate() {
            if b < 1.0 {
                continue;
            }
            let f = frames[k];
            let neighbour = |d: isize| -> f64 {
                let i = k as isize + d;
                if i < 0 || i as usize >= frames.len() || frames[i as usize].abs_diff(f) != 1 {
                    return 0.0;
                }
                badness[i as usize]
            };
            if b > SUDDEN * neighbour(-1).max(neighbour(1)) {
                out.push(f);
            }
        }
        out
    }
}

/// How many times its neighbours' a rejected sample's residual must be to count as a glitch.
pub const SUDDEN: f64 = 3.0;

/// Robust weights for residual norms `r`: Huber in the first rounds, Tukey's biweight after.
/// `median_factor` turns the median norm into σ (1.538 for 3-D, 1.177 for 2-D Gaussians);
/// `floor` is the smallest σ believed, so noise-free data keeps unit weights.
fn robust_weights(r: &[f64], round: usize, median_factor: f64, floor: f64) -> (Vec<f64>, f64) {
    let mut sample = r.to_vec();
    let sigma = (super::noise::median(&mut sample) / median_factor).max(floor);
    let w = r
        .iter()
        .map(|&x| {
            let e = x / sigma;
            if round < 2 {
                if e <= 3.0 { 1.0 } else { 3.0 / e }
            } else {
                if e >= TUKEY_C { 0.0 } else { (1.0 - (e / TUKEY_C).powi(2)).powi(2) }
            }
        })
        .collect();
    (w, sigma)
}

/// Tukey's cut-off, in robust standard deviations of the residual norm.
const TUKEY_C: f64 = 7.0;

/// The weighted normal system of `u − R_rel·v = t_rel` over the samples.
struct PointSystem {
    n: Matrix6<f64>,
    rhs: Vector6<f64>,
    wsum: f64,
}

/// With `A = [I, −R]`: `AᵀA = [I, −R; −Rᵀ, I]` and `Aᵀt = [t; −Rᵀt]`, summed directly.
fn point_system(s: &JointSamples, w: &[f64]) -> PointSystem {
    let mut sum_r = Matrix3::zeros();
    let mut sum_t = Vector3::zeros();
    let mut sum_rt = Vector3::zeros();
    let mut wsum = 0.0;
    for ((rel, r), &wf) in s.relative.iter().zip(&s.matrices).zip(w) {
        if wf == 0.0 {
            continue;
        }
        let t = rel.translation.vector;
        sum_r += wf * r;
        sum_t += wf * t;
        sum_rt += wf * r.tr_mul(&t);
        wsum += wf;
    }
    let mut n = Matrix6::zeros();
    n.fixed_view_mut::<3, 3>(0, 0).copy_from(&(Matrix3::identity() * wsum));
    n.fixed_view_mut::<3, 3>(3, 3).copy_from(&(Matrix3::identity() * wsum));
    n.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-sum_r));
    n.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-sum_r.transpose()));
    let rhs = Vector6::new(sum_t.x, sum_t.y, sum_t.z, -sum_rt.x, -sum_rt.y, -sum_rt.z);
    PointSystem { n, rhs, wsum }
}

fn point_residuals(s: &JointSamples, u: &Vector3<f64>, v: &Vector3<f64>) -> Vec<f64> {
    s.relative.iter().zip(&s.matrices).map(|(rel, r)| (u - r * v - rel.translation.vector).norm()).collect()
}

/// Subtracts the errors-in-variables term from `sys.n`, with the rotation noise of parent and
/// child capped so that it explains no more than the residual variance. Halves the correction
/// until the matrix stays positive definite.
fn corrected(
    sys: &PointSystem,
    noise_p: Noise,
    noise_c: Noise,
    u: &Vector3<f64>,
    v: &Vector3<f64>,
    var_res: f64,
) -> Matrix6<f64> {
    let (sp2, sc2) = (noise_p.rotation_rad.powi(2), noise_c.rotation_rad.powi(2));
    let trans = noise_p.translation_m.powi(2) + noise_c.translation_m.powi(2);
    let rot = (2.0 / 3.0) * (sp2 * u.norm_squared() + sc2 * v.norm_squared());
    // What the residuals leave for rotation noise (per axis).
    let k2 = if rot > 0.0 { ((var_res - trans) / rot).clamp(0.0, 1.0) } else { 0.0 };
    let mut scale = if k2.is_finite() { k2 } else { 0.0 };
    loop {
        let mut m = sys.n;
        for i in 0..3 {
            m[(i, i)] -= scale * 2.0 * sp2 * sys.wsum;
            m[(i + 3, i + 3)] -= scale * 2.0 * sc2 * sys.wsum;
        }
        // A NaN scale (from a non-finite input) counts as spent: it once looped forever.
        // From at most 1 the halvings end within ten rounds.
        let spent = scale.is_nan() || scale < 1e-3;
        if spent || m.cholesky().is_some() {
            return if spent { sys.n } else { m };
        }
        scale *= 0.5;
    }
}

fn split(x: &Vector6<f64>) -> (Vector3<f64>, Vector3<f64>) {
    (x.fixed_rows::<3>(0).into_owned(), x.fixed_rows::<3>(3).into_owned())
}

fn weighted_var(r: &[f64], w: &[f64], dof: f64) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for (x, wf) in r.iter().zip(w) {
        num += wf * x * x;
        den += wf;
    }
    if den <= dof { 0.0 } else { num / (3.0 * den - dof) }
}

fn rms(r: &[f64], w: &[f64]) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for (x, wf) in r.iter().zip(w) {
        if *wf > 0.0 {
            num += x * x;
            den += 1.0;
        }
    }
    if den == 0.0 { 0.0 } else { (num / den).sqrt() }
}

/// Frame pairs for the closed form: each frame with the one a third of the capture later, so
/// that an outlier spoils only two displacements and the pairs span the motion.
fn pair_screws(s: &JointSamples) -> Vec<super::screw::Screw> {
    let n = s.relative.len();
    let stride = (n / 3).max(1);
    // A start needs no more than a few hundred displacements.
    let every = (n / 400).max(1);
    (0..n)
        .step_by(every)
        .filter_map(|i| {
            let j = (i + stride) % n;
            if i == j {
                return None;
            }
            screw_of(&(s.relative[j] * s.relative[i].inverse()))
        })
        .collect()
}

/// The largest angle between any inlier relative rotation and the first inlier one, in degrees.
fn rotation_range_deg(s: &JointSamples, w: &[f64]) -> f64 {
    let mut first: Option<UnitQuaternion<f64>> = None;
    let mut range: f64 = 0.0;
    for (rel, &wf) in s.relative.iter().zip(w) {
        if wf == 0.0 {
            continue;
        }
        match first {
            None => first = Some(rel.rotation),
            Some(q) => range = range.max(q.angle_to(&rel.rotation)),
        }
    }
    range.to_degrees()
}

/// Mean child-frame translation: where a joint that never moved is put (the child's origin).
fn still_joint(s: &JointSamples, w: &[f64]) -> (Vector3<f64>, Vector3<f64>) {
    let (mut sum, mut n) = (Vector3::zeros(), 0.0);
    for (rel, &wf) in s.relative.iter().zip(w) {
        if wf > 0.0 {
            sum += rel.translation.vector;
            n += 1.0;
        }
    }
    (if n > 0.0 { sum / n } else { Vector3::zeros() }, Vector3::zeros())
}

/// A child origin that stays within this of its mean position in the parent's frame (metres)
/// moves only by rounding: the joint is at it, as a BVH's joints are at their children's origins.
pub const ORIGIN_AT_JOINT_M: f64 = 1e-9;

/// Solves a spherical joint: the centre `u` (parent frame) and `v` (child frame).
pub fn fit_spherical(name: &str, child_name: &str, s: &JointSamples, noise_p: Noise, noise_c: Noise) -> JointFit {
    let n = s.relative.len();
    let mut warnings = Vec::new();
    let mean_t = s.relative.iter().map(|r| r.translation.vector).sum::<Vector3<f64>>() / n as f64;
    let mut w = vec![1.0; n];
    let mut pos_sigma = f64::INFINITY;
    let mut normal = Matrix6::identity();
    let (mut u, mut v);
    let at_origin = s.relative.iter().all(|r| (r.translation.vector - mean_t).amax() <= ORIGIN_AT_JOINT_M);
    if at_origin {
        // The child's origin never moves in the parent (a BVH joint, exact to rounding): it is
        // the centre, which zeroes every residual; the least squares below would find it too,
        // in four rounds or more. One round of weights and normal matrix gives its figures.
        (u, v) = (mean_t, Vector3::zeros());
        let r = point_residuals(s, &u, &v);
        let (weights, sigma) = robust_weights(&r, 2, 1.538, 1e-6);
        w = weights;
        pos_sigma = sigma;
        let sys = point_system(s, &w);
        normal = corrected(&sys, noise_p, noise_c, &u, &v, weighted_var(&r, &w, 6.0));
    } else {
        // Closed form: the screw axes of the displacements meet at the centre.
        let lines: Vec<_> =
            pair_screws(s).iter().map(|sc| (sc.point, sc.axis.into_inner(), (0.5 * sc.angle).sin().powi(2))).collect();
        (u, _) = nearest_point_to_lines(&lines, &mean_t).unwrap_or((mean_t, 0.0));
        v = s.relative.iter().map(|r| r.inverse() * nalgebra::Point3::from(u)).map(|p| p.coords).sum::<Vector3<f64>>()
            / n as f64;
    }
    for round in 0..if at_origin { 0 } else { 8 } {
        let r = point_residuals(s, &u, &v);
        let (weights, sigma) = robust_weights(&r, round, 1.538, 1e-6);
        w = weights;
        pos_sigma = sigma;
        let sys = point_system(s, &w);
        let var_res = weighted_var(&r, &w, 6.0);
        normal = corrected(&sys, noise_p, noise_c, &u, &v, var_res);
        let Some(x) = normal.lu().solve(&sys.rhs) else { break };
        let (nu, nv) = split(&x);
        let step = (nu - u).norm() + (nv - v).norm();
        u = nu;
        v = nv;
        if step < 1e-8 && round >= 3 {
            break;
        }
    }
    let r = point_residuals(s, &u, &v);
    let range = rotation_range_deg(s, &w);
    let var_res = weighted_var(&r, &w, 6.0);
    let wsum: f64 = w.iter().sum();
    let lambda_min = SymmetricEigen::new(normal).eigenvalues.min().max(1e-300);
    let centre_sigma = (var_res / lambda_min).sqrt();
    if range < STILL_DEG {
        (u, v) = still_joint(s, &w);
        warnings.push(Warning::new(
            WarningKind::Still,
            name,
            format!("{range:.2}°"),
            format!(
                "{name}: the joint never moved (rotation range {range:.2} degrees): it is placed at the origin of segment {child_name}"
            ),
        ));
    } else if centre_sigma > LOOSE_CENTRE_M && wsum > 6.0 {
        // The centre's uncertainty falls as the square of the range of motion.
        let at_good_range = centre_sigma * (range / GOOD_RANGE_DEG).min(1.0).powi(2);
        let why = if at_good_range <= LOOSE_CENTRE_M {
            "move the joint more".to_owned()
        } else {
            format!("the segment poses are too noisy to fix it better (residual RMS {:.1} mm)", rms(&r, &w) * 1e3)
        };
        warnings.push(Warning::new(
            WarningKind::LooseCentre,
            name,
            format!("{:.1} mm", centre_sigma * 1e3),
            format!(
                "{name}: the centre is poorly determined (uncertainty {:.1} mm, rotation range {range:.0} degrees); {why}",
                centre_sigma * 1e3
            ),
        ));
    }
    JointFit {
        kind: JointKind::Spherical,
        residual_rms_m: rms(&r, &w),
        outlier_frames: Vec::new(),
        scales: (pos_sigma, None),
        fixed: false,
        point_from_motion: range >= STILL_DEG,
        u,
        v,
        warnings,
    }
}

/// A joint placed at its child segment's origin, for captures whose segment frames sit at
/// their joints but whose motion is too short to fit it.
pub fn at_child_origin(name: &str, child_name: &str, s: &JointSamples, kind: crate::topology::JointType) -> JointFit {
    let w = vec![1.0; s.relative.len()];
    let (u, v) = still_joint(s, &w);
    let q = s.relative[0].rotation;
    let kind = match kind {
        crate::topology::JointType::Spherical => JointKind::Spherical,
        crate::topology::JointType::Revolute => {
            JointKind::Revolute { axis_in_parent: q * Vector3::x(), axis_in_child: Vector3::x(), zero_rotation: q }
        }
        crate::topology::JointType::Fixed => JointKind::Fixed { rotation: q },
        crate::topology::JointType::Free => unreachable!("free joints are solved part by part (synth::free)"),
    };
    JointFit {
        kind,
        u,
        v,
        residual_rms_m: 0.0,
        outlier_frames: Vec::new(),
        scales: (f64::INFINITY, None),
        fixed: true,
        point_from_motion: false,
        warnings: vec![Warning::new(
            WarningKind::TooFewFrames,
            name,
            plural_frames(s.frames.len()),
            format!(
                "{name}: only {}, too few to fit the joint; it is placed at the origin of segment {child_name}",
                plural_frames(s.frames.len())
            ),
        )],
    }
}

/// `1 frame`, `3 frames`.
fn plural_frames(n: usize) -> String {
    if n == 1 { "1 frame".to_owned() } else { format!("{n} frames") }
}

/// A fixed joint: the child's mean rotation relative to the parent, and SPEC's point, the
/// child's origin (`u` its mean position in the parent's frame, `v` zero). The residual is the
/// RMS distance of that origin from its mean.
pub fn fit_fixed(s: &JointSamples) -> JointFit {
    let w = vec![1.0; s.relative.len()];
    let (u, v) = still_joint(s, &w);
    let rotation = mean_rotation(s.relative.iter().map(|r| &r.rotation));
    let r: Vec<f64> = s.relative.iter().map(|rel| (rel.translation.vector - u).norm()).collect();
    JointFit {
        kind: JointKind::Fixed { rotation },
        residual_rms_m: rms(&r, &w),
        outlier_frames: Vec::new(),
        scales: (f64::INFINITY, None),
        fixed: true,
        point_from_motion: false,
        u,
        v,
        warnings: Vec::new(),
    }
}

/// The chordal mean of rotations (the normalised sum of quaternions on one side of the
/// double cover); the identity for none.
pub fn mean_rotation<'a>(qs: impl Iterator<Item = &'a UnitQuaternion<f64>>) -> UnitQuaternion<f64> {
    let mut sum = nalgebra::Quaternion::new(0.0, 0.0, 0.0, 0.0);
    let mut first: Option<nalgebra::Quaternion<f64>> = None;
    for q in qs {
        let q = *q.quaternion();
        let f = *first.get_or_insert(q);
        sum += if q.dot(&f) < 0.0 { -q } else { q };
    }
    nalgebra::Unit::try_new(sum, 1e-12).unwrap_or_else(UnitQuaternion::identity)
}

/// The twist angle of `q` about the unit `axis` (swing-twist decomposition), in (−π, π].
pub fn twist_about(q: &UnitQuaternion<f64>, axis: &Vector3<f64>) -> f64 {
    let p = q.imag().dot(axis);
    let a = 2.0 * p.atan2(q.w);
    super::super::skeleton::wrap_angle(a)
}

/// A right-handed frame whose x axis is `x` and whose y axis is `y_hint` made perpendicular.
pub fn frame_with_x(x: &Vector3<f64>, y_hint: &Vector3<f64>) -> UnitQuaternion<f64> {
    let x = x.normalize();
    let mut y = y_hint - x * x.dot(y_hint);
    if y.norm() < 1e-6 {
        let other = if x.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
        y = other - x * x.dot(&other);
    }
    let y = y.normalize();
    let z = x.cross(&y);
    UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_basis_unchecked(&[x, y, z]))
}

/// Solves a revolute joint: axis in both frames and the point by SPEC's convention, the point
/// on the axis nearest `previous_point` (the previous joint's point, in the parent's frame),
/// unless the motion also turns about other axes and so determines a centre. With
/// `frames_at_joints` the point is the one nearest the child segment's origin instead.
pub fn fit_revolute(
    name: &str,
    child_name: &str,
    s: &JointSamples,
    noise_p: Noise,
    noise_c: Noise,
    previous_point: &Vector3<f64>,
    frames_at_joints: bool,
) -> JointFit {
    let n = s.relative.len();
    let mut warnings = Vec::new();
    // Closed form: the screw axes of the displacements all are the joint axis.
    let screws = pair_screws(s);
    let dirs: Vec<_> = screws.iter().map(|sc| (sc.axis.into_inner(), (0.5 * sc.angle).sin().powi(2))).collect();
    let mut a_p = principal_direction(&dirs).map(Unit::into_inner).unwrap_or_else(Vector3::x);
    let mut a_c = s
        .relative
        .iter()
        .map(|r| r.rotation.inverse() * a_p)
        .sum::<Vector3<f64>>()
        .try_normalize(1e-12)
        .unwrap_or_else(Vector3::x);

    // Axis refinement: the smallest eigenvector of Σ w [I, −Rᵀ; −R, I] over (a_c, a_p).
    let mut w_axis = vec![1.0; n];
    let mut axis_sigma = f64::INFINITY;
    for round in 0..8 {
        let r: Vec<f64> = s.matrices.iter().map(|rm| (rm * a_c - a_p).norm()).collect();
        let (weights, sigma) = robust_weights(&r, round, 1.177, 1e-6);
        w_axis = weights;
        axis_sigma = sigma;
        // With A = [R, −I]: AᵀA = [I, −Rᵀ; −R, I].
        let mut sum_r = Matrix3::zeros();
        let mut wsum = 0.0;
        for (rm, &wf) in s.matrices.iter().zip(&w_axis) {
            sum_r += wf * rm;
            wsum += wf;
        }
        let mut m = Matrix6::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&(Matrix3::identity() * wsum));
        m.fixed_view_mut::<3, 3>(3, 3).copy_from(&(Matrix3::identity() * wsum));
        m.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-sum_r.transpose()));
        m.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-sum_r));
        let eig = SymmetricEigen::new(m);
        let k = eig.eigenvalues.imin();
        let e = eig.eigenvectors.column(k).into_owned();
        let (c, p) = split(&e);
        let (Some(c), Some(p)) = (c.try_normalize(1e-12), p.try_normalize(1e-12)) else { break };
        let sign = if p.dot(&a_p) < 0.0 { -1.0 } else { 1.0 };
        let step = (sign * p - a_p).norm();
        a_p = sign * p;
        a_c = sign * c;
        if step < 1e-8 && round >= 3 {
            break;
        }
    }
    // Joint frames with x on the axis; the zero angle sits near the first sample.
    let b_p = frame_with_x(&a_p, &(s.relative[0].rotation * Vector3::y()));
    let b_c = frame_with_x(&a_c, &(s.relative[0].rotation.inverse() * (b_p * Vector3::y())));
    let zero = b_p * b_c.inverse();
    let angles: Vec<f64> = s.relative.iter().map(|rel| twist_about(&(rel.rotation * zero.inverse()), &a_p)).collect();
    let off_axis: Vec<f64> = s
        .relative
        .iter()
        .zip(&angles)
        .map(|(rel, &th)| {
            (UnitQuaternion::from_axis_angle(&Unit::new_unchecked(a_p), th) * zero).angle_to(&rel.rotation)
        })
        .collect();

    // The point: the same corrected system as a spherical joint, with the direction along the
    // axis (n = [a_p; a_c], which a pure hinge leaves free) fixed by a constraint.
    let nvec = Vector6::new(a_p.x, a_p.y, a_p.z, a_c.x, a_c.y, a_c.z);
    let mut w = w_axis.clone();
    let mut pos_sigma = f64::INFINITY;
    let mut normal = Matrix6::identity();
    let mut rhs = Vector6::zeros();
    let mean_t = s.relative.iter().map(|r| r.translation.vector).sum::<Vector3<f64>>() / n as f64;
    let at_origin = s.relative.iter().all(|r| (r.translation.vector - mean_t).amax() <= ORIGIN_AT_JOINT_M);
    let (mut u, mut v);
    if at_origin {
        // The child's origin never moves in the parent (a BVH joint): it is on the axis and
        // zeroes every point residual, where the constrained fit below would end up too (the
        // point along the axis nearest the child's origin, or the centre the motion fixes).
        // One round of weights and normal matrix gives its figures.
        (u, v) = (mean_t, Vector3::zeros());
        let r = point_residuals(s, &u, &v);
        let (w_pos, sigma) = robust_weights(&r, 2, 1.538, 1e-6);
        pos_sigma = sigma;
        w = w_pos.iter().zip(&w_axis).map(|(a, b)| a.min(*b)).collect();
        let sys = point_system(s, &w);
        normal = corrected(&sys, noise_p, noise_c, &u, &v, weighted_var(&r, &w, 5.0));
        rhs = sys.rhs;
    } else {
        u = nearest_point_to_lines(
            &screws
                .iter()
                .map(|sc| (sc.point, sc.axis.into_inner(), (0.5 * sc.angle).sin().powi(2)))
                .collect::<Vec<_>>(),
            previous_point,
        )
        .map(|(p, _)| p)
        .unwrap_or(*previous_point);
        v = s.relative.iter().map(|r| (r.inverse() * nalgebra::Point3::from(u)).coords).sum::<Vector3<f64>>()
            / n as f64;
    }
    for round in 0..if at_origin { 0 } else { 8 } {
        let r = point_residuals(s, &u, &v);
        let (w_pos, sigma) = robust_weights(&r, round, 1.538, 1e-6);
        pos_sigma = sigma;
        w = w_pos.iter().zip(&w_axis).map(|(a, b)| a.min(*b)).collect();
        let sys = point_system(s, &w);
        let var_res = weighted_var(&r, &w, 5.0);
        normal = corrected(&sys, noise_p, noise_c, &u, &v, var_res);
        rhs = sys.rhs;
        let mut kkt = SMatrix::<f64, 7, 7>::zeros();
        kkt.fixed_view_mut::<6, 6>(0, 0).copy_from(&normal);
        kkt.fixed_view_mut::<6, 1>(0, 6).copy_from(&nvec);
        kkt.fixed_view_mut::<1, 6>(6, 0).copy_from(&nvec.transpose());
        let mut b = SVector::<f64, 7>::zeros();
        b.fixed_rows_mut::<6>(0).copy_from(&rhs);
        let Some(x) = kkt.lu().solve(&b) else { break };
        let (nu, nv) = split(&x.fixed_rows::<6>(0).into_owned());
        let step = (nu - u).norm() + (nv - v).norm();
        u = nu;
        v = nv;
        if step < 1e-8 && round >= 3 {
            break;
        }
    }
    // Does the motion fix the point along the axis? If it turns about other axes by more than
    // the noise explains and the ball-joint system then pins the point to within 2 mm, or that
    // system pins it to within 0.5 mm however little it turns (a noise-free capture).
    let r = point_residuals(s, &u, &v);
    let inlier_off: Vec<f64> = off_axis.iter().zip(&w).filter(|(_, wf)| **wf > 0.0).map(|(o, _)| *o).collect();
    let off_rms = (inlier_off.iter().map(|o| o * o).sum::<f64>() / inlier_off.len().max(1) as f64).sqrt();
    let noise_off = (2.0 * (noise_p.rotation_rad.powi(2) + noise_c.rotation_rad.powi(2))).sqrt();
    let excess_off = (off_rms.powi(2) - noise_off.powi(2)).max(0.0).sqrt();
    // The centre the unconstrained (ball-joint) system gives, and how well it is pinned along
    // the axis by that system's own residuals: a hinge leaves it free; a joint that also
    // turns about other axes, noise-free or not, fixes it.
    let centre = normal.lu().solve(&rhs);
    let along_sigma = centre.map_or(f64::INFINITY, |x| {
        let (cu, cv) = split(&x);
        let r_full = point_residuals(s, &cu, &cv);
        let var_full = weighted_var(&r_full, &w, 6.0);
        // Along a pure hinge's axis the system is singular to rounding: no curvature at all.
        let curvature = nvec.dot(&(normal * nvec)) / 2.0;
        if curvature > 1e-6 * normal.trace() / 6.0 { (var_full / curvature).sqrt() } else { f64::INFINITY }
    });
    let turns_off_axis = excess_off > 1f64.to_radians() || off_rms > 3f64.to_radians();
    let determines_centre = (turns_off_axis && along_sigma < 0.002) || along_sigma < 0.0005;
    if determines_centre {
        // SPEC: the axis passes through the centre the motion determines, and that is the point.
        if let Some(x) = centre {
            (u, v) = split(&x);
        }
    } else {
        // SPEC: the point on the axis nearest the previous joint's. Where the segment frames
        // sit at their joints (a BVH), the child's origin is on the axis and is the joint.
        let s_along = if frames_at_joints { -a_c.dot(&v) } else { a_p.dot(&(previous_point - u)) };
        u += s_along * a_p;
        v += s_along * a_c;
    }
    if excess_off > 3f64.to_radians() {
        warnings.push(Warning::new(
            WarningKind::OffHinge,
            name,
            format!("{:.1}°", off_rms.to_degrees()),
            format!(
                "{name}: the capture also turns about other axes (RMS {:.1} degrees off the hinge); a revolute joint cannot follow it",
                off_rms.to_degrees()
            ),
        ));
    }

    let inlier_angles: Vec<f64> = angles.iter().zip(&w).filter(|(_, wf)| **wf > 0.0).map(|(a, _)| *a).collect();
    let lo = inlier_angles.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = inlier_angles.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let range = if hi >= lo { (hi - lo).to_degrees() } else { 0.0 };
    let mut kind = JointKind::Revolute { axis_in_parent: a_p, axis_in_child: a_c, zero_rotation: zero };
    let mut point_from_motion = determines_centre;
    if range < STILL_DEG {
        point_from_motion = false;
        (u, v) = still_joint(s, &w);
        let q = s.relative[0].rotation;
        let a_c = Vector3::x();
        let a_p = q * a_c;
        kind = JointKind::Revolute { axis_in_parent: a_p, axis_in_child: a_c, zero_rotation: q };
        warnings.push(Warning::new(
            WarningKind::Still,
            name,
            format!("{range:.2}°"),
            format!(
                "{name}: the joint never moved (flexion range {range:.2} degrees): it is placed at the origin of segment {child_name} with the axis along that segment's x axis"
            ),
        ));
    } else {
        // The axis tilts by about the off-axis noise over the flexion range, per √frames.
        let inliers = inlier_angles.len().max(1) as f64;
        let axis_sigma = off_rms / (range.to_radians() * inliers.sqrt());
        if axis_sigma > LOOSE_AXIS_RAD {
            // The axis's uncertainty falls in proportion to the flexion range.
            let at_good_range = axis_sigma * (range / GOOD_RANGE_DEG).min(1.0);
            let why = if at_good_range <= LOOSE_AXIS_RAD {
                "move the joint more".to_owned()
            } else {
                format!(
                    "the captured rotations scatter too much about the axis to fix it better (RMS {:.1} degrees)",
                    off_rms.to_degrees()
                )
            };
            warnings.push(Warning::new(
                WarningKind::LooseAxis,
                name,
                format!("{:.1}°", axis_sigma.to_degrees()),
                format!(
                    "{name}: the axis is poorly determined (flexion range {range:.0} degrees, uncertainty {:.1} degrees); {why}",
                    axis_sigma.to_degrees()
                ),
            ));
        }
    }
    JointFit {
        kind,
        residual_rms_m: rms(&r, &w),
        outlier_frames: Vec::new(),
        scales: (pos_sigma, Some(axis_sigma)),
        fixed: false,
        point_from_motion,
        u,
        v,
        warnings,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Translation3;

    /// A child whose origin sits at the joint (a BVH's) gets that origin as its centre in
    /// closed form, and the same centre as the iterative fit finds when the origin moves a
    /// little (1 µm, above the closed form's 1 nm).
    #[test]
    fn a_child_origin_at_the_joint_is_its_centre() {
        let offset = Vector3::new(0.1, -0.4, 0.05);
        let samples = |wobble: f64| {
            let relative: Vec<Isometry3<f64>> = (0..200)
                .map(|f| {
                    let t = f as f64 * 0.05;
                    let q = UnitQuaternion::from_euler_angles(0.8 * t.sin(), 0.5 * (1.3 * t).cos(), 0.3 * t);
                    let shift = Vector3::new((7.0 * t).sin(), (5.0 * t).cos(), (3.0 * t).sin()) * wobble;
                    Isometry3::from_parts(Translation3::from(offset + shift), q)
                })
                .collect();
            JointSamples::new((0..200).collect(), relative)
        };
        let noise = Noise::FLOOR;
        let exact = fit_spherical("knee", "shin", &samples(0.0), noise, noise);
        assert_eq!(exact.v, Vector3::zeros());
        assert!((exact.u - offset).amax() < 1e-15, "{:?}", exact.u);
        assert!(exact.residual_rms_m < 1e-15 && exact.warnings.is_empty() && exact.point_from_motion);
        let fitted = fit_spherical("knee", "shin", &samples(1e-6), noise, noise);
        assert!((fitted.u - offset).amax() < 1e-5 && fitted.v.amax() < 1e-5, "{:?} {:?}", fitted.u, fitted.v);
        assert_ne!(fitted.v, Vector3::zeros(), "the wobbling origin takes the iterative fit");
    }

    /// A hinge whose child origin sits at the joint, turning 0.2° off its axis as well, has
    /// that origin as its point: the constrained fit's point along the axis is not taken.
    #[test]
    fn a_hinge_child_origin_at_the_joint_is_its_point() {
        let offset = Vector3::new(0.0, -0.45, 0.02);
        let axis = Unit::new_normalize(Vector3::new(1.0, 0.1, -0.2));
        let relative: Vec<Isometry3<f64>> = (0..200)
            .map(|f| {
                let t = f as f64 * 0.05;
                let off = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.2f64.to_radians() * (3.0 * t).cos());
                let q = off * UnitQuaternion::from_axis_angle(&axis, 1.1 * t.sin());
                Isometry3::from_parts(Translation3::from(offset), q)
            })
            .collect();
        let s = JointSamples::new((0..200).collect(), relative);
        let fit = fit_revolute("knee", "shin", &s, Noise::FLOOR, Noise::FLOOR, &Vector3::zeros(), true);
        assert!(matches!(fit.kind, JointKind::Revolute { .. }));
        assert!((fit.u - offset).amax() < 1e-9 && fit.v.amax() < 1e-9, "{:?} {:?}", fit.u, fit.v);
    }
}
