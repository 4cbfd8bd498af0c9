//! The motion of every frame: the root pose and every joint angle, fitted to all measured
//! segments of the frame at once (not joint by joint), by Gauss-Newton on the noise-weighted
//! distance between model and measured segment poses.
//!
//! Placing a joint through its parent segment alone carries the parent's noise to the joint
//! and down the chain; fitting the whole tree weights every segment by its own noise, so a
//! joint point is pinned by both of its segments and by everything beyond them.
//!
//! The normal matrix of this fit has the structure of the tree: each segment's pose moves
//! with the twists of the joints on its path. Eliminating the joints from the leaves inwards
//! (the articulated-body recursion of robot dynamics) leaves a 6×6 matrix per segment and
//! one per joint degree of freedom, so a step costs a fixed amount per joint, with no
//! matrix over all the variables.

use super::noise::Noise;
use crate::frame_set::FrameSet;
use crate::skeleton::JointKind;
use crate::topology::Topology;
use nalgebra::{
    Cholesky, Isometry3, Matrix3, Matrix6, Matrix6x3, Point3, Translation3, Unit, UnitQuaternion, Vector3, Vector6,
};

/// The solved geometry of one joint as the frame solver needs it.
#[derive(Debug, Clone)]
pub struct JointGeometry {
    pub kind: JointKind,
    pub u: Vector3<f64>,
    pub v: Vector3<f64>,
}

/// The state of one frame: the root pose and each joint's relative rotation (and, for a
/// revolute joint, its angle).
#[derive(Debug)]
pub struct FrameState {
    pub root: Isometry3<f64>,
    pub rotations: Vec<UnitQuaternion<f64>>,
    pub angles: Vec<f64>,
}

impl Clone for FrameState {
    fn clone(&self) -> Self {
        FrameState { root: self.root, rotations: self.rotations.clone(), angles: self.angles.clone() }
    }

    /// Reuses the vectors' storage: the fit copies states every step.
    fn clone_from(&mut self, other: &Self) {
        self.root = other.root;
        self.rotations.clone_from(&other.rotations);
        self.angles.clone_from(&other.angles);
    }
}

impl FrameState {
    fn empty() -> FrameState {
        FrameState { root: Isometry3::identity(), rotations: Vec::new(), angles: Vec::new() }
    }
}

/// One joint's solved motion over the frames, in the parent's frame.
#[derive(Debug, Clone)]
pub enum JointMotion {
    /// A spherical joint: its relative rotation per frame.
    Rotations(Vec<UnitQuaternion<f64>>),
    /// A revolute joint: its angle per frame, in radians; its rotation is the rotation by the
    /// angle about `axis` composed with `zero`.
    Angles { axis: Unit<Vector3<f64>>, zero: UnitQuaternion<f64>, angles: Vec<f64> },
    /// A fixed joint: its one rotation.
    Fixed(UnitQuaternion<f64>),
}

impl JointMotion {
    /// The motion of a joint of geometry `g` with room for `frames` frames.
    fn with_capacity(g: &JointGeometry, frames: usize) -> JointMotion {
        match &g.kind {
            JointKind::Spherical => JointMotion::Rotations(Vec::with_capacity(frames)),
            JointKind::Revolute { axis_in_parent, zero_rotation, .. } => JointMotion::Angles {
                axis: Unit::new_unchecked(*axis_in_parent),
                zero: *zero_rotation,
                angles: Vec::with_capacity(frames),
            },
            JointKind::Fixed { rotation } => JointMotion::Fixed(*rotation),
            JointKind::Free => unreachable!("free joints are solved part by part (synth::free)"),
        }
    }

    /// The relative rotation at frame `f`.
    #[inline]
    pub fn rotation(&self, f: usize) -> UnitQuaternion<f64> {
        match self {
            JointMotion::Rotations(r) => r[f],
            JointMotion::Angles { axis, zero, angles } => UnitQuaternion::from_axis_angle(axis, angles[f]) * zero,
            JointMotion::Fixed(q) => *q,
        }
    }

    /// The hinge angle at frame `f` (zero for a joint that is not a hinge).
    #[inline]
    pub fn angle(&self, f: usize) -> f64 {
        match self {
            JointMotion::Angles { angles, .. } => angles[f],
            JointMotion::Rotations(_) | JointMotion::Fixed(_) => 0.0,
        }
    }

    /// Sets frame `f` to rotation `q` and angle `a` (each kept where the joint has it).
    #[inline]
    fn set(&mut self, f: usize, q: UnitQuaternion<f64>, a: f64) {
        match self {
            JointMotion::Rotations(r) => r[f] = q,
            JointMotion::Angles { angles, .. } => angles[f] = a,
            JointMotion::Fixed(_) => {}
        }
    }

    /// Appends `other`'s frames (a joint of the same geometry).
    fn extend_from(&mut self, other: &JointMotion) {
        match (self, other) {
            (JointMotion::Rotations(r), JointMotion::Rotations(o)) => r.extend_from_slice(o),
            (JointMotion::Angles { angles, .. }, JointMotion::Angles { angles: o, .. }) => angles.extend_from_slice(o),
            _ => {}
        }
    }
}

/// Per-frame results over the whole capture. A revolute joint's motion is its angle alone,
/// a fixed joint's nothing: their rotations follow from the geometry.
pub struct Motion {
    pub root: Vec<Option<Isometry3<f64>>>,
    /// Per joint, its motion over the frames.
    pub joints: Vec<JointMotion>,
    /// `observed[j]`: the frames where some segment at or beyond joint j's child was used.
    pub observed: Vec<FrameSet>,
    /// `used[s]`: the frames whose sample of segment s entered the fit.
    pub used: Vec<FrameSet>,
    /// `outlier[s]`: the frames where segment s was measured but treated as an outlier.
    pub outlier: Vec<FrameSet>,
    /// `errors[f * segments + s]`: position (m) and orientation (rad) error of a used sample,
    /// in single precision: figures to report, not to solve with.
    pub errors: Vec<(f32, f32)>,
    /// Frame fits that stopped at [`FIT_MAX_STEPS`] before converging.
    pub capped_fits: usize,
}

impl Motion {
    /// No frames yet, with room for `frames` frames of `segments` segments.
    pub fn with_capacity(geom: &[JointGeometry], segments: usize, frames: usize) -> Motion {
        Motion {
            root: Vec::with_capacity(frames),
            joints: geom.iter().map(|g| JointMotion::with_capacity(g, frames)).collect(),
            observed: Vec::new(),
            used: (0..segments).map(|_| FrameSet::with_capacity(frames)).collect(),
            outlier: (0..segments).map(|_| FrameSet::with_capacity(frames)).collect(),
            errors: Vec::with_capacity(frames * segments),
            capped_fits: 0,
        }
    }

    /// `frames` unsolved frames of `segments` segments (rotations identity, angles zero).
    pub fn unsolved(geom: &[JointGeometry], segments: usize, frames: usize) -> Motion {
        let mut m = Motion::with_capacity(geom, segments, frames);
        m.root.resize(frames, None);
        for jm in &mut m.joints {
            match jm {
                JointMotion::Rotations(r) => r.resize(frames, UnitQuaternion::identity()),
                JointMotion::Angles { angles, .. } => angles.resize(frames, 0.0),
                JointMotion::Fixed(_) => {}
            }
        }
        m.used = vec![FrameSet::new(frames); segments];
        m.outlier = vec![FrameSet::new(frames); segments];
        m.errors.resize(frames * segments, (0.0, 0.0));
        m
    }

    /// Joint `j`'s relative rotation at frame `f`.
    #[inline]
    pub fn rotation(&self, j: usize, f: usize) -> UnitQuaternion<f64> {
        self.joints[j].rotation(f)
    }

    /// Loads the joints of frame `f` into `st` (its root left as it is).
    pub fn load_joints(&self, f: usize, st: &mut FrameState) {
        for (j, jm) in self.joints.iter().enumerate() {
            st.rotations[j] = jm.rotation(f);
            st.angles[j] = jm.angle(f);
        }
    }

    /// Stores `st` as frame `f`'s solution.
    pub fn store(&mut self, f: usize, st: &FrameState) {
        self.root[f] = Some(st.root);
        for (j, jm) in self.joints.iter_mut().enumerate() {
            jm.set(f, st.rotations[j], st.angles[j]);
        }
    }

    /// Appends `part`'s frames (solved for the same geometry), `observed` aside.
    pub fn append(&mut self, part: &Motion) {
        self.root.extend_from_slice(&part.root);
        for (jm, p) in self.joints.iter_mut().zip(&part.joints) {
            jm.extend_from(p);
        }
        for (u, p) in self.used.iter_mut().zip(&part.used) {
            u.extend_from(p);
        }
        for (o, p) in self.outlier.iter_mut().zip(&part.outlier) {
            o.extend_from(p);
        }
        self.errors.extend_from_slice(&part.errors);
        self.capped_fits += part.capped_fits;
    }
}

/// The variable layout of the fit and which segments each joint moves.
struct Layout {
    /// Offset of each joint's first variable.
    offset: Vec<usize>,
    /// Offset of the root's six variables (last).
    root_offset: usize,
    n: usize,
    /// For each segment, the joints from the root to it.
    paths: Vec<Vec<usize>>,
    /// For each joint, the segments at or beyond its child.
    subtree: Vec<Vec<usize>>,
}

fn dof(kind: &JointKind) -> usize {
    match kind {
        JointKind::Spherical => 3,
        JointKind::Revolute { .. } => 1,
        JointKind::Fixed { .. } => 0,
        JointKind::Free => unreachable!("free joints are solved part by part (synth::free)"),
    }
}

impl Layout {
    fn new(topo: &Topology, geom: &[JointGeometry]) -> Layout {
        let nj = topo.joints.len();
        let mut offset = vec![0; nj];
        let mut k = 0;
        for j in (0..nj).rev() {
            offset[j] = k;
            k += dof(&geom[j].kind);
        }
        let root_offset = k;
        let n = k + 6;
        let paths: Vec<Vec<usize>> = (0..topo.segments.len()).map(|s| topo.path_to(s)).collect();
        // Each joint's subtree: the segments whose path passes through it, in order (counted
        // first, so that each list is made at its size).
        let mut size = vec![0usize; nj];
        for &j in paths.iter().flatten() {
            size[j] += 1;
        }
        let mut subtree: Vec<Vec<usize>> = size.iter().map(|&n| Vec::with_capacity(n)).collect();
        for (s, path) in paths.iter().enumerate() {
            for &j in path {
                subtree[j].push(s);
            }
        }
        Layout { offset, root_offset, n, paths, subtree }
    }
}

/// One joint's part of the factored normal matrix: its twists `S` (6×d), `U = A S` with A
/// the articulated matrix of its child's subtree, and `D⁻¹` with `D = Sᵀ A S` plus prior
/// and damping (d×d). A spherical joint's S is `[I; [c]×]`, known from its centre c; a
/// revolute joint's is one twist, and only the first column of U and entry of D⁻¹ count; a
/// fixed joint has none and passes its child's matrix to its parent unchanged.
#[derive(Clone, Copy)]
struct JointFactor {
    dof: usize,
    center: Vector3<f64>,
    twist: Vector6<f64>,
    u: Matrix6x3<f64>,
    d_inv: Matrix3<f64>,
}

/// A joint's parent and child segment and the offset of its variables.
#[derive(Clone, Copy)]
struct Link {
    parent: usize,
    child: usize,
    offset: usize,
}

/// Gauss-Newton steps one frame's fit may take; it converges in a handful, so reaching this
/// means the frame did not converge (counted in [`FrameSolver::capped_fits`]).
pub const FIT_MAX_STEPS: usize = 40;

/// The frame solver for one topology and joint geometry.
pub struct FrameSolver<'a> {
    topo: &'a Topology,
    geom: &'a [JointGeometry],
    layout: Layout,
    /// Per segment: 1/σ_rotation and 1/σ_translation.
    inv_sigma: Vec<(f64, f64)>,
    /// Per joint: the cosine of half the angle within which a prediction from the frames
    /// before counts as agreeing with the measured relative rotation; the same for the root,
    /// and the root's distance.
    joint_close: Vec<f64>,
    root_close: f64,
    root_near: f64,
    /// Near-exact data (a BVH's, see [`near_exact`](Self::near_exact)): a fit may start from
    /// the factored normal matrix of the fit before, and a prediction must also stay within a
    /// few times the frame before's fit of the measurement.
    exact: bool,
    /// The gradient over the layout's variables.
    g: Vec<f64>,
    poses: Vec<Isometry3<f64>>,
    seg_cost: Vec<f64>,
    seg_err: Vec<(f64, f64)>,
    /// Per segment: the weighted residual (rotation, translation) at the last linearisation.
    resid: Vec<Vector6<f64>>,
    dx: Vec<f64>,
    trial: FrameState,
    /// The state the prior of left-out segments pulls towards (the previous frame's).
    prior: FrameState,
    prior_sigma: f64,
    /// Fits stopped by the step limit before they converged (see [`FIT_MAX_STEPS`]).
    pub capped_fits: usize,
    /// Per joint: the weight of its prior (zero when its child is used).
    prior_w: Vec<f64>,
    /// Per segment: `P_sᵀ ρ_s` and `P_sᵀ P_s`; per joint: the sum of `P_sᵀ ρ_s` over the
    /// joint's subtree.
    phi: Vec<Vector6<f64>>,
    inertia: Vec<Matrix6<f64>>,
    acc_phi: Vec<Vector6<f64>>,
    /// Per joint, its centre in the world and (revolute) its world axis.
    center: Vec<Vector3<f64>>,
    axis: Vec<Vector3<f64>>,
    /// Per joint, its segments and variable offset.
    links: Vec<Link>,
    /// The factored normal matrix: per segment its articulated matrix (the subtree's
    /// `P_sᵀ P_s` with the joints beyond eliminated, lower triangle), per joint its factor.
    art: Vec<Matrix6<f64>>,
    factors: Vec<JointFactor>,
    /// The inverse of the root's articulated matrix (zero where it could not be factored): a
    /// product in each step instead of two triangular solves, whose divisions form a chain.
    root_inverse: Matrix6<f64>,
    /// The root position the factored matrix's root twists are taken about.
    root_at: Vector3<f64>,
    /// The root position of the last linearisation.
    root_t: Vector3<f64>,
    /// Per segment, the twist of the last step and the backward pass's bias.
    vel: Vec<Vector6<f64>>,
    bias: Vec<Vector6<f64>>,
    /// Per joint, `D⁻¹ (Sᵀ bias + g)` of the last step.
    y: Vec<Vector3<f64>>,
    /// The steps still to come below which a fit has converged (see [`CONVERGED_REMAINING`]).
    converged_remaining: f64,
    /// Every segment used, for [`exact_state`](Self::exact_state).
    all_used: Vec<bool>,
    /// The factored matrix can be reused: built at the least damping, for `factor_used`.
    factor_valid: bool,
    factor_used: Vec<bool>,
    /// Fits started from the factored matrix since it was built.
    factor_age: usize,
    /// Fits so far; the first that may start from an older matrix, and how many fits the
    /// next failed try puts that off by (doubling up to 64 while tries fail).
    fits: usize,
    reuse_next: usize,
    reuse_wait: usize,
}

/// Fits in a row that may start from one factored normal matrix (see
/// [`FrameSolver::near_exact`]).
const REUSE_MAX_AGE: usize = 8;

/// A closed-form state within this of every measured segment (metres, radians; on every
/// axis) is the fit's solution: with every segment's error below it, the whole state is within
/// a few times it of the optimum, which is as near as the fit itself gets (it stops when the
/// steps still to come add up to less than [`CONVERGED_REMAINING`], ten times this). A BVH
/// written to six decimals leaves its own joints' frames off by up to a few 10⁻⁷ rad, which
/// a fit would only move by as much.
pub const EXACT: f64 = 1e-6;

/// The spread of the pull towards the previous frame on joints whose child is left out.
pub const PRIOR_SIGMA_RAD: f64 = 0.05;

/// A step smaller than this (radians or metres) ends the iteration at once.
const CONVERGED: f64 = 1e-6;
/// The iteration also ends when the steps still to come, judged by how fast the last ones
/// shrank, add up to less than this (radians or metres: 10 µm, far below the noise of any
/// capture), or than [`CONVERGED_NOISE_FRACTION`] of the smallest noise of any segment where
/// that is more. Started from the motion of the frames before, a frame usually needs two steps.
const CONVERGED_REMAINING: f64 = 1e-5;
/// The fraction of the noise that steps still to come may add up to: a change of 1 % of the
/// noise moves no pose measurably (poses from keypoints, with noise of millimetres and tens of
/// milliradians, then stop a step earlier; a pose file of 1 mm noise or less keeps 10 µm).
const CONVERGED_NOISE_FRACTION: f64 = 0.01;

/// The rotation vector of `q` (its log); a series in place of `atan2` for small angles, which
/// is where the frame fit spends its time.
pub fn log_rotation(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let v = if q.w < 0.0 { -q.imag() } else { q.imag() };
    let s2 = v.norm_squared();
    if s2 < SMALL_SIN2 {
        // The angle is 2·asin|v|: v · 2·asin(s)/s, without a division or a square root.
        v * (2.0 * asin_ratio(s2))
    } else {
        q.scaled_axis()
    }
}

/// Below this square of a half angle's sine (s ≤ 0.1, angles up to 11°), [`asin_ratio`]'s
/// series holds.
pub const SMALL_SIN2: f64 = 0.01;

/// asin(s)/s from s² < [`SMALL_SIN2`]: its series in s² to the s¹⁰ term, exact to 1e-12 there.
/// (One chain of products: out-of-order execution overlaps it with the next segment's, which
/// a branch to a shorter series for smaller angles only gets in the way of.)
#[inline]
pub fn asin_ratio(s2: f64) -> f64 {
    1.0 + s2 * (1.0 / 6.0 + s2 * (3.0 / 40.0 + s2 * (5.0 / 112.0 + s2 * (35.0 / 1152.0 + s2 * (63.0 / 2816.0)))))
}

/// 2·atan2(s, c) for s ≥ 0 and c ≥ 0 with s² + c² = 1 up to rounding (a unit quaternion's
/// half angle), given s²: 2·asin(s) by [`asin_ratio`] where the angle is small, else atan2.
pub fn double_half_angle(s2: f64, c: f64) -> f64 {
    let s = s2.sqrt();
    if s2 < SMALL_SIN2 { 2.0 * s * asin_ratio(s2) } else { 2.0 * s.atan2(c) }
}

/// `q` brought back to unit length: products of unit quaternions drift off it by rounding,
/// and a drifted one scales what it rotates (a prediction from two frames multiplies three).
pub fn unit(q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let q = q.quaternion();
    UnitQuaternion::new_unchecked(q * (1.0 / q.norm()))
}

/// The smallest noise of any segment, rotation (radians) or translation (metres); zero for
/// no segments.
fn smallest_noise(noise: &[Noise]) -> f64 {
    let smallest = noise.iter().map(|n| n.translation_m.min(n.rotation_rad)).fold(f64::INFINITY, f64::min);
    if smallest.is_finite() { smallest } else { 0.0 }
}

/// The rotation `exp(w)`; a series in place of `sin`/`cos` for small angles.
pub fn exp_rotation(w: &Vector3<f64>) -> UnitQuaternion<f64> {
    let h2 = w.norm_squared() * 0.25;
    if h2 < 1e-4 {
        // cos and sin/x of the half angle to fourth order; the next terms are below 1e-14,
        // and so is the result's distance from unit length.
        let c = 1.0 + h2 * (-0.5 + h2 * (1.0 / 24.0));
        let s = 0.5 + h2 * (-1.0 / 12.0 + h2 * (1.0 / 240.0));
        UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(c, s * w.x, s * w.y, s * w.z))
    } else {
        UnitQuaternion::from_scaled_axis(*w)
    }
}

impl<'a> FrameSolver<'a> {
    pub fn new(topo: &'a Topology, geom: &'a [JointGeometry], noise: &[Noise]) -> Self {
        let layout = Layout::new(topo, geom);
        let n = layout.n;
        let (ns, nj) = (topo.segments.len(), topo.joints.len());
        let inv_sigma: Vec<(f64, f64)> =
            noise.iter().map(|nz| (1.0 / nz.rotation_rad, 1.0 / nz.translation_m)).collect();
        // Five times the noise of the relative rotation (1° at least); see `initial_state_with`.
        let tolerance = |spread: f64| (5.0 * 3f64.sqrt() * spread).max(1f64.to_radians());
        let joint_close = topo
            .joints
            .iter()
            .map(|jt| (0.5 * tolerance(noise[jt.parent].rotation_rad.hypot(noise[jt.child].rotation_rad))).cos())
            .collect();
        let root_close = (0.5 * tolerance(noise[0].rotation_rad)).cos();
        let root_near = (5.0 * 3f64.sqrt() * noise[0].translation_m).max(0.01);
        let factors = geom
            .iter()
            .map(|g| JointFactor {
                dof: dof(&g.kind),
                center: Vector3::zeros(),
                twist: Vector6::zeros(),
                u: Matrix6x3::zeros(),
                d_inv: Matrix3::zeros(),
            })
            .collect();
        let links = topo
            .joints
            .iter()
            .zip(&layout.offset)
            .map(|(jt, &offset)| Link { parent: jt.parent, child: jt.child, offset })
            .collect();
        FrameSolver {
            topo,
            geom,
            layout,
            inv_sigma,
            joint_close,
            root_close,
            root_near,
            exact: false,
            g: vec![0.0; n],
            poses: vec![Isometry3::identity(); ns],
            seg_cost: vec![0.0; ns],
            seg_err: vec![(0.0, 0.0); ns],
            resid: vec![Vector6::zeros(); ns],
            dx: vec![0.0; n],
            trial: FrameState::empty(),
            prior: FrameState::empty(),
            prior_sigma: PRIOR_SIGMA_RAD,
            capped_fits: 0,
            prior_w: vec![0.0; nj],
            phi: vec![Vector6::zeros(); ns],
            inertia: vec![Matrix6::zeros(); ns],
            acc_phi: vec![Vector6::zeros(); nj],
            center: vec![Vector3::zeros(); nj],
            axis: vec![Vector3::zeros(); nj],
            art: vec![Matrix6::zeros(); ns],
            factors,
            links,
            root_inverse: Matrix6::zeros(),
            root_at: Vector3::zeros(),
            root_t: Vector3::zeros(),
            vel: vec![Vector6::zeros(); ns],
            bias: vec![Vector6::zeros(); ns],
            y: vec![Vector3::zeros(); nj],
            converged_remaining: CONVERGED_REMAINING.max(CONVERGED_NOISE_FRACTION * smallest_noise(noise)),
            all_used: vec![true; ns],
            factor_valid: false,
            factor_used: vec![false; ns],
            factor_age: 0,
            fits: 0,
            reuse_next: 0,
            reuse_wait: 1,
        }
    }

    /// For near-exact data whose frames are the joints' own (a BVH's), fitted frame after
    /// frame of one capture:
    /// - each fit may start from the factored normal matrix of the fit before, where that was
    ///   built for the same used segments at the least damping and no more than
    ///   [`REUSE_MAX_AGE`] fits ago. The gradient is still each frame's own, so a fit ends at
    ///   the same optimum; the older matrix only slows its convergence slightly (a step that
    ///   makes things worse builds a fresh one, as in any fit, and so does a fit that needed
    ///   more than two steps);
    /// - a prediction from the frames before is taken as the start only within a few times
    ///   the frame before's fit of the measurement, which on such data is the better start.
    ///
    /// On noisy measurements both cost more steps than they save (the pose bench's solve took
    /// 12 % more instructions), so they are off unless asked for.
    pub fn near_exact(&mut self, exact: bool) {
        self.exact = exact;
        self.factor_valid = false;
    }

    /// The relative pose of joint j's child in its parent's frame.
    fn relative(&self, j: usize, q: &UnitQuaternion<f64>) -> Isometry3<f64> {
        let g = &self.geom[j];
        Isometry3::from_parts(Translation3::from(g.u - q * g.v), *q)
    }

    /// The world poses of all segments for `st`, and the world centre of every joint (on the
    /// way: the child's origin is the centre less the child's rotation of v).
    fn forward(&mut self, st: &FrameState) {
        self.poses[0] = st.root;
        for (j, link) in self.links.iter().enumerate() {
            let parent = self.poses[link.parent];
            let g = &self.geom[j];
            let c = (parent * Point3::from(g.u)).coords;
            let rotation = parent.rotation * st.rotations[j];
            self.center[j] = c;
            self.poses[link.child] = Isometry3::from_parts(Translation3::from(c - rotation * g.v), rotation);
        }
    }

    /// The weighted residual of segment s against its measured pose `m`: rotation (the log
    /// of model times measured⁻¹), then translation.
    fn residual(&self, s: usize, m: &Isometry3<f64>) -> Vector6<f64> {
        self.weighted(s, self.offsets(s, m))
    }

    /// Segment s's model pose off its measured pose `m`, unweighted: the log of model times
    /// measured⁻¹ (radians), and model less measured position (metres).
    fn offsets(&self, s: usize, m: &Isometry3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let p = &self.poses[s];
        (log_rotation(&(p.rotation * m.rotation.inverse())), p.translation.vector - m.translation.vector)
    }

    /// Segment s's [`offsets`](Self::offsets) weighted by its noise: its residual.
    fn weighted(&self, s: usize, (rotation, position): (Vector3<f64>, Vector3<f64>)) -> Vector6<f64> {
        let (wr, wt) = self.inv_sigma[s];
        let (rr, rt) = (rotation * wr, position * wt);
        Vector6::new(rr.x, rr.y, rr.z, rt.x, rt.y, rt.z)
    }

    /// Stores segment s's residual at the current poses; zero for an unused segment.
    fn record(&mut self, s: usize, meas: &[Option<Isometry3<f64>>], used: &[bool]) {
        self.resid[s] = match (&meas[s], used[s]) {
            (Some(m), true) => self.residual(s, m),
            _ => Vector6::zeros(),
        };
    }

    /// Each segment's weighted squared residual and its position (m) and orientation (rad)
    /// errors, from the stored residuals.
    fn settle(&mut self) {
        for (s, r) in self.resid.iter().enumerate() {
            let (wr, wt) = self.inv_sigma[s];
            let (rot, pos) = (r.fixed_rows::<3>(0).norm_squared(), r.fixed_rows::<3>(3).norm_squared());
            self.seg_cost[s] = rot + pos;
            self.seg_err[s] = (pos.sqrt() / wt, rot.sqrt() / wr);
        }
    }

    /// Linearises the fit at the current poses and centres (`forward` done): fills the
    /// gradient and, with `hessian`, each segment's `P_sᵀ P_s` and each joint's prior weight
    /// for [`factor`](Self::factor); stores each used segment's residual and returns the cost.
    ///
    /// In spatial-vector form a joint degree of freedom is a world twist ξ = (ω, c × ω), and
    /// a segment's pose moves with the twist `V_s`, the sum of the twists on its path; its
    /// residual changes by `P_s V_s` with `P_s` depending on s alone. So the gradient entry of
    /// a variable is `ξᵀ Σ_s P_sᵀ ρ_s`, summed over the segments it moves: accumulated once
    /// from the leaves up instead of once per segment and variable.
    fn linearize(&mut self, st: &FrameState, meas: &[Option<Isometry3<f64>>], used: &[bool], hessian: bool) -> f64 {
        let ns = meas.len();
        let mut cost = 0.0;
        // Per segment: φ_s = P_sᵀ ρ_s and M_s = P_sᵀ P_s.
        for s in 0..ns {
            if !used[s] {
                self.phi[s] = Vector6::zeros();
                self.resid[s] = Vector6::zeros();
                if hessian {
                    self.inertia[s] = Matrix6::zeros();
                }
                continue;
            }
            let m = meas[s].as_ref().unwrap();
            let r = self.residual(s, m);
            self.resid[s] = r;
            cost += r.norm_squared();
            let (wr, wt) = self.inv_sigma[s];
            let r_rot = r.fixed_rows::<3>(0);
            let r_pos = r.fixed_rows::<3>(3);
            // The rotation residual is wr·θ with θ = log(exp(δ)·R); dθ = J_l⁻¹(θ)·δ, and
            // J_l⁻¹(θ)ᵀ θ = θ (θ lies on its own axis), so the exact gradient of ½|wr·θ|²
            // is wr·(wr·θ) with no Jacobian: the minimum it finds is exact.
            let p = self.poses[s].translation.vector;
            let tau = wr * r_rot + wt * p.cross(&r_pos);
            let force = wt * r_pos;
            self.phi[s] = Vector6::new(tau.x, tau.y, tau.z, force.x, force.y, force.z);
            if hessian {
                // The normal matrix takes J_l⁻¹ = I (it is I + O(residual)): that only moves the
                // iteration's path, not where it ends, which the exact gradient fixes. Then
                // PᵀP = [wr² I + wt² (|p|² I − p pᵀ), wt² [p]×; wt² [p]×ᵀ, wt² I].
                let (wr2, wt2) = (wr * wr, wt * wt);
                let d = wr2 + wt2 * p.norm_squared();
                let q = p * wt2;
                let (x, y, z) = (p.x, p.y, p.z);
                #[rustfmt::skip]
                let m = Matrix6::new(
                    d - q.x * x, -q.x * y, -q.x * z, 0.0, -q.z, q.y,
                    -q.y * x, d - q.y * y, -q.y * z, q.z, 0.0, -q.x,
                    -q.z * x, -q.z * y, d - q.z * z, -q.y, q.x, 0.0,
                    0.0, q.z, -q.y, wt2, 0.0, 0.0,
                    -q.z, 0.0, q.x, 0.0, wt2, 0.0,
                    q.y, -q.x, 0.0, 0.0, 0.0, wt2,
                );
                self.inertia[s] = m;
            }
        }
        // Subtree sums, leaves first; the root segment's sum covers everything.
        for j in (0..self.topo.joints.len()).rev() {
            let c = self.topo.joints[j].child;
            let mut phi = self.phi[c];
            for &k in &self.topo.child_joints[c] {
                phi += self.acc_phi[k];
            }
            self.acc_phi[j] = phi;
        }
        let mut phi_all = self.phi[0];
        for &k in &self.topo.child_joints[0] {
            phi_all += self.acc_phi[k];
        }
        // A rotation about a world axis e through c has the twist (e, c × e), so its gradient
        // entry is eᵀ(φ_ω + φ_v × c) for the φ summed over the segments it moves; a
        // translation along e has the twist (0, e).
        let torque = |phi: &Vector6<f64>, c: &Vector3<f64>| phi.fixed_rows::<3>(0) + phi.fixed_rows::<3>(3).cross(c);
        let root_t = st.root.translation.vector;
        self.root_t = root_t;
        for (j, link) in self.links.iter().enumerate() {
            let parent = &self.poses[link.parent];
            let c = self.center[j];
            let o = link.offset;
            let t = torque(&self.acc_phi[j], &c);
            match &self.geom[j].kind {
                JointKind::Spherical => self.g[o..o + 3].copy_from_slice(t.as_slice()),
                JointKind::Revolute { axis_in_parent, .. } => {
                    let w = parent.rotation * axis_in_parent;
                    self.axis[j] = w;
                    self.g[o] = w.dot(&t);
                }
                JointKind::Fixed { .. } | JointKind::Free => {}
            }
        }
        let o = self.layout.root_offset;
        self.g[o..o + 3].copy_from_slice(torque(&phi_all, &root_t).as_slice());
        self.g[o + 3..o + 6].copy_from_slice(phi_all.fixed_rows::<3>(3).into_owned().as_slice());
        cost + self.add_prior(st, used, hessian)
    }

    /// A joint whose child segment is left out of this frame is pinned only by what lies
    /// beyond it, which can be next to nothing (a straight knee seen from the foot alone); a
    /// weak pull towards the previous frame keeps it where the motion was.
    fn add_prior(&mut self, st: &FrameState, used: &[bool], hessian: bool) -> f64 {
        let w = self.prior_sigma.powi(-2);
        let mut cost = 0.0;
        for (j, joint) in self.topo.joints.iter().enumerate() {
            if hessian {
                self.prior_w[j] = if used[joint.child] { 0.0 } else { w };
            }
            if used[joint.child] {
                continue;
            }
            let o = self.layout.offset[j];
            match &self.geom[j].kind {
                JointKind::Spherical => {
                    let r = self.poses[joint.parent].rotation
                        * log_rotation(&(st.rotations[j] * self.prior.rotations[j].inverse()));
                    cost += w * r.norm_squared();
                    for k in 0..3 {
                        self.g[o + k] += w * r[k];
                    }
                }
                JointKind::Revolute { .. } => {
                    let r = st.angles[j] - self.prior.angles[j];
                    cost += w * r * r;
                    self.g[o] += w * r;
                }
                JointKind::Fixed { .. } | JointKind::Free => {}
            }
        }
        cost
    }

    /// [`factor`](Self::factor), noting the used segments it was built for.
    fn factor_fresh(&mut self, damping: f64, used: &[bool]) {
        self.factor(damping);
        if self.exact {
            self.factor_used.copy_from_slice(used);
            self.factor_age = 0;
        }
    }

    /// Factors the normal matrix of the last `linearize` with `hessian`, its joint
    /// diagonals and the root's scaled by `1 + damping`.
    ///
    /// Leaves first, each joint's variables are eliminated against the articulated matrix A
    /// of its child's subtree: with twists S, `U = A S` and `D = Sᵀ A S`, the parent's
    /// articulated matrix gains `A − U D⁻¹ Uᵀ`. What is left at the root is a 6×6 matrix
    /// over the root's twist. This is the Cholesky factorisation of the whole normal matrix
    /// in tree order, done in 6-vector blocks.
    fn factor(&mut self, damping: f64) {
        let scale = 1.0 + damping;
        self.art.copy_from_slice(&self.inertia);
        for j in (0..self.links.len()).rev() {
            let Link { parent, child, .. } = self.links[j];
            // The eliminations below update only the lower triangles (the matrices are
            // symmetric); U needs the whole of A.
            let mut a = self.art[child];
            a.fill_upper_triangle_with_lower_triangle();
            let f = &mut self.factors[j];
            let prior = self.prior_w[j];
            let target = &mut self.art[parent];
            *target += a;
            if f.dof == 0 {
                continue;
            }
            if f.dof == 1 {
                let (w, c) = (self.axis[j], self.center[j]);
                let v = c.cross(&w);
                let s = Vector6::new(w.x, w.y, w.z, v.x, v.y, v.z);
                let u = a * s;
                let d = (s.dot(&u) + prior) * scale;
                let d_inv = if d > 0.0 { 1.0 / d } else { 0.0 };
                f.twist = s;
                f.u.set_column(0, &u);
                f.d_inv[(0, 0)] = d_inv;
                target.syger(-d_inv, &u, &u, 1.0);
            } else {
                // S = [I; [c]×]: U = A's left half plus its right half times [c]×.
                let c = self.center[j];
                let cx = c.cross_matrix();
                f.center = c;
                f.u = a.fixed_columns::<3>(0) + a.fixed_columns::<3>(3) * cx;
                let mut d: Matrix3<f64> = f.u.fixed_rows::<3>(0) - cx * f.u.fixed_rows::<3>(3);
                for i in 0..3 {
                    d[(i, i)] = (d[(i, i)] + prior) * scale;
                }
                // D is positive definite: its child is used, or the prior holds it.
                f.d_inv = d.try_inverse().unwrap_or_else(Matrix3::zeros);
                let k = f.u * f.d_inv;
                for i in 0..3 {
                    target.syger(-1.0, &k.column(i), &f.u.column(i), 1.0);
                }
            }
        }
        let mut a0 = self.art[0];
        for i in 0..6 {
            // A root seen through few segments can leave directions unpinned; the tiny ridge
            // keeps the factor finite there (the gradient has no component along them).
            a0[(i, i)] = a0[(i, i)] * scale + 1e-12;
        }
        self.root_inverse = Cholesky::new(a0)
            .or_else(|| Cholesky::new_with_substitute(a0, 1e-12))
            .map_or_else(Matrix6::zeros, |ch| ch.inverse());
        self.root_at = self.root_t;
    }

    /// The Gauss-Newton step for the current gradient and factored normal matrix, into `dx`;
    /// each segment's twist under it into `vel`.
    ///
    /// Backwards, each joint's share of the gradient is passed to its parent as a bias; at
    /// the root the 6×6 system gives the root's twist; forwards, each joint's step follows
    /// from its parent's twist.
    fn step(&mut self) {
        let o = self.layout.root_offset;
        self.bias.fill(Vector6::zeros());
        for j in (0..self.links.len()).rev() {
            let Link { parent, child, offset } = self.links[j];
            let f = &self.factors[j];
            let b = self.bias[child];
            let pass = if f.dof == 0 {
                b
            } else if f.dof == 1 {
                let y = f.d_inv[(0, 0)] * (f.twist.dot(&b) + self.g[offset]);
                self.y[j] = Vector3::new(y, 0.0, 0.0);
                b - f.u.column(0) * y
            } else {
                // Sᵀ b = b_ω − [c]× b_v = b_ω + b_v × c.
                let g = Vector3::new(self.g[offset], self.g[offset + 1], self.g[offset + 2]);
                let e = b.fixed_rows::<3>(0) + b.fixed_rows::<3>(3).cross(&f.center) + g;
                let y = f.d_inv * e;
                self.y[j] = y;
                b - f.u * y
            };
            self.bias[parent] += pass;
        }
        // The layout's root variables (w, t) move the root by the twist (w, r × w + t) with r
        // the root's position: their gradient (g_w, g_v) is (g_ω − r × g_v, g_v) in twist terms.
        let r = self.root_at;
        let gw = Vector3::new(self.g[o], self.g[o + 1], self.g[o + 2]);
        let gv = Vector3::new(self.g[o + 3], self.g[o + 4], self.g[o + 5]);
        let gw = gw + r.cross(&gv);
        let rhs = self.bias[0] + Vector6::new(gw.x, gw.y, gw.z, gv.x, gv.y, gv.z);
        let v0 = -(self.root_inverse * rhs);
        self.vel[0] = v0;
        for j in 0..self.links.len() {
            let Link { parent, child, offset } = self.links[j];
            let f = &self.factors[j];
            let vp = self.vel[parent];
            if f.dof == 0 {
                self.vel[child] = vp;
            } else if f.dof == 1 {
                let delta = -(f.d_inv[(0, 0)] * f.u.column(0).dot(&vp) + self.y[j].x);
                self.vel[child] = vp + f.twist * delta;
                self.dx[offset] = delta;
            } else {
                let delta = -(f.d_inv * f.u.tr_mul(&vp) + self.y[j]);
                let v = f.center.cross(&delta);
                self.vel[child] = vp + Vector6::new(delta.x, delta.y, delta.z, v.x, v.y, v.z);
                self.dx[offset..offset + 3].copy_from_slice(delta.as_slice());
            }
        }
        let w = v0.fixed_rows::<3>(0).into_owned();
        let t = v0.fixed_rows::<3>(3) - r.cross(&w);
        self.dx[o..o + 3].copy_from_slice(w.as_slice());
        self.dx[o + 3..o + 6].copy_from_slice(t.as_slice());
    }

    /// Each used segment's residual after the last step, from the residuals of the last
    /// linearisation and the step's segment twists: exact to second order in the step, which
    /// is all a converged step leaves.
    fn predict(&mut self, used: &[bool]) {
        for s in 0..self.resid.len() {
            if !used[s] {
                continue;
            }
            let (wr, wt) = self.inv_sigma[s];
            let v = self.vel[s];
            let w = v.fixed_rows::<3>(0).into_owned();
            let p = self.poses[s].translation.vector;
            let moved = wr * w;
            let shifted = wt * (v.fixed_rows::<3>(3) + w.cross(&p));
            let r = &mut self.resid[s];
            for k in 0..3 {
                r[k] += moved[k];
                r[k + 3] += shifted[k];
            }
        }
    }

    /// Applies the variable change `dx`; returns its largest component.
    fn apply(&mut self, st: &mut FrameState, dx: &[f64]) -> f64 {
        let mut biggest: f64 = 0.0;
        for (j, joint) in self.topo.joints.iter().enumerate() {
            let o = self.layout.offset[j];
            match &self.geom[j].kind {
                JointKind::Spherical => {
                    let w = Vector3::new(dx[o], dx[o + 1], dx[o + 2]);
                    biggest = biggest.max(w.amax());
                    let parent = self.poses[joint.parent].rotation;
                    st.rotations[j] = exp_rotation(&(parent.inverse() * w)) * st.rotations[j];
                }
                JointKind::Revolute { axis_in_parent, .. } => {
                    biggest = biggest.max(dx[o].abs());
                    st.angles[j] += dx[o];
                    st.rotations[j] = exp_rotation(&(axis_in_parent * dx[o])) * st.rotations[j];
                }
                JointKind::Fixed { .. } | JointKind::Free => {}
            }
        }
        let o = self.layout.root_offset;
        let w = Vector3::new(dx[o], dx[o + 1], dx[o + 2]);
        let t = Vector3::new(dx[o + 3], dx[o + 4], dx[o + 5]);
        biggest = biggest.max(w.amax()).max(t.amax());
        st.root = Isometry3::from_parts(
            Translation3::from(st.root.translation.vector + t),
            exp_rotation(&w) * st.root.rotation,
        );
        biggest
    }

    /// Fits `st` to the used measured segments of one frame; returns each used segment's
    /// weighted squared residual.
    ///
    /// Gauss-Newton converges only linearly here (by about 1/100 a step: the residuals are
    /// noise, not zero), so the normal matrix is built and factored once and reused while the
    /// gradient is recomputed each step; it is rebuilt, with more damping, only when a step
    /// fails to lower the cost.
    pub fn fit(&mut self, st: &mut FrameState, meas: &[Option<Isometry3<f64>>], used: &[bool]) -> &[f64] {
        const LEAST_DAMPING: f64 = 1e-9;
        let mut damping = LEAST_DAMPING;
        self.forward(st);
        self.fits += 1;
        let reuse = self.exact
            && self.factor_valid
            && self.fits >= self.reuse_next
            && self.factor_age < REUSE_MAX_AGE
            && self.factor_used.as_slice() == used;
        let mut cost = self.linearize(st, meas, used, !reuse);
        if reuse {
            self.factor_age += 1;
        } else {
            self.factor_fresh(damping, used);
        }
        // Whether the factored normal matrix was built at `st` itself.
        let mut fresh = !reuse;
        let mut steps = 0;
        let mut trial = std::mem::replace(&mut self.trial, FrameState::empty());
        let mut current = true;
        let mut last_change = f64::INFINITY;
        let mut converged = false;
        for _ in 0..FIT_MAX_STEPS {
            steps += 1;
            self.step();
            trial.clone_from(st);
            let dx = std::mem::take(&mut self.dx);
            let change = self.apply(&mut trial, &dx);
            self.dx = dx;
            // Converged when the steps left (shrinking by the ratio of the last two) add up
            // to less than a micrometre or microradian.
            let remaining = if last_change.is_finite() {
                let ratio = (change / last_change).min(0.99);
                change * ratio / (1.0 - ratio)
            } else {
                f64::INFINITY
            };
            last_change = change;
            if change < CONVERGED || remaining < self.converged_remaining {
                // A step this small cannot make things worse; take it without a new gradient,
                // and its residuals from the linearisation it was taken from.
                st.clone_from(&trial);
                self.predict(used);
                current = true;
                converged = true;
                break;
            }
            self.forward(&trial);
            let new_cost = self.linearize(&trial, meas, used, false);
            let worse = new_cost > cost * (1.0 + 1e-9) && new_cost > 1e-24;
            if !worse {
                st.clone_from(&trial);
                cost = new_cost;
                current = true;
                fresh = false;
                if !(reuse && steps == 2 && self.factor_age > 0) {
                    continue;
                }
                // Two steps on the older matrix did not converge: the poses have moved too far
                // from it; on with a matrix built here, and the next fits wait longer before
                // trying an older one again.
                self.reuse_wait = (2 * self.reuse_wait).min(64);
                self.reuse_next = self.fits + self.reuse_wait;
                cost = self.linearize(st, meas, used, true);
                self.factor_fresh(damping, used);
                fresh = true;
                continue;
            }
            // The step made things worse: first a normal matrix built here, then more damping.
            if fresh {
                damping *= 100.0;
                if damping > 1e6 {
                    // No step lowers the cost any more: as converged as it gets.
                    current = false;
                    converged = true;
                    break;
                }
            }
            self.forward(st);
            cost = self.linearize(st, meas, used, true);
            self.factor_fresh(damping, used);
            fresh = true;
            current = true;
        }
        if !converged {
            self.capped_fits += 1;
        }
        // The next fit starts from this matrix only if it was built at the least damping and,
        // if it was already old, still converged in two steps.
        self.factor_valid = damping == LEAST_DAMPING && (self.factor_age == 0 || steps <= 2);
        if reuse && self.factor_age > 0 && steps <= 2 {
            self.reuse_wait = 1;
        }
        self.trial = trial;
        // A few products per fit drift off unit length by rounding alone; bring them back once,
        // so that frame after frame it cannot add up.
        for q in st.rotations.iter_mut() {
            *q = unit(q);
        }
        st.root.rotation = unit(&st.root.rotation);
        // The residuals are `st`'s unless the loop gave up on a trial step (then the trial's).
        // The poses are those of the last linearisation, not always `st`'s.
        if !current {
            self.forward(st);
            for s in 0..meas.len() {
                self.record(s, meas, used);
            }
        }
        self.settle();
        &self.seg_cost
    }

    /// The closed-form state of one frame from the measured relative poses, with `held` for
    /// what this frame cannot tell. `None` when no segment is usable.
    pub fn initial_state(
        &mut self,
        meas: &[Option<Isometry3<f64>>],
        used: &[bool],
        held: &FrameState,
        st: &mut FrameState,
    ) -> bool {
        self.initial_state_with(meas, used, held, None, st)
    }

    /// [`initial_state`](Self::initial_state), but where `before` (the frame before `held`)
    /// is given, each joint starts from the two frames' motion carried on at constant velocity
    /// if that agrees with the measured relative rotation to within five times its noise (and
    /// 1° at least): that start carries the fitted, not the raw, noise. (The prediction's
    /// product of three rotations is off unit length by rounding only; the fit that follows
    /// brings every rotation back to it.)
    pub fn initial_state_with(
        &mut self,
        meas: &[Option<Isometry3<f64>>],
        used: &[bool],
        held: &FrameState,
        before: Option<&FrameState>,
        st: &mut FrameState,
    ) -> bool {
        st.clone_from(held);
        self.prior.clone_from(held);
        for (j, joint) in self.topo.joints.iter().enumerate() {
            if let JointKind::Fixed { rotation } = &self.geom[j].kind {
                st.rotations[j] = *rotation;
                continue;
            }
            let (Some(p), Some(c)) = (&meas[joint.parent], &meas[joint.child]) else { continue };
            if !(used[joint.parent] && used[joint.child]) {
                continue;
            }
            let rel = p.rotation.inverse() * c.rotation;
            // Within the tolerance angle τ of `rel` when |q·rel| > cos(τ/2).
            // Where the frame before fitted both segments more closely than the tolerance
            // (near-exact data, a BVH's), a prediction off the measured rotation by more than
            // five times that fit's errors is a worse start than the measurement itself.
            // On noisy data the fit's errors are the noise, and the tolerance above stands.
            let cos_half_tol = if self.exact {
                let fitted = self.seg_err[joint.parent].1.hypot(self.seg_err[joint.child].1);
                self.joint_close[j].max((2.5 * fitted).min(1.0).cos())
            } else {
                self.joint_close[j]
            };
            let close = |q: &UnitQuaternion<f64>| q.quaternion().dot(rel.quaternion()).abs() > cos_half_tol;
            match &self.geom[j].kind {
                JointKind::Spherical => {
                    st.rotations[j] = rel;
                    if let Some(b) = before {
                        let q = held.rotations[j] * b.rotations[j].inverse() * held.rotations[j];
                        if close(&q) {
                            st.rotations[j] = q;
                        }
                    }
                }
                JointKind::Revolute { axis_in_parent, zero_rotation, .. } => {
                    let axis = Unit::new_unchecked(*axis_in_parent);
                    if let Some(b) = before {
                        // Rot(axis, 2θ₁ − θ₂)·zero = exp(axis·(θ₁ − θ₂))·Rot(axis, θ₁)·zero.
                        let step = held.angles[j] - b.angles[j];
                        let a = held.angles[j] + step;
                        let q = exp_rotation(&(axis_in_parent * step)) * held.rotations[j];
                        if close(&q) {
                            st.angles[j] = a;
                            st.rotations[j] = q;
                            continue;
                        }
                    }
                    let a = super::joint::twist_about(&(rel * zero_rotation.inverse()), axis_in_parent);
                    let prev = held.angles[j];
                    st.angles[j] = prev + crate::skeleton::wrap_angle(a - prev);
                    st.rotations[j] = UnitQuaternion::from_axis_angle(&axis, st.angles[j]) * zero_rotation;
                }
                JointKind::Fixed { .. } | JointKind::Free => {}
            }
        }
        if used[0] {
            st.root = meas[0].unwrap();
            if let Some(b) = before {
                let t = 2.0 * held.root.translation.vector - b.root.translation.vector;
                let r = held.root.rotation * b.root.rotation.inverse() * held.root.rotation;
                // As for the joints: no further off the measurement than five times the fit
                // of the frame before allows.
                let (close, far) = if self.exact {
                    let (fit_t, fit_r) = self.seg_err[0];
                    (self.root_close.max((2.5 * fit_r).min(1.0).cos()), self.root_near.min(5.0 * fit_t))
                } else {
                    (self.root_close, self.root_near)
                };
                let near = r.quaternion().dot(st.root.rotation.quaternion()).abs() > close;
                if (t - st.root.translation.vector).norm() < far && near {
                    st.root = Isometry3::from_parts(Translation3::from(t), r);
                }
            }
            return true;
        }
        // The root is not measured: carry it from the first used segment, nearest the root.
        let Some(s) = (0..meas.len()).filter(|&s| used[s]).min_by_key(|&s| self.layout.paths[s].len()) else {
            return false;
        };
        let mut chain = Isometry3::identity();
        for &j in &self.layout.paths[s] {
            chain *= self.relative(j, &st.rotations[j]);
        }
        st.root = meas[s].unwrap() * chain.inverse();
        true
    }

    /// Whether a frame's closed-form state can be exact: every ball joint sits at its child's
    /// origin (a BVH's joints), so the measured relative rotations alone place every segment.
    pub fn may_be_exact(&self) -> bool {
        self.geom.iter().all(|g| !matches!(g.kind, JointKind::Spherical) || g.v == Vector3::zeros())
    }

    /// The closed-form state of one frame ([`initial_state`](Self::initial_state) from
    /// `held`, every segment used) when it already matches every segment to within
    /// [`EXACT`] (metres and radians): then no fit could move it by more than its own
    /// convergence threshold, and it is the frame's solution, with its errors as after a
    /// [`fit`](Self::fit). `false`, with `st` undefined, where some segment is not matched.
    pub fn exact_state(&mut self, meas: &[Option<Isometry3<f64>>], held: &FrameState, st: &mut FrameState) -> bool {
        if meas.iter().any(Option::is_none) {
            return false;
        }
        // (Taken out for the call: it borrows the solver.)
        let all = std::mem::take(&mut self.all_used);
        let placed = self.initial_state(meas, &all, held, st);
        self.all_used = all;
        if !placed {
            return false;
        }
        self.forward(st);
        for (s, m) in meas.iter().enumerate() {
            let m = m.as_ref().expect("every segment measured");
            // The offsets checked are those the residual is made of.
            let off = self.offsets(s, m);
            if off.0.amax() > EXACT || off.1.amax() > EXACT {
                return false;
            }
            self.resid[s] = self.weighted(s, off);
        }
        for q in st.rotations.iter_mut() {
            *q = unit(q);
        }
        st.root.rotation = unit(&st.root.rotation);
        self.settle();
        // The frames it stands for move the poses on from the last factored matrix's.
        self.factor_valid = false;
        true
    }

    /// The position (metres) and orientation (radians) error of each used segment, for the
    /// poses of the last `fit`.
    pub fn errors(&self, out: &mut [(f32, f32)]) {
        for (o, &(p, r)) in out.iter_mut().zip(&self.seg_err) {
            *o = (p as f32, r as f32);
        }
    }

    /// Makes `st` what joints whose child is left out are pulled towards.
    pub fn hold(&mut self, st: &FrameState) {
        self.prior.clone_from(st);
    }

    /// The spread of the pull on joints whose child is left out, in radians.
    pub fn set_prior_sigma(&mut self, sigma: f64) {
        self.prior_sigma = sigma;
    }

    /// The topology being solved.
    pub fn topology(&self) -> &'a Topology {
        self.topo
    }

    /// Whether joint j is observed: some used segment lies at or beyond its child.
    pub fn observed(&self, j: usize, used: &[bool]) -> bool {
        self.layout.subtree[j].iter().any(|&s| used[s])
    }

    /// The segments at and beyond joint `j`: those whose measurement observes it.
    pub fn subtree(&self, j: usize) -> &[usize] {
        &self.layout.subtree[j]
    }

    /// World poses of all segments for `st`.
    pub fn segment_poses(&mut self, st: &FrameState) -> &[Isometry3<f64>] {
        self.forward(st);
        &self.poses
    }
}

/// A used sample's weighted squared residual, for a segment of noise `nz`, from its errors as
/// [`FrameSolver::errors`] gives them (so to single precision).
pub fn cost_of(nz: &Noise, (p, r): (f32, f32)) -> f64 {
    (f64::from(r) / nz.rotation_rad).powi(2) + (f64::from(p) / nz.translation_m).powi(2)
}

/// Picks which measured segments of one frame to leave out, given the joints whose two
/// measured segments disagree (`flagged`) and the segments whose sample jumps away from its
/// neighbours in time (`jumps`): repeatedly the segment with the largest share of flagged
/// checks, so that a glitch is blamed on its own segment and not on its neighbours. A jump
/// alone leaves a segment out only once no joint can check it (its neighbours are gone).
pub fn blame(topo: &Topology, measured: &[bool], flagged: &[bool], jumps: &[bool]) -> Vec<usize> {
    let mut covered = vec![false; topo.joints.len()];
    let mut out: Vec<usize> = Vec::new();
    loop {
        let mut best: Option<(f64, usize, usize)> = None;
        for s in 0..topo.segments.len() {
            if !measured[s] || out.contains(&s) {
                continue;
            }
            let incident = topo.child_joints[s].iter().copied().chain(topo.parent_joint[s]);
            let (mut evaluated, mut bad) = (0usize, 0usize);
            for j in incident {
                let jt = &topo.joints[j];
                let other = if jt.parent == s { jt.child } else { jt.parent };
                if measured[jt.parent] && measured[jt.child] && !out.contains(&other) {
                    evaluated += 1;
                    if flagged[j] && !covered[j] {
                        bad += 1;
                    }
                }
            }
            if bad == 0 && !(jumps[s] && evaluated == 0) {
                continue;
            }
            let score = (bad + jumps[s] as usize) as f64 / (evaluated + 1) as f64;
            let total = bad + jumps[s] as usize;
            if best.is_none_or(|(bs, bb, _)| score > bs || (score == bs && total > bb)) {
                best = Some((score, total, s));
            }
        }
        let Some((_, _, s)) = best else { break };
        out.push(s);
        for j in topo.child_joints[s].iter().copied().chain(topo.parent_joint[s]) {
            covered[j] = true;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{GenerateOptions, Generated, generate};
    use rand::{Rng, SeedableRng};

    #[test]
    fn the_half_angle_series_is_atan2() {
        // Half angles from 1e-9 rad to π/2, across the series' end at s = 0.1.
        for k in 0..=400 {
            let half = 1e-9 * (std::f64::consts::FRAC_PI_2 / 1e-9).powf(k as f64 / 400.0);
            let (s, c) = half.sin_cos();
            let want = 2.0 * s.atan2(c);
            let got = double_half_angle(s * s, c);
            assert!((got - want).abs() <= 1e-12 * want, "half angle {half}: {got} against {want}");
        }
        assert_eq!(double_half_angle(0.0, 1.0), 0.0);
    }

    /// A generated capture of the human topology and its true joint geometry.
    fn truth(frames: usize) -> (Topology, Generated, Vec<JointGeometry>) {
        let topo = Topology::human();
        let g = generate(&topo, &GenerateOptions { frames, noise_mm: 5.0, noise_deg: 3.0, ..Default::default() });
        let geom = g
            .truth
            .joints
            .iter()
            .map(|j| JointGeometry { kind: j.kind.clone(), u: j.center_in_parent, v: j.center_in_child })
            .collect();
        (topo, g, geom)
    }

    /// The true state of frame f.
    fn true_state(g: &Generated, f: usize) -> FrameState {
        FrameState {
            root: g.truth.root_poses[f].unwrap(),
            rotations: g.truth.joints.iter().map(|j| j.relative_rotation(f)).collect(),
            angles: g.truth.joints.iter().map(|j| j.hinge_angles.get(f).copied().unwrap_or(0.0)).collect(),
        }
    }

    /// The true (noise-free) segment poses of frame f.
    fn exact(g: &Generated, f: usize) -> Vec<Option<Isometry3<f64>>> {
        g.truth.segment_poses(f).unwrap().into_iter().map(Some).collect()
    }

    /// The gradient after moving variable k of `st` by `step`.
    fn gradient_after(
        solver: &mut FrameSolver,
        st: &FrameState,
        meas: &[Option<Isometry3<f64>>],
        k: usize,
        step: f64,
    ) -> (f64, Vec<f64>) {
        let mut s2 = st.clone();
        let mut dx = vec![0.0; solver.layout.n];
        dx[k] = step;
        solver.forward(&s2);
        solver.apply(&mut s2, &dx);
        solver.forward(&s2);
        let used = vec![true; meas.len()];
        let cost = solver.linearize(&s2, meas, &used, false);
        (cost, solver.g.clone())
    }

    /// The series forms of log and exp agree with nalgebra's trigonometric ones over every
    /// range they cover (log to 1e-13 of the angle, exp to 1e-14), and the exp is unit length.
    #[test]
    fn log_and_exp_series_match_the_exact_forms() {
        let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
        for k in 0..400 {
            let angle = 1e-7 * 1.05f64.powi(k);
            if angle > 1.0 {
                break;
            }
            let w = axis * angle;
            let q = UnitQuaternion::from_scaled_axis(w);
            for q in [q, UnitQuaternion::new_unchecked(-q.into_inner())] {
                let err = (log_rotation(&q) - w).norm() / angle;
                assert!(err < 1e-13, "log at {angle:.3e} rad: {err:.3e} off, relative");
            }
            let e = exp_rotation(&w);
            let err = (e.coords - q.coords).amax();
            assert!(err < 1e-14, "exp at {angle:.3e} rad: {err:.3e} off");
            assert!((e.quaternion().norm() - 1.0).abs() < 1e-14, "exp at {angle:.3e} rad: not unit");
        }
    }

    /// The analytic gradient of the frame cost matches finite differences (noisy data).
    #[test]
    fn gradient_matches_finite_differences() {
        let (topo, g, geom) = truth(3);
        let noise = vec![Noise { translation_m: 0.001, rotation_rad: 0.01 }; topo.segments.len()];
        let mut solver = FrameSolver::new(&topo, &geom, &noise);
        let meas: Vec<Option<Isometry3<f64>>> = g.capture.segments.iter().map(|s| s.poses.get(1).copied()).collect();
        let st = true_state(&g, 1);
        solver.forward(&st);
        solver.linearize(&st, &meas, &vec![true; meas.len()], true);
        let grad = solver.g.clone();
        let eps = 1e-6;
        for i in 0..solver.layout.n {
            let fd = (gradient_after(&mut solver, &st, &meas, i, eps).0
                - gradient_after(&mut solver, &st, &meas, i, -eps).0)
                / (2.0 * eps)
                / 2.0;
            assert!((fd - grad[i]).abs() < 1e-4 * (1.0 + fd.abs()), "var {i}: fd {fd} analytic {}", grad[i]);
        }
    }

    /// The world twist of every variable at the last linearisation, in the layout's order.
    fn twists(solver: &FrameSolver) -> Vec<Vector6<f64>> {
        let rot = |e: Vector3<f64>, c: Vector3<f64>| {
            let v = c.cross(&e);
            Vector6::new(e.x, e.y, e.z, v.x, v.y, v.z)
        };
        let mut t = vec![Vector6::zeros(); solver.layout.n];
        for (j, geo) in solver.geom.iter().enumerate() {
            let (o, c) = (solver.layout.offset[j], solver.center[j]);
            match geo.kind {
                JointKind::Spherical => (0..3).for_each(|k| t[o + k] = rot(Vector3::ith(k, 1.0), c)),
                JointKind::Revolute { .. } => t[o] = rot(solver.axis[j], c),
                JointKind::Fixed { .. } | JointKind::Free => {}
            }
        }
        let o = solver.layout.root_offset;
        for k in 0..3 {
            t[o + k] = rot(Vector3::ith(k, 1.0), solver.root_t);
            t[o + 3 + k] = Vector6::ith(3 + k, 1.0);
        }
        t
    }

    /// The dense normal matrix of the last `linearize` with `hessian`, over the layout's
    /// variables: entry (a, b) is `ξ_aᵀ (Σ_s P_sᵀ P_s) ξ_b` over the segments both move, plus
    /// the priors.
    fn dense_normal_matrix(solver: &FrameSolver) -> nalgebra::DMatrix<f64> {
        let n = solver.layout.n;
        let twist = twists(solver);
        let ns = solver.poses.len();
        let mut moves = vec![vec![true; ns]; n];
        for (j, geo) in solver.geom.iter().enumerate() {
            for k in 0..dof(&geo.kind) {
                moves[solver.layout.offset[j] + k] = (0..ns).map(|s| solver.layout.subtree[j].contains(&s)).collect();
            }
        }
        let mut h = nalgebra::DMatrix::zeros(n, n);
        for a in 0..n {
            for b in 0..n {
                for s in (0..ns).filter(|&s| moves[a][s] && moves[b][s]) {
                    h[(a, b)] += twist[a].dot(&(solver.inertia[s] * twist[b]));
                }
            }
        }
        for (j, geo) in solver.geom.iter().enumerate() {
            for k in 0..dof(&geo.kind) {
                let o = solver.layout.offset[j] + k;
                h[(o, o)] += solver.prior_w[j];
            }
        }
        h
    }

    /// At a zero-residual state the normal matrix is the Hessian of half the cost: its
    /// product with any direction matches the finite-difference change of the gradient.
    #[test]
    fn normal_matrix_matches_gradient_differences() {
        let (topo, g, geom) = truth(3);
        let noise = vec![Noise { translation_m: 0.001, rotation_rad: 0.01 }; topo.segments.len()];
        let mut solver = FrameSolver::new(&topo, &geom, &noise);
        let meas = exact(&g, 1);
        let st = true_state(&g, 1);
        solver.forward(&st);
        solver.linearize(&st, &meas, &vec![true; meas.len()], true);
        let n = solver.layout.n;
        let h = dense_normal_matrix(&solver);
        let eps = 1e-6;
        for k in 0..n {
            let (gp, gm) =
                (gradient_after(&mut solver, &st, &meas, k, eps).1, gradient_after(&mut solver, &st, &meas, k, -eps).1);
            for i in 0..n {
                let fd = (gp[i] - gm[i]) / (2.0 * eps);
                let an = h[(i, k)];
                assert!((fd - an).abs() < 1e-3 * (1.0 + an.abs()), "H[{i}][{k}]: fd {fd} analytic {an}");
            }
        }
    }

    /// The step of the tree elimination is the solution of the dense normal equations
    /// `H dx = −g`, also with segments left out (their joints held by the prior) and with
    /// the normal matrix built at another state than the gradient.
    #[test]
    fn tree_step_solves_the_normal_equations() {
        let (topo, g, geom) = truth(3);
        let noise = vec![Noise { translation_m: 0.002, rotation_rad: 0.02 }; topo.segments.len()];
        let mut solver = FrameSolver::new(&topo, &geom, &noise);
        let meas: Vec<Option<Isometry3<f64>>> = g.capture.segments.iter().map(|s| s.poses.get(1).copied()).collect();
        // The root; an upper arm (a spherical joint held by its prior, the forearm and hand
        // still seen); the other forearm and hand (two revolute joints held, nothing beyond).
        let seg = |name: &str| topo.segments.iter().position(|s| s == name).unwrap();
        let left_out = [0, seg("left_upper_arm"), seg("right_forearm"), seg("right_hand")];
        let used: Vec<bool> = (0..meas.len()).map(|s| !left_out.contains(&s)).collect();
        let st = true_state(&g, 1);
        solver.hold(&true_state(&g, 0));
        solver.forward(&st);
        solver.linearize(&st, &meas, &used, true);
        let h = dense_normal_matrix(&solver);
        solver.factor(0.0);
        // The gradient at a moved state, the normal matrix kept.
        let mut moved = st.clone();
        let mut dx = vec![0.0; solver.layout.n];
        for (i, d) in dx.iter_mut().enumerate() {
            *d = 0.01 * ((i as f64) * 0.7).sin();
        }
        solver.apply(&mut moved, &dx);
        solver.forward(&moved);
        solver.linearize(&moved, &meas, &used, false);
        solver.step();
        // The old state's normal matrix with the new gradient, both over the layout's variables.
        let grad = nalgebra::DVector::from_column_slice(&solver.g);
        let want = h.lu().solve(&(-&grad)).unwrap();
        let got = nalgebra::DVector::from_column_slice(&solver.dx);
        let err = (&got - &want).amax();
        assert!(err < 1e-9 * (1.0 + want.amax()), "step differs by {err:.3e} (step {:.3e})", want.amax());
        assert!(want.amax() > 1e-4, "the test must take a real step");
    }

    /// From a start a few degrees off in every joint, the fit of an exact frame reaches it to
    /// within the convergence criterion.
    #[test]
    fn converges_from_a_perturbed_start() {
        let (topo, g, geom) = truth(60);
        let noise = vec![Noise::FLOOR; topo.segments.len()];
        let mut solver = FrameSolver::new(&topo, &geom, &noise);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for f in (0..60).step_by(7) {
            let meas = exact(&g, f);
            let used = vec![true; meas.len()];
            let truth = true_state(&g, f);
            let mut st = truth.clone();
            for (j, geo) in geom.iter().enumerate() {
                match &geo.kind {
                    JointKind::Spherical => {
                        let w = Vector3::from_fn(|_, _| rng.random_range(-0.05..0.05));
                        st.rotations[j] = UnitQuaternion::from_scaled_axis(w) * st.rotations[j];
                    }
                    JointKind::Revolute { axis_in_parent, zero_rotation, .. } => {
                        st.angles[j] += rng.random_range(-0.05..0.05);
                        st.rotations[j] =
                            UnitQuaternion::from_axis_angle(&Unit::new_unchecked(*axis_in_parent), st.angles[j])
                                * zero_rotation;
                    }
                    JointKind::Fixed { .. } | JointKind::Free => {}
                }
            }
            solver.hold(&st);
            solver.fit(&mut st, &meas, &used);
            solver.forward(&st);
            let fitted: Vec<Isometry3<f64>> = solver.poses.clone();
            solver.forward(&truth);
            for (s, (a, b)) in fitted.iter().zip(&solver.poses).enumerate() {
                let d = (a.translation.vector - b.translation.vector).norm();
                assert!(d < 2.0 * CONVERGED_REMAINING, "frame {f}, segment {s}: {d:.3e} m off");
            }
        }
    }
}
