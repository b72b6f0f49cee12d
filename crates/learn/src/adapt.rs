//! Re-registration: moving a learned skill onto an operator's correction without re-learning.
//!
//! When the set-up moved (the plate was nudged), the operator's correction is the skill's own
//! path carried by one rigid motion. The model (docs/adaptation.md) is a rotation by `θ` about
//! the vertical axis and a translation `t`:
//!
//! ```text
//! x' = R(θ) x + t,   R(θ) rotates the horizontal plane and leaves the vertical axis alone
//! ```
//!
//! [`fit_planar_rigid`] finds it in closed form from paired points `p_i → q_i` with weights
//! `w_i` (a weighted Procrustes/Kabsch problem restricted to the plane, whose solution is one
//! `atan2`): with weighted centroids `p̄, q̄` and the centred horizontal coordinates
//! `p̃ = (p_u, p_v) − p̄`, `q̃ = (q_u, q_v) − q̄`,
//!
//! ```text
//! θ   = atan2( Σ w (p̃_u q̃_v − p̃_v q̃_u),  Σ w (p̃_u q̃_u + p̃_v q̃_v) )
//! t_h = q̄_h − R(θ) p̄_h,        t_up = Σ w (q_up − p_up) / Σ w
//! ```
//!
//! which minimises `Σ w |R p + t − q|²` exactly. [`register_correction`] pairs each sample of a
//! correction with the skill's prediction at the same phase: the phase of every sample is the
//! best non-decreasing path of the correction through the skill's model of position and phase
//! (the alignment phase-EM uses, [`crate::phase_path`]), the prediction is the GMR of position
//! given that phase, and alignment and fit alternate (the correction mapped back by the current
//! estimate is aligned again) until the estimate stops moving.
//!
//! [`transform_skill`] applies a transform to a skill. For a DMP the transform is exact: with
//! `g' = R g + t` and the forcing term `F' = A⁻¹ R A F` (`A` the amplitude terms), every
//! trajectory `x(t)` of the old skill maps to the trajectory `R x(t) + t` of the new one, because
//! `g' − x' = R (g − x)` and `ẋ' = R ẋ` make the acceleration `R ẍ`. In the joint mixture over
//! `[F, x, s]` this is the affine map `z' = T z + c` of every component: `μ' = T μ + c`,
//! `Σ' = T Σ Tᵀ`.

use crate::canonical::CanonicalSystem;
use crate::demo::Demonstration;
use crate::error::{LearnError, Result};
use crate::gmm::Gmm;
use crate::gmr::GmrQuery;
use crate::phase_path::{phase_of_progress, PathModel, PathSettings};
use crate::skill::{ModelGroup, Skill};
use serde::{Deserialize, Serialize};

/// A rotation about the vertical axis followed by a translation: `x' = R(θ) x + t`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlanarRigid {
    /// The vertical axis: 0 `x`, 1 `y`, 2 `z` (the slave base frame has `y` up).
    pub up: usize,
    /// Rotation about `+up`, rad (right-handed).
    pub angle_rad: f64,
    /// Translation, m.
    pub translation_m: [f64; 3],
}

impl PlanarRigid {
    /// No motion, with `up` the vertical axis.
    pub fn identity(up: usize) -> Self {
        Self {
            up,
            angle_rad: 0.0,
            translation_m: [0.0; 3],
        }
    }

    /// Rotation by `angle_rad` about the vertical line through `centre_m`, then a shift by
    /// `shift_m`: how a plate centred at `centre_m` moves when it is turned and pushed.
    pub fn about(up: usize, angle_rad: f64, centre_m: [f64; 3], shift_m: [f64; 3]) -> Self {
        let r = Self {
            up,
            angle_rad,
            translation_m: [0.0; 3],
        };
        let rc = r.rotate(centre_m);
        let mut t = [0.0; 3];
        for i in 0..3 {
            t[i] = centre_m[i] - rc[i] + shift_m[i];
        }
        Self {
            translation_m: t,
            ..r
        }
    }

    /// The horizontal axes `(u, v)`: a positive rotation about `up` turns `u` towards `v`.
    pub fn horizontal(up: usize) -> (usize, usize) {
        ((up + 1) % 3, (up + 2) % 3)
    }

    /// `R(θ) v`.
    pub fn rotate(&self, v: [f64; 3]) -> [f64; 3] {
        let (u, w) = Self::horizontal(self.up);
        let (s, c) = self.angle_rad.sin_cos();
        let mut out = v;
        out[u] = c * v[u] - s * v[w];
        out[w] = s * v[u] + c * v[w];
        out
    }

    /// `R(θ) p + t`.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = self.rotate(p);
        [
            r[0] + self.translation_m[0],
            r[1] + self.translation_m[1],
            r[2] + self.translation_m[2],
        ]
    }

    /// The inverse motion: `x = R(−θ) (x' − t)`.
    pub fn inverse(&self) -> Self {
        let r = Self {
            up: self.up,
            angle_rad: -self.angle_rad,
            translation_m: [0.0; 3],
        };
        let t = r.rotate(self.translation_m);
        Self {
            translation_m: [-t[0], -t[1], -t[2]],
            ..r
        }
    }

    /// This motion followed by `next`.
    pub fn then(&self, next: &PlanarRigid) -> Self {
        let t = next.apply(self.translation_m);
        Self {
            up: self.up,
            angle_rad: crate::circular::wrap_pi(self.angle_rad + next.angle_rad),
            translation_m: t,
        }
    }

    /// The 3 × 3 rotation matrix, row-major.
    pub fn matrix(&self) -> [[f64; 3]; 3] {
        let mut m = [[0.0; 3]; 3];
        for j in 0..3 {
            let mut e = [0.0; 3];
            e[j] = 1.0;
            let c = self.rotate(e);
            for i in 0..3 {
                m[i][j] = c[i];
            }
        }
        m
    }

    /// Length of the translation, m.
    pub fn translation_norm_m(&self) -> f64 {
        self.translation_m.iter().map(|v| v * v).sum::<f64>().sqrt()
    }

    /// Largest displacement of any point within `radius_m` of the vertical line through
    /// `centre_m` (horizontally), m: `|R c + t − c| + 2 r |sin(θ/2)|`, a bound of how far the
    /// motion moves a workpiece of that size.
    pub fn displacement_bound_m(&self, centre_m: [f64; 3], radius_m: f64) -> f64 {
        let c = self.apply(centre_m);
        let d = (0..3).map(|i| (c[i] - centre_m[i]).powi(2)).sum::<f64>();
        d.sqrt() + 2.0 * radius_m * (0.5 * self.angle_rad).sin().abs()
    }
}

/// `demo` (positions `x, y, z`) carried by `t`: every sample `p` becomes `t(p)`.
pub fn transform_demonstration(demo: &Demonstration, t: &PlanarRigid) -> Result<Demonstration> {
    if demo.dof() != 3 {
        return Err(LearnError::Usage(format!(
            "`{}` has {} DOF; a rigid transform needs x, y, z",
            demo.name,
            demo.dof()
        )));
    }
    let n = demo.len();
    let mut cols: Vec<Vec<f64>> = (0..3).map(|_| Vec::with_capacity(n)).collect();
    for i in 0..n {
        let p = t.apply([demo.columns[0][i], demo.columns[1][i], demo.columns[2][i]]);
        for (c, v) in cols.iter_mut().zip(p) {
            c.push(v);
        }
    }
    Demonstration::new(
        demo.name.clone(),
        demo.dof_names.clone(),
        demo.t_s.clone(),
        cols,
    )
}

/// A fitted transform and how well it explains the pairs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RigidFit {
    /// The transform.
    pub transform: PlanarRigid,
    /// Weighted RMS of `|R p + t − q|`, m.
    pub rms_m: f64,
    /// Largest `|R p + t − q|` over pairs with a positive weight, m.
    pub max_m: f64,
    /// Pairs used.
    pub pairs: usize,
}

/// The weighted least-squares rotation about `up` and translation mapping `from[i]` onto
/// `to[i]` (closed form, module docs). `weights`: one per pair, finite and non-negative, or
/// empty for equal weights. Fails on mismatched lengths, non-finite input, no positive weight,
/// or `up` not an axis.
pub fn fit_planar_rigid(
    from: &[[f64; 3]],
    to: &[[f64; 3]],
    weights: &[f64],
    up: usize,
) -> Result<RigidFit> {
    if up > 2 {
        return Err(LearnError::Usage(format!(
            "vertical axis {up} is not 0 (x), 1 (y) or 2 (z)"
        )));
    }
    if from.len() != to.len() || (!weights.is_empty() && weights.len() != from.len()) {
        return Err(LearnError::Usage(format!(
            "rigid fit: {} points onto {} with {} weights",
            from.len(),
            to.len(),
            weights.len()
        )));
    }
    let w = |i: usize| weights.get(i).copied().unwrap_or(1.0);
    let mut sw = 0.0;
    let (mut pbar, mut qbar) = ([0.0; 3], [0.0; 3]);
    for (i, (p, q)) in from.iter().zip(to).enumerate() {
        let wi = w(i);
        if !(wi >= 0.0 && wi.is_finite()) || p.iter().chain(q).any(|v| !v.is_finite()) {
            return Err(LearnError::Usage(format!(
                "rigid fit: pair {i} has a non-finite value or a negative weight"
            )));
        }
        sw += wi;
        for a in 0..3 {
            pbar[a] += wi * p[a];
            qbar[a] += wi * q[a];
        }
    }
    if !(sw > 0.0) {
        return Err(LearnError::Usage(
            "rigid fit: no pair with a positive weight".into(),
        ));
    }
    for a in 0..3 {
        pbar[a] /= sw;
        qbar[a] /= sw;
    }
    let (u, v) = PlanarRigid::horizontal(up);
    let (mut s_cos, mut s_sin) = (0.0, 0.0);
    for (i, (p, q)) in from.iter().zip(to).enumerate() {
        let (pu, pv) = (p[u] - pbar[u], p[v] - pbar[v]);
        let (qu, qv) = (q[u] - qbar[u], q[v] - qbar[v]);
        s_cos += w(i) * (pu * qu + pv * qv);
        s_sin += w(i) * (pu * qv - pv * qu);
    }
    let angle = if s_cos == 0.0 && s_sin == 0.0 {
        0.0
    } else {
        s_sin.atan2(s_cos)
    };
    let rot = PlanarRigid {
        up,
        angle_rad: angle,
        translation_m: [0.0; 3],
    };
    let rp = rot.rotate(pbar);
    let mut t = [0.0; 3];
    for a in 0..3 {
        t[a] = qbar[a] - rp[a];
    }
    let transform = PlanarRigid {
        translation_m: t,
        ..rot
    };
    let (mut ss, mut max) = (0.0, 0.0f64);
    for (i, (p, q)) in from.iter().zip(to).enumerate() {
        let m = transform.apply(*p);
        let e2: f64 = (0..3).map(|a| (m[a] - q[a]).powi(2)).sum();
        ss += w(i) * e2;
        if w(i) > 0.0 {
            max = max.max(e2.sqrt());
        }
    }
    Ok(RigidFit {
        transform,
        rms_m: (ss / sw).sqrt(),
        max_m: max,
        pairs: from.len(),
    })
}

/// The one model group covering the three Cartesian DOF, with its position dimensions.
fn cartesian_group(skill: &Skill) -> Result<(&ModelGroup, [usize; 3])> {
    if skill.dof() != 3 {
        return Err(LearnError::Usage(format!(
            "re-registration needs a Cartesian skill (x, y, z); this one has {} DOF",
            skill.dof()
        )));
    }
    let g = skill
        .model
        .groups
        .iter()
        .find(|g| g.dofs.len() == 3)
        .ok_or_else(|| {
            LearnError::Usage(
                "re-registration needs the joint model (one mixture over every DOF)".into(),
            )
        })?;
    let pos = g.position_dims.as_ref().ok_or_else(|| {
        LearnError::Usage("the skill's model has no position dimensions to register".into())
    })?;
    let mut dims = [0usize; 3];
    for (k, &dof) in g.dofs.iter().enumerate() {
        if let (Some(slot), Some(&p)) = (dims.get_mut(dof), pos.get(k)) {
            *slot = p;
        }
    }
    Ok((g, dims))
}

/// The skill moved by `t` (module docs): goal or anchor, reference start and every mixture
/// component, forcing terms rotated. Exact for the DMP: the new skill's rollout from `t(x₀)` is
/// `t` of the old one's from `x₀`. A skill of three DOF (x, y, z in that order) is required;
/// a rotation needs the two horizontal DOF in one model group (the joint model).
pub fn transform_skill(skill: &Skill, t: &PlanarRigid) -> Result<Skill> {
    if skill.dof() != 3 {
        return Err(LearnError::Usage(format!(
            "a rigid transform needs a Cartesian skill (x, y, z); this one has {} DOF",
            skill.dof()
        )));
    }
    if t.up > 2 || !t.angle_rad.is_finite() || t.translation_m.iter().any(|v| !v.is_finite()) {
        return Err(LearnError::Usage(format!(
            "transform {t:?} is not finite or has no vertical axis"
        )));
    }
    let r = t.matrix();
    let amp = &skill.dmp.amplitude;
    let mut out = skill.clone();
    let to3 = |v: &[f64]| [v[0], v[1], v[2]];
    out.dmp.goal = t.apply(to3(&skill.dmp.goal)).to_vec();
    out.reference_start = t.apply(to3(&skill.reference_start)).to_vec();
    out.reference_start_velocity = t.rotate(to3(&skill.reference_start_velocity)).to_vec();
    let (hu, hv) = PlanarRigid::horizontal(t.up);
    for (gi, g) in skill.model.groups.iter().enumerate() {
        let dim = g.gmm.dim();
        // T: identity except the rotation blocks; c: the translation on position dims.
        let mut tm = vec![0.0; dim * dim];
        for i in 0..dim {
            tm[i * dim + i] = 1.0;
        }
        let mut c = vec![0.0; dim];
        let has = |dof: usize| g.dofs.contains(&dof);
        if t.angle_rad != 0.0 && (has(hu) != has(hv)) {
            return Err(LearnError::Usage(
                "a rotation needs both horizontal DOF in one model group (the joint model)".into(),
            ));
        }
        for (ki, &di) in g.dofs.iter().enumerate() {
            for (kj, &dj) in g.dofs.iter().enumerate() {
                let rij = r[di][dj];
                if let Some(pos) = &g.position_dims {
                    tm[pos[ki] * dim + pos[kj]] = rij;
                }
                if let Some(f) = &g.forcing_dims {
                    tm[f[ki] * dim + f[kj]] = rij * amp[dj] / amp[di];
                }
            }
            if let Some(pos) = &g.position_dims {
                c[pos[ki]] = t.translation_m[di];
            }
        }
        let k = g.gmm.k();
        let mut means = Vec::with_capacity(k * dim);
        let mut covs = Vec::with_capacity(k * dim * dim);
        let mut ts = vec![0.0; dim * dim];
        for comp in 0..k {
            let mu = g.gmm.mean(comp);
            for a in 0..dim {
                let m: f64 = (0..dim).map(|b| tm[a * dim + b] * mu[b]).sum();
                means.push(m + c[a]);
            }
            let s = g.gmm.cov(comp);
            for a in 0..dim {
                for b in 0..dim {
                    ts[a * dim + b] = (0..dim).map(|e| tm[a * dim + e] * s[e * dim + b]).sum();
                }
            }
            for a in 0..dim {
                for b in 0..dim {
                    let v: f64 = (0..dim).map(|e| ts[a * dim + e] * tm[b * dim + e]).sum();
                    covs.push(v);
                }
            }
            // Symmetric to the last bit.
            let base = covs.len() - dim * dim;
            for a in 0..dim {
                for b in 0..a {
                    let v = 0.5 * (covs[base + a * dim + b] + covs[base + b * dim + a]);
                    covs[base + a * dim + b] = v;
                    covs[base + b * dim + a] = v;
                }
            }
        }
        let gmm = Gmm::new(
            dim,
            g.gmm.weights().to_vec(),
            means,
            covs,
            g.gmm.circular().to_vec(),
        )?;
        if let Some(out_g) = out.model.groups.get_mut(gi) {
            out_g.gmm = gmm;
        }
    }
    out.validate()?;
    Ok(out)
}

/// Settings of [`register_correction`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RegisterOptions {
    /// The vertical axis (0 `x`, 1 `y`, 2 `z`); default 1, the slave base frame's up.
    pub up_axis: usize,
    /// Phase grid points per cycle of the alignment.
    pub grid: usize,
    /// Largest alignment iterations (align, fit, map back).
    pub iterations: usize,
    /// Clip of each sample's log-likelihood below its best phase, nats.
    pub clip_nats: f64,
    /// Fastest speed of the correction relative to the skill's, for the alignment.
    pub max_speed: f64,
    /// Stop when an iteration changes the translation by less than this, m ...
    pub tolerance_m: f64,
    /// ... and the angle by less than this, rad.
    pub tolerance_rad: f64,
    /// Huber scale of the residuals, m: a pair whose residual `r` exceeds it weighs `c/r` of
    /// its weight in the next fit (iteratively reweighted least squares), so the few samples
    /// where the skill and the correction disagree in shape (a dip a little early or shallow)
    /// do not pull the transform. 0 turns it off.
    pub huber_m: f64,
}

impl Default for RegisterOptions {
    fn default() -> Self {
        Self {
            up_axis: 1,
            grid: 512,
            iterations: 20,
            clip_nats: 8.0,
            max_speed: 3.0,
            tolerance_m: 1e-6,
            tolerance_rad: 1e-6,
            huber_m: 5e-4,
        }
    }
}

/// What [`register_correction`] or [`register_corrections`] found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Registration {
    /// The fit of the last iteration: transform and residuals (over every correction's pairs).
    pub fit: RigidFit,
    /// The skill's phase at every sample used of the last correction given.
    pub phases: Vec<f64>,
    /// The same for every correction, in the order given.
    pub phases_each: Vec<Vec<f64>>,
    /// Weighted RMS residual of each correction's pairs under the joint transform, m.
    pub rms_each_m: Vec<f64>,
    /// Iterations run.
    pub iterations: usize,
    /// Samples used over all corrections (each is thinned to about two per phase grid step).
    pub samples: usize,
}

/// Estimates the rigid motion (module docs) that carries the skill's path onto `correction`
/// (positions `x, y, z`, m, any rate; a segment anywhere in the cycle). `weights`: one per
/// sample of `correction` (e.g. to favour where the workpiece constrains the tool), or empty for
/// equal weights.
pub fn register_correction(
    skill: &Skill,
    correction: &Demonstration,
    weights: &[f64],
    opts: &RegisterOptions,
) -> Result<Registration> {
    register_corrections(skill, &[(correction, weights, 1.0)], opts)
}

/// One correction of a joint registration: its samples, their weights, its own weight.
struct Pairs {
    obs: Vec<[f64; 3]>,
    base_w: Vec<f64>,
    w: Vec<f64>,
    settings: PathSettings,
    back: Vec<f64>,
    pred: Vec<[f64; 3]>,
    phases: Vec<f64>,
}

/// [`register_correction`] over several corrections at once: one rigid motion for all of them
/// (the set-up moved once; each correction shows part of the cycle). Each entry is a
/// correction, its per-sample weights (empty: equal) and the correction's own weight (e.g. by
/// recency); every correction is aligned to the skill on its own, and one fit pools every
/// pair, each pair weighing `weight · w_i / n` (`n` the correction's samples used), so a
/// correction counts by its weight, not by its length. The Huber re-weighting and the
/// alternation of alignment and fit are those of a single correction.
pub fn register_corrections(
    skill: &Skill,
    corrections: &[(&Demonstration, &[f64], f64)],
    opts: &RegisterOptions,
) -> Result<Registration> {
    let (g, pos) = cartesian_group(skill)?;
    if corrections.is_empty() {
        return Err(LearnError::Usage(
            "registration needs at least one correction".into(),
        ));
    }
    if !(opts.grid >= 16 && opts.grid <= 1 << 16) || opts.iterations == 0 {
        return Err(LearnError::Usage(format!(
            "register options: grid {} must be in [16, 65536] and iterations ≥ 1",
            opts.grid
        )));
    }
    let canonical = skill.dmp.canonical;
    let mut dims: Vec<usize> = pos.to_vec();
    dims.push(g.phase_dim);
    let marginal = g.gmm.marginal(&dims)?;
    let path_model = PathModel::new(&marginal, canonical, opts.grid)?;
    let gmr = GmrQuery::new(&g.gmm, g.phase_dim, &pos)?;
    // Thin each correction to about two samples per grid step of the skill's clock.
    let period = skill.reference_period_s;
    let step_s = period / (2.0 * opts.grid as f64);
    let nominal = opts.grid as f64 * step_s / period;
    let mut sets = Vec::with_capacity(corrections.len());
    for &(correction, weights, weight) in corrections {
        if correction.dof() != 3 {
            return Err(LearnError::Usage(format!(
                "correction `{}` has {} DOF; x, y, z needed",
                correction.name,
                correction.dof()
            )));
        }
        if !weights.is_empty() && weights.len() != correction.len() {
            return Err(LearnError::Usage(format!(
                "{} weights for the {} samples of `{}`",
                weights.len(),
                correction.len(),
                correction.name
            )));
        }
        if !(weight.is_finite() && weight > 0.0) {
            return Err(LearnError::Usage(format!(
                "correction `{}`: weight {weight} must be finite and positive",
                correction.name
            )));
        }
        let mut picked: Vec<usize> = Vec::new();
        let mut next_t = f64::NEG_INFINITY;
        for (i, &t) in correction.t_s.iter().enumerate() {
            if t >= next_t {
                picked.push(i);
                next_t = t + step_s;
            }
        }
        if picked.len() < 4 {
            return Err(LearnError::Usage(format!(
                "correction `{}` is too short to register ({} samples at the skill's phase resolution)",
                correction.name,
                picked.len()
            )));
        }
        let c = &correction.columns;
        let obs: Vec<[f64; 3]> = picked
            .iter()
            .map(|&i| {
                let at = |a: usize| c.get(a).and_then(|col| col.get(i)).copied();
                match (at(0), at(1), at(2)) {
                    (Some(x), Some(y), Some(z)) => Ok([x, y, z]),
                    _ => Err(LearnError::Usage(format!(
                        "correction `{}`: row {i} is short",
                        correction.name
                    ))),
                }
            })
            .collect::<Result<_>>()?;
        let n = picked.len() as f64;
        let base_w: Vec<f64> = picked
            .iter()
            .map(|&i| weight / n * weights.get(i).copied().unwrap_or(1.0))
            .collect();
        let span_s = correction.duration_s().max(step_s);
        sets.push(Pairs {
            settings: PathSettings {
                grid: opts.grid,
                max_step: PathSettings::max_step_for(opts.max_speed, nominal),
                clip_nats: opts.clip_nats,
                max_cycles: ((span_s / period * opts.max_speed).ceil() as usize + 1).clamp(1, 64),
                // The re-registration keeps the light smoothing it was measured with.
                smooth_half: 2,
            },
            back: vec![0.0; obs.len() * 3],
            pred: vec![[0.0; 3]; obs.len()],
            phases: Vec::new(),
            w: base_w.clone(),
            base_w,
            obs,
        });
    }
    let mut current = PlanarRigid::identity(opts.up_axis);
    let mut fit = None;
    let mut iterations = 0;
    let (mut all_p, mut all_q, mut all_w) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..opts.iterations {
        iterations += 1;
        let inv = current.inverse();
        all_p.clear();
        all_q.clear();
        all_w.clear();
        for set in &mut sets {
            for (row, q) in set.back.chunks_exact_mut(3).zip(&set.obs) {
                row.copy_from_slice(&inv.apply(*q));
            }
            let path = path_model.best_path(&set.back, &set.settings);
            set.phases = path
                .progress
                .iter()
                .map(|&u| phase_of_progress(canonical, u))
                .collect();
            for (p, &s) in set.pred.iter_mut().zip(&set.phases) {
                gmr.query(s, p);
            }
            if set.pred.iter().flatten().any(|v| !v.is_finite()) {
                return Err(LearnError::Numerical(
                    "the skill's position prediction is not finite along the correction".into(),
                ));
            }
            all_p.extend_from_slice(&set.pred);
            all_q.extend_from_slice(&set.obs);
            all_w.extend_from_slice(&set.w);
        }
        let f = fit_planar_rigid(&all_p, &all_q, &all_w, opts.up_axis)?;
        let moved = (0..3)
            .map(|a| (f.transform.translation_m[a] - current.translation_m[a]).powi(2))
            .sum::<f64>()
            .sqrt();
        let turned = crate::circular::wrap_pi(f.transform.angle_rad - current.angle_rad).abs();
        current = f.transform;
        fit = Some(f);
        if opts.huber_m > 0.0 {
            for set in &mut sets {
                for ((wi, b), (p, q)) in set
                    .w
                    .iter_mut()
                    .zip(&set.base_w)
                    .zip(set.pred.iter().zip(&set.obs))
                {
                    let r = distance(current.apply(*p), *q);
                    *wi = if r > opts.huber_m {
                        b * opts.huber_m / r
                    } else {
                        *b
                    };
                }
            }
        }
        if moved < opts.tolerance_m && turned < opts.tolerance_rad {
            break;
        }
    }
    let fit = fit.ok_or_else(|| LearnError::Numerical("no registration iteration ran".into()))?;
    // Each correction's RMS with the weights of the fit (as the fit's own RMS over all pairs).
    let rms_of = |set: &Pairs| {
        let (mut sw, mut s2) = (0.0, 0.0);
        for ((p, q), w) in set.pred.iter().zip(&set.obs).zip(&set.w) {
            let r = distance(current.apply(*p), *q);
            sw += w;
            s2 += w * r * r;
        }
        if sw > 0.0 {
            (s2 / sw).sqrt()
        } else {
            0.0
        }
    };
    let rms_each_m: Vec<f64> = sets.iter().map(rms_of).collect();
    let samples = sets.iter().map(|s| s.obs.len()).sum();
    let phases_each: Vec<Vec<f64>> = sets.into_iter().map(|s| s.phases).collect();
    Ok(Registration {
        fit,
        phases: phases_each.last().cloned().unwrap_or_default(),
        phases_each,
        rms_each_m,
        iterations,
        samples,
    })
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

/// The weights of a re-learn from the original takes plus the operator's corrections
/// (docs/adaptation.md): every original take weighs `original`; the newest correction weighs
/// `newest_correction`, and each older one half as much per `half_life` corrections of age,
///
/// ```text
/// w_j = newest_correction · 2^(−a_j / half_life),   a_j = corrections newer than j
/// ```
///
/// so the model follows what the operator does now without forgetting the task's shape.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecencyWeights {
    /// Weight of each original take.
    pub original: f64,
    /// Weight of the newest correction.
    pub newest_correction: f64,
    /// Corrections of age that halve a correction's weight.
    pub half_life: f64,
}

impl Default for RecencyWeights {
    /// Originals 1, the newest correction 8, halved every 2 corrections.
    fn default() -> Self {
        Self {
            original: 1.0,
            newest_correction: 8.0,
            half_life: 2.0,
        }
    }
}

impl RecencyWeights {
    /// Checks every figure is finite and positive.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("original", self.original),
            ("newest_correction", self.newest_correction),
            ("half_life", self.half_life),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(LearnError::InvalidOption(format!(
                    "recency weight `{name}` = {v} must be finite and positive"
                )));
            }
        }
        Ok(())
    }

    /// Weights of `originals` takes followed by `corrections` corrections, oldest first.
    pub fn weights(&self, originals: usize, corrections: usize) -> Vec<f64> {
        let mut w = vec![self.original; originals];
        w.extend((0..corrections).map(|j| {
            let age = (corrections - 1 - j) as f64;
            self.newest_correction * (-age / self.half_life).exp2()
        }));
        w
    }
}

/// The space a skill's rollout must stay in to be accepted: the safety layer's workspace box
/// and speed limit, in the skill's frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Envelope {
    /// Lower corner of the box, m.
    pub min_m: [f64; 3],
    /// Upper corner of the box, m.
    pub max_m: [f64; 3],
    /// Largest speed, m/s.
    pub max_speed_mps: f64,
}

/// Settings of [`check_candidate`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AcceptOptions {
    /// Largest distance from the last good version's path, at the same phase, outside the
    /// corrected region, m.
    pub max_deviation_m: f64,
    /// Cycles rolled out (discrete: the movement and this many more durations at the goal).
    pub cycles: f64,
    /// Rollout sample rate, Hz.
    pub rate_hz: f64,
    /// Phase bins of the comparison per cycle.
    pub bins: usize,
    /// The comparison with the last good path leaves out the first this many cycles of both
    /// rollouts: from a start off the path each version first converges to its own cycle, and
    /// where that transient goes says nothing about the path (the envelope is checked
    /// throughout).
    pub settle_cycles: f64,
}

impl Default for AcceptOptions {
    /// 10 mm, two cycles at 200 Hz, 720 bins, the first half cycle left out of the comparison.
    fn default() -> Self {
        Self {
            max_deviation_m: 0.01,
            cycles: 2.0,
            rate_hz: 200.0,
            bins: 720,
            settle_cycles: 0.5,
        }
    }
}

/// Why a candidate was refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "reason")]
pub enum Refusal {
    /// The rollout left the workspace box.
    OutsideEnvelope {
        /// Time from the rollout's start, s.
        at_s: f64,
        /// Where, m.
        position_m: [f64; 3],
    },
    /// The rollout was faster than the speed limit.
    TooFast {
        /// Time from the rollout's start, s.
        at_s: f64,
        /// Speed, m/s.
        speed_mps: f64,
    },
    /// Outside the corrected region the path moved further than allowed.
    TooFarFromLastGood {
        /// Phase where the distance is largest (rad for rhythmic).
        phase: f64,
        /// That distance, m.
        distance_m: f64,
    },
    /// The rollout failed (not finite).
    Rollout {
        /// The error.
        error: String,
    },
}

/// What [`check_candidate`] found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    /// `None`: accepted.
    pub refusal: Option<Refusal>,
    /// Largest distance from the last good version's path outside the corrected region, m.
    pub max_deviation_m: f64,
    /// Samples of the rollout compared.
    pub compared: usize,
}

impl Verdict {
    /// Whether the candidate may be swapped in.
    pub fn accepted(&self) -> bool {
        self.refusal.is_none()
    }
}

/// Progress in `[0, 1)` of a phase (cycles for rhythmic, `1 − s` for discrete).
fn phase_fraction(canonical: CanonicalSystem, s: f64) -> f64 {
    match canonical {
        CanonicalSystem::Rhythmic { .. } => (s / std::f64::consts::TAU).rem_euclid(1.0),
        CanonicalSystem::Discrete { .. } => (1.0 - s).clamp(0.0, 1.0 - 1e-12),
    }
}

/// Whether phase `s` lies in one of `region`'s intervals `(from, to)` (rhythmic: rad, taken
/// counter-clockwise from `from` to `to`, wrapping; discrete: `to ≤ s ≤ from` or the reverse).
pub fn in_region(canonical: CanonicalSystem, region: &[(f64, f64)], s: f64) -> bool {
    region.iter().any(|&(a, b)| match canonical {
        CanonicalSystem::Rhythmic { .. } => {
            let tau = std::f64::consts::TAU;
            let span = (b - a).rem_euclid(tau);
            (s - a).rem_euclid(tau) <= span
        }
        CanonicalSystem::Discrete { .. } => s >= a.min(b) && s <= a.max(b),
    })
}

/// Checks a new skill version before it may replace `last_good`: its rollout from `start`
/// (positions, at rest) must stay inside `envelope`, and at every phase outside `corrected`
/// (the phase intervals the corrections covered, [`in_region`]) within
/// `opts.max_deviation_m` of where `last_good`'s rollout from the same start is at that phase.
/// A refusal says where and why. Errors only on unusable input (shapes, options).
pub fn check_candidate(
    last_good: &Skill,
    candidate: &Skill,
    start: &[f64],
    envelope: &Envelope,
    corrected: &[(f64, f64)],
    opts: &AcceptOptions,
) -> Result<Verdict> {
    let deviation_ok = opts.max_deviation_m > 0.0 && opts.max_deviation_m.is_finite();
    let cycles_ok = opts.cycles > 0.0 && opts.cycles <= 100.0;
    let bins_ok = opts.bins >= 8 && opts.bins <= 1 << 20;
    let settle_ok = opts.settle_cycles >= 0.0 && opts.settle_cycles < opts.cycles;
    if !(deviation_ok && cycles_ok && bins_ok && settle_ok) {
        return Err(LearnError::InvalidOption(format!(
            "accept options {opts:?}: max_deviation_m > 0, cycles in (0, 100], bins in [8, 2^20], \
             settle_cycles in [0, cycles)"
        )));
    }
    if candidate.dof() != 3 || last_good.dof() != 3 || start.len() != 3 {
        return Err(LearnError::Usage(
            "candidate check needs Cartesian skills and start (x, y, z)".into(),
        ));
    }
    let length = crate::skill::RolloutLength::Cycles(opts.cycles);
    let new = match candidate.rollout(Some(start), length, opts.rate_hz) {
        Ok(t) => t,
        Err(e) => {
            return Ok(Verdict {
                refusal: Some(Refusal::Rollout {
                    error: e.to_string(),
                }),
                max_deviation_m: f64::INFINITY,
                compared: 0,
            })
        }
    };
    for (i, (x, v)) in new.x.iter().zip(&new.xdot).enumerate() {
        let at_s = new.t_s.get(i).copied().unwrap_or(0.0);
        let p = [x[0], x[1], x[2]];
        if (0..3).any(|a| !(p[a] >= envelope.min_m[a] && p[a] <= envelope.max_m[a])) {
            return Ok(Verdict {
                refusal: Some(Refusal::OutsideEnvelope {
                    at_s,
                    position_m: p,
                }),
                max_deviation_m: f64::NAN,
                compared: 0,
            });
        }
        let speed = v.iter().map(|c| c * c).sum::<f64>().sqrt();
        if !(speed <= envelope.max_speed_mps) {
            return Ok(Verdict {
                refusal: Some(Refusal::TooFast {
                    at_s,
                    speed_mps: speed,
                }),
                max_deviation_m: f64::NAN,
                compared: 0,
            });
        }
    }
    let old = last_good.rollout(Some(start), length, opts.rate_hz)?;
    // The last good path by phase bin (the latest sample of each bin).
    let canonical = last_good.dmp.canonical;
    let settle_s = opts.settle_cycles * last_good.reference_period_s;
    let mut table: Vec<Option<[f64; 3]>> = vec![None; opts.bins];
    for ((x, &s), _) in old
        .x
        .iter()
        .zip(&old.phase)
        .zip(&old.t_s)
        .filter(|(_, t)| **t >= settle_s)
    {
        let b = (phase_fraction(canonical, s) * opts.bins as f64) as usize;
        if let Some(slot) = table.get_mut(b.min(opts.bins - 1)) {
            *slot = Some([x[0], x[1], x[2]]);
        }
    }
    let (mut worst, mut worst_phase, mut compared) = (0.0f64, 0.0, 0usize);
    for ((x, &s), _) in new
        .x
        .iter()
        .zip(&new.phase)
        .zip(&new.t_s)
        .filter(|(_, t)| **t >= settle_s)
    {
        if in_region(candidate.dmp.canonical, corrected, s) {
            continue;
        }
        let b = (phase_fraction(canonical, s) * opts.bins as f64) as usize;
        let Some(Some(q)) = table.get(b.min(opts.bins - 1)) else {
            continue;
        };
        let d = (0..3).map(|a| (x[a] - q[a]).powi(2)).sum::<f64>().sqrt();
        compared += 1;
        if d > worst {
            worst = d;
            worst_phase = s;
        }
    }
    let refusal = (worst > opts.max_deviation_m).then_some(Refusal::TooFarFromLastGood {
        phase: worst_phase,
        distance_m: worst,
    });
    Ok(Verdict {
        refusal,
        max_deviation_m: worst,
        compared,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_closed_form_fit_recovers_an_exact_planar_motion() {
        let t = PlanarRigid::about(1, 0.05, [0.01, -0.05, 0.0], [0.004, 0.001, -0.002]);
        let from: Vec<[f64; 3]> = (0..50)
            .map(|i| {
                let a = i as f64 * 0.37;
                [
                    0.03 * a.cos(),
                    -0.05 + 0.01 * (2.0 * a).sin(),
                    0.03 * a.sin(),
                ]
            })
            .collect();
        let to: Vec<[f64; 3]> = from.iter().map(|p| t.apply(*p)).collect();
        let f = fit_planar_rigid(&from, &to, &[], 1).unwrap();
        assert!((f.transform.angle_rad - 0.05).abs() < 1e-12);
        for a in 0..3 {
            assert!((f.transform.translation_m[a] - t.translation_m[a]).abs() < 1e-12);
        }
        assert!(f.rms_m < 1e-12);
    }

    #[test]
    fn recency_halves_a_correction_per_half_life() {
        let w = RecencyWeights::default().weights(2, 3);
        assert_eq!(w.len(), 5);
        assert_eq!((w[0], w[1]), (1.0, 1.0));
        assert!((w[4] - 8.0).abs() < 1e-12);
        assert!((w[2] - 4.0).abs() < 1e-12);
    }

    #[test]
    fn inverse_and_composition_undo_each_other() {
        let t = PlanarRigid::about(2, -0.3, [0.1, 0.2, 0.0], [0.01, 0.0, 0.02]);
        let p = [0.3, -0.1, 0.05];
        let back = t.inverse().apply(t.apply(p));
        let id = t.then(&t.inverse());
        for a in 0..3 {
            assert!((back[a] - p[a]).abs() < 1e-15);
            assert!(id.translation_m[a].abs() < 1e-15);
        }
        assert!(id.angle_rad.abs() < 1e-15);
    }

    #[test]
    fn weights_select_the_pairs_that_count() {
        let t = PlanarRigid::about(1, 0.02, [0.0; 3], [0.003, 0.0, 0.0]);
        let mut from: Vec<[f64; 3]> = (0..20)
            .map(|i| [0.01 * i as f64, 0.0, 0.02 * (i % 3) as f64])
            .collect();
        let mut to: Vec<[f64; 3]> = from.iter().map(|p| t.apply(*p)).collect();
        let mut w = vec![1.0; 20];
        // A wild pair with weight 0 changes nothing.
        from.push([0.0; 3]);
        to.push([1.0, 1.0, 1.0]);
        w.push(0.0);
        let f = fit_planar_rigid(&from, &to, &w, 1).unwrap();
        assert!((f.transform.angle_rad - 0.02).abs() < 1e-12);
        assert!(f.max_m < 1e-12);
        assert!(fit_planar_rigid(&from, &to, &[], 3).is_err());
        assert!(fit_planar_rigid(&from, &to, &[1.0], 1).is_err());
    }
}
