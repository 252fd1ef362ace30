//! Sparse matrices assembled from triplets with a fixed pattern: built once into compressed
//! sparse columns (the form clarabel takes), then refilled with new values every cycle in the same
//! order, so the solver's data can be overwritten in place.

use clarabel::algebra::CscMatrix;

/// Triplets `(row, col, value)` pushed in a fixed order. The first assembly fixes the pattern;
/// later assemblies must push the same `(row, col)` sequence (checked in debug builds).
#[derive(Debug, Clone, Default)]
pub struct Triplets {
    rows: Vec<usize>,
    cols: Vec<usize>,
    values: Vec<f64>,
}

impl Triplets {
    /// Empties the list, keeping its memory.
    pub fn clear(&mut self) {
        self.rows.clear();
        self.cols.clear();
        self.values.clear();
    }

    /// Adds `value` at `(row, col)`; duplicates are summed.
    pub fn push(&mut self, row: usize, col: usize, value: f64) {
        self.rows.push(row);
        self.cols.push(col);
        self.values.push(value);
    }

    /// Number of triplets.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }
}

/// The compressed pattern of a triplet list and where each triplet lands in it.
#[derive(Debug, Clone)]
pub struct Pattern {
    rows: usize,
    cols: usize,
    colptr: Vec<usize>,
    rowval: Vec<usize>,
    /// For triplet t, the index of its entry in the compressed values.
    slot_of_triplet: Vec<usize>,
    /// The triplets' (row, col) sequence, to check later assemblies against in debug builds.
    #[cfg(debug_assertions)]
    order: Vec<(usize, usize)>,
}

impl Pattern {
    /// Compresses the pattern of `t` for a `rows x cols` matrix. For clarabel's P the caller
    /// pushes upper-triangle entries only.
    pub fn new(t: &Triplets, rows: usize, cols: usize) -> Self {
        let mut keyed: Vec<(usize, usize, usize)> =
            (0..t.len()).map(|i| (t.cols[i], t.rows[i], i)).collect();
        keyed.sort_unstable();
        let mut colptr = vec![0usize; cols + 1];
        let mut rowval = Vec::with_capacity(keyed.len());
        let mut slot_of_triplet = vec![0usize; t.len()];
        let mut last: Option<(usize, usize)> = None;
        for &(c, r, i) in &keyed {
            debug_assert!(
                r < rows && c < cols,
                "triplet ({r}, {c}) outside {rows}x{cols}"
            );
            if last != Some((c, r)) {
                rowval.push(r);
                colptr[c + 1] += 1;
                last = Some((c, r));
            }
            slot_of_triplet[i] = rowval.len() - 1;
        }
        for c in 0..cols {
            colptr[c + 1] += colptr[c];
        }
        Self {
            rows,
            cols,
            colptr,
            rowval,
            slot_of_triplet,
            #[cfg(debug_assertions)]
            order: (0..t.len()).map(|i| (t.rows[i], t.cols[i])).collect(),
        }
    }

    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.rowval.len()
    }

    /// The compressed values of `t`, which must follow this pattern's triplet order.
    pub fn values_into(&self, t: &Triplets, out: &mut Vec<f64>) {
        #[cfg(debug_assertions)]
        {
            let same = t.len() == self.order.len()
                && (0..t.len()).all(|i| (t.rows[i], t.cols[i]) == self.order[i]);
            assert!(same, "triplet pattern changed between assemblies");
        }
        out.clear();
        out.resize(self.nnz(), 0.0);
        for (i, &slot) in self.slot_of_triplet.iter().enumerate() {
            out[slot] += t.values[i];
        }
    }

    /// A clarabel matrix with this pattern and the values of `t`.
    pub fn matrix(&self, t: &Triplets) -> CscMatrix<f64> {
        let mut nzval = Vec::new();
        self.values_into(t, &mut nzval);
        CscMatrix::new(
            self.rows,
            self.cols,
            self.colptr.clone(),
            self.rowval.clone(),
            nzval,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn duplicates_sum_and_values_refill_in_place() {
        let mut t = Triplets::default();
        t.push(0, 0, 1.0);
        t.push(1, 0, 2.0);
        t.push(0, 1, 3.0);
        t.push(0, 0, 4.0);
        let p = Pattern::new(&t, 2, 2);
        let m = p.matrix(&t);
        assert_eq!(m.colptr, vec![0, 2, 3]);
        assert_eq!(m.rowval, vec![0, 1, 0]);
        assert_eq!(m.nzval, vec![5.0, 2.0, 3.0]);
        t.clear();
        t.push(0, 0, 10.0);
        t.push(1, 0, 20.0);
        t.push(0, 1, 30.0);
        t.push(0, 0, 0.0);
        let mut v = Vec::new();
        p.values_into(&t, &mut v);
        assert_eq!(v, vec![10.0, 20.0, 30.0]);
    }
}
