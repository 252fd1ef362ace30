//! The small dense kernels of the Riccati recursion, in place and allocation-free: a Cholesky
//! factor of a leading block, its solves, and a stage's gain and cost-to-go.

use nalgebra::DMatrix;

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

/// The gain and the cost-to-go of one stage, from `m` whose leading `nu x nu` block holds the
/// Cholesky factor `L` of the input block, `S = m[0..nu, nu..]` and `Q = m[nu.., nu..]`:
/// `P = Q - W'W` with `W = L^{-1} S`, and `K = L^{-T} W = (L L')^{-1} S`.
///
/// `kt` (`nx x nu`) receives `K'`: its column i is K's row i. Every inner loop is an axpy down
/// a contiguous column (S's rows are `m`'s columns below the input block, `m` being symmetric).
pub(crate) fn gain_and_cost_to_go(
    m: &DMatrix<f64>,
    nu: usize,
    nx: usize,
    kt: &mut DMatrix<f64>,
    p: &mut DMatrix<f64>,
) {
    let ld = m.nrows();
    let ms = m.as_slice();
    let l = |i: usize, k: usize| ms[k * ld + i];
    let kts = kt.as_mut_slice();
    // W's rows, by forward substitution: w_i = (s_i - sum_{k<i} L[i,k] w_k) / L[i,i].
    for i in 0..nu {
        let (done, rest) = kts.split_at_mut(i * nx);
        let wi = &mut rest[..nx];
        wi.copy_from_slice(&ms[i * ld + nu..i * ld + nu + nx]);
        for k in 0..i {
            axpy(-l(i, k), &done[k * nx..(k + 1) * nx], wi);
        }
        let d = 1.0 / l(i, i);
        wi.iter_mut().for_each(|x| *x *= d);
    }
    // P = Q - W'W, column by column; both triangles get the same products in the same order.
    let ps = p.as_mut_slice();
    for b in 0..nx {
        let pcol = &mut ps[b * nx..(b + 1) * nx];
        pcol.copy_from_slice(&ms[(nu + b) * ld + nu..(nu + b) * ld + nu + nx]);
        for i in 0..nu {
            let wi = &kts[i * nx..(i + 1) * nx];
            axpy(-wi[b], wi, pcol);
        }
    }
    // K's rows, by back substitution: k_i = (w_i - sum_{k>i} L[k,i] k_k) / L[i,i].
    for i in (0..nu).rev() {
        let (head, done) = kts.split_at_mut((i + 1) * nx);
        let ki = &mut head[i * nx..];
        for k in i + 1..nu {
            axpy(-l(k, i), &done[(k - i - 1) * nx..(k - i) * nx], ki);
        }
        let d = 1.0 / l(i, i);
        ki.iter_mut().for_each(|x| *x *= d);
    }
}

/// `y += a x`.
pub(crate) fn axpy(a: f64, x: &[f64], y: &mut [f64]) {
    for (y, x) in y.iter_mut().zip(x) {
        *y += a * x;
    }
}

/// `y = K' u` from `kt = K'` (`nx x nu`): a sum of `kt`'s columns.
pub(crate) fn gain_transpose_times(kt: &DMatrix<f64>, u: &[f64], y: &mut [f64]) {
    y.iter_mut().for_each(|v| *v = 0.0);
    let nx = kt.nrows();
    for (i, &ui) in u.iter().enumerate() {
        axpy(ui, &kt.as_slice()[i * nx..(i + 1) * nx], y);
    }
}

/// `y = K x` from `kt = K'`: `y[i]` is `kt`'s column i dotted with x.
pub(crate) fn gain_times(kt: &DMatrix<f64>, x: &[f64], y: &mut [f64]) {
    let nx = kt.nrows();
    for (i, yi) in y.iter_mut().enumerate() {
        let ki = &kt.as_slice()[i * nx..(i + 1) * nx];
        *yi = ki.iter().zip(x).map(|(a, b)| a * b).sum();
    }
}

/// `dst = src'` for `src` (`rows x cols`, column-major) into `dst` (`cols x rows`).
pub(crate) fn transpose(src: &[f64], rows: usize, cols: usize, dst: &mut [f64]) {
    let (src, dst) = (&src[..rows * cols], &mut dst[..rows * cols]);
    for (c, col) in src.chunks_exact(rows).enumerate() {
        for (r, &x) in col.iter().enumerate() {
            dst[r * cols + c] = x;
        }
    }
}

/// `y = P x + p` for a square `P`.
pub(crate) fn affine(p: &DMatrix<f64>, x: &[f64], offset: &[f64], y: &mut [f64]) {
    y.copy_from_slice(offset);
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
    use nalgebra::DVector;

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

    #[test]
    fn the_gain_and_cost_to_go_are_the_schur_complement() {
        // M = [R S; S' Q] with R 2x2, Q 3x3; K = R^{-1} S and P = Q - S' R^{-1} S.
        let m0 = DMatrix::from_row_slice(
            5,
            5,
            &[
                4.0, 1.0, 0.3, -0.2, 0.5, //
                1.0, 3.0, 0.1, 0.4, -0.6, //
                0.3, 0.1, 2.0, 0.2, 0.1, //
                -0.2, 0.4, 0.2, 3.0, 0.3, //
                0.5, -0.6, 0.1, 0.3, 2.5,
            ],
        );
        let r = m0.view((0, 0), (2, 2)).into_owned();
        let sm = m0.view((0, 2), (2, 3)).into_owned();
        let q = m0.view((2, 2), (3, 3)).into_owned();
        let k_want = r.clone().cholesky().unwrap().solve(&sm);
        let p_want = &q - sm.transpose() * &k_want;
        let mut m = m0.clone();
        assert!(cholesky_leading(&mut m, 2));
        let (mut kt, mut p) = (DMatrix::zeros(3, 2), DMatrix::zeros(3, 3));
        gain_and_cost_to_go(&m, 2, 3, &mut kt, &mut p);
        assert!((kt.transpose() - &k_want).amax() < 1e-14, "{kt} {k_want}");
        assert!((&p - &p_want).amax() < 1e-14, "{p} {p_want}");
        assert_eq!(p, p.transpose());
        let (x, mut u) = ([0.5, -1.0, 2.0], [0.0; 2]);
        gain_times(&kt, &x, &mut u);
        let u_want = &k_want * DVector::from_column_slice(&x);
        assert!((DVector::from_column_slice(&u) - u_want).amax() < 1e-14);
        let mut y = [0.0; 3];
        gain_transpose_times(&kt, &u, &mut y);
        let y_want = k_want.transpose() * DVector::from_column_slice(&u);
        assert!((DVector::from_column_slice(&y) - y_want).amax() < 1e-14);
        let mut not_pd = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(!cholesky_leading(&mut not_pd, 2));
    }
}
