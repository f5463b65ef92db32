//! The rows a target run's sweep measures its candidates on: every row,
//! or one row drawn from each stratum of `stride` consecutive rows
//! (seeded: the same rows every run).
//!
//! A sweep's cost is its candidates' fits, one per row, T and P (128
//! candidates on the default grid: 160 µs a row on the 720 MB benchmark,
//! nine tenths of the sweep pass). A target run chooses among them by
//! their errors and sizes and then fits its choice exactly, so a sample
//! of rows serves it as well as every row: each candidate's squared error
//! is estimated as Σ (stratum rows × the drawn row's error), with a
//! standard error from the spread of the drawn rows' errors, and its size
//! from the file of runs of consecutive rows drawn the same way (see
//! [`super::Sweep::bytes`]). The data's
//! sums of squares and maximum, and every row's f, maximum and shift, are
//! still taken from every row.

/// Rows a sample draws when it is taken: enough that a candidate's
/// squared error is estimated to about 1% (the drawn rows' errors spread
/// with a coefficient of variation near 1 on the presets and captures).
pub const SAMPLE_ROWS: usize = 8192;

/// The fewest strides worth sampling at: below it every row is measured
/// (a sample of a quarter or more of the rows saves less than the
/// re-measurement of an ambiguous choice costs).
const MIN_STRIDE: usize = 4;

/// Which rows a sweep is asked to measure its candidates on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SampleRows {
    /// Every row (a sweep measuring exactly always does).
    #[default]
    Every,
    /// [`RowSample::auto`].
    Auto,
    /// One row of every so many.
    Stride(usize),
}

impl SampleRows {
    /// The sample of a dataset of `rows` rows.
    pub fn of(self, rows: usize) -> RowSample {
        match self {
            SampleRows::Every => RowSample::all(rows),
            SampleRows::Auto => RowSample::auto(rows),
            SampleRows::Stride(s) => RowSample::stratified(rows, s),
        }
    }
}

/// Which rows a sweep measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RowSample {
    rows: usize,
    stride: usize,
    /// Rows in each stratum of the size sample (one run drawn from each).
    run_stratum: usize,
}

/// Consecutive rows in each run of the size sample: a file's sections
/// compress by what neighbouring rows share (f32 coefficients of a smooth
/// material repeat: 1 byte a row where 28 are stored, T = 1, P = 0 on the
/// 720 MB veined benchmark), which rows drawn far apart do not show (a
/// file of single rows drawn every 8 was 4 times as large per row, of
/// runs of 32 rows 3.5–4 times, of runs of 1024 about twice).
pub const SIZE_RUN: usize = 1024;

/// The error sample's rows against the size sample's.
const SIZE_SHARE: usize = 2;

impl RowSample {
    /// Every one of `rows` rows.
    pub fn all(rows: usize) -> Self {
        RowSample {
            rows,
            stride: 1,
            run_stratum: rows.max(1),
        }
    }

    /// One row of every `stride` consecutive ones of `rows`, and for sizes
    /// runs of `SIZE_RUN` rows, half as many rows in all (at least one
    /// run).
    pub fn stratified(rows: usize, stride: usize) -> Self {
        let stride = stride.max(1);
        let runs = (rows.div_ceil(stride) / (SIZE_SHARE * SIZE_RUN)).max(1);
        RowSample {
            rows,
            stride,
            run_stratum: rows.div_ceil(runs).max(1),
        }
    }

    /// About [`SAMPLE_ROWS`] of `rows`, or every row where that is more
    /// than a quarter of them.
    pub fn auto(rows: usize) -> Self {
        match rows / SAMPLE_ROWS {
            stride if stride >= MIN_STRIDE => Self::stratified(rows, stride),
            _ => Self::all(rows),
        }
    }

    pub fn is_all(&self) -> bool {
        self.stride == 1
    }

    pub fn stride(&self) -> usize {
        self.stride
    }

    /// The rows the error sample draws.
    pub fn len(&self) -> usize {
        self.rows.div_ceil(self.stride)
    }

    pub fn is_empty(&self) -> bool {
        self.rows == 0
    }

    /// How many rows row `row` stands for in the error sample: its
    /// stratum's rows if it was drawn, else 0.
    pub fn weight(&self, row: usize) -> usize {
        if self.is_all() {
            return 1;
        }
        let stratum = row / self.stride;
        let first = stratum * self.stride;
        let len = self.stride.min(self.rows - first);
        match first + drawn(stratum, len, 0) == row {
            true => len,
            false => 0,
        }
    }

    /// Whether row `row` is in the size sample: runs of `SIZE_RUN` rows,
    /// one drawn from each of its strata.
    pub fn sized(&self, row: usize) -> bool {
        if self.is_all() {
            return true;
        }
        let stratum = row / self.run_stratum;
        let first = stratum * self.run_stratum;
        let len = self.run_stratum.min(self.rows - first);
        let start = first + drawn(stratum, len.div_ceil(SIZE_RUN), 1) * SIZE_RUN;
        (start..start + SIZE_RUN).contains(&row)
    }

    /// Whether row `row`'s candidates are fitted: in either sample.
    pub fn fitted(&self, row: usize) -> bool {
        self.weight(row) > 0 || self.sized(row)
    }
}

/// The one of `len` drawn from stratum `stratum` of sample `salt`: a
/// fixed hash of its index (splitmix64's finalizer), so the sample is the
/// same for any chunking, thread count or run.
fn drawn(stratum: usize, len: usize, salt: u64) -> usize {
    let mut z = (stratum as u64 ^ salt << 56).wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    (z % len as u64) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_stratum_draws_one_row_and_the_weights_cover_every_row() {
        for (rows, stride) in [(1000, 7), (65_536, 8), (10, 3), (5, 1), (9, 9), (8, 16)] {
            let s = RowSample::stratified(rows, stride);
            let weights: Vec<usize> = (0..rows).map(|r| s.weight(r)).collect();
            assert_eq!(weights.iter().sum::<usize>(), rows, "{rows} {stride}");
            let drawn = weights.iter().filter(|&&w| w > 0).count();
            assert_eq!(drawn, s.len(), "{rows} {stride}");
            for (j, stratum) in weights.chunks(stride).enumerate() {
                let w: Vec<usize> = stratum.iter().copied().filter(|&w| w > 0).collect();
                assert_eq!(w, vec![stratum.len()], "stratum {j} of {rows}/{stride}");
            }
        }
        // not every stratum draws its first row (the strata are not aliased
        // with a period of the grid)
        let s = RowSample::stratified(65_536, 8);
        let offsets: std::collections::BTreeSet<usize> = (0..65_536)
            .filter(|&r| s.weight(r) > 0)
            .map(|r| r % 8)
            .collect();
        assert_eq!(offsets.len(), 8);
        // the size sample: runs of SIZE_RUN rows, half the error sample's
        // rows, one run in each of its strata
        let sized: Vec<usize> = (0..65_536).filter(|&r| s.sized(r)).collect();
        assert_eq!(sized.len(), s.len() / 2);
        for run in sized.chunks(SIZE_RUN) {
            assert_eq!(run[0] % SIZE_RUN, 0);
            assert_eq!(run[SIZE_RUN - 1], run[0] + SIZE_RUN - 1);
        }
        let small = RowSample::stratified(1000, 7);
        let sized = (0..1000).filter(|&r| small.sized(r)).count();
        assert!((1..=SIZE_RUN).contains(&sized));
    }

    #[test]
    fn small_datasets_are_measured_on_every_row() {
        assert!(RowSample::auto(4096).is_all());
        assert!(RowSample::auto(4 * SAMPLE_ROWS - 1).is_all());
        assert_eq!(RowSample::auto(65_536).stride(), 8);
    }
}
