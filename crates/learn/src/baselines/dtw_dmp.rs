//! DTW-aligned forcing terms + GMM, reproduced through the DMP (Alizadeh 2014; the paper's
//! Fig. 5c–7c).
//!
//! 1. Preprocess every take as the proposed method does ([`crate::prepare`]) and compute its
//!    forcing-term targets with the reference's `τ`, anchor and amplitude (paper III-B):
//!    `F = ẍ/(τ² a) − α_x(β_x(g − x) − ẋ/τ)/a`.
//! 2. DTW-align each take's forcing terms `[F_1..F_D]` to the reference's
//!    ([`super::align_to_reference`]).
//! 3. Attach the reference's phase and fit a GMM over `[F_1..F_D, s]` from equal time bins
//!    ([`super::fit_time_based`]), the phase circular for rhythmic skills.
//! 4. Reproduce through the DMP ([`crate::Reproduction::Dmp`]): GMR gives `F(s)`, the
//!    transformation system integrates from the current state. The model has no position, so the
//!    start phase is the paper's least summed |acceleration| (IV-A).

use super::{align_to_reference, assemble_rows, finish, fit_time_based, report_stage};
use crate::demo::Demonstration;
use crate::error::{LearnError, Result};
use crate::options::LearnOptions;
use crate::phase_em::{EmProgress, Stage};
use crate::prepare::{Learned, Prepared};
use crate::skill::{ModelGroup, Reproduction};

/// Learns the DTW + DMP baseline (module docs).
pub(crate) fn learn(
    demos: &[Demonstration],
    opts: &LearnOptions,
    prep: &Prepared,
    progress: &mut dyn FnMut(&EmProgress),
) -> Result<Learned> {
    let dof = prep.dof;
    report_stage(progress, Stage::Aligning);
    let series: Vec<Vec<f64>> = (0..demos.len()).map(|j| prep.forcing(j, opts)).collect();
    if series.iter().flatten().any(|v| !v.is_finite()) {
        return Err(LearnError::Numerical("forcing terms are not finite".into()));
    }
    let aligned = align_to_reference(&series, dof, prep.reference)?;
    report_stage(progress, Stage::ChoosingComponents);
    let (rows, prog) = assemble_rows(&aligned, dof, prep.n_ref(), prep.canonical);
    let (gmm, ll, table) = fit_time_based(&rows, dof + 1, prep.canonical, &prog, opts)?;
    report_stage(progress, Stage::Done);
    let group = ModelGroup {
        gmm,
        phase_dim: dof,
        dofs: (0..dof).collect(),
        forcing_dims: Some((0..dof).collect()),
        position_dims: None,
    };
    finish(
        demos,
        opts,
        prep,
        group,
        Reproduction::Dmp,
        &aligned,
        ll,
        table,
    )
}
