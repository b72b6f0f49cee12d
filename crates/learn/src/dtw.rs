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
//! accumulated costs. [`DtwWorkspace::align`] also keeps one direction byte per admissible cell
//! (`n·m` bytes without a band, 64 MB for 8 000 × 8 000, instead of the 512 MB of a full `f64`
//! cost matrix) and backtracks through it. A workspace keeps its buffers between calls: repeated
//! calls on series no longer than before do not allocate. The input series are never copied into
//! a matrix; the workspace keeps one transposed copy of the reference (`m·d` values) so that the
//! hot loop reads it with vector-friendly contiguous loads.
//!
//! # How it is fast
//!
//! `D(i, j)` depends on `D(i, j−1)`, so a row-by-row loop is one long chain of dependent
//! `min` + `add` (about eight cycles a cell). The kernel instead sweeps strips of [`LANES`] rows at
//! once along a staircase: at step `s`, lane `k` computes cell `(i+k, s−k)`, whose left neighbour is
//! its own previous result and whose upper and diagonal neighbours are the previous results of lane
//! `k−1`. The lanes are independent within a step, so the processor overlaps them. `min` is written
//! as a compare-and-select (inputs are checked finite, so no NaN handling is needed) and the band
//! and matrix edges are applied by masking only in the few steps where a lane is outside them.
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

/// Number of rows the kernel sweeps at once (a power of two).
pub const LANES: usize = 8;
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
        if data.len() % dim != 0 {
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
    /// Accumulated costs of the row above the current strip; column `j` at index `j + LANES`.
    prev: Vec<f64>,
    /// Accumulated costs of the strip's last row, same layout.
    next: Vec<f64>,
    /// The reference, one column per dimension, time reversed and padded (see `fill_columns`).
    cols: Vec<f64>,
    /// The strip's query samples, dimension-major: `lanes[dd·LANES + k]`.
    lanes: Vec<f64>,
    /// Directions, strip after strip, step after step, `LANES` bytes a step.
    dirs: Vec<u8>,
    /// For each strip: offset of its directions in `dirs` and its first step.
    strips: Vec<(usize, usize)>,
    /// The last path, first pair first.
    path: Vec<(usize, usize)>,
}

/// Direction bits of a cell: bit 0 set when the vertical predecessor beat the diagonal one, bit 1
/// set when the left predecessor beat both. The step taken back is left if bit 1 is set, else up
/// if bit 0 is set, else diagonal.
const UP_BIT: u8 = 1;
const LEFT_BIT: u8 = 2;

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
        let (distance, _) = self.run(&p, reference.data, options.cost, false);
        Ok(distance)
    }

    /// The DTW distance of `query` to `reference` and the warping path, borrowed from this
    /// workspace until its next use.
    pub fn align(
        &mut self,
        query: Series<'_>,
        reference: Series<'_>,
        options: &DtwOptions,
    ) -> Result<AlignmentRef<'_>, DtwError> {
        let p = check(query, reference, options)?;
        self.plan_directions(&p)?;
        let (distance, j_end) = self.run(&p, reference.data, options.cost, true);
        self.backtrack(&p, j_end)?;
        Ok(AlignmentRef {
            distance,
            path: &self.path,
        })
    }

    /// Lay out the direction storage of every strip; fails before computing anything if it
    /// cannot be allocated.
    fn plan_directions(&mut self, p: &Problem<'_>) -> Result<(), DtwError> {
        self.strips.clear();
        let mut total: usize = 0;
        let mut overflow = false;
        let mut i = 0;
        while i < p.n {
            let rows = LANES.min(p.n - i);
            let (s0, s1) = p.steps(i, rows);
            self.strips.push((total, s0));
            match (s1 - s0 + 1)
                .checked_mul(LANES)
                .and_then(|c| total.checked_add(c))
            {
                Some(t) => total = t,
                None => {
                    overflow = true;
                    total = usize::MAX;
                    break;
                }
            }
            i += LANES;
        }
        let too_large = DtwError::TooLarge {
            n: p.n,
            m: p.m,
            bytes: total,
        };
        if overflow {
            return Err(too_large);
        }
        if self.dirs.len() < total {
            self.dirs
                .try_reserve(total - self.dirs.len())
                .map_err(|_| too_large)?;
            self.dirs.resize(total, 0);
        }
        Ok(())
    }

    /// Fill the accumulated-cost rows; returns the distance and the end column.
    fn run(&mut self, p: &Problem<'_>, b: &[f64], cost: LocalCost, path: bool) -> (f64, usize) {
        // Dispatch to monomorphised kernels: the dimension as a constant for the usual 1–3, the
        // cost and the direction recording as type-level switches.
        macro_rules! go {
            ($dc:literal) => {
                match (cost, path) {
                    (LocalCost::SquaredEuclidean, false) => {
                        self.run_with::<false, false, $dc>(p, b)
                    }
                    (LocalCost::SquaredEuclidean, true) => self.run_with::<false, true, $dc>(p, b),
                    (LocalCost::Euclidean, false) => self.run_with::<true, false, $dc>(p, b),
                    (LocalCost::Euclidean, true) => self.run_with::<true, true, $dc>(p, b),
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

    #[inline(always)]
    fn run_with<const EUCLID: bool, const PATH: bool, const D: usize>(
        &mut self,
        p: &Problem<'_>,
        b: &[f64],
    ) -> (f64, usize) {
        let (n, m, d) = (p.n, p.m, p.d);
        let row_len = m + 2 * LANES;
        let col_len = m + 2 * (LANES - 1);
        fill_columns(&mut self.cols, b, m, d, col_len);
        for row in [&mut self.prev, &mut self.next] {
            row.clear();
            row.resize(row_len, INF);
        }
        // The virtual row −1: D(−1, −1) = 0 (closed begin), or D(−1, j) = 0 for all j (open).
        let virtual_end = if p.open_begin { LANES + m } else { LANES };
        for v in self.prev.iter_mut().take(virtual_end).skip(LANES - 1) {
            *v = 0.0;
        }
        self.lanes.clear();
        self.lanes.resize(d * LANES, 0.0);

        let mut i = 0;
        let mut strip = 0;
        while i < n {
            let rows = LANES.min(n - i);
            // Query samples of the strip, dimension-major; rows past the end repeat the last one
            // (their lanes are masked).
            for k in 0..LANES {
                let r = (i + k).min(n - 1);
                let src = p.a.get(r * d..(r + 1) * d).unwrap_or(&[]);
                for (dd, &v) in src.iter().enumerate() {
                    if let Some(slot) = self.lanes.get_mut(dd * LANES + k) {
                        *slot = v;
                    }
                }
            }
            // Admissible steps of each lane: lane k is inside the band and the matrix for
            // lo[k] ≤ s ≤ hi[k]; lanes past the last row never are.
            let mut lo = [usize::MAX; LANES];
            let mut hi = [0usize; LANES];
            for k in 0..rows {
                let (l, h) = p.band(i + k);
                lo[k] = l + k;
                hi[k] = h + k;
            }
            let (s0, s1) = p.steps(i, rows);
            // Steps at which every lane is admissible (half-open), swept without masks.
            let interior =
                (rows == LANES && lo[LANES - 1] <= hi[0]).then(|| (lo[LANES - 1], hi[0] + 1));
            let dirs: &mut [u8] = if PATH {
                let base = self.strips.get(strip).map_or(0, |&(base, _)| base);
                let len = (s1 - s0 + 1) * LANES;
                self.dirs.get_mut(base..base + len).unwrap_or(&mut [])
            } else {
                &mut []
            };
            let mut fixed_a = [[0.0; LANES]; MAX_FIXED_D];
            let mut fixed_cols: [&[f64]; MAX_FIXED_D] = [&[]; MAX_FIXED_D];
            for (dd, (fa, chunk)) in fixed_a
                .iter_mut()
                .zip(self.lanes.chunks_exact(LANES))
                .enumerate()
            {
                fa.copy_from_slice(chunk);
                if let Some(slot) = fixed_cols.get_mut(dd) {
                    *slot = self
                        .cols
                        .get(dd * col_len..(dd + 1) * col_len)
                        .unwrap_or(&[]);
                }
            }
            let mut k = Kernel::<EUCLID, PATH, D> {
                fixed_a,
                fixed_cols,
                prev: &self.prev,
                next: &mut self.next,
                cols: &self.cols,
                lanes: &self.lanes,
                dirs,
                d,
                m,
                col_len,
                s0,
                last: rows - 1,
                lo,
                hi,
                out: [INF; LANES],
                up_prev: [INF; LANES],
            };
            // Lane 0's diagonal at the first step is column s0 − 1 of the row above.
            k.up_prev[0] = k.prev.get(s0 + LANES - 1).copied().unwrap_or(INF);
            match interior {
                Some((a, b)) => {
                    k.sweep::<true>(s0, a);
                    k.sweep::<false>(a, b);
                    k.sweep::<true>(b, s1 + 1);
                }
                None => k.sweep::<true>(s0, s1 + 1),
            }

            core::mem::swap(&mut self.prev, &mut self.next);
            if strip == 0 {
                // `next` now holds the virtual row: forget it, so that columns the next strips
                // do not write read as inadmissible.
                self.next.fill(INF);
            }
            i += LANES;
            strip += 1;
        }

        // `prev` holds row n − 1, valid inside its band.
        let (lo, hi) = p.band(n - 1);
        if p.open_end {
            let row = self.prev.get(lo + LANES..hi + LANES + 1).unwrap_or(&[]);
            let mut best = (INF, hi);
            for (j, &v) in (lo..).zip(row) {
                if v < best.0 {
                    best = (v, j);
                }
            }
            best
        } else {
            (self.prev.get(m - 1 + LANES).copied().unwrap_or(INF), m - 1)
        }
    }

    /// Follow the directions back from `(n − 1, j_end)` into `self.path`.
    fn backtrack(&mut self, p: &Problem<'_>, j_end: usize) -> Result<(), DtwError> {
        self.path.clear();
        let (mut i, mut j) = (p.n - 1, j_end);
        loop {
            self.path.push((i, j));
            if i == 0 && (p.open_begin || j == 0) {
                break;
            }
            let dir = self
                .strips
                .get(i / LANES)
                .and_then(|&(base, s0)| {
                    let k = i % LANES;
                    let s = (j + k).checked_sub(s0)?;
                    self.dirs.get(base + s * LANES + k).copied()
                })
                .ok_or(DtwError::Internal { i, j })?;
            let (left, up) = (dir & LEFT_BIT != 0, dir & UP_BIT != 0);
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

/// Lay out the reference for the kernel: one column of `col_len = m + 2(LANES − 1)` values per
/// dimension, time reversed and padded with `LANES − 1` zeros at each end, so that
/// `col[u] = b[m − 1 − (u − (LANES − 1))]`. Lane `k` at step `s` needs `b[s − k]`, which is
/// `col[m + LANES − 2 − s + k]`: the lanes of one step read `LANES` consecutive values.
fn fill_columns(cols: &mut Vec<f64>, b: &[f64], m: usize, d: usize, col_len: usize) {
    cols.clear();
    cols.resize(d * col_len, 0.0);
    for (dd, col) in cols.chunks_exact_mut(col_len).enumerate() {
        let body = col.iter_mut().skip(LANES - 1).take(m);
        for (slot, sample) in body.zip(b.chunks_exact(d).rev()) {
            *slot = sample.get(dd).copied().unwrap_or(0.0);
        }
    }
}

/// The state of one strip sweep.
struct Kernel<'a, const EUCLID: bool, const PATH: bool, const D: usize> {
    /// The strip's query samples for a dimension `D ≤ MAX_FIXED_D` known at compile time.
    fixed_a: [[f64; LANES]; MAX_FIXED_D],
    /// The reference columns for a dimension known at compile time.
    fixed_cols: [&'a [f64]; MAX_FIXED_D],
    prev: &'a [f64],
    next: &'a mut [f64],
    cols: &'a [f64],
    lanes: &'a [f64],
    dirs: &'a mut [u8],
    d: usize,
    m: usize,
    col_len: usize,
    /// First step of the strip (the origin of `dirs`).
    s0: usize,
    /// Lane of the strip's last row (its results go to `next`).
    last: usize,
    lo: [usize; LANES],
    hi: [usize; LANES],
    /// Each lane's result at the previous step (the left neighbour of its next cell).
    out: [f64; LANES],
    /// The upper neighbour each lane used at the previous step (its next diagonal).
    up_prev: [f64; LANES],
}

impl<const EUCLID: bool, const PATH: bool, const D: usize> Kernel<'_, EUCLID, PATH, D> {
    /// Steps `sa..sb`. `MASKED` applies the band and the matrix edges lane by lane; without it
    /// every lane must be admissible at every step.
    #[inline(always)]
    fn sweep<const MASKED: bool>(&mut self, sa: usize, sb: usize) {
        if sa >= sb {
            return;
        }
        let count = sb - sa;
        // Row above: column s at index s + LANES. Output: column s − last at s − last + LANES.
        let ups = self
            .prev
            .get(sa + LANES..)
            .unwrap_or(&[])
            .iter()
            .take(count);
        let outs = self
            .next
            .get_mut(sa + LANES - self.last..)
            .unwrap_or(&mut [])
            .iter_mut();
        let mut dirs = self
            .dirs
            .get_mut((sa - self.s0) * LANES..)
            .unwrap_or(&mut [])
            .chunks_exact_mut(LANES);
        let d = self.d;
        let last = self.last & (LANES - 1);
        let mut out = self.out;
        let mut up_prev = self.up_prev;
        for ((s, &up0), dst) in (sa..sb).zip(ups).zip(outs) {
            // Local costs of the step's cells: lane k is (i + k, s − k).
            let u0 = self.m + LANES - 2 - s;
            let mut c = [0.0f64; LANES];
            if D > 0 {
                // Dimension known at compile time: unrolled, no per-dimension checks.
                for dd in 0..D.min(MAX_FIXED_D) {
                    let Some(Ok(w)) = self.fixed_cols[dd]
                        .get(u0..u0 + LANES)
                        .map(<&[f64; LANES]>::try_from)
                    else {
                        continue;
                    };
                    let a = &self.fixed_a[dd];
                    for k in 0..LANES {
                        let diff = a[k] - w[k];
                        c[k] += diff * diff;
                    }
                }
            }
            for (a_dd, col) in self
                .lanes
                .chunks_exact(LANES)
                .zip(self.cols.chunks_exact(self.col_len))
                .take(if D == 0 { d } else { 0 })
            {
                let (Some(w), Ok(a)) = (col.get(u0..u0 + LANES), <&[f64; LANES]>::try_from(a_dd))
                else {
                    continue;
                };
                let Ok(w) = <&[f64; LANES]>::try_from(w) else {
                    continue;
                };
                for k in 0..LANES {
                    let diff = a[k] - w[k];
                    c[k] += diff * diff;
                }
            }
            if EUCLID {
                for ck in &mut c {
                    *ck = ck.sqrt();
                }
            }
            if MASKED {
                for ((ck, &lo), &hi) in c.iter_mut().zip(&self.lo).zip(&self.hi) {
                    let admissible = lo <= s && s <= hi;
                    *ck = if admissible { *ck } else { INF };
                }
            }
            let mut up = [0.0f64; LANES];
            up[0] = up0;
            up[1..].copy_from_slice(&out[..LANES - 1]);
            let mut dir = [0u8; LANES];
            for k in 0..LANES {
                let diag = up_prev[k];
                let from_up = up[k] < diag;
                let vertical = if from_up { up[k] } else { diag };
                let from_left = out[k] < vertical;
                let best = if from_left { out[k] } else { vertical };
                out[k] = c[k] + best;
                dir[k] = from_up as u8 | ((from_left as u8) << 1);
            }
            up_prev = up;
            *dst = out[last];
            if PATH {
                if let Some(chunk) = dirs.next() {
                    chunk.copy_from_slice(&dir);
                }
            }
        }
        self.out = out;
        self.up_prev = up_prev;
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
