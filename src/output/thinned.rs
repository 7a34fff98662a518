//! A bounded copy of a run's force record for what reads it after the run (the table on
//! stdout, the SVG plot): every row while the record is short, and for a long one every
//! `stride`-th row, the stride doubling each time the copy fills, so that the memory it
//! takes does not grow with the duration (the CSV streams every row to disk).

/// Rows kept at most (below this the copy is the whole record).
pub const MAX_ROWS: usize = 20_000;

/// See the module documentation; `T` is a row (the CSV's values by default).
#[derive(Debug, Clone)]
pub struct Thinned<T = Vec<f64>> {
    rows: Vec<T>,
    stride: u64,
    seen: u64,
    cap: usize,
}

impl<T> Default for Thinned<T> {
    fn default() -> Self {
        Thinned::with_cap(MAX_ROWS)
    }
}

impl<T> Thinned<T> {
    /// An empty copy holding at most `cap` rows (at least 2).
    pub fn with_cap(cap: usize) -> Self {
        Thinned {
            rows: Vec::new(),
            stride: 1,
            seen: 0,
            cap: cap.max(2),
        }
    }

    /// Offers the next row of the record.
    pub fn push(&mut self, row: T) {
        if self.seen.is_multiple_of(self.stride) {
            self.rows.push(row);
            if self.rows.len() >= self.cap {
                // Keep the rows at multiples of twice the stride: the even-indexed ones.
                let mut k = 0;
                self.rows.retain(|_| {
                    k += 1;
                    (k - 1) % 2 == 0
                });
                self.stride *= 2;
            }
        }
        self.seen += 1;
    }

    /// The rows kept, in order: rows `0, stride, 2 stride, ...` of the record.
    pub fn rows(&self) -> &[T] {
        &self.rows
    }

    /// Rows offered (the record's length).
    pub fn len(&self) -> u64 {
        self.seen
    }

    /// Whether no row was offered.
    pub fn is_empty(&self) -> bool {
        self.seen == 0
    }

    /// Every how many rows one is kept (1: all of them).
    pub fn stride(&self) -> u64 {
        self.stride
    }

    /// The rows kept.
    pub fn into_rows(self) -> Vec<T> {
        self.rows
    }
}

impl crate::run::RunObserver for Thinned {
    fn sample(&mut self, _sample: &crate::Sample, row: &[f64]) -> crate::Result<()> {
        self.push(row.to_vec());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_record_keeps_evenly_spaced_rows_within_its_cap() {
        let mut t: Thinned = Thinned::with_cap(8);
        for i in 0..5 {
            t.push(vec![i as f64]);
        }
        assert_eq!(t.stride(), 1);
        assert_eq!(t.rows().len(), 5, "short: the whole record");
        for i in 5..1000 {
            t.push(vec![i as f64]);
            assert!(t.rows().len() < 8);
        }
        assert_eq!(t.len(), 1000);
        let s = t.stride();
        assert!(s >= 128, "{s}");
        for (k, r) in t.rows().iter().enumerate() {
            assert_eq!(
                r[0],
                (k as u64 * s) as f64,
                "row {k} is record row {}",
                k as u64 * s
            );
        }
        // The last kept row is within one stride of the end.
        assert!(1000 - t.rows().last().unwrap()[0] as u64 <= s);
    }
}
