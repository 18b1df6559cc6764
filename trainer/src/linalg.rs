//! Dense `f32` products for the solvers, over the `gemm` crate.
//!
//! `gemm` was chosen by measurement (`../shared/notes/trainer-math.md`): with its AVX-512
//! kernels it ran the dense products of these problems several times faster than
//! `matrixmultiply` and on par with PyTorch. Every call here is single-threaded: the solvers
//! split their work into independent blocks over rayon, so that a result never depends on the
//! number of threads.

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
    fn empty_shapes() {
        let mut out = vec![f32::NAN; 4];
        matmul_transposed(&[], &[], 2, 2, 0, &mut out);
        assert_eq!(out, [0.0; 4]);
        matmul_transposed(&[], &[1.0; 6], 0, 2, 3, &mut out);
        assert_eq!(out, [0.0; 4], "no rows: nothing written");
    }
}
