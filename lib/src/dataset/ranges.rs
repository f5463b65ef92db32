//! Some ranges of another source's rows, each of whole light-grid rows, as
//! a dataset of its own: the light rows kept, in order, and nothing
//! copied. A sample of a correction layer's blocks seen as a dataset, so
//! that a model can be fitted to those rows alone (`pipeline::target`).

use super::{RowSource, Shape};
use crate::error::{Error, Result, Setting};

/// Rows `first .. first + count` of `inner` for each range, in order.
pub struct RowRanges<'a> {
    inner: &'a dyn RowSource,
    /// (first row in `inner`, rows, first row here), by first row here.
    ranges: Vec<(usize, usize, usize)>,
    shape: Shape,
}

impl<'a> RowRanges<'a> {
    /// The ranges `(first, count)` of `inner`'s rows, each of whole rows
    /// of its light grid, increasing and apart.
    pub fn new(inner: &'a dyn RowSource, ranges: &[(usize, usize)]) -> Result<Self> {
        let full = inner.shape();
        let w = full.w as usize;
        let bad = |reason: String| Error::Option {
            option: Setting::Caller("row ranges"),
            reason,
        };
        let mut out = Vec::with_capacity(ranges.len());
        let (mut here, mut end) = (0usize, 0usize);
        for &(first, count) in ranges {
            if !first.is_multiple_of(w) || !count.is_multiple_of(w) || count == 0 {
                return Err(bad(format!(
                    "rows {first}..{} are not whole rows of the {w}-wide light grid",
                    first + count
                )));
            }
            if first < end || first + count > full.rows() {
                return Err(bad(format!(
                    "rows {first}..{} overlap the last range or pass the {} rows of {}",
                    first + count,
                    full.rows(),
                    inner.name()
                )));
            }
            out.push((first, count, here));
            here += count;
            end = first + count;
        }
        if here == 0 {
            return Err(bad("no rows".into()));
        }
        let shape = Shape {
            h: (here / w) as u64,
            ..full
        };
        Ok(RowRanges {
            inner,
            ranges: out,
            shape,
        })
    }

    /// The range holding row `row` of this source.
    fn range_of(&self, row: usize) -> usize {
        self.ranges.partition_point(|r| r.2 <= row) - 1
    }

    /// Each piece of rows `first .. first + count` here, as (row in
    /// `inner`, rows, offset in rows from `first`); rows past the last
    /// range are left out.
    fn pieces(&self, first: usize, count: usize, mut each: impl FnMut(usize, usize, usize)) {
        let (mut row, end) = (first, first.saturating_add(count).min(self.shape.rows()));
        while row < end {
            let (start, len, at) = self.ranges[self.range_of(row)];
            let n = (at + len).min(end) - row;
            each(start + (row - at), n, row - first);
            row += n;
        }
    }
}

impl RowSource for RowRanges<'_> {
    fn shape(&self) -> Shape {
        self.shape
    }
    fn name(&self) -> String {
        format!(
            "{} ({} ranges of rows, {} rows)",
            self.inner.name(),
            self.ranges.len(),
            self.shape.rows()
        )
    }
    fn read_rows(&self, first: usize, out: &mut [f32]) -> Result<()> {
        let len = self.shape.row_len();
        let count = out.len() / len.max(1);
        if count * len != out.len() || first.saturating_add(count) > self.shape.rows() {
            return Err(Error::Mismatch {
                what: "rows read from a dataset of row ranges",
                left: format!("rows {first}.. ({} values)", out.len()),
                right: format!("{} rows of {len} values", self.shape.rows()),
            });
        }
        let mut result = Ok(());
        self.pieces(first, count, |row, n, at| {
            if result.is_ok() {
                result = self
                    .inner
                    .read_rows(row, &mut out[at * len..(at + n) * len]);
            }
        });
        result
    }
    fn will_need(&self, first: usize, count: usize) {
        self.pieces(first, count, |row, n, _| self.inner.will_need(row, n));
    }
    fn done_with(&self, first: usize, count: usize) {
        self.pieces(first, count, |row, n, _| self.inner.done_with(row, n));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::MemoryDataset;

    #[test]
    fn rows_are_the_ranges_in_order() {
        let shape = Shape::new(6, 2, 1, 1, 1);
        let data = MemoryDataset::new(shape, (0..12).map(|v| v as f32).collect()).unwrap();
        let view = RowRanges::new(&data, &[(2, 4), (10, 2)]).unwrap();
        assert_eq!(view.shape(), Shape::new(3, 2, 1, 1, 1));
        let mut out = vec![0.0f32; 6];
        view.read_rows(0, &mut out).unwrap();
        assert_eq!(out, [2.0, 3.0, 4.0, 5.0, 10.0, 11.0]);
        let mut two = vec![0.0f32; 2];
        view.read_rows(3, &mut two).unwrap();
        assert_eq!(two, [5.0, 10.0]);
        assert!(RowRanges::new(&data, &[(1, 2)]).is_err());
        assert!(RowRanges::new(&data, &[(4, 2), (2, 2)]).is_err());
        assert!(RowRanges::new(&data, &[(10, 4)]).is_err());
        // past the last row: refused (and a hint there, ignored)
        assert!(view.read_rows(5, &mut two).is_err());
        view.will_need(4, 10);
    }
}
