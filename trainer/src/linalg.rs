//! Dense `f32` products for the solvers, over the `gemm` crate.
//!
//! `gemm` was chosen by measurement (`../shared/notes/trainer-math.md`): with its AVX-512
//! kernels it ran the dense products of these problems several times faster than
//! `matrixmultiply` and on par with PyTorch. Every call here is single-threaded: the solvers
//! split their work into independent blocks over rayon, so that a result never depends on the
//! number of threads.
//!
//! The one place in the trainer allowed `unsafe`: `gemm` takes raw pointers and strides, and
//! every call checks the slices' lengths against the shapes before handing them over.
#![allow(unsafe_code)]

use gemm::{Parallelism, gemm};

/// `out = a · bᵀ`, with `a` a row-major `rows × inner` matrix, `b` a row-major `cols × inner`
/// matrix (so each of its rows is one column of the product) and `out` row-major `rows × cols`.
///
/// # Panics
/// If a slice is shorter than its shape says (a caller's bug, not a data error).
pub fn matmul_transposed(
    a: &[f32],
    b: &[f32],
    rows: usize,
    cols: usize,
    inner: usize,
    out: &mut [f32],
) {
    matmul_transposed_strided(a, inner, b, inner, rows, cols, inner, out);
}

/// As [`matmul_transposed`], with rows of `a` starting every `a_stride` elements and rows of
/// `b` every `b_stride` (both `>= inner`): the product of column windows of wider matrices.
///
/// # Panics
/// If a stride is below `inner` or a slice is shorter than its shape says.
#[allow(clippy::too_many_arguments)]
pub fn matmul_transposed_strided(
    a: &[f32],
    a_stride: usize,
    b: &[f32],
    b_stride: usize,
    rows: usize,
    cols: usize,
    inner: usize,
    out: &mut [f32],
) {
    assert!(a_stride >= inner && b_stride >= inner, "stride below inner");
    let needed = |count: usize, stride: usize| {
        if count == 0 {
            0
        } else {
            (count - 1) * stride + inner
        }
    };
    assert!(
        a.len() >= needed(rows, a_stride),
        "a is shorter than its shape"
    );
    assert!(
        b.len() >= needed(cols, b_stride),
        "b is shorter than its shape"
    );
    assert!(out.len() >= rows * cols, "out is shorter than rows × cols");
    if rows == 0 || cols == 0 {
        return;
    }
    if inner == 0 {
        out[..rows * cols].fill(0.0);
        return;
    }
    let stride = |n: usize| isize::try_from(n).expect("matrix dimensions fit in isize");
    // SAFETY: the asserts above keep every element gemm reads or writes inside the slices:
    // out[i, j] at i·cols + j, a[i, l] at i·a_stride + l, bᵀ[l, j] = b[j, l] at
    // j·b_stride + l, for i < rows, j < cols, l < inner. `out` is borrowed mutably, so it
    // overlaps neither input. With `read_dst` false the destination is only written.
    unsafe {
        gemm(
            rows,
            cols,
            inner,
            out.as_mut_ptr(),
            1,
            stride(cols),
            false,
            a.as_ptr(),
            1,
            stride(a_stride),
            b.as_ptr(),
            stride(b_stride),
            1,
            0.0,
            1.0,
            false,
            false,
            false,
            Parallelism::None,
        );
    }
}

/// A read-only matrix view: element `(i, j)` is `data[i * row_stride + j * col_stride]`, so a
/// transpose is the same data with the strides swapped.
#[derive(Clone, Copy, Debug)]
pub struct MatRef<'a> {
    /// The elements.
    pub data: &'a [f32],
    /// Rows.
    pub rows: usize,
    /// Columns.
    pub cols: usize,
    /// Distance between consecutive rows.
    pub row_stride: usize,
    /// Distance between consecutive columns.
    pub col_stride: usize,
}

impl<'a> MatRef<'a> {
    /// A row-major `rows × cols` matrix.
    pub fn row_major(data: &'a [f32], rows: usize, cols: usize) -> Self {
        MatRef {
            data,
            rows,
            cols,
            row_stride: cols,
            col_stride: 1,
        }
    }

    /// The transpose (no copy).
    pub fn t(self) -> Self {
        MatRef {
            rows: self.cols,
            cols: self.rows,
            row_stride: self.col_stride,
            col_stride: self.row_stride,
            ..self
        }
    }

    /// Whether every element lies inside `data`.
    fn fits(&self) -> bool {
        self.rows == 0
            || self.cols == 0
            || (self.rows - 1) * self.row_stride + (self.cols - 1) * self.col_stride
                < self.data.len()
    }
}

/// `out = a · b` (or `out += a · b` when `accumulate`), `out` row-major `a.rows × b.cols`.
///
/// # Panics
/// If the inner dimensions differ or a slice is shorter than its shape says (a caller's bug).
pub fn matmul(a: MatRef<'_>, b: MatRef<'_>, out: &mut [f32], accumulate: bool) {
    assert_eq!(a.cols, b.rows, "inner dimensions differ");
    assert!(a.fits() && b.fits(), "a view is larger than its data");
    let (m, n, k) = (a.rows, b.cols, a.cols);
    assert!(out.len() >= m * n, "out is shorter than its shape");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            out[..m * n].fill(0.0);
        }
        return;
    }
    let stride = |n: usize| isize::try_from(n).expect("matrix dimensions fit in isize");
    // SAFETY: `fits` keeps every element of `a` and `b` that gemm reads inside their slices,
    // and the assert above keeps out[i, j] at i·n + j inside `out`, which is borrowed mutably
    // and so overlaps neither input. With `read_dst` false the destination is only written.
    unsafe {
        gemm(
            m,
            n,
            k,
            out.as_mut_ptr(),
            1,
            stride(n),
            accumulate,
            a.data.as_ptr(),
            stride(a.col_stride),
            stride(a.row_stride),
            b.data.as_ptr(),
            stride(b.col_stride),
            stride(b.row_stride),
            1.0,
            1.0,
            false,
            false,
            false,
            Parallelism::None,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: &[f32], b: &[f32], rows: usize, cols: usize, inner: usize) -> Vec<f32> {
        let mut out = vec![0.0; rows * cols];
        for i in 0..rows {
            for j in 0..cols {
                out[i * cols + j] = (0..inner)
                    .map(|l| a[i * inner + l] * b[j * inner + l])
                    .sum();
            }
        }
        out
    }

    #[test]
    fn matches_the_definition() {
        for &(rows, cols, inner) in &[(1, 1, 1), (3, 5, 7), (17, 33, 129), (64, 2, 1369)] {
            let a: Vec<f32> = (0..rows * inner)
                .map(|i| ((i * 7) % 13) as f32 - 6.0)
                .collect();
            let b: Vec<f32> = (0..cols * inner)
                .map(|i| ((i * 5) % 11) as f32 * 0.5)
                .collect();
            let mut out = vec![f32::NAN; rows * cols];
            matmul_transposed(&a, &b, rows, cols, inner, &mut out);
            let expected = naive(&a, &b, rows, cols, inner);
            for (x, y) in out.iter().zip(&expected) {
                assert!((x - y).abs() <= 1e-4 * y.abs().max(1.0), "{x} vs {y}");
            }
        }
    }

    #[test]
    fn windows_of_wider_matrices() {
        let (rows, cols, inner, wide) = (5, 4, 6, 10);
        let a: Vec<f32> = (0..rows * wide).map(|i| (i % 7) as f32 - 3.0).collect();
        let b: Vec<f32> = (0..cols * wide).map(|i| (i % 5) as f32).collect();
        let offset = 3;
        let mut out = vec![0.0; rows * cols];
        matmul_transposed_strided(
            &a[offset..],
            wide,
            &b[offset..],
            wide,
            rows,
            cols,
            inner,
            &mut out,
        );
        let pack = |m: &[f32], n: usize| -> Vec<f32> {
            (0..n)
                .flat_map(|r| m[r * wide + offset..r * wide + offset + inner].to_vec())
                .collect()
        };
        let expected = naive(&pack(&a, rows), &pack(&b, cols), rows, cols, inner);
        assert_eq!(out, expected);
    }

    #[test]
    fn strided_views_and_accumulation() {
        let (m, n, k) = (7, 5, 9);
        let a: Vec<f32> = (0..m * k).map(|i| ((i * 3) % 7) as f32 - 3.0).collect();
        let b: Vec<f32> = (0..k * n).map(|i| ((i * 5) % 11) as f32 * 0.25).collect();
        // a · b with b row-major is matmul_transposed against bᵀ laid out row-major.
        let bt: Vec<f32> = (0..n * k).map(|i| b[(i % k) * n + i / k]).collect();
        let expected = naive(&a, &bt, m, n, k);
        let mut out = vec![f32::NAN; m * n];
        matmul(
            MatRef::row_major(&a, m, k),
            MatRef::row_major(&b, k, n),
            &mut out,
            false,
        );
        assert_eq!(out, expected);
        // (aᵀ)ᵀ = a, and accumulating adds the product once more.
        let at: Vec<f32> = (0..k * m).map(|i| a[(i % m) * k + i / m]).collect();
        matmul(
            MatRef::row_major(&at, k, m).t(),
            MatRef::row_major(&bt, n, k).t(),
            &mut out,
            true,
        );
        for (x, y) in out.iter().zip(&expected) {
            assert_eq!(*x, 2.0 * y);
        }
    }

    #[test]
    fn empty_shapes() {
        let mut out = vec![f32::NAN; 4];
        matmul_transposed(&[], &[], 2, 2, 0, &mut out);
        assert_eq!(out, [0.0; 4]);
        matmul_transposed(&[], &[1.0; 6], 0, 2, 3, &mut out);
        assert_eq!(out, [0.0; 4], "no rows: nothing written");
    }
}
