//! DTW + GMM/GMR over position (Calinon, Guenter & Billard 2007; the paper's Fig. 5b–7b).
//!
//! 1. Preprocess every take as the proposed method does ([`crate::prepare`]).
//! 2. DTW-align each take's positions to the reference's ([`super::align_to_reference`]).
//! 3. Attach the reference's phase `s(r)` and fit a GMM over `[x_1..x_D, s]` from equal time bins
//!    ([`super::fit_time_based`]); rhythmic phases are circular, so every difference to a
//!    component's mean is wrapped into `[−π, π)` (the paper's "mapped in the interval
//!    `[μ − π, μ + π]`").
//! 4. Reproduce by GMR: `x(s) = Σ_k w_k(s) (μ_x,k + Σ_xs,k/σ²_s,k (s − μ_s,k))`, with `s` advancing
//!    at the reference's rate ([`crate::Reproduction::PositionGmr`]). The current position does not
//!    enter the motion (the paper's second criticism); the start phase is the highest posterior
//!    `p(s | x)` of the model's position–phase mixture.

use super::{align_to_reference, assemble_rows, finish, fit_time_based, report_stage};
use crate::demo::Demonstration;
use crate::error::Result;
use crate::options::LearnOptions;
use crate::phase_em::{EmProgress, Stage};
use crate::prepare::{Learned, Prepared};
use crate::skill::{ModelGroup, Reproduction};

/// Learns the DTW + GMR baseline (module docs).
pub(crate) fn learn(
    demos: &[Demonstration],
    opts: &LearnOptions,
    prep: &Prepared,
    progress: &mut dyn FnMut(&EmProgress),
) -> Result<Learned> {
    let dof = prep.dof;
    report_stage(progress, Stage::Aligning);
    let series: Vec<Vec<f64>> = (0..demos.len()).map(|j| prep.positions(j)).collect();
    let aligned = align_to_reference(&series, dof, prep.reference)?;
    report_stage(progress, Stage::ChoosingComponents);
    let (rows, prog) = assemble_rows(&aligned, dof, prep.n_ref(), prep.canonical);
    let (gmm, ll, table) = fit_time_based(&rows, dof + 1, prep.canonical, &prog, opts)?;
    report_stage(progress, Stage::Done);
    let group = ModelGroup {
        gmm,
        phase_dim: dof,
        dofs: (0..dof).collect(),
        forcing_dims: None,
        position_dims: Some((0..dof).collect()),
    };
    finish(
        demos,
        opts,
        prep,
        group,
        Reproduction::PositionGmr,
        &aligned,
        ll,
        table,
    )
}
