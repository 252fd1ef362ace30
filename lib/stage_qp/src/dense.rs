//! The small dense kernels of the Riccati recursion, in place and allocation-free: a Cholesky
//! factor of a leading block, its solves, and the symmetric update `Q - S'K`.

use nalgebra::{DMatrix, DVector};

/// Factors the leading `n x n` block of `m` as `L L'` in place (L in its lower triangle).
/// Returns `false` if the block is not positive definite.
pub(crate) fn cholesky_leading(m: &mut DMatrix<f64>, n: usize) -> bool {
    // Left-looking, by columns: column j is updated by the columns before it, then scaled.
    let ld = m.nrows();
    let a = m.as_mut_slice();
    for j in 0..n {
        let (done, rest) = a.split_at_mut(j * ld);
        let cj = &mut rest[..n];
        for k in 0..j {
            let ck = &done[k * ld..k * ld + n];
            let ljk = ck[j];
            for (x, l) in cj[j..].iter_mut().zip(&ck[j..]) {
                *x -= l * ljk;
            }
        }
        let d = cj[j];
        if d.is_nan() || d <= 0.0 {
            return false;
        }
        let d = d.sqrt();
        cj[j] = d;
        for x in &mut cj[j + 1..] {
            *x /= d;
        }
    }
    true
}

/// Solves `L L' x = b` in place, `L` the leading `n x n` lower triangle of `l`; `b` is a
/// contiguous slice of length `n`. Column-oriented: every inner loop runs down a column.
pub(crate) fn cholesky_solve(l: &DMatrix<f64>, n: usize, b: &mut [f64]) {
    let ld = l.nrows();
    let l = l.as_slice();
    let b = &mut b[..n];
    for k in 0..n {
        let col = &l[k * ld..k * ld + n];
        let bk = b[k] / col[k];
        b[k] = bk;
        for (bi, lik) in b[k + 1..].iter_mut().zip(&col[k + 1..]) {
            *bi -= lik * bk;
        }
    }
    for i in (0..n).rev() {
        let col = &l[i * ld..i * ld + n];
        let dot: f64 = col[i + 1..]
            .iter()
            .zip(&b[i + 1..])
            .map(|(a, x)| a * x)
            .sum();
        b[i] = (b[i] - dot) / col[i];
    }
}

/// `K = (L L')^{-1} S` with `S = m[0..nu, nu..nu+nx]` and `L` in `m`'s leading block.
pub(crate) fn gain(m: &DMatrix<f64>, nu: usize, nx: usize, k: &mut DMatrix<f64>) {
    for c in 0..nx {
        let dst = &mut k.as_mut_slice()[c * nu..(c + 1) * nu];
        for r in 0..nu {
            dst[r] = m[(r, nu + c)];
        }
        cholesky_solve(m, nu, dst);
    }
}

/// `P = Q - S' K`, with `Q = m[nu.., nu..]`, `S = m[0..nu, nu..]`; symmetric by construction.
pub(crate) fn schur(
    m: &DMatrix<f64>,
    nu: usize,
    nx: usize,
    k: &DMatrix<f64>,
    p: &mut DMatrix<f64>,
) {
    for j in 0..nx {
        let kj = &k.as_slice()[j * nu..(j + 1) * nu];
        for i in 0..=j {
            let si = &m.as_slice()[(nu + i) * m.nrows()..(nu + i) * m.nrows() + nu];
            let dot: f64 = si.iter().zip(kj).map(|(a, b)| a * b).sum();
            let v = m[(nu + i, nu + j)] - dot;
            p[(i, j)] = v;
            p[(j, i)] = v;
        }
    }
}

/// `y = K' u` for `K` (`nu x nx`): `y[j] = K[:, j] . u`.
pub(crate) fn gain_transpose_times(k: &DMatrix<f64>, u: &[f64], y: &mut [f64]) {
    let nu = k.nrows();
    for (j, yj) in y.iter_mut().enumerate() {
        let kj = &k.as_slice()[j * nu..(j + 1) * nu];
        *yj = kj.iter().zip(u).map(|(a, b)| a * b).sum();
    }
}

/// `y = K x` for `K` (`nu x nx`).
pub(crate) fn gain_times(k: &DMatrix<f64>, x: &[f64], y: &mut [f64]) {
    y.iter_mut().for_each(|v| *v = 0.0);
    let nu = k.nrows();
    for (j, &xj) in x.iter().enumerate() {
        let kj = &k.as_slice()[j * nu..(j + 1) * nu];
        for (yi, kij) in y.iter_mut().zip(kj) {
            *yi += kij * xj;
        }
    }
}

/// `y = P x + p` for a square `P`.
pub(crate) fn affine(p: &DMatrix<f64>, x: &[f64], offset: &DVector<f64>, y: &mut [f64]) {
    y.copy_from_slice(offset.as_slice());
    let n = p.nrows();
    for (j, &xj) in x.iter().enumerate() {
        let pj = &p.as_slice()[j * n..(j + 1) * n];
        for (yi, pij) in y.iter_mut().zip(pj) {
            *yi += pij * xj;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_leading_block_factor_solves_its_system() {
        // A 3x3 SPD block inside a 4x4 matrix.
        let mut m = DMatrix::from_row_slice(
            4,
            4,
            &[
                4.0, 1.0, 0.5, 9.0, //
                1.0, 3.0, 0.2, 9.0, //
                0.5, 0.2, 2.0, 9.0, //
                9.0, 9.0, 9.0, 9.0,
            ],
        );
        let a = m.view((0, 0), (3, 3)).into_owned();
        assert!(cholesky_leading(&mut m, 3));
        let mut b = [1.0, -2.0, 0.5];
        cholesky_solve(&m, 3, &mut b);
        let r = &a * DVector::from_column_slice(&b) - DVector::from_column_slice(&[1.0, -2.0, 0.5]);
        assert!(r.amax() < 1e-14, "{r}");
        let mut not_pd = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(!cholesky_leading(&mut not_pd, 2));
    }
}
