//! Safe, bounds-checked matrix products over `f32` slices, computed by the `gemm`
//! crate (the same kernels Burn's CPU backend uses).
//!
//! The dense networks of [`crate::dense`] call [`matmul`] for products large enough to
//! profit from blocked SIMD kernels (VAE-sized layers); below that a plain loop wins.
//! Large products are split between threads by blocks of output rows, each summed over
//! the inner dimension in the same order, so results do not depend on the thread count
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
    // Inside a rayon task the caller already parallelises, except on the worker that
    // runs a training step (see `crate::parallel`).
    let threads = if crate::parallel::may_split() {
        rayon::current_num_threads()
    } else {
        1
    };
    matmul_split(dst, accumulate, lhs, rhs, threads);
}

/// [`matmul`] on checked views, split over `threads` tasks (on the current rayon pool):
/// `dst`'s rows in contiguous blocks, one single-threaded product each. (gemm's own
/// `Parallelism::Rayon` was slower on two threads than on one for every shape of the
/// agents, measured with `examples/gemm_rate.rs`; a row block is the same product on
/// fewer rows, summed over the inner dimension in the same order, so the split changes
/// no bit — the test below compares against one thread.)
fn matmul_split(
    dst: &mut [f32],
    accumulate: bool,
    lhs: MatRef<'_>,
    rhs: MatRef<'_>,
    threads: usize,
) {
    let (m, k, n) = (lhs.rows, lhs.cols, rhs.cols);
    if threads < 2 || m * n * k < PARALLEL_WORK || m < 2 * ROW_BLOCK {
        return matmul_serial(dst, accumulate, lhs, rhs);
    }
    // Blocks of whole ROW_BLOCK-row groups, as even as possible.
    let groups = m.div_ceil(ROW_BLOCK);
    let tasks = threads.min(groups);
    let mut blocks = Vec::with_capacity(tasks);
    let (mut rest, mut first_row) = (&mut dst[..], 0);
    for t in 0..tasks {
        let rows = if t + 1 == tasks {
            m - first_row
        } else {
            (groups * (t + 1) / tasks) * ROW_BLOCK - first_row
        };
        let (block, tail) = rest.split_at_mut(rows * n);
        blocks.push((first_row, rows, block));
        rest = tail;
        first_row += rows;
    }
    rayon::scope(|scope| {
        for (r0, rows, block) in blocks {
            scope.spawn(move |_| {
                let view = MatRef {
                    data: &lhs.data[r0 * lhs.row_stride..],
                    rows,
                    ..lhs
                };
                matmul_serial(block, accumulate, view, rhs);
            });
        }
    });
}

/// Rows per block of a split product (a multiple of every kernel's row tile).
const ROW_BLOCK: usize = 64;

/// One single-threaded gemm call on checked views.
fn matmul_serial(dst: &mut [f32], accumulate: bool, lhs: MatRef<'_>, rhs: MatRef<'_>) {
    let (m, k, n) = (lhs.rows, lhs.cols, rhs.cols);
    lhs.check();
    // SAFETY: every index gemm reads or writes is (r·rs + c·cs) for r < rows, c < cols
    // of one of the three views; `check` and the asserts of `matmul` bound the largest
    // such index by the slice's length, all strides are non-negative, and `dst` is a
    // unique borrow (a disjoint row block of the caller's) that cannot alias the shared
    // `lhs`/`rhs` slices.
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
            gemm::Parallelism::None,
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
        // The agents' shapes: a 2×256 layer over IDAC's 256·51 rows (forward, weight
        // gradient Xᵀ·D, input gradient D·Wᵀ), a batch-256 layer, and odd sizes.
        for (m, k, n, transposed) in [
            (512, 300, 400, false),
            (13_056, 256, 256, false),
            (256, 13_056, 256, true),
            (13_056, 256, 256, true),
            (256, 256, 256, false),
            (1000, 23, 256, false),
            (259, 256, 12, true),
        ] {
            let a = values(m * k, 4);
            let b = values(k * n, 5);
            let run = |threads: usize, accumulate: bool| {
                let mut dst = values(m * n, 6);
                let lhs = if transposed {
                    MatRef::row_major(&a, k, m).t()
                } else {
                    MatRef::row_major(&a, m, k)
                };
                matmul_split(
                    &mut dst,
                    accumulate,
                    lhs,
                    MatRef::row_major(&b, k, n),
                    threads,
                );
                dst
            };
            for accumulate in [false, true] {
                let one = run(1, accumulate);
                assert!(one == run(2, accumulate), "{m}×{k}×{n} on 2 threads");
                assert!(one == run(3, accumulate), "{m}×{k}×{n} on 3 threads");
            }
        }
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
