//! Dynamic time warping: multi-dimensional, with an optional Sakoe–Chiba band and open-begin /
//! open-end (subsequence) variants, returning the distance and, on request, the warping path.
//!
//! The DTW baselines of the paper's comparison (section IV, Table I: Calinon et al. 2007 and
//! Alizadeh et al. 2014) align every demonstration to a reference with this module.
//!
//! # The recurrence
//!
//! For a *query* `a` of `n` samples and a *reference* `b` of `m` samples, both of dimension `d` and
//! stored row-major (sample `i` is `a[i·d .. (i+1)·d]`), with local cost `c(i, j)` ([`LocalCost`]):
//!
//! ```text
//! D(i, j) = c(i, j) + min( D(i−1, j−1), D(i−1, j), D(i, j−1) )      (symmetric1 step pattern)
//! D(0, 0) = c(0, 0)                              closed begin
//! D(0, j) = c(0, j)          for every j         open begin
//! distance = D(n−1, m−1)                         closed end
//! distance = min_j D(n−1, j)                     open end
//! ```
//!
//! (Sakoe & Chiba 1978; open-begin/open-end as in Tormene et al. 2009, "Matching incomplete time
//! series with dynamic time warping", and the R package `dtw`.) The open variants are open **over the
//! reference only**: the query is always consumed whole. A partial take is therefore the query and
//! the full cycle the reference; `open_end` lets the take stop half way, `open_begin` lets it start
//! anywhere in the cycle, both together find the best matching subsequence.
//!
//! The distance is the sum of the local costs along the optimal path — with
//! [`LocalCost::SquaredEuclidean`] that is a sum of squared distances. (dtaidistance reports the
//! square root of that sum; take `distance.sqrt()` to compare.)
//!
//! The **Sakoe–Chiba band** of radius `r` admits only the cells with `|i − j| ≤ w`, where
//! `w = max(r, |n − m|)`; the widening to `|n − m|` (the convention of dtaidistance) keeps the
//! corner `(n−1, m−1)` reachable, so every banded problem has a path.
//!
//! # Cost and memory
//!
//! Time is `O(n·m)` (`O(n·w)` with a band). [`DtwWorkspace::distance`] keeps two rows of `m`
//! accumulated costs. [`DtwWorkspace::align`] also keeps the *directions* of every admissible cell
//! — which predecessor won, two bits (AVX-512 kernel) or one byte (portable kernel) a cell, 16 MB
//! or 64 MB for 8 000 × 8 000, instead of the 512 MB of a full `f64` cost matrix — and backtracks
//! through them. A workspace keeps its buffers between calls: repeated calls on series no longer
//! than before do not allocate; a fresh one reserves the directions without zeroing them (the
//! kernel appends them as it goes). The input series are never copied into a matrix; the
//! workspace keeps one transposed copy of the reference (`m·d` values) so that the hot loop reads
//! it with contiguous vector loads.
//!
//! # How it is fast
//!
//! `D(i, j)` depends on `D(i, j−1)`, so a row-by-row loop is one long chain of dependent
//! `min` + `add` (about eight cycles a cell). The kernels instead sweep strips of `L` rows at once
//! along a staircase: at step `s`, lane `k` computes cell `(i+k, s−k)`, whose left neighbour is
//! its own previous result and whose upper and diagonal neighbours are the previous results of
//! lane `k−1`. The lanes are independent within a step, so one step is a few vector instructions
//! and the processor overlaps the steps' independent parts (the local costs) with the dependent
//! chain. `min` is a compare-and-select (inputs are checked finite, so no NaN handling is needed),
//! and the band and matrix edges are applied by masking only in the few steps where a lane is
//! outside them.
//!
//! There are two kernels, chosen at run time ([`simd::level`](crate::simd::level), so
//! `REPRISE_SIMD=baseline` forces the portable one):
//!
//! - on x86-64 with AVX-512F, strips of [`LANES`] = 16 rows held in two 8-lane registers, written
//!   with `std::arch` intrinsics; the directions come straight from the compare masks, two bits a
//!   cell;
//! - everywhere else, plain Rust over `[f64; 8]` arrays (strips of 8 rows: what fits the 16
//!   registers of baseline x86-64), one direction byte a cell.
//!
//! Both do the same floating-point operations in the same order (no fused multiply-add), so they
//! return bit-identical distances and identical paths; the tests check both against a full-matrix
//! reference, ties included.
//!
//! # Example
//! ```
//! use reprise_learn::dtw::{DtwOptions, DtwWorkspace, Series};
//! let a = [0.0, 0.0, 1.0, 1.0, 2.0, 2.0]; // three 2-D samples
//! let b = [0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 2.0, 2.0]; // the same, first sample held twice
//! let (a, b) = (Series::new(&a, 2)?, Series::new(&b, 2)?);
//! let mut ws = DtwWorkspace::new();
//! let al = ws.align(a, b, &DtwOptions::default())?;
//! assert_eq!(al.distance, 0.0);
//! assert_eq!(al.path, &[(0, 0), (0, 1), (1, 2), (2, 3)]);
//! # Ok::<(), reprise_learn::dtw::DtwError>(())
//! ```

use thiserror::Error;

/// Rows the AVX-512 kernel sweeps at once (the portable kernel sweeps 8).
pub const LANES: usize = 16;
const INF: f64 = f64::INFINITY;
/// Band radius that stands for "no band" (large, yet far from overflow when added to an index).
const NO_BAND: usize = usize::MAX / 4;
/// Dimensions up to this one get a kernel with the dimension fixed at compile time.
const MAX_FIXED_D: usize = 3;

/// Which of the two series an error is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Which {
    /// The query (the series consumed whole: the first argument).
    Query,
    /// The reference (the series the open variants may cut: the second argument).
    Reference,
}

impl core::fmt::Display for Which {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Which::Query => "query",
            Which::Reference => "reference",
        })
    }
}

/// What can go wrong in a DTW computation.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum DtwError {
    /// A series was declared with dimension zero.
    #[error("a series needs a dimension of at least 1 (got 0)")]
    ZeroDimension,
    /// A row-major series whose length is not a multiple of its dimension.
    #[error(
        "a series of {len} values cannot be split into samples of dimension {dim}: pass n·d values"
    )]
    Ragged {
        /// Number of values given.
        len: usize,
        /// Declared dimension.
        dim: usize,
    },
    /// A series has no samples.
    #[error("the {0} series is empty: DTW needs at least one sample in each series")]
    Empty(Which),
    /// The two series have different dimensions.
    #[error("the query has dimension {query} but the reference has dimension {reference}")]
    DimensionMismatch {
        /// Dimension of the query.
        query: usize,
        /// Dimension of the reference.
        reference: usize,
    },
    /// A sample holds NaN or an infinity.
    #[error("the {which} series holds a non-finite value at sample {sample}")]
    NonFinite {
        /// Which series.
        which: Which,
        /// Index of the first offending sample.
        sample: usize,
    },
    /// The direction matrix of the path variant does not fit in memory.
    #[error("a warping path of {n} × {m} samples needs {bytes} bytes of directions, which cannot be allocated: use a band or the distance-only variant")]
    TooLarge {
        /// Query length.
        n: usize,
        /// Reference length.
        m: usize,
        /// Bytes needed (saturated at `usize::MAX`).
        bytes: usize,
    },
    /// An internal invariant broke while backtracking (a bug: please report it with the inputs).
    #[error("internal error in DTW backtracking at cell ({i}, {j})")]
    Internal {
        /// Query index of the cell.
        i: usize,
        /// Reference index of the cell.
        j: usize,
    },
}

/// The local cost `c(i, j)` between query sample `a_i` and reference sample `b_j`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LocalCost {
    /// `c = Σ_k (a_ik − b_jk)²` (the default; what dtaidistance accumulates).
    #[default]
    SquaredEuclidean,
    /// `c = sqrt(Σ_k (a_ik − b_jk)²)`.
    Euclidean,
}

/// How to align.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DtwOptions {
    /// Local cost.
    pub cost: LocalCost,
    /// Sakoe–Chiba band radius in samples (`None`: no band). Widened to `|n − m|` when smaller.
    pub band: Option<usize>,
    /// The path may start at any reference sample (`D(0, j) = c(0, j)`).
    pub open_begin: bool,
    /// The path may end at any reference sample (`distance = min_j D(n−1, j)`).
    pub open_end: bool,
}

impl DtwOptions {
    /// Subsequence alignment: open at both ends.
    pub fn subsequence() -> Self {
        Self {
            open_begin: true,
            open_end: true,
            ..Self::default()
        }
    }
    /// These options with a Sakoe–Chiba band of `radius` samples.
    pub fn with_band(mut self, radius: usize) -> Self {
        self.band = Some(radius);
        self
    }
    /// These options with local cost `cost`.
    pub fn with_cost(mut self, cost: LocalCost) -> Self {
        self.cost = cost;
        self
    }
}

/// A borrowed series of samples of dimension `dim`, stored row-major (sample after sample).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Series<'a> {
    data: &'a [f64],
    dim: usize,
}

impl<'a> Series<'a> {
    /// A view of `data` as samples of `dim` values each; `data.len()` must be a multiple of
    /// `dim`. Finiteness is checked when the series is used.
    pub fn new(data: &'a [f64], dim: usize) -> Result<Self, DtwError> {
        if dim == 0 {
            return Err(DtwError::ZeroDimension);
        }
        if !data.len().is_multiple_of(dim) {
            return Err(DtwError::Ragged {
                len: data.len(),
                dim,
            });
        }
        Ok(Self { data, dim })
    }
    /// A view of fixed-size points (e.g. `&[[x, y, z]]`).
    pub fn from_points<const D: usize>(points: &'a [[f64; D]]) -> Result<Self, DtwError> {
        Self::new(points.as_flattened(), D)
    }
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.data.len() / self.dim
    }
    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
    /// Dimension of a sample.
    pub fn dim(&self) -> usize {
        self.dim
    }
    /// The values, row-major.
    pub fn as_slice(&self) -> &'a [f64] {
        self.data
    }
    /// Sample `i`, if there is one.
    pub fn sample(&self, i: usize) -> Option<&'a [f64]> {
        self.data.get(i * self.dim..(i + 1) * self.dim)
    }
}

/// A distance with its warping path, owned.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Alignment {
    /// Sum of the local costs along the path.
    pub distance: f64,
    /// Pairs `(query index, reference index)` from the first matched pair to the last; each step
    /// advances one or both indices by one.
    pub path: Vec<(usize, usize)>,
}

/// A distance with its warping path, borrowed from the [`DtwWorkspace`] that computed it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignmentRef<'w> {
    /// Sum of the local costs along the path.
    pub distance: f64,
    /// Pairs `(query index, reference index)`, first to last.
    pub path: &'w [(usize, usize)],
}

impl AlignmentRef<'_> {
    /// An owned copy.
    pub fn to_alignment(&self) -> Alignment {
        Alignment {
            distance: self.distance,
            path: self.path.to_vec(),
        }
    }
}

/// Buffers reused between DTW calls, so that repeated calls do not allocate.
#[derive(Debug, Clone, Default)]
pub struct DtwWorkspace {
    /// Accumulated costs of the row above the current strip; column `j` at index `j + L`, `L`
    /// the strip height of the kernel.
    prev: Vec<f64>,
    /// Accumulated costs of the strip's last row, same layout.
    next: Vec<f64>,
    /// The reference, one column per dimension, time reversed and padded (see `fill_columns`).
    cols: Vec<f64>,
    /// The strip's query samples, dimension-major: `lanes[dd·L + k]`.
    lanes: Vec<f64>,
    /// Directions, strip after strip, step after step, in the kernel's [`Layout`].
    dirs: Vec<u8>,
    /// For each strip: offset of its first code in `dirs` and its first step.
    strips: Vec<(usize, usize)>,
    /// Strip height and direction layout of the kernel that filled `dirs`.
    strip_rows: usize,
    layout: Layout,
    /// The last path, first pair first.
    path: Vec<(usize, usize)>,
    /// Run the portable kernel even where the AVX-512 one could (the tests compare the two).
    portable_only: bool,
}

/// How a kernel stores the directions of one step of a strip of `L` rows. Either way a lane has
/// an "up" bit, set when its vertical predecessor beat its diagonal one (`up < diag`), and a
/// "left" bit, set when its left predecessor beat both (`left < min(up, diag)`). The step taken
/// back is left if the left bit is set, else up if the up bit is, else diagonal: ties go to the
/// diagonal, then to the vertical step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
enum Layout {
    /// `L` bytes, byte `k` for lane `k`: bit 0 its up bit, bit 1 its left bit (the portable
    /// kernel: what it can produce cheaply without vector masks).
    #[default]
    Bytes,
    /// `L / 4` bytes, a little-endian integer: bit `k` is lane `k`'s up bit, bit `L + k` its
    /// left bit (the AVX-512 kernel, straight from its compare masks): two bits a cell.
    Packed,
}

impl Layout {
    fn step_bytes(self, rows: usize) -> usize {
        match self {
            Layout::Bytes => rows,
            Layout::Packed => rows / 4,
        }
    }
    /// The (up, left) bits of lane `k` of a step stored as `bytes`.
    fn bits(self, bytes: &[u8], rows: usize, k: usize) -> Option<(bool, bool)> {
        match self {
            Layout::Bytes => bytes.get(k).map(|&b| (b & 1 != 0, b & 2 != 0)),
            Layout::Packed => {
                let code = (bytes.iter().rev()).fold(0u64, |code, &b| code << 8 | u64::from(b));
                Some(((code >> k) & 1 != 0, (code >> (rows + k)) & 1 != 0))
            }
        }
    }
}

/// Steps a kernel collects on the stack before appending their codes to `dirs` in one go.
const BATCH: usize = 64;
/// Strip height of the portable kernel (what fits the 16 SSE registers of baseline x86-64).
const PORTABLE_LANES: usize = 8;

/// The geometry of one problem, checked.
#[derive(Debug, Clone, Copy)]
struct Problem<'a> {
    a: &'a [f64],
    n: usize,
    m: usize,
    d: usize,
    /// Effective band radius (`NO_BAND` for none).
    w: usize,
    open_begin: bool,
    open_end: bool,
}

impl Problem<'_> {
    /// Admissible reference columns of query row `i` (inclusive).
    fn band(&self, i: usize) -> (usize, usize) {
        (
            i.saturating_sub(self.w),
            (i.saturating_add(self.w)).min(self.m - 1),
        )
    }
    /// First and last step of the strip starting at row `i` with `rows` rows.
    fn steps(&self, i: usize, rows: usize) -> (usize, usize) {
        let (lo, _) = self.band(i);
        let (_, hi) = self.band(i + rows - 1);
        (lo, hi + rows - 1)
    }
}

fn check<'a>(a: Series<'a>, b: Series<'_>, options: &DtwOptions) -> Result<Problem<'a>, DtwError> {
    if a.dim != b.dim {
        return Err(DtwError::DimensionMismatch {
            query: a.dim,
            reference: b.dim,
        });
    }
    for (s, which) in [(&a, Which::Query), (&b, Which::Reference)] {
        if s.is_empty() {
            return Err(DtwError::Empty(which));
        }
        if let Some(pos) = s.data.iter().position(|v| !v.is_finite()) {
            return Err(DtwError::NonFinite {
                which,
                sample: pos / s.dim,
            });
        }
    }
    let (n, m) = (a.len(), b.len());
    let w = match options.band {
        Some(r) => r.max(n.abs_diff(m)).min(NO_BAND),
        None => NO_BAND,
    };
    Ok(Problem {
        a: a.data,
        n,
        m,
        d: a.dim,
        w,
        open_begin: options.open_begin,
        open_end: options.open_end,
    })
}

impl DtwWorkspace {
    /// An empty workspace; buffers grow on first use.
    pub fn new() -> Self {
        Self::default()
    }

    /// The DTW distance of `query` to `reference` (see the [module docs](self) for the
    /// recurrence). Memory: two rows of the reference's length.
    pub fn distance(
        &mut self,
        query: Series<'_>,
        reference: Series<'_>,
        options: &DtwOptions,
    ) -> Result<f64, DtwError> {
        let p = check(query, reference, options)?;
        let backend = Backend::select(self.portable_only);
        let (distance, _) = self.run(&p, reference.data, options.cost, false, backend);
        Ok(distance)
    }

    /// The DTW distance of `query` to `reference` and the warping path, borrowed from this
    /// workspace until its next use. Memory: two bits per cell in the band, plus the path.
    pub fn align(
        &mut self,
        query: Series<'_>,
        reference: Series<'_>,
        options: &DtwOptions,
    ) -> Result<AlignmentRef<'_>, DtwError> {
        let p = check(query, reference, options)?;
        let backend = Backend::select(self.portable_only);
        let bytes = self.plan_directions(&p, backend.lanes(), backend.layout())?;
        let (distance, j_end) = self.run(&p, reference.data, options.cost, true, backend);
        if self.dirs.len() != bytes {
            return Err(DtwError::Internal {
                i: p.n - 1,
                j: j_end,
            });
        }
        self.backtrack(&p, j_end)?;
        Ok(AlignmentRef {
            distance,
            path: &self.path,
        })
    }

    /// Lay out the directions of every strip of `rows` rows and reserve room for them; fails
    /// before computing anything if they cannot be allocated. Returns their size in bytes.
    fn plan_directions(
        &mut self,
        p: &Problem<'_>,
        rows: usize,
        layout: Layout,
    ) -> Result<usize, DtwError> {
        let step_bytes = layout.step_bytes(rows);
        self.strips.clear();
        (self.strip_rows, self.layout) = (rows, layout);
        let mut total: Option<usize> = Some(0);
        let mut i = 0;
        while i < p.n {
            let (s0, s1) = p.steps(i, rows.min(p.n - i));
            let Some(t) = total else { break };
            self.strips.push((t, s0));
            total = (s1 - s0 + 1)
                .checked_mul(step_bytes)
                .and_then(|b| t.checked_add(b));
            i += rows;
        }
        let too_large = DtwError::TooLarge {
            n: p.n,
            m: p.m,
            bytes: total.unwrap_or(usize::MAX),
        };
        let Some(total) = total else {
            return Err(too_large);
        };
        // The kernel appends the codes: no zeroing, and no reallocation on reuse.
        self.dirs.clear();
        self.dirs.try_reserve_exact(total).map_err(|_| too_large)?;
        Ok(total)
    }

    /// Fill the accumulated-cost rows; returns the distance and the end column. With `path`,
    /// appends every strip's direction codes to `dirs` (reserved by `plan_directions`).
    fn run(
        &mut self,
        p: &Problem<'_>,
        b: &[f64],
        cost: LocalCost,
        path: bool,
        backend: Backend,
    ) -> (f64, usize) {
        // Monomorphised kernels: the dimension as a constant for the usual 1–3, the cost and the
        // direction recording as type-level switches.
        macro_rules! go {
            ($dc:literal) => {
                match (cost, path) {
                    (LocalCost::SquaredEuclidean, false) => {
                        self.run_kernel::<false, false, $dc>(p, b, backend)
                    }
                    (LocalCost::SquaredEuclidean, true) => {
                        self.run_kernel::<false, true, $dc>(p, b, backend)
                    }
                    (LocalCost::Euclidean, false) => {
                        self.run_kernel::<true, false, $dc>(p, b, backend)
                    }
                    (LocalCost::Euclidean, true) => {
                        self.run_kernel::<true, true, $dc>(p, b, backend)
                    }
                }
            };
        }
        match p.d {
            1 => go!(1),
            2 => go!(2),
            3 => go!(3),
            _ => go!(0),
        }
    }

    fn run_kernel<const EUCLID: bool, const PATH: bool, const D: usize>(
        &mut self,
        p: &Problem<'_>,
        b: &[f64],
        backend: Backend,
    ) -> (f64, usize) {
        match backend {
            Backend::Portable => {
                self.run_with::<PORTABLE_LANES>(p, b, portable::strip::<EUCLID, PATH, D>)
            }
            #[cfg(target_arch = "x86_64")]
            Backend::Avx512 => self.run_with::<{ avx512::LANES }>(p, b, |strip, dirs| {
                // SAFETY: `Backend::select` returns `Avx512` only when `simd::level()` found
                // AVX-512F (with `is_x86_feature_detected!`), the one feature the kernel enables.
                unsafe { avx512::strip::<EUCLID, PATH, D>(strip, dirs) }
            }),
        }
    }

    /// The strip loop around a kernel sweeping `L` rows at once.
    fn run_with<const L: usize>(
        &mut self,
        p: &Problem<'_>,
        b: &[f64],
        mut kernel: impl FnMut(&mut Strip<'_, L>, &mut Vec<u8>),
    ) -> (f64, usize) {
        let (n, m, d) = (p.n, p.m, p.d);
        let row_len = m + 2 * L;
        let col_len = m + 2 * (L - 1);
        fill_columns(&mut self.cols, b, m, d, L);
        for row in [&mut self.prev, &mut self.next] {
            row.clear();
            row.resize(row_len, INF);
        }
        // The virtual row −1: D(−1, −1) = 0 (closed begin), or D(−1, j) = 0 for all j (open).
        let virtual_end = if p.open_begin { L + m } else { L };
        for v in self.prev.iter_mut().take(virtual_end).skip(L - 1) {
            *v = 0.0;
        }
        self.lanes.clear();
        self.lanes.resize(d * L, 0.0);

        let mut i = 0;
        while i < n {
            let rows = L.min(n - i);
            // Query samples of the strip, dimension-major; rows past the end repeat the last one
            // (their lanes are masked).
            for k in 0..L {
                let r = (i + k).min(n - 1);
                let src = p.a.get(r * d..(r + 1) * d).unwrap_or(&[]);
                for (dd, &v) in src.iter().enumerate() {
                    if let Some(slot) = self.lanes.get_mut(dd * L + k) {
                        *slot = v;
                    }
                }
            }
            // Admissible steps of each lane: lane k is inside the band and the matrix for
            // lo[k] ≤ s ≤ hi[k]; lanes past the last row never are.
            let mut lo = [usize::MAX; L];
            let mut hi = [0usize; L];
            for k in 0..rows {
                let (l, h) = p.band(i + k);
                lo[k] = l + k;
                hi[k] = h + k;
            }
            let (s0, s1) = p.steps(i, rows);
            let mut strip = Strip {
                prev: &self.prev,
                next: &mut self.next,
                cols: &self.cols,
                col_len,
                a: &self.lanes,
                d,
                m,
                last: rows - 1,
                lo,
                hi,
                s0,
                s1,
                // Steps at which every lane is admissible (half-open), swept without masks.
                interior: (rows == L && lo[L - 1] <= hi[0]).then(|| (lo[L - 1], hi[0] + 1)),
                // Lane 0's diagonal at the first step is column s0 − 1 of the row above.
                diag0: self.prev.get(s0 + L - 1).copied().unwrap_or(INF),
            };
            kernel(&mut strip, &mut self.dirs);

            core::mem::swap(&mut self.prev, &mut self.next);
            if i == 0 {
                // `next` now holds the virtual row: forget it, so that columns the next strips
                // do not write read as inadmissible.
                self.next.fill(INF);
            }
            i += L;
        }

        // `prev` holds row n − 1, valid inside its band.
        let (lo, hi) = p.band(n - 1);
        if p.open_end {
            let row = self.prev.get(lo + L..hi + L + 1).unwrap_or(&[]);
            let mut best = (INF, hi);
            for (j, &v) in (lo..).zip(row) {
                if v < best.0 {
                    best = (v, j);
                }
            }
            best
        } else {
            (self.prev.get(m - 1 + L).copied().unwrap_or(INF), m - 1)
        }
    }

    /// Follow the directions back from `(n − 1, j_end)` into `self.path`.
    fn backtrack(&mut self, p: &Problem<'_>, j_end: usize) -> Result<(), DtwError> {
        self.path.clear();
        let (rows, layout) = (self.strip_rows.max(1), self.layout);
        let step_bytes = layout.step_bytes(rows);
        let (mut i, mut j) = (p.n - 1, j_end);
        loop {
            self.path.push((i, j));
            if i == 0 && (p.open_begin || j == 0) {
                break;
            }
            let k = i % rows;
            let (up, left) = self
                .strips
                .get(i / rows)
                .and_then(|&(base, s0)| {
                    let at = base + (j + k).checked_sub(s0)? * step_bytes;
                    layout.bits(self.dirs.get(at..at + step_bytes)?, rows, k)
                })
                .ok_or(DtwError::Internal { i, j })?;
            match (left, up) {
                (true, _) if j > 0 => j -= 1,
                (false, true) if i > 0 => i -= 1,
                (false, false) if i > 0 && j > 0 => {
                    i -= 1;
                    j -= 1;
                }
                _ => return Err(DtwError::Internal { i, j }),
            }
        }
        self.path.reverse();
        Ok(())
    }
}

/// Lay out the reference for a kernel of `L` lanes: one column of `col_len = m + 2(L − 1)`
/// values per dimension, time reversed and padded with `L − 1` zeros at each end, so that
/// `col[u] = b[m − 1 − (u − (L − 1))]`. Lane `k` at step `s` needs `b[s − k]`, which is
/// `col[m + L − 2 − s + k]`: the lanes of one step read `L` consecutive values.
fn fill_columns(cols: &mut Vec<f64>, b: &[f64], m: usize, d: usize, lanes: usize) {
    let col_len = m + 2 * (lanes - 1);
    cols.clear();
    cols.resize(d * col_len, 0.0);
    for (dd, col) in cols.chunks_exact_mut(col_len).enumerate() {
        let body = col.iter_mut().skip(lanes - 1).take(m);
        for (slot, sample) in body.zip(b.chunks_exact(d).rev()) {
            *slot = sample.get(dd).copied().unwrap_or(0.0);
        }
    }
}

/// Which kernel sweeps the strips. Both compute bit-identical costs, distances and paths.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Backend {
    /// Plain Rust over `[f64; 8]` arrays, for every target.
    Portable,
    /// `std::arch` AVX-512F intrinsics, strips of 16 rows in two 8-lane registers.
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Backend {
    /// AVX-512 where [`simd::level`](crate::simd::level) allows it, else portable.
    fn select(portable_only: bool) -> Self {
        #[cfg(target_arch = "x86_64")]
        if !portable_only && crate::simd::level() == crate::simd::Level::Avx512 {
            return Backend::Avx512;
        }
        let _ = portable_only;
        Backend::Portable
    }
    /// How it stores directions.
    fn layout(self) -> Layout {
        match self {
            Backend::Portable => Layout::Bytes,
            #[cfg(target_arch = "x86_64")]
            Backend::Avx512 => Layout::Packed,
        }
    }
    /// Strip height.
    fn lanes(self) -> usize {
        match self {
            Backend::Portable => PORTABLE_LANES,
            #[cfg(target_arch = "x86_64")]
            Backend::Avx512 => avx512::LANES,
        }
    }
}

/// One strip of `L` rows, as a kernel sees it.
struct Strip<'a, const L: usize> {
    /// Accumulated costs of the row above; column `j` at index `j + L`.
    prev: &'a [f64],
    /// Where the strip's last row goes, same layout.
    next: &'a mut [f64],
    /// The reference columns, `col_len` values per dimension (see [`fill_columns`]).
    cols: &'a [f64],
    col_len: usize,
    /// The strip's query samples, dimension-major: `a[dd·L + k]`.
    a: &'a [f64],
    d: usize,
    m: usize,
    /// Lane of the strip's last row (its results go to `next`).
    last: usize,
    /// Lane `k` is admissible at the steps `lo[k] ..= hi[k]`.
    lo: [usize; L],
    hi: [usize; L],
    /// First and last step.
    s0: usize,
    s1: usize,
    /// Steps at which every lane is admissible (half-open), swept without masks.
    interior: Option<(usize, usize)>,
    /// Lane 0's diagonal neighbour at the first step.
    diag0: f64,
}

impl<const L: usize> Strip<'_, L> {
    /// The sub-slices steps `s..end` read and write: the row above at columns `s..end`, the
    /// last row's cells they write, and for each dimension `dd < D` (the others repeat the
    /// first) the reference values, whose `L`-windows taken from the back are the steps'.
    #[inline(always)]
    fn batch<const D: usize>(
        &mut self,
        s: usize,
        end: usize,
    ) -> (&[f64], &mut [f64], [&[f64]; MAX_FIXED_D]) {
        // Step t reads reference columns u0 .. u0 + L with u0 = m + L − 2 − t.
        let u_lo = self.m + L - 1 - end;
        let len = end - s + L - 1;
        let regions = core::array::from_fn(|dd| {
            let at = if dd < D { dd } else { 0 } * self.col_len + u_lo;
            self.cols.get(at..at + len).unwrap_or(&[])
        });
        let prev = self.prev.get(s + L..end + L).unwrap_or(&[]);
        let last = self.last;
        let next = self
            .next
            .get_mut(s + L - last..end + L - last)
            .unwrap_or(&mut []);
        (prev, next, regions)
    }
}

/// The kernel in plain Rust: what runs where AVX-512 does not, and the reference the AVX-512 kernel
/// is tested against.
mod portable {
    use super::{Strip, BATCH, INF, MAX_FIXED_D, PORTABLE_LANES as L};

    /// The lanes' state between steps.
    struct State {
        /// Each lane's result at the previous step (the left neighbour of its next cell).
        out: [f64; L],
        /// The upper neighbour each lane used at the previous step (its next diagonal).
        up_prev: [f64; L],
    }

    /// Sweep a whole strip: the few steps at its ends where some lane is outside the band or
    /// the matrix with masks, the others without.
    pub(super) fn strip<const EUCLID: bool, const PATH: bool, const D: usize>(
        st: &mut Strip<'_, L>,
        dirs: &mut Vec<u8>,
    ) {
        let mut state = State {
            out: [INF; L],
            up_prev: [INF; L],
        };
        state.up_prev[0] = st.diag0;
        let mut fixed_a = [[0.0; L]; MAX_FIXED_D];
        for (fa, chunk) in fixed_a.iter_mut().zip(st.a.chunks_exact(L)) {
            fa.copy_from_slice(chunk);
        }
        let (s0, s1) = (st.s0, st.s1);
        match st.interior {
            Some((a, b)) => {
                sweep::<EUCLID, PATH, true, D>(st, &fixed_a, &mut state, s0, a, dirs);
                sweep::<EUCLID, PATH, false, D>(st, &fixed_a, &mut state, a, b, dirs);
                sweep::<EUCLID, PATH, true, D>(st, &fixed_a, &mut state, b, s1 + 1, dirs);
            }
            None => sweep::<EUCLID, PATH, true, D>(st, &fixed_a, &mut state, s0, s1 + 1, dirs),
        }
    }

    /// Steps `sa..sb`. `MASKED` applies the band and the matrix edges lane by lane; without it
    /// every lane must be admissible at every step.
    #[inline(always)]
    fn sweep<const EUCLID: bool, const PATH: bool, const MASKED: bool, const D: usize>(
        st: &mut Strip<'_, L>,
        fixed_a: &[[f64; L]; MAX_FIXED_D],
        state: &mut State,
        sa: usize,
        sb: usize,
        dirs: &mut Vec<u8>,
    ) {
        let (lo, hi, last_lane) = (st.lo, st.hi, st.last);
        let (a, d, m, col_len) = (st.a, st.d, st.m, st.col_len);
        let cols = st.cols;
        let mut buf = [[0u8; L]; BATCH];
        let mut s = sa;
        while s < sb {
            let end = sb.min(s + BATCH);
            let count = end - s;
            let (prev, next, [r0, r1, r2]) = st.batch::<D>(s, end);
            let slots = buf.iter_mut().zip(s..end).zip(prev).zip(next);
            let windows = r0
                .windows(L)
                .rev()
                .zip(r1.windows(L).rev())
                .zip(r2.windows(L).rev());
            for ((((slot, t), &above), dst), ((x0, x1), x2)) in slots.zip(windows) {
                let mut c = [0.0f64; L];
                if D > 0 {
                    // Dimension known at compile time: the reference windows of this step.
                    for (dd, x) in [x0, x1, x2].into_iter().enumerate().take(D) {
                        if let (Some(x), Some(a)) = (x.first_chunk::<L>(), fixed_a.get(dd)) {
                            accumulate(&mut c, dd == 0, a, x);
                        }
                    }
                } else {
                    let u0 = m + L - 2 - t;
                    for dd in 0..d {
                        let x = cols.get(dd * col_len + u0..).and_then(|x| x.first_chunk());
                        let a = a.get(dd * L..).and_then(|a| a.first_chunk());
                        if let (Some(x), Some(a)) = (x, a) {
                            accumulate(&mut c, dd == 0, a, x);
                        }
                    }
                }
                if EUCLID {
                    for ck in &mut c {
                        *ck = ck.sqrt();
                    }
                }
                if MASKED {
                    for ((ck, &lo), &hi) in c.iter_mut().zip(&lo).zip(&hi) {
                        let admissible = lo <= t && t <= hi;
                        *ck = if admissible { *ck } else { INF };
                    }
                }
                recur::<PATH>(state, &c, above, slot);
                // The strip's last row: the last lane, unless the strip is the short last one
                // (which is swept masked throughout).
                *dst = if MASKED {
                    state.out.get(last_lane).copied().unwrap_or(INF)
                } else {
                    state.out[L - 1]
                };
            }
            if PATH {
                dirs.extend_from_slice(buf.get(..count).unwrap_or(&[]).as_flattened());
            }
            s = end;
        }
    }

    /// `c += (a − x)²` lane by lane (`c = (a − x)²` for the first dimension).
    #[inline(always)]
    fn accumulate(c: &mut [f64; L], first: bool, a: &[f64; L], x: &[f64; L]) {
        for k in 0..L {
            let diff = a[k] - x[k];
            c[k] = if first {
                diff * diff
            } else {
                c[k] + diff * diff
            };
        }
    }

    /// The recurrence of one step from its cells' local costs `c` and the row above's value at
    /// its column; with `PATH`, writes the step's directions to `dir`, one byte a lane (see
    /// [`Layout::Bytes`](super::Layout::Bytes)).
    #[inline(always)]
    fn recur<const PATH: bool>(state: &mut State, c: &[f64; L], above: f64, dir: &mut [u8; L]) {
        let mut up = [0.0f64; L];
        up[0] = above;
        up[1..].copy_from_slice(&state.out[..L - 1]);
        for k in 0..L {
            let diag = state.up_prev[k];
            let left = state.out[k];
            let from_up = up[k] < diag;
            let vertical = if from_up { up[k] } else { diag };
            let from_left = left < vertical;
            let best = if from_left { left } else { vertical };
            state.out[k] = c[k] + best;
            if PATH {
                dir[k] = from_up as u8 | (from_left as u8) << 1;
            }
        }
        state.up_prev = up;
    }
}

/// The kernel with AVX-512F intrinsics: a strip's 16 lanes are two registers of 8 `f64`. It gives
/// the same bits as [`portable`]: the local costs and the sums are the same operations in the same
/// order (no fused multiply-add); `vminpd(x, y)` is exactly `if x < y { x } else { y }`, and the
/// minimum of three values is the same value in any order (no NaN, no −0); the directions come
/// from the same strict comparisons.
///
/// The intrinsics are stable since Rust 1.89, as is the `avx512f` target feature that
/// [`simd`](crate::simd) already enables, so this crate needs 1.89 whatever `rust-version` says.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::incompatible_msrv)]
mod avx512 {
    use super::{Strip, BATCH, INF, MAX_FIXED_D};
    use core::arch::x86_64::*;

    /// Rows of a strip: two registers of 8 lanes.
    pub(super) const LANES: usize = super::LANES;
    const _: () = assert!(LANES == 16);

    /// The lanes' state between steps: lanes 0–7 in `[0]`, 8–15 in `[1]`.
    struct State {
        /// Each lane's result at the previous step.
        out: [__m512d; 2],
        /// The upper neighbour each lane used at the previous step.
        up_prev: [__m512d; 2],
    }

    /// What stays fixed during a strip.
    struct Consts {
        /// The query samples for a dimension known at compile time.
        fixed_a: [[__m512d; 2]; MAX_FIXED_D],
        /// Per-lane admissible steps.
        lo: [__m512i; 2],
        hi: [__m512i; 2],
        /// Index of the strip's last lane, for `vpermt2pd`.
        last: __m512i,
    }

    /// Eight values from `v[at..]`; +∞ past the end (never happens: the callers' buffers are
    /// padded, and an infinite cost would only make a cell inadmissible).
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn load8(v: &[f64], at: usize) -> __m512d {
        match v.get(at..).and_then(|w| w.first_chunk::<8>()) {
            Some(w) => _mm512_set_pd(w[7], w[6], w[5], w[4], w[3], w[2], w[1], w[0]),
            None => _mm512_set1_pd(INF),
        }
    }

    /// Sixteen consecutive values as two registers (+∞ if `w` is short, as in [`load8`]).
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn load16(w: &[f64]) -> [__m512d; 2] {
        match w.first_chunk::<LANES>() {
            Some(w) => [
                _mm512_set_pd(w[7], w[6], w[5], w[4], w[3], w[2], w[1], w[0]),
                _mm512_set_pd(w[15], w[14], w[13], w[12], w[11], w[10], w[9], w[8]),
            ],
            None => [_mm512_set1_pd(INF); 2],
        }
    }

    /// Eight step bounds as unsigned 64-bit lanes.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn bounds(v: &[usize; LANES], half: usize) -> __m512i {
        let g = |k: usize| v.get(8 * half + k).map_or(u64::MAX, |&x| x as u64) as i64;
        _mm512_set_epi64(g(7), g(6), g(5), g(4), g(3), g(2), g(1), g(0))
    }

    /// Sweep a whole strip, as [`portable::strip`](super::portable) does.
    ///
    /// Only call it on a CPU with AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(super) fn strip<const EUCLID: bool, const PATH: bool, const D: usize>(
        st: &mut Strip<'_, LANES>,
        dirs: &mut Vec<u8>,
    ) {
        let inf = _mm512_set1_pd(INF);
        let mut state = State {
            out: [inf; 2],
            // Lane 0's diagonal at the first step, +∞ for the others.
            up_prev: [_mm512_mask_blend_pd(1, inf, _mm512_set1_pd(st.diag0)), inf],
        };
        let k = Consts {
            fixed_a: core::array::from_fn(|dd| {
                [load8(st.a, dd * LANES), load8(st.a, dd * LANES + 8)]
            }),
            lo: [bounds(&st.lo, 0), bounds(&st.lo, 1)],
            hi: [bounds(&st.hi, 0), bounds(&st.hi, 1)],
            last: _mm512_set1_epi64(st.last as i64),
        };
        let (s0, s1) = (st.s0, st.s1);
        match st.interior {
            Some((a, b)) => {
                sweep::<EUCLID, PATH, true, D>(st, &k, &mut state, s0, a, dirs);
                sweep::<EUCLID, PATH, false, D>(st, &k, &mut state, a, b, dirs);
                sweep::<EUCLID, PATH, true, D>(st, &k, &mut state, b, s1 + 1, dirs);
            }
            None => sweep::<EUCLID, PATH, true, D>(st, &k, &mut state, s0, s1 + 1, dirs),
        }
    }

    /// Steps `sa..sb`, in batches whose inputs are sliced once (no bounds checks in the loop for
    /// the dimensions known at compile time).
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn sweep<const EUCLID: bool, const PATH: bool, const MASKED: bool, const D: usize>(
        st: &mut Strip<'_, LANES>,
        k: &Consts,
        state: &mut State,
        sa: usize,
        sb: usize,
        dirs: &mut Vec<u8>,
    ) {
        let (a, d, m, col_len) = (st.a, st.d, st.m, st.col_len);
        let cols = st.cols;
        let zero = [_mm512_setzero_pd(); 2];
        let mut buf = [[0u8; LANES / 4]; BATCH];
        let mut s = sa;
        while s < sb {
            let end = sb.min(s + BATCH);
            let count = end - s;
            let (prev, next, [r0, r1, r2]) = st.batch::<D>(s, end);
            let slots = buf.iter_mut().zip(s..end).zip(prev).zip(next);
            let windows = (r0.windows(LANES).rev())
                .zip(r1.windows(LANES).rev())
                .zip(r2.windows(LANES).rev());
            for ((((slot, t), &above), dst), ((x0, x1), x2)) in slots.zip(windows) {
                let mut c = zero;
                if D > 0 {
                    // Dimension known at compile time: the reference windows of this step.
                    c = accumulate(true, c, k.fixed_a[0], load16(x0));
                    if D > 1 {
                        c = accumulate(false, c, k.fixed_a[1], load16(x1));
                    }
                    if D > 2 {
                        c = accumulate(false, c, k.fixed_a[2], load16(x2));
                    }
                } else {
                    let u0 = m + LANES - 2 - t;
                    for dd in 0..d {
                        let a = [load8(a, dd * LANES), load8(a, dd * LANES + 8)];
                        let x = load16(cols.get(dd * col_len + u0..).unwrap_or(&[]));
                        c = accumulate(dd == 0, c, a, x);
                    }
                }
                let (code, last) = recur::<EUCLID, PATH, MASKED>(k, state, c, above, t);
                if PATH {
                    *slot = code.to_le_bytes();
                }
                *dst = last;
            }
            if PATH {
                dirs.extend_from_slice(buf.get(..count).unwrap_or(&[]).as_flattened());
            }
            s = end;
        }
    }

    /// `c + (a − x)²` lane by lane, or `(a − x)²` alone for the first dimension.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn accumulate(
        first: bool,
        [c0, c1]: [__m512d; 2],
        [a0, a1]: [__m512d; 2],
        [x0, x1]: [__m512d; 2],
    ) -> [__m512d; 2] {
        let (d0, d1) = (_mm512_sub_pd(a0, x0), _mm512_sub_pd(a1, x1));
        let (q0, q1) = (_mm512_mul_pd(d0, d0), _mm512_mul_pd(d1, d1));
        if first {
            [q0, q1]
        } else {
            [_mm512_add_pd(c0, q0), _mm512_add_pd(c1, q1)]
        }
    }

    /// The recurrence of one step from its cells' squared distances `c` and the row above's
    /// value at its column; returns the step's directions and the last lane's result.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn recur<const EUCLID: bool, const PATH: bool, const MASKED: bool>(
        k: &Consts,
        state: &mut State,
        [mut c0, mut c1]: [__m512d; 2],
        above: f64,
        t: usize,
    ) -> (u32, f64) {
        let inf = _mm512_set1_pd(INF);
        let [out0, out1] = state.out;
        let [upp0, upp1] = state.up_prev;
        if EUCLID {
            (c0, c1) = (_mm512_sqrt_pd(c0), _mm512_sqrt_pd(c1));
        }
        if MASKED {
            let tv = _mm512_set1_epi64(t as i64);
            let in0 = _mm512_cmple_epu64_mask(k.lo[0], tv) & _mm512_cmple_epu64_mask(tv, k.hi[0]);
            let in1 = _mm512_cmple_epu64_mask(k.lo[1], tv) & _mm512_cmple_epu64_mask(tv, k.hi[1]);
            c0 = _mm512_mask_blend_pd(in0, inf, c0);
            c1 = _mm512_mask_blend_pd(in1, inf, c1);
        }
        // Upper neighbours: lane 0 reads the row above, lane k the result of lane k − 1.
        let above = _mm512_set1_pd(above);
        let up0 = _mm512_castsi512_pd(_mm512_alignr_epi64::<7>(
            _mm512_castpd_si512(out0),
            _mm512_castpd_si512(above),
        ));
        let up1 = _mm512_castsi512_pd(_mm512_alignr_epi64::<7>(
            _mm512_castpd_si512(out1),
            _mm512_castpd_si512(out0),
        ));
        // best = min(up, diag, left): the same value in any order (no NaN, no −0).
        let (best0, best1, code) = if PATH {
            // With the directions, ties resolved as in `portable`: `up < diag`, then
            // `left < min(up, diag)`, both strict.
            let v0 = _mm512_min_pd(up0, upp0);
            let v1 = _mm512_min_pd(up1, upp1);
            let fu0 = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(up0, upp0);
            let fu1 = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(up1, upp1);
            let fl0 = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(out0, v0);
            let fl1 = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(out1, v1);
            let code =
                u32::from(fu0) | u32::from(fu1) << 8 | u32::from(fl0) << 16 | u32::from(fl1) << 24;
            (_mm512_min_pd(out0, v0), _mm512_min_pd(out1, v1), code)
        } else {
            // Without them, min(diag, left) first, in parallel with the lane shift that makes
            // `up`: the chain from one step's results to the next is one `vminpd` shorter.
            let best0 = _mm512_min_pd(_mm512_min_pd(upp0, out0), up0);
            let best1 = _mm512_min_pd(_mm512_min_pd(upp1, out1), up1);
            (best0, best1, 0)
        };
        let out0 = _mm512_add_pd(c0, best0);
        let out1 = _mm512_add_pd(c1, best1);
        state.out = [out0, out1];
        state.up_prev = [up0, up1];
        let last = _mm512_cvtsd_f64(_mm512_permutex2var_pd(out0, k.last, out1));
        (code, last)
    }
}

/// The DTW distance of `query` to `reference` with a fresh workspace; see
/// [`DtwWorkspace::distance`].
pub fn dtw_distance(
    query: Series<'_>,
    reference: Series<'_>,
    options: &DtwOptions,
) -> Result<f64, DtwError> {
    DtwWorkspace::new().distance(query, reference, options)
}

/// The DTW distance and warping path of `query` to `reference` with a fresh workspace; see
/// [`DtwWorkspace::align`].
pub fn dtw(
    query: Series<'_>,
    reference: Series<'_>,
    options: &DtwOptions,
) -> Result<Alignment, DtwError> {
    let mut ws = DtwWorkspace::new();
    let al = ws.align(query, reference, options)?;
    Ok(al.to_alignment())
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn cost(a: &Series<'_>, b: &Series<'_>, i: usize, j: usize, c: LocalCost) -> f64 {
        let sq: f64 = a
            .sample(i)
            .unwrap()
            .iter()
            .zip(b.sample(j).unwrap())
            .map(|(x, y)| (x - y) * (x - y))
            .sum();
        match c {
            LocalCost::SquaredEuclidean => sq,
            LocalCost::Euclidean => sq.sqrt(),
        }
    }

    fn band_radius(n: usize, m: usize, o: &DtwOptions) -> usize {
        o.band.map_or(usize::MAX, |r| r.max(n.abs_diff(m)))
    }

    /// The minimum over every monotone, continuous path, enumerated one by one.
    fn brute_force(a: &Series<'_>, b: &Series<'_>, o: &DtwOptions) -> f64 {
        struct Walk<'x> {
            a: &'x Series<'x>,
            b: &'x Series<'x>,
            o: &'x DtwOptions,
            w: usize,
            best: f64,
        }
        impl Walk<'_> {
            fn walk(&mut self, i: usize, j: usize, acc: f64) {
                let (n, m) = (self.a.len(), self.b.len());
                if i >= n || j >= m || i.abs_diff(j) > self.w {
                    return;
                }
                let acc = acc + cost(self.a, self.b, i, j, self.o.cost);
                if i == n - 1 && (self.o.open_end || j == m - 1) && acc < self.best {
                    self.best = acc;
                }
                self.walk(i + 1, j + 1, acc);
                self.walk(i + 1, j, acc);
                self.walk(i, j + 1, acc);
            }
        }
        let (n, m) = (a.len(), b.len());
        let mut walk = Walk {
            a,
            b,
            o,
            w: band_radius(n, m, o),
            best: f64::INFINITY,
        };
        let starts = if o.open_begin { m } else { 1 };
        for j0 in 0..starts {
            walk.walk(0, j0, 0.0);
        }
        walk.best
    }

    /// The textbook full-matrix recurrence, row by row.
    fn naive(a: &Series<'_>, b: &Series<'_>, o: &DtwOptions) -> f64 {
        let (n, m) = (a.len(), b.len());
        let w = band_radius(n, m, o);
        let mut dm = vec![vec![f64::INFINITY; m]; n];
        for i in 0..n {
            for j in 0..m {
                if i.abs_diff(j) > w {
                    continue;
                }
                let c = cost(a, b, i, j, o.cost);
                let mut best = f64::INFINITY;
                if i == 0 && (o.open_begin || j == 0) {
                    best = 0.0;
                }
                if i > 0 && j > 0 {
                    best = best.min(dm[i - 1][j - 1]);
                }
                if i > 0 {
                    best = best.min(dm[i - 1][j]);
                }
                if j > 0 {
                    best = best.min(dm[i][j - 1]);
                }
                dm[i][j] = c + best;
            }
        }
        if o.open_end {
            dm[n - 1].iter().copied().fold(f64::INFINITY, f64::min)
        } else {
            dm[n - 1][m - 1]
        }
    }

    /// The path is continuous and monotone, starts and ends where the options allow, stays in
    /// the band, and its cost is the distance.
    fn assert_valid_path(a: &Series<'_>, b: &Series<'_>, o: &DtwOptions, al: &AlignmentRef<'_>) {
        let (n, m) = (a.len(), b.len());
        let w = band_radius(n, m, o);
        let p = al.path;
        let (&(i0, j0), &(i1, j1)) = (p.first().unwrap(), p.last().unwrap());
        assert_eq!(i0, 0);
        assert!(
            o.open_begin || j0 == 0,
            "closed begin must start at (0, 0): {p:?}"
        );
        assert_eq!(i1, n - 1);
        assert!(
            o.open_end || j1 == m - 1,
            "closed end must end at (n-1, m-1): {p:?}"
        );
        for s in p.windows(2) {
            let (di, dj) = (s[1].0 - s[0].0, s[1].1 - s[0].1);
            assert!(
                matches!((di, dj), (1, 1) | (1, 0) | (0, 1)),
                "bad step {s:?}"
            );
        }
        assert!(
            p.iter().all(|&(i, j)| i.abs_diff(j) <= w),
            "path leaves the band"
        );
        let along: f64 = p.iter().map(|&(i, j)| cost(a, b, i, j, o.cost)).sum();
        assert!(
            (along - al.distance).abs() <= 1e-9 * (1.0 + along),
            "{along} vs {}",
            al.distance
        );
    }

    fn options() -> impl Strategy<Value = DtwOptions> {
        (
            prop_oneof![
                Just(LocalCost::SquaredEuclidean),
                Just(LocalCost::Euclidean)
            ],
            prop_oneof![Just(None), (0usize..5).prop_map(Some)],
            any::<bool>(),
            any::<bool>(),
        )
            .prop_map(|(cost, band, open_begin, open_end)| DtwOptions {
                cost,
                band,
                open_begin,
                open_end,
            })
    }

    fn pair(max_len: usize) -> impl Strategy<Value = (usize, Vec<f64>, Vec<f64>)> {
        (1usize..=5, 1..=max_len, 1..=max_len).prop_flat_map(|(d, n, m)| {
            (
                Just(d),
                prop::collection::vec(-2.0f64..2.0, n * d),
                prop::collection::vec(-2.0f64..2.0, m * d),
            )
        })
    }

    /// The full-matrix recurrence with the kernel's tie rules (`up` must beat `diag` strictly,
    /// `left` must beat both strictly; the first minimal column for an open end), and its
    /// backtrack: the path the module must return, bit for bit.
    fn reference_alignment(
        a: &Series<'_>,
        b: &Series<'_>,
        o: &DtwOptions,
    ) -> (f64, Vec<(usize, usize)>) {
        let (n, m) = (a.len(), b.len());
        let w = band_radius(n, m, o);
        let mut dm = vec![vec![f64::INFINITY; m]; n];
        let mut dir = vec![vec![(false, false); m]; n];
        // Row −1: D(−1, −1) = 0, and D(−1, j) = 0 for every j with an open begin.
        let virtual_row = |j: Option<usize>| match j {
            None => 0.0,
            Some(_) if o.open_begin => 0.0,
            Some(_) => f64::INFINITY,
        };
        for i in 0..n {
            for j in 0..m {
                if i.abs_diff(j) > w {
                    continue;
                }
                let mut sq = 0.0;
                for (x, y) in a.sample(i).unwrap().iter().zip(b.sample(j).unwrap()) {
                    sq += (x - y) * (x - y);
                }
                let c = match o.cost {
                    LocalCost::SquaredEuclidean => sq,
                    LocalCost::Euclidean => sq.sqrt(),
                };
                let (up, diag) = if i == 0 {
                    (virtual_row(Some(j)), virtual_row(j.checked_sub(1)))
                } else {
                    let diag = j.checked_sub(1).map_or(f64::INFINITY, |jj| dm[i - 1][jj]);
                    (dm[i - 1][j], diag)
                };
                let left = j.checked_sub(1).map_or(f64::INFINITY, |jj| dm[i][jj]);
                let from_up = up < diag;
                let vertical = if from_up { up } else { diag };
                let from_left = left < vertical;
                dm[i][j] = c + if from_left { left } else { vertical };
                dir[i][j] = (from_up, from_left);
            }
        }
        let (lo, hi) = (
            (n - 1).saturating_sub(w),
            (n - 1).saturating_add(w).min(m - 1),
        );
        let j_end = if o.open_end {
            let mut best = (f64::INFINITY, hi);
            for j in lo..=hi {
                if dm[n - 1][j] < best.0 {
                    best = (dm[n - 1][j], j);
                }
            }
            best.1
        } else {
            m - 1
        };
        let mut path = vec![];
        let (mut i, mut j) = (n - 1, j_end);
        loop {
            path.push((i, j));
            if i == 0 && (o.open_begin || j == 0) {
                break;
            }
            match dir[i][j] {
                (_, true) => j -= 1,
                (true, false) => i -= 1,
                (false, false) => {
                    i -= 1;
                    j -= 1;
                }
            }
        }
        path.reverse();
        (dm[n - 1][j_end], path)
    }

    /// Workspaces for every kernel this machine can run: the portable one, and the AVX-512 one
    /// where the CPU has it (otherwise both are portable).
    fn every_kernel() -> [DtwWorkspace; 2] {
        [
            DtwWorkspace::new(),
            DtwWorkspace {
                portable_only: true,
                ..DtwWorkspace::default()
            },
        ]
    }

    /// Series of small integers: many exactly equal costs, so ties decide the path.
    fn integer_pair(max_len: usize) -> impl Strategy<Value = (usize, Vec<f64>, Vec<f64>)> {
        (1usize..=4, 1..=max_len, 1..=max_len).prop_flat_map(|(d, n, m)| {
            (
                Just(d),
                prop::collection::vec((-2i32..=2).prop_map(f64::from), n * d),
                prop::collection::vec((-2i32..=2).prop_map(f64::from), m * d),
            )
        })
    }

    fn assert_same_as_reference(
        (d, a, b): (usize, Vec<f64>, Vec<f64>),
        o: DtwOptions,
    ) -> Result<(), TestCaseError> {
        let (a, b) = (Series::new(&a, d).unwrap(), Series::new(&b, d).unwrap());
        let (dist, path) = reference_alignment(&a, &b, &o);
        for mut ws in every_kernel() {
            let al = ws.align(a, b, &o).unwrap();
            prop_assert_eq!(al.distance.to_bits(), dist.to_bits());
            prop_assert_eq!(al.path, path.as_slice());
            prop_assert_eq!(ws.distance(a, b, &o).unwrap().to_bits(), dist.to_bits());
        }
        Ok(())
    }

    proptest! {
        #[test]
        fn distance_and_path_match_exhaustive_enumeration_on_small_series(
            (d, a, b) in pair(6), o in options()
        ) {
            let (a, b) = (Series::new(&a, d).unwrap(), Series::new(&b, d).unwrap());
            let expected = brute_force(&a, &b, &o);
            let mut ws = DtwWorkspace::new();
            let dist = ws.distance(a, b, &o).unwrap();
            prop_assert!((dist - expected).abs() <= 1e-9 * (1.0 + expected), "{dist} vs {expected}");
            let al = ws.align(a, b, &o).unwrap();
            prop_assert!((al.distance - expected).abs() <= 1e-9 * (1.0 + expected));
            assert_valid_path(&a, &b, &o, &al);
        }

        #[test]
        fn strips_and_band_edges_agree_with_the_full_matrix_recurrence(
            (d, a, b) in pair(45), o in options(), wide in 0usize..20
        ) {
            let o = DtwOptions { band: o.band.map(|r| r + wide), ..o };
            let (a, b) = (Series::new(&a, d).unwrap(), Series::new(&b, d).unwrap());
            let expected = naive(&a, &b, &o);
            let mut ws = DtwWorkspace::new();
            let dist = ws.distance(a, b, &o).unwrap();
            prop_assert!((dist - expected).abs() <= 1e-9 * (1.0 + expected), "{dist} vs {expected}");
            let al = ws.align(a, b, &o).unwrap();
            prop_assert!((al.distance - expected).abs() <= 1e-9 * (1.0 + expected));
            assert_valid_path(&a, &b, &o, &al);
        }

        #[test]
        fn paths_equal_the_reference_recurrence_exactly_with_many_ties(
            pair in integer_pair(70), o in options(), wide in 0usize..40
        ) {
            let o = DtwOptions { band: o.band.map(|r| r + wide), ..o };
            assert_same_as_reference(pair, o)?;
        }

        #[test]
        fn paths_equal_the_reference_recurrence_exactly_on_real_valued_series(
            pair in pair(70), o in options(), wide in 0usize..40
        ) {
            let o = DtwOptions { band: o.band.map(|r| r + wide), ..o };
            assert_same_as_reference(pair, o)?;
        }
    }

    /// A deterministic, non-repeating 3-D curve (distinct samples, so zero-cost paths are unique).
    fn curve(n: usize) -> Vec<f64> {
        (0..n)
            .flat_map(|i| {
                let t = i as f64 * 0.37;
                [t.sin() + 0.01 * t, (1.3 * t).cos(), 0.05 * t]
            })
            .collect()
    }

    #[test]
    fn both_kernels_give_the_reference_path_on_long_series_with_ties() {
        // A curve against a time-warped copy, both rounded to a coarse grid: long strips (many
        // batches of steps), band edges, and many equal costs.
        let grid = |v: Vec<f64>| v.into_iter().map(|x| (x * 4.0).round()).collect::<Vec<_>>();
        let a = grid(curve(300));
        let b = grid(
            (0..280)
                .flat_map(|i| {
                    let t = (i as f64 + 8.0 * (i as f64 * 0.02).sin()) * 0.37 * 300.0 / 280.0;
                    [t.sin() + 0.01 * t, (1.3 * t).cos(), 0.05 * t]
                })
                .collect(),
        );
        for cost in [LocalCost::SquaredEuclidean, LocalCost::Euclidean] {
            for band in [None, Some(25)] {
                for (open_begin, open_end) in
                    [(false, false), (true, false), (false, true), (true, true)]
                {
                    let o = DtwOptions {
                        cost,
                        band,
                        open_begin,
                        open_end,
                    };
                    assert_same_as_reference((3, a.clone(), b.clone()), o).unwrap();
                    assert_same_as_reference((3, b.clone(), a.clone()), o).unwrap();
                }
            }
        }
    }

    #[test]
    fn identical_series_align_on_the_diagonal_at_zero_cost() {
        let a = curve(100);
        let s = Series::new(&a, 3).unwrap();
        let mut ws = DtwWorkspace::new();
        let al = ws.align(s, s, &DtwOptions::default()).unwrap();
        assert_eq!(al.distance, 0.0);
        let diag: Vec<_> = (0..100).map(|i| (i, i)).collect();
        assert_eq!(al.path, diag.as_slice());
    }

    #[test]
    fn a_series_against_its_twice_stretched_copy_maps_each_sample_to_its_two_copies() {
        let a = curve(37);
        let b: Vec<f64> = a
            .chunks(3)
            .flat_map(|p| [p, p])
            .flatten()
            .copied()
            .collect();
        let (sa, sb) = (Series::new(&a, 3).unwrap(), Series::new(&b, 3).unwrap());
        let mut ws = DtwWorkspace::new();
        let al = ws.align(sa, sb, &DtwOptions::default()).unwrap();
        assert_eq!(al.distance, 0.0);
        let expected: Vec<_> = (0..37).flat_map(|i| [(i, 2 * i), (i, 2 * i + 1)]).collect();
        assert_eq!(al.path, expected.as_slice());
        // And the other way round: both copies map to the one sample.
        let al = ws.align(sb, sa, &DtwOptions::default()).unwrap();
        let expected: Vec<_> = (0..37).flat_map(|i| [(2 * i, i), (2 * i + 1, i)]).collect();
        assert_eq!(al.path, expected.as_slice());
    }

    #[test]
    fn a_zero_band_on_equal_lengths_forces_the_diagonal_and_sums_its_costs() {
        let a = curve(50);
        let b: Vec<f64> = curve(53)[9..].to_vec(); // 50 samples, shifted by 3
        let (sa, sb) = (Series::new(&a, 3).unwrap(), Series::new(&b, 3).unwrap());
        let o = DtwOptions::default().with_band(0);
        let mut ws = DtwWorkspace::new();
        let diag_sum: f64 = (0..50).map(|i| cost(&sa, &sb, i, i, o.cost)).sum();
        let al = ws.align(sa, sb, &o).unwrap();
        assert!((al.distance - diag_sum).abs() < 1e-12);
        assert!(al.path.iter().all(|&(i, j)| i == j));
        // The band constrains: without it the shift is absorbed and the distance is smaller.
        let free = ws.distance(sa, sb, &DtwOptions::default()).unwrap();
        assert!(free < diag_sum);
        // A radius at least the shift finds the same as no band here.
        let banded = ws
            .distance(sa, sb, &DtwOptions::default().with_band(10))
            .unwrap();
        assert!(banded <= diag_sum && banded >= free);
    }

    #[test]
    fn a_band_narrower_than_the_length_difference_is_widened_so_a_path_exists() {
        let a = curve(20);
        let b = curve(45);
        let (sa, sb) = (Series::new(&a, 3).unwrap(), Series::new(&b, 3).unwrap());
        let o = DtwOptions::default().with_band(0);
        let mut ws = DtwWorkspace::new();
        let al = ws.align(sa, sb, &o).unwrap();
        assert!(al.distance.is_finite());
        assert_valid_path(&sa, &sb, &o, &al);
    }

    #[test]
    fn open_end_matches_a_prefix_take_and_stops_where_it_stopped() {
        let r = curve(120);
        let q = r[..3 * 70].to_vec();
        let (sq, sr) = (Series::new(&q, 3).unwrap(), Series::new(&r, 3).unwrap());
        let mut ws = DtwWorkspace::new();
        let o = DtwOptions {
            open_end: true,
            ..DtwOptions::default()
        };
        let al = ws.align(sq, sr, &o).unwrap();
        assert_eq!(al.distance, 0.0);
        assert_eq!(al.path.last(), Some(&(69, 69)));
        // Closed at the end the take must be stretched over the whole cycle: it costs.
        assert!(ws.distance(sq, sr, &DtwOptions::default()).unwrap() > 1.0);
    }

    #[test]
    fn open_begin_matches_a_take_that_starts_late_in_the_cycle() {
        let r = curve(120);
        let q = r[3 * 45..].to_vec();
        let (sq, sr) = (Series::new(&q, 3).unwrap(), Series::new(&r, 3).unwrap());
        let o = DtwOptions {
            open_begin: true,
            ..DtwOptions::default()
        };
        let mut ws = DtwWorkspace::new();
        let al = ws.align(sq, sr, &o).unwrap();
        assert_eq!(al.distance, 0.0);
        assert_eq!(al.path.first(), Some(&(0, 45)));
        assert_eq!(al.path.last(), Some(&(74, 119)));
    }

    #[test]
    fn subsequence_alignment_finds_a_middle_segment() {
        let r = curve(200);
        let q = r[3 * 60..3 * 130].to_vec();
        let (sq, sr) = (Series::new(&q, 3).unwrap(), Series::new(&r, 3).unwrap());
        let mut ws = DtwWorkspace::new();
        let al = ws.align(sq, sr, &DtwOptions::subsequence()).unwrap();
        assert_eq!(al.distance, 0.0);
        let expected: Vec<_> = (0..70).map(|i| (i, i + 60)).collect();
        assert_eq!(al.path, expected.as_slice());
    }

    #[test]
    fn euclidean_cost_of_a_constant_offset_is_the_offset_times_the_length() {
        // b = a + (3, 4, 0) everywhere: every local Euclidean cost is 5, the diagonal is optimal.
        let a = curve(30);
        let b: Vec<f64> = a
            .chunks(3)
            .flat_map(|p| [p[0] + 3.0, p[1] + 4.0, p[2]])
            .collect();
        let (sa, sb) = (Series::new(&a, 3).unwrap(), Series::new(&b, 3).unwrap());
        let o = DtwOptions::default()
            .with_cost(LocalCost::Euclidean)
            .with_band(0);
        let d = dtw_distance(sa, sb, &o).unwrap();
        assert!((d - 150.0).abs() < 1e-9, "{d}");
    }

    #[test]
    fn single_samples_and_single_rows_align() {
        let a = [1.0, 2.0];
        let b = [1.0, 2.0, 1.0, 2.5, 0.0, 2.0];
        let (sa, sb) = (Series::new(&a, 2).unwrap(), Series::new(&b, 2).unwrap());
        let al = dtw(sa, sb, &DtwOptions::default()).unwrap();
        assert_eq!(al.path, vec![(0, 0), (0, 1), (0, 2)]);
        assert!((al.distance - (0.25 + 1.0)).abs() < 1e-12);
        let al = dtw(sb, sa, &DtwOptions::subsequence()).unwrap();
        assert_eq!(al.path.len(), 3);
    }

    #[test]
    fn bad_inputs_are_errors_not_panics() {
        let a = [0.0; 6];
        assert_eq!(Series::new(&a, 0), Err(DtwError::ZeroDimension));
        assert_eq!(Series::new(&a, 4), Err(DtwError::Ragged { len: 6, dim: 4 }));
        let (s3, s2) = (Series::new(&a, 3).unwrap(), Series::new(&a, 2).unwrap());
        let o = DtwOptions::default();
        let mut ws = DtwWorkspace::new();
        assert_eq!(
            ws.distance(s3, s2, &o),
            Err(DtwError::DimensionMismatch {
                query: 3,
                reference: 2
            })
        );
        let empty = Series::new(&[], 3).unwrap();
        assert_eq!(
            ws.distance(empty, s3, &o),
            Err(DtwError::Empty(Which::Query))
        );
        assert_eq!(
            ws.align(s3, empty, &o).map(|_| ()),
            Err(DtwError::Empty(Which::Reference))
        );
        let nan = [0.0, 0.0, 0.0, 1.0, f64::NAN, 0.0];
        let sn = Series::new(&nan, 3).unwrap();
        assert_eq!(
            ws.distance(s3, sn, &o),
            Err(DtwError::NonFinite {
                which: Which::Reference,
                sample: 1
            })
        );
        // The workspace still works after errors.
        assert_eq!(ws.distance(s3, s3, &o), Ok(0.0));
    }

    #[test]
    fn repeated_alignments_of_the_same_size_reuse_the_workspace_buffers() {
        let a = curve(300);
        let b = curve(280);
        let (sa, sb) = (Series::new(&a, 3).unwrap(), Series::new(&b, 3).unwrap());
        let mut ws = DtwWorkspace::new();
        let first = ws
            .align(sa, sb, &DtwOptions::default())
            .unwrap()
            .to_alignment();
        let ptrs = |ws: &DtwWorkspace| {
            (
                ws.dirs.as_ptr(),
                ws.prev.as_ptr(),
                ws.next.as_ptr(),
                ws.cols.as_ptr(),
                ws.path.as_ptr(),
            )
        };
        let before = ptrs(&ws);
        let second = ws
            .align(sa, sb, &DtwOptions::default())
            .unwrap()
            .to_alignment();
        assert_eq!(first, second);
        let mut after = ptrs(&ws);
        // `prev` and `next` swap roles strip after strip; the set of buffers is what matters.
        if after.1 != before.1 {
            core::mem::swap(&mut after.1, &mut after.2);
        }
        assert_eq!(before, after);
    }
}
