//! The motion of every frame: the root pose and every joint angle, fitted to all measured
//! segments of the frame at once (not joint by joint), by Gauss-Newton on the noise-weighted
//! distance between model and measured segment poses.
//!
//! Placing a joint through its parent segment alone carries the parent's noise to the joint
//! and down the chain; fitting the whole tree weights every segment by its own noise, so a
//! joint point is pinned by both of its segments and by everything beyond them.
//!
//! The normal matrix of this fit is sparse in a known way: two variables couple only when
//! one joint is an ancestor of the other. Ordering the variables leaves first (root last)
//! makes its Cholesky factor keep exactly that pattern, so the factorisation only visits
//! ancestor pairs.

use super::noise::Noise;
use crate::skeleton::JointKind;
use crate::topology::Topology;
use nalgebra::{Isometry3, Matrix6, Point3, Translation3, Unit, UnitQuaternion, Vector3, Vector6};

/// The solved geometry of one joint as the frame solver needs it.
#[derive(Debug, Clone)]
pub struct JointGeometry {
    pub kind: JointKind,
    pub u: Vector3<f64>,
    pub v: Vector3<f64>,
}

/// The state of one frame: the root pose and each joint's relative rotation (and, for a
/// revolute joint, its angle).
#[derive(Debug, Clone)]
pub struct FrameState {
    pub root: Isometry3<f64>,
    pub rotations: Vec<UnitQuaternion<f64>>,
    pub angles: Vec<f64>,
}

/// Per-frame results over the whole capture.
pub struct Motion {
    pub root: Vec<Option<Isometry3<f64>>>,
    pub rotations: Vec<Vec<UnitQuaternion<f64>>>,
    pub angles: Vec<Vec<f64>>,
    /// `observed[j][f]`: some segment at or beyond joint j's child was used in frame f.
    pub observed: Vec<Vec<bool>>,
    /// `used[s][f]`: segment s's sample entered the fit of frame f.
    pub used: Vec<Vec<bool>>,
    /// `outlier[s][f]`: segment s was measured in frame f but treated as an outlier.
    pub outlier: Vec<Vec<bool>>,
    /// `errors[f * segments + s]`: position (m) and orientation (rad) error of a used sample.
    pub errors: Vec<(f64, f64)>,
}

/// Which variables a segment's pose depends on, and the variable layout of the fit.
struct Layout {
    /// Offset of each joint's first variable.
    offset: Vec<usize>,
    /// Offset of the root's six variables (last).
    root_offset: usize,
    n: usize,
    /// For each variable, the later variables it couples with (same joint, ancestors, root).
    couples: Vec<Vec<usize>>,
    /// For each segment, the joints from the root to it.
    paths: Vec<Vec<usize>>,
    /// For each joint, the segments at or beyond its child.
    subtree: Vec<Vec<usize>>,
}

fn dof(kind: &JointKind) -> usize {
    match kind {
        JointKind::Spherical => 3,
        JointKind::Revolute { .. } => 1,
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
        let mut couples = vec![Vec::new(); n];
        for j in 0..nj {
            let path = &paths[topo.joints[j].child];
            let d = dof(&geom[j].kind);
            for a in 0..d {
                let i = offset[j] + a;
                let mut c: Vec<usize> = (a + 1..d).map(|b| offset[j] + b).collect();
                for &anc in path.iter().filter(|&&x| x != j) {
                    c.extend((0..dof(&geom[anc].kind)).map(|b| offset[anc] + b));
                }
                c.extend(root_offset..n);
                c.sort_unstable();
                couples[i] = c;
            }
        }
        for a in 0..6 {
            couples[root_offset + a] = (root_offset + a + 1..n).collect();
        }
        let subtree = (0..nj)
            .map(|j| (0..topo.segments.len()).filter(|&s| paths[s].contains(&j)).collect::<Vec<usize>>())
            .collect();
        Layout { offset, root_offset, n, couples, paths, subtree }
    }
}

/// The elimination plan of the sparse Cholesky factorisation: for each column j, the flat
/// indices of the entries below the diagonal (`couples[j]`, row-major n×n) and of every entry
/// its elimination updates, with the two column entries whose product it subtracts.
struct CholeskyPlan {
    below: Vec<Vec<u32>>,
    updates: Vec<Vec<(u32, u8, u8)>>,
}

impl CholeskyPlan {
    fn new(n: usize, couples: &[Vec<usize>]) -> CholeskyPlan {
        let below = (0..n).map(|j| couples[j].iter().map(|&i| (i * n + j) as u32).collect()).collect();
        let updates = (0..n)
            .map(|j| {
                let cj = &couples[j];
                let mut u = Vec::with_capacity(cj.len() * (cj.len() + 1) / 2);
                for (ai, &a) in cj.iter().enumerate() {
                    for (bi, &b) in cj[..=ai].iter().enumerate() {
                        u.push(((a * n + b) as u32, ai as u8, bi as u8));
                    }
                }
                u
            })
            .collect();
        CholeskyPlan { below, updates }
    }

    /// Factors in place the symmetric positive (semi)definite `h` (row-major n×n, lower
    /// triangle used) into its Cholesky factor L; `inv_diag` gets L's reciprocal diagonal.
    fn factor(&self, h: &mut [f64], inv_diag: &mut [f64], n: usize) {
        let mut col = [0.0f64; 256];
        for j in 0..n {
            let d = h[j * n + j];
            let l = if d > 1e-12 { d } else { 1e-12 }.sqrt();
            h[j * n + j] = l;
            let inv = 1.0 / l;
            inv_diag[j] = inv;
            for (k, &i) in self.below[j].iter().enumerate() {
                let v = h[i as usize] * inv;
                h[i as usize] = v;
                col[k] = v;
            }
            for &(t, a, b) in &self.updates[j] {
                h[t as usize] -= col[a as usize] * col[b as usize];
            }
        }
    }

    /// Solves `L Lᵀ x = b` in place with the factor from [`CholeskyPlan::factor`]; `rows[j]`
    /// are the rows below the diagonal in column j.
    fn solve(&self, l: &[f64], inv_diag: &[f64], rows: &[Vec<usize>], b: &mut [f64]) {
        for j in 0..b.len() {
            let y = b[j] * inv_diag[j];
            b[j] = y;
            for (&i, &k) in rows[j].iter().zip(&self.below[j]) {
                b[i] -= l[k as usize] * y;
            }
        }
        for j in (0..b.len()).rev() {
            let mut x = b[j];
            for (&i, &k) in rows[j].iter().zip(&self.below[j]) {
                x -= l[k as usize] * b[i];
            }
            b[j] = x * inv_diag[j];
        }
    }
}

/// The frame solver for one topology and joint geometry.
pub struct FrameSolver<'a> {
    topo: &'a Topology,
    geom: &'a [JointGeometry],
    layout: Layout,
    /// Per segment: 1/σ_rotation and 1/σ_translation.
    inv_sigma: Vec<(f64, f64)>,
    h: Vec<f64>,
    g: Vec<f64>,
    poses: Vec<Isometry3<f64>>,
    seg_cost: Vec<f64>,
    seg_err: Vec<(f64, f64)>,
    plan: CholeskyPlan,
    inv_diag: Vec<f64>,
    dx: Vec<f64>,
    trial: FrameState,
    /// The state the prior of left-out segments pulls towards (the previous frame's).
    prior: FrameState,
    prior_sigma: f64,
    /// Per segment: `P_sᵀ ρ_s` and `P_sᵀ P_s`; per joint: their sums over the joint's subtree.
    phi: Vec<Vector6<f64>>,
    inertia: Vec<Matrix6<f64>>,
    acc_phi: Vec<Vector6<f64>>,
    acc_inertia: Vec<Matrix6<f64>>,
    /// Per variable, its world twist.
    twist: Vec<Vector6<f64>>,
}

/// The spread of the pull towards the previous frame on joints whose child is left out.
pub const PRIOR_SIGMA_RAD: f64 = 0.05;

/// A step smaller than this (radians or metres) ends the iteration at once.
const CONVERGED: f64 = 1e-6;
/// The iteration also ends when the steps still to come, judged by how fast the last ones
/// shrank, add up to less than this (radians or metres: 10 µm, far below the noise of any
/// capture). Started from the motion of the frames before, a frame usually needs two steps.
const CONVERGED_REMAINING: f64 = 1e-5;

/// The rotation vector of `q` (its log); a series in place of `atan2` for small angles, which
/// is where the frame fit spends its time.
pub fn log_rotation(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    let v = if q.w < 0.0 { -q.imag() } else { q.imag() };
    let s2 = v.norm_squared();
    if s2 < 0.01 {
        // The angle is 2·asin|v|: v · 2·asin(s)/s, whose series in s² to the s¹⁰ term is
        // exact to 1e-12 for s ≤ 0.1 (angles up to 11°), without a division or a square root.
        let k = 1.0
            + s2 * (1.0 / 6.0 + s2 * (3.0 / 40.0 + s2 * (5.0 / 112.0 + s2 * (35.0 / 1152.0 + s2 * (63.0 / 2816.0)))));
        v * (2.0 * k)
    } else {
        q.scaled_axis()
    }
}

/// `q` brought back to unit length: products of unit quaternions drift off it by rounding,
/// and a drifted one scales what it rotates (a prediction from two frames multiplies three).
pub fn unit(q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    let q = q.quaternion();
    UnitQuaternion::new_unchecked(q * (1.0 / q.norm()))
}

/// The rotation `exp(w)`; a series in place of `sin`/`cos` for small angles.
pub fn exp_rotation(w: &Vector3<f64>) -> UnitQuaternion<f64> {
    let h2 = w.norm_squared() * 0.25;
    if h2 < 1e-4 {
        // cos and sin/x of the half angle to fourth order; the next term is below 1e-12.
        let c = 1.0 - h2 / 2.0 + h2 * h2 / 24.0;
        let s = 0.5 * (1.0 - h2 / 6.0 + h2 * h2 / 120.0);
        UnitQuaternion::new_normalize(nalgebra::Quaternion::new(c, s * w.x, s * w.y, s * w.z))
    } else {
        UnitQuaternion::from_scaled_axis(*w)
    }
}

/// `J_l⁻¹(r)` of SO(3): maps a left perturbation of a rotation to the change of its log.
fn inverse_left_jacobian(r: &Vector3<f64>) -> nalgebra::Matrix3<f64> {
    let th2 = r.norm_squared();
    let k = r.cross_matrix();
    let c = if th2 < 0.01 {
        // Series of 1/θ² − (1 + cos θ)/(2θ sin θ); the next term is below 1e-9 here.
        1.0 / 12.0 + th2 / 720.0 + th2 * th2 / 30240.0
    } else {
        let th = th2.sqrt();
        1.0 / th2 - (1.0 + th.cos()) / (2.0 * th * th.sin())
    };
    nalgebra::Matrix3::identity() - 0.5 * k + c * k * k
}

impl<'a> FrameSolver<'a> {
    pub fn new(topo: &'a Topology, geom: &'a [JointGeometry], noise: &[Noise]) -> Self {
        let layout = Layout::new(topo, geom);
        let plan = CholeskyPlan::new(layout.n, &layout.couples);
        let n = layout.n;
        let inv_sigma = noise.iter().map(|nz| (1.0 / nz.rotation_rad, 1.0 / nz.translation_m)).collect();
        FrameSolver {
            topo,
            geom,
            layout,
            inv_sigma,
            h: vec![0.0; n * n],
            g: vec![0.0; n],
            poses: vec![Isometry3::identity(); topo.segments.len()],
            seg_cost: vec![0.0; topo.segments.len()],
            seg_err: vec![(0.0, 0.0); topo.segments.len()],
            plan,
            inv_diag: vec![0.0; n],
            dx: vec![0.0; n],
            phi: vec![Vector6::zeros(); topo.segments.len()],
            inertia: vec![Matrix6::zeros(); topo.segments.len()],
            acc_phi: vec![Vector6::zeros(); topo.joints.len()],
            acc_inertia: vec![Matrix6::zeros(); topo.joints.len()],
            twist: vec![Vector6::zeros(); n],

            trial: FrameState { root: Isometry3::identity(), rotations: Vec::new(), angles: Vec::new() },
            prior: FrameState { root: Isometry3::identity(), rotations: Vec::new(), angles: Vec::new() },
            prior_sigma: PRIOR_SIGMA_RAD,
        }
    }

    /// The relative pose of joint j's child in its parent's frame.
    fn relative(&self, j: usize, q: &UnitQuaternion<f64>) -> Isometry3<f64> {
        let g = &self.geom[j];
        Isometry3::from_parts(Translation3::from(g.u - q * g.v), *q)
    }

    fn forward(&mut self, st: &FrameState) {
        self.poses[0] = st.root;
        for (j, joint) in self.topo.joints.iter().enumerate() {
            self.poses[joint.child] = self.poses[joint.parent] * self.relative(j, &st.rotations[j]);
        }
    }

    /// Weighted squared residual of every used segment (`None` for unused ones).
    fn residual(&self, s: usize, m: &Isometry3<f64>) -> ([f64; 6], f64) {
        let p = &self.poses[s];
        let (wr, wt) = self.inv_sigma[s];
        let rr = log_rotation(&(p.rotation * m.rotation.inverse())) * wr;
        let rt = (p.translation.vector - m.translation.vector) * wt;
        let r = [rr.x, rr.y, rr.z, rt.x, rt.y, rt.z];
        (r, r.iter().map(|x| x * x).sum())
    }

    /// Stores segment s's weighted squared residual and its position (m) and orientation
    /// (rad) errors; zero for an unused segment.
    fn record(&mut self, s: usize, meas: &[Option<Isometry3<f64>>], used: &[bool]) {
        let (c, e) = match (&meas[s], used[s]) {
            (Some(m), true) => {
                let (r, e2) = self.residual(s, m);
                let (wr, wt) = self.inv_sigma[s];
                let rot = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt() / wr;
                let pos = (r[3] * r[3] + r[4] * r[4] + r[5] * r[5]).sqrt() / wt;
                (e2, (pos, rot))
            }
            _ => (0.0, (0.0, 0.0)),
        };
        self.seg_cost[s] = c;
        self.seg_err[s] = e;
    }

    /// Linearises the fit at the current poses (`forward` done): fills the gradient and, with
    /// `hessian`, the normal matrix; stores each used segment's weighted squared residual and
    /// returns the cost.
    ///
    /// In spatial-vector form a joint degree of freedom is a world twist ξ = (ω, c × ω), and
    /// its Jacobian column for segment s is `P_s ξ` with `P_s` depending on s alone. So the
    /// gradient entry is `ξᵀ Σ_s P_sᵀ ρ_s` and the normal-matrix entry of two coupled
    /// variables is `ξ_aᵀ (Σ_s P_sᵀ P_s) ξ_b`, both sums over the subtree of the deeper joint:
    /// accumulated once from the leaves up instead of once per segment and column pair.
    fn linearize(&mut self, st: &FrameState, meas: &[Option<Isometry3<f64>>], used: &[bool], hessian: bool) -> f64 {
        let ns = meas.len();
        let mut cost = 0.0;
        // Per segment: φ_s = P_sᵀ ρ_s and M_s = P_sᵀ P_s.
        for s in 0..ns {
            self.seg_cost[s] = 0.0;
            self.seg_err[s] = (0.0, 0.0);
            self.phi[s] = Vector6::zeros();
            if hessian {
                self.inertia[s] = Matrix6::zeros();
            }
            if !used[s] {
                continue;
            }
            let m = meas[s].as_ref().unwrap();
            let (r, e2) = self.residual(s, m);
            self.seg_cost[s] = e2;
            cost += e2;
            let (wr, wt) = self.inv_sigma[s];
            self.seg_err[s] = (
                (r[3] * r[3] + r[4] * r[4] + r[5] * r[5]).sqrt() / wt,
                (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt() / wr,
            );
            let r_rot = Vector3::new(r[0], r[1], r[2]);
            let r_pos = Vector3::new(r[3], r[4], r[5]);
            // d log(exp(δ)·R) = J_l⁻¹(r)·δ: the exact derivative keeps the minimum exact.
            let a = inverse_left_jacobian(&(r_rot / wr)) * wr;
            let p = self.poses[s].translation.vector;
            let tau = a.transpose() * r_rot + wt * p.cross(&r_pos);
            let force = wt * r_pos;
            self.phi[s] = Vector6::new(tau.x, tau.y, tau.z, force.x, force.y, force.z);
            if hessian {
                // The normal matrix takes J_l⁻¹ = I (it is I + O(residual)): that only moves the
                // iteration's path, not where it ends, which the exact gradient fixes. Then
                // PᵀP = [wr² I + wt² (|p|² I − p pᵀ), wt² [p]×; wt² [p]×ᵀ, wt² I].
                let (wr2, wt2) = (wr * wr, wt * wt);
                let d = wr2 + wt2 * p.norm_squared();
                let pp = p * p.transpose();
                let px = p.cross_matrix() * wt2;
                self.inertia[s] = Matrix6::from_fn(|i, k| match (i < 3, k < 3) {
                    (true, true) => (if i == k { d } else { 0.0 }) - wt2 * pp[(i, k)],
                    (true, false) => px[(i, k - 3)],
                    (false, true) => px[(k, i - 3)],
                    (false, false) => {
                        if i == k {
                            wt2
                        } else {
                            0.0
                        }
                    }
                });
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
            if hessian {
                let mut mm = self.inertia[c];
                for &k in &self.topo.child_joints[c] {
                    mm += self.acc_inertia[k];
                }
                self.acc_inertia[j] = mm;
            }
        }
        let mut phi_all = self.phi[0];
        let mut m_all = self.inertia[0];
        for &k in &self.topo.child_joints[0] {
            phi_all += self.acc_phi[k];
            if hessian {
                m_all += self.acc_inertia[k];
            }
        }
        // Twists of every degree of freedom, in the layout's order.
        let root_t = st.root.translation.vector;
        for k in 0..3 {
            let e = Vector3::ith(k, 1.0);
            let v = root_t.cross(&e);
            self.twist[self.layout.root_offset + k] = Vector6::new(e.x, e.y, e.z, v.x, v.y, v.z);
            self.twist[self.layout.root_offset + 3 + k] = Vector6::new(0.0, 0.0, 0.0, e.x, e.y, e.z);
        }
        for (j, joint) in self.topo.joints.iter().enumerate() {
            let parent = &self.poses[joint.parent];
            let c = (parent * Point3::from(self.geom[j].u)).coords;
            let o = self.layout.offset[j];
            match &self.geom[j].kind {
                JointKind::Spherical => {
                    for k in 0..3 {
                        let e = Vector3::ith(k, 1.0);
                        let v = c.cross(&e);
                        self.twist[o + k] = Vector6::new(e.x, e.y, e.z, v.x, v.y, v.z);
                    }
                }
                JointKind::Revolute { axis_in_parent, .. } => {
                    let w = parent.rotation * axis_in_parent;
                    let v = c.cross(&w);
                    self.twist[o] = Vector6::new(w.x, w.y, w.z, v.x, v.y, v.z);
                }
            }
        }
        for (j, geom) in self.geom.iter().enumerate() {
            let o = self.layout.offset[j];
            for d in 0..dof(&geom.kind) {
                self.g[o + d] = self.twist[o + d].dot(&self.acc_phi[j]);
            }
        }
        for d in 0..6 {
            let i = self.layout.root_offset + d;
            self.g[i] = self.twist[i].dot(&phi_all);
        }
        if hessian {
            // Joint b against itself and every variable after it that it couples with (its
            // own later dofs, its ancestors', the root's): every entry of the pattern, which
            // is all the factorisation reads, so nothing needs clearing first.
            // A rotation about a world axis e_k through c has ξ = (e_k, c × e_k), so M·ξ is
            // M's column k plus M's right half times c × e_k; a translation's is a column.
            let unit_rotation = |m: &Matrix6<f64>, k: usize, xi: &Vector6<f64>| -> Vector6<f64> {
                m.column(k) + m.fixed_columns::<3>(3) * xi.fixed_rows::<3>(3)
            };
            for (j, geom) in self.geom.iter().enumerate() {
                let o = self.layout.offset[j];
                let m = self.acc_inertia[j];
                match geom.kind {
                    JointKind::Spherical => {
                        for d in 0..3 {
                            let y = unit_rotation(&m, d, &self.twist[o + d]);
                            self.fill_column(o + d, &y);
                        }
                    }
                    JointKind::Revolute { .. } => {
                        let y = m * self.twist[o];
                        self.fill_column(o, &y);
                    }
                }
            }
            for d in 0..6 {
                let b = self.layout.root_offset + d;
                let y = if d >= 3 { m_all.column(d).into_owned() } else { unit_rotation(&m_all, d, &self.twist[b]) };
                self.fill_column(b, &y);
            }
        }
        cost + self.add_prior(st, used, hessian)
    }

    /// Column b of the normal matrix: `ξ_aᵀ y` for b itself and every variable it couples with.
    fn fill_column(&mut self, b: usize, y: &Vector6<f64>) {
        let n = self.layout.n;
        self.h[b * n + b] = self.twist[b].dot(y);
        for &a in &self.layout.couples[b] {
            self.h[a * n + b] = self.twist[a].dot(y);
        }
    }

    /// A joint whose child segment is left out of this frame is pinned only by what lies
    /// beyond it, which can be next to nothing (a straight knee seen from the foot alone); a
    /// weak pull towards the previous frame keeps it where the motion was.
    fn add_prior(&mut self, st: &FrameState, used: &[bool], hessian: bool) -> f64 {
        let n = self.layout.n;
        let w = self.prior_sigma.powi(-2);
        let mut cost = 0.0;
        for (j, joint) in self.topo.joints.iter().enumerate() {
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
                        if hessian {
                            self.h[(o + k) * n + o + k] += w;
                        }
                    }
                }
                JointKind::Revolute { .. } => {
                    let r = st.angles[j] - self.prior.angles[j];
                    cost += w * r * r;
                    self.g[o] += w * r;
                    if hessian {
                        self.h[o * n + o] += w;
                    }
                }
            }
        }
        cost
    }

    /// Damps and factors the normal matrix filled by `linearize`.
    fn factor(&mut self, damping: f64) {
        let n = self.layout.n;
        for i in 0..n {
            self.h[i * n + i] *= 1.0 + damping;
        }
        self.plan.factor(&mut self.h, &mut self.inv_diag, n);
    }

    /// The Gauss-Newton step for the current gradient and factored normal matrix.
    fn step(&mut self) {
        for (d, g) in self.dx.iter_mut().zip(&self.g) {
            *d = -*g;
        }
        self.plan.solve(&self.h, &self.inv_diag, &self.layout.couples, &mut self.dx);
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
        let mut damping = 1e-9;
        self.forward(st);
        let mut cost = self.linearize(st, meas, used, true);
        self.factor(damping);
        // Whether the factored normal matrix was built at `st` itself.
        let mut fresh = true;
        let mut trial = std::mem::replace(&mut self.trial, st.clone());
        let mut current = true;
        let mut last_change = f64::INFINITY;
        for _ in 0..40 {
            self.step();
            trial.clone_from(st);
            let dx = std::mem::take(&mut self.dx);
            let change = self.apply(&mut trial, &dx);
            self.dx = dx;
            self.forward(&trial);
            // Converged when the steps left (shrinking by the ratio of the last two) add up
            // to less than a micrometre or microradian.
            let remaining = if last_change.is_finite() {
                let ratio = (change / last_change).min(0.99);
                change * ratio / (1.0 - ratio)
            } else {
                f64::INFINITY
            };
            last_change = change;
            if change < CONVERGED || remaining < CONVERGED_REMAINING {
                // A step this small cannot make things worse; take it without a new gradient.
                st.clone_from(&trial);
                for s in 0..meas.len() {
                    self.record(s, meas, used);
                }
                current = true;
                break;
            }
            let new_cost = self.linearize(&trial, meas, used, false);
            let worse = new_cost > cost * (1.0 + 1e-9) && new_cost > 1e-24;
            if !worse {
                st.clone_from(&trial);
                cost = new_cost;
                current = true;
                fresh = false;
                continue;
            }
            // The step made things worse: first a normal matrix built here, then more damping.
            if fresh {
                damping *= 100.0;
                if damping > 1e6 {
                    current = false;
                    break;
                }
            }
            self.forward(st);
            cost = self.linearize(st, meas, used, true);
            self.factor(damping);
            fresh = true;
            current = true;
        }
        self.trial = trial;
        // A few products per fit drift off unit length by rounding alone; bring them back once,
        // so that frame after frame it cannot add up.
        for q in st.rotations.iter_mut() {
            *q = unit(q);
        }
        st.root.rotation = unit(&st.root.rotation);
        // `seg_cost` and the poses hold the last linearised state, which is `st` unless the
        // loop gave up on a trial step.
        if !current {
            self.forward(st);
            for s in 0..meas.len() {
                self.record(s, meas, used);
            }
        }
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
    /// 1° at least): that start carries the fitted, not the raw, noise.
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
        let spread = |s: usize| 1.0 / self.inv_sigma[s].0;
        for (j, joint) in self.topo.joints.iter().enumerate() {
            let (Some(p), Some(c)) = (&meas[joint.parent], &meas[joint.child]) else { continue };
            if !(used[joint.parent] && used[joint.child]) {
                continue;
            }
            let rel = p.rotation.inverse() * c.rotation;
            // Within the tolerance angle τ of `rel` when |q·rel| > cos(τ/2).
            let tol = (5.0 * 3f64.sqrt() * spread(joint.parent).hypot(spread(joint.child))).max(1f64.to_radians());
            let close = |q: &UnitQuaternion<f64>| q.quaternion().dot(rel.quaternion()).abs() > (0.5 * tol).cos();
            match &self.geom[j].kind {
                JointKind::Spherical => {
                    st.rotations[j] = rel;
                    if let Some(b) = before {
                        let q = unit(&(held.rotations[j] * b.rotations[j].inverse() * held.rotations[j]));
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
                        let q = unit(&(exp_rotation(&(axis_in_parent * step)) * held.rotations[j]));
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
            }
        }
        if used[0] {
            st.root = meas[0].unwrap();
            if let Some(b) = before {
                let t = 2.0 * held.root.translation.vector - b.root.translation.vector;
                let r = unit(&(held.root.rotation * b.root.rotation.inverse() * held.root.rotation));
                let (rot_tol, pos_tol) = (
                    (5.0 * 3f64.sqrt() * spread(0)).max(1f64.to_radians()),
                    (5.0 * 3f64.sqrt() / self.inv_sigma[0].1).max(0.01),
                );
                let near = r.quaternion().dot(st.root.rotation.quaternion()).abs() > (0.5 * rot_tol).cos();
                if (t - st.root.translation.vector).norm() < pos_tol && near {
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

    /// The position (metres) and orientation (radians) error of each used segment, for the
    /// poses of the last `fit`.
    pub fn errors(&self, out: &mut [(f64, f64)]) {
        out.copy_from_slice(&self.seg_err);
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

    /// World poses of all segments for `st`.
    pub fn segment_poses(&mut self, st: &FrameState) -> &[Isometry3<f64>] {
        self.forward(st);
        &self.poses
    }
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
            rotations: g.truth.joints.iter().map(|j| j.relative_rotations[f]).collect(),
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

    /// The analytic gradient of the frame cost matches finite differences (noisy data).
    #[test]
    fn gradient_matches_finite_differences() {
        let (topo, g, geom) = truth(3);
        let noise = vec![Noise { translation_m: 0.001, rotation_rad: 0.01 }; topo.segments.len()];
        let mut solver = FrameSolver::new(&topo, &geom, &noise);
        let meas: Vec<Option<Isometry3<f64>>> = g.capture.segments.iter().map(|s| s.poses[1]).collect();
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
        let h = solver.h.clone();
        let full = |i: usize, k: usize| if i >= k { h[i * n + k] } else { h[k * n + i] };
        let eps = 1e-6;
        for k in 0..n {
            let (gp, gm) =
                (gradient_after(&mut solver, &st, &meas, k, eps).1, gradient_after(&mut solver, &st, &meas, k, -eps).1);
            for i in 0..n {
                let fd = (gp[i] - gm[i]) / (2.0 * eps);
                let an = full(i, k);
                assert!((fd - an).abs() < 1e-3 * (1.0 + an.abs()), "H[{i}][{k}]: fd {fd} analytic {an}");
            }
        }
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
