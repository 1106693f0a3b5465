//! Safe, bounds-checked matrix products over `f32` slices, computed by the `gemm`
//! crate (the same kernels Burn's CPU backend uses).
//!
//! The dense networks of [`crate::dense`] call [`matmul`] for products large enough to
//! profit from blocked SIMD kernels (VAE-sized layers); below that a plain loop wins.
//! `gemm` splits work between threads over output blocks only and always sums the
//! inner dimension in the same order, so results do not depend on the thread count
//! (checked by a test below).

/// A read-only strided view of a `rows × cols` matrix: element (r, c) is
/// `data[r * row_stride + c * col_stride]`.
#[derive(Clone, Copy, Debug)]
pub struct MatRef<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    row_stride: usize,
    col_stride: usize,
}

impl<'a> MatRef<'a> {
    /// A row-major `rows × cols` matrix.
    ///
    /// # Panics
    /// If `data` is shorter than `rows * cols`.
    pub fn row_major(data: &'a [f32], rows: usize, cols: usize) -> Self {
        let view = Self {
            data,
            rows,
            cols,
            row_stride: cols,
            col_stride: 1,
        };
        view.check();
        view
    }

    /// The transpose (no copy).
    pub fn t(self) -> Self {
        Self {
            data: self.data,
            rows: self.cols,
            cols: self.rows,
            row_stride: self.col_stride,
            col_stride: self.row_stride,
        }
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns.
    pub fn cols(&self) -> usize {
        self.cols
    }

    fn check(&self) {
        if self.rows > 0 && self.cols > 0 {
            let last = (self.rows - 1) * self.row_stride + (self.cols - 1) * self.col_stride;
            assert!(
                last < self.data.len(),
                "a {}×{} view needs {} values, the slice has {}",
                self.rows,
                self.cols,
                last + 1,
                self.data.len()
            );
        }
    }
}

/// Products with at least this many multiply-adds run on all of rayon's threads.
const PARALLEL_WORK: usize = 1 << 20;

/// `dst = lhs · rhs` (or `dst += lhs · rhs` with `accumulate`), `dst` row-major
/// `lhs.rows() × rhs.cols()`.
///
/// # Panics
/// If the shapes do not agree or `dst` has the wrong length.
pub fn matmul(dst: &mut [f32], accumulate: bool, lhs: MatRef<'_>, rhs: MatRef<'_>) {
    let (m, k, n) = (lhs.rows, lhs.cols, rhs.cols);
    assert_eq!(rhs.rows, k, "inner dimensions {k} and {} differ", rhs.rows);
    assert_eq!(dst.len(), m * n, "destination is not {m}×{n}");
    lhs.check();
    rhs.check();
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            dst.fill(0.0);
        }
        return;
    }
    // Inside a rayon task the caller already parallelises; nesting only adds overhead.
    let threads = if rayon::current_thread_index().is_some() {
        1
    } else {
        rayon::current_num_threads()
    };
    matmul_split(dst, accumulate, lhs, rhs, threads);
}

/// [`matmul`] on checked views, split over `threads` tasks (on the current rayon pool).
fn matmul_split(
    dst: &mut [f32],
    accumulate: bool,
    lhs: MatRef<'_>,
    rhs: MatRef<'_>,
    threads: usize,
) {
    let (m, k, n) = (lhs.rows, lhs.cols, rhs.cols);
    let parallelism = if threads > 1 && m * n * k >= PARALLEL_WORK {
        gemm::Parallelism::Rayon(threads)
    } else {
        gemm::Parallelism::None
    };
    // SAFETY: every index gemm reads or writes is (r·rs + c·cs) for r < rows, c < cols
    // of one of the three views; `check` and the asserts above bound the largest such
    // index by the slice's length, all strides are non-negative, and `dst` is a unique
    // borrow that cannot alias the shared `lhs`/`rhs` slices.
    #[allow(unsafe_code)]
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            lhs.data.as_ptr(),
            lhs.col_stride as isize,
            lhs.row_stride as isize,
            rhs.data.as_ptr(),
            rhs.col_stride as isize,
            rhs.row_stride as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(
        m: usize,
        k: usize,
        n: usize,
        a: impl Fn(usize, usize) -> f32,
        b: impl Fn(usize, usize) -> f32,
    ) -> Vec<f64> {
        let mut out = vec![0.0; m * n];
        for r in 0..m {
            for c in 0..n {
                out[r * n + c] = (0..k).map(|i| a(r, i) as f64 * b(i, c) as f64).sum();
            }
        }
        out
    }

    fn values(len: usize, seed: u32) -> Vec<f32> {
        (0..len)
            .map(|i| {
                (((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) >> 8) % 2001) as f32
                    / 1000.0
                    - 1.0
            })
            .collect()
    }

    #[test]
    fn products_and_transposes_match_a_plain_loop() {
        let (m, k, n) = (37, 53, 29);
        let a = values(m * k, 1);
        let b = values(k * n, 2);
        let bt = values(n * k, 3);
        let mut dst = vec![0.0; m * n];
        matmul(
            &mut dst,
            false,
            MatRef::row_major(&a, m, k),
            MatRef::row_major(&b, k, n),
        );
        let want = naive(m, k, n, |r, i| a[r * k + i], |i, c| b[i * n + c]);
        for (d, w) in dst.iter().zip(&want) {
            assert!((*d as f64 - w).abs() < 1e-4, "{d} vs {w}");
        }
        // dst += a · btᵀ
        let before = dst.clone();
        matmul(
            &mut dst,
            true,
            MatRef::row_major(&a, m, k),
            MatRef::row_major(&bt, n, k).t(),
        );
        let want2 = naive(m, k, n, |r, i| a[r * k + i], |i, c| bt[c * k + i]);
        for ((d, w), b0) in dst.iter().zip(&want2).zip(&before) {
            assert!((*d as f64 - w - *b0 as f64).abs() < 1e-4);
        }
    }

    #[test]
    fn thread_count_does_not_change_results() {
        let (m, k, n) = (512, 300, 400);
        let a = values(m * k, 4);
        let b = values(k * n, 5);
        let run = |threads: usize| {
            let mut dst = vec![0.0; m * n];
            let (lhs, rhs) = (MatRef::row_major(&a, m, k), MatRef::row_major(&b, k, n));
            matmul_split(&mut dst, false, lhs, rhs, threads);
            dst
        };
        let one = run(1);
        assert_eq!(one, run(2));
        assert_eq!(one, run(3));
    }

    #[test]
    #[should_panic(expected = "inner dimensions")]
    fn mismatched_shapes_panic_with_a_message() {
        let a = [0.0f32; 6];
        let mut dst = [0.0f32; 4];
        matmul(
            &mut dst,
            false,
            MatRef::row_major(&a, 2, 3),
            MatRef::row_major(&a, 2, 3),
        );
    }
}
