//! Safe, bounds-checked matrix products over `f32` slices, with one order of operations
//! on every x86-64 CPU with AVX2 and FMA — so that a seed gives the same bits on AVX2
//! and AVX-512 machines alike.
//!
//! Most products run the `gemm` crate's packed kernels (the ones Burn's CPU backend
//! uses): every output element is one chain of fused multiply-adds over the inner
//! dimension, starting from zero, in blocks along that dimension, each block's sum then
//! added to the destination. Their AVX2 and AVX-512 builds do the same arithmetic;
//! only the block length could move with the CPU (gemm derives it from the L1 cache
//! and its tile height: 512 on common CPUs, 1,024 for its AVX2 kernels on a 12-way
//! 48 KiB L1). So the inner dimension is cut here into the blocks gemm uses on common
//! CPUs before gemm sees it ([`packed_block`]).
//!
//! Two of gemm's algorithms instead sum *along* the inner dimension in vector lanes —
//! a matrix times a vector (its row-major gemv) and products with at most 256 outputs
//! (its "horizontal" kernels) — so their partial sums follow the vector width. Those
//! products are computed here ([`Route::Dot`], [`Route::BlockedDot`]) with gemm's
//! AVX-512 order (16 lanes, the same partial sums and reduction tree) at every level,
//! which keeps the results that AVX-512 machines produced; the code is the same at
//! every level ([`crate::simd_levels`]), only the instructions differ. [`reference`](fn@reference)
//! writes every route's order out one output at a time: the tests hold the products
//! to it bit for bit, and under a capped [`crate::simd::level`] it stands in for
//! gemm's kernels, which cannot be capped.
//!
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

/// How a product is computed: by gemm, or by one of the dot-product orders here. The
/// conditions are gemm-common 0.19's dispatch (`gemm_basic_generic`), in its order,
/// for a row-major destination.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Route {
    /// gemm's packed kernels: per output, a fused chain over each [`packed_block`].
    Packed,
    /// gemm's column-major matrix–vector product: per output, one fused chain over the
    /// whole inner dimension, into the destination.
    ColumnGemv,
    /// gemm's products with an inner dimension of 1 or 2: plain products and sums.
    Tiny,
    /// A dot product per output: 8 × 16 lanes over whole 128-blocks, their sum, 16
    /// lanes over whole 16-blocks, the lanes summed in order, a fused scalar tail
    /// (gemm's row-major gemv at 16 lanes).
    Dot,
    /// A dot product per output in blocks of 1,024, each by 16 lanes (the last
    /// 16-block zero-padded) reduced as a tree, added to the destination (gemm's
    /// horizontal kernels at 16 lanes).
    BlockedDot,
}

impl Route {
    /// The route of `lhs · rhs`.
    pub fn of(lhs: &MatRef<'_>, rhs: &MatRef<'_>) -> Self {
        let (m, k, n) = (lhs.rows, lhs.cols, rhs.cols);
        let (dst_cs, dst_rs) = (1, n);
        let (lhs_cs, lhs_rs) = (lhs.col_stride, lhs.row_stride);
        let (rhs_cs, rhs_rs) = (rhs.col_stride, rhs.row_stride);
        if lhs_cs == 1 && rhs_rs == 1 && m * n <= 16 * 16 {
            Self::BlockedDot
        } else if k <= 2 {
            Self::Tiny
        } else if (n <= 1 && lhs_rs == 1 && dst_rs == 1) || (m <= 1 && rhs_cs == 1 && dst_cs == 1) {
            Self::ColumnGemv
        } else if (n <= 1 || m <= 1) && lhs_cs == 1 && rhs_rs == 1 {
            Self::Dot
        } else {
            Self::Packed
        }
    }

    /// Whether gemm computes this route.
    fn by_gemm(self) -> bool {
        matches!(self, Self::Packed | Self::ColumnGemv | Self::Tiny)
    }
}

/// The block length along the inner dimension of a packed `m × k × n` product: gemm's
/// choice on common CPUs (up to 512; for products larger than 64 × 64, `k` cut into
/// equal blocks of at most 512).
pub fn packed_block(m: usize, k: usize, n: usize) -> usize {
    const MAX: usize = 512;
    if m <= 64 && n <= 64 {
        k.min(MAX)
    } else {
        k.div_ceil(k.div_ceil(MAX))
    }
}

/// [`matmul`] on checked views, split over `threads` tasks (on the current rayon pool):
/// `dst`'s rows in contiguous blocks, one single-threaded product each. (gemm's own
/// `Parallelism::Rayon` was slower on two threads than on one for every shape of the
/// agents, measured with `examples/gemm_rate.rs`; a row block is the same product on
/// fewer rows, summed over the inner dimension in the same order, so the split changes
/// no bit — the test below compares against one thread. A split that would change a
/// block's route, or its inner blocks, is not made.)
fn matmul_split(
    dst: &mut [f32],
    accumulate: bool,
    lhs: MatRef<'_>,
    rhs: MatRef<'_>,
    threads: usize,
) {
    let (m, k, n) = (lhs.rows, lhs.cols, rhs.cols);
    let route = Route::of(&lhs, &rhs);
    let inner = packed_block(m, k, n);
    if threads < 2 || m * n * k < PARALLEL_WORK || m < 2 * ROW_BLOCK {
        return product(dst, accumulate, lhs, rhs, route, inner);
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
        let view = MatRef {
            data: &lhs.data[first_row * lhs.row_stride..],
            rows,
            ..lhs
        };
        blocks.push((view, block));
        rest = tail;
        first_row += rows;
    }
    // gemm dispatches each block anew; the dot-product routes are ours, per output.
    if route.by_gemm()
        && blocks.iter().any(|(view, _)| {
            Route::of(view, &rhs) != route || packed_block(view.rows, k, n) != inner
        })
    {
        return product(dst, accumulate, lhs, rhs, route, inner);
    }
    rayon::scope(|scope| {
        for (view, block) in blocks {
            scope.spawn(move |_| product(block, accumulate, view, rhs, route, inner));
        }
    });
}

/// Rows per block of a split product (a multiple of every kernel's row tile).
const ROW_BLOCK: usize = 64;

/// One single-threaded product on checked views by `route` (inner blocks of `inner`
/// for [`Route::Packed`]).
fn product(
    dst: &mut [f32],
    accumulate: bool,
    lhs: MatRef<'_>,
    rhs: MatRef<'_>,
    route: Route,
    inner: usize,
) {
    let k = lhs.cols;
    match route {
        _ if !route.by_gemm() => dot_products(dst, accumulate, lhs, rhs, route),
        // gemm's kernels are the CPU's best; under a lower cap, the reference order.
        _ if crate::simd::level() != crate::simd::detected() => {
            ordered_reference(dst, accumulate, lhs, rhs, route, inner)
        }
        Route::Packed => {
            let mut depth = 0;
            while depth < k {
                let len = inner.min(k - depth);
                let lhs_block = MatRef {
                    data: &lhs.data[depth * lhs.col_stride..],
                    cols: len,
                    ..lhs
                };
                let rhs_block = MatRef {
                    data: &rhs.data[depth * rhs.row_stride..],
                    rows: len,
                    ..rhs
                };
                let accumulate = accumulate || depth > 0;
                if len <= 2 {
                    // gemm would take its k ≤ 2 products here: the packed order instead.
                    ordered_reference(dst, accumulate, lhs_block, rhs_block, Route::Packed, len);
                } else {
                    gemm_call(dst, accumulate, lhs_block, rhs_block);
                }
                depth += len;
            }
        }
        _ => gemm_call(dst, accumulate, lhs, rhs),
    }
}

/// One single-threaded gemm call on checked views.
fn gemm_call(dst: &mut [f32], accumulate: bool, lhs: MatRef<'_>, rhs: MatRef<'_>) {
    let (m, k, n) = (lhs.rows, lhs.cols, rhs.cols);
    lhs.check();
    rhs.check();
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

/// Lanes of the dot-product orders (gemm's AVX-512 width, fixed at every level).
const LANES: usize = 16;

/// `acc[l] = a[l]·b[l] + acc[l]`, fused, for the 16 lanes.
#[inline(always)]
fn fma_lanes(acc: &mut [f32; LANES], a: &[f32], b: &[f32]) {
    // Fixed-size arrays: one bounds check each, and straight-line lanes the compiler
    // turns into vector FMAs.
    let a: &[f32; LANES] = a[..LANES].try_into().expect("16 values");
    let b: &[f32; LANES] = b[..LANES].try_into().expect("16 values");
    for l in 0..LANES {
        acc[l] = a[l].mul_add(b[l], acc[l]);
    }
}

#[inline(always)]
fn add_lanes(x: [f32; LANES], y: [f32; LANES]) -> [f32; LANES] {
    let mut sum = x;
    for l in 0..LANES {
        sum[l] += y[l];
    }
    sum
}

/// [`Route::Dot`]'s sum of `a·b` (equal lengths).
#[inline(always)]
fn gemv_dot(a: &[f32], b: &[f32]) -> f32 {
    let k = a.len();
    let mut acc = [[0.0f32; LANES]; 8];
    let mut d = 0;
    while d + 8 * LANES <= k {
        for (j, acc) in acc.iter_mut().enumerate() {
            fma_lanes(acc, &a[d + j * LANES..], &b[d + j * LANES..]);
        }
        d += 8 * LANES;
    }
    let [a0, a1, a2, a3, a4, a5, a6, a7] = acc;
    let mut lanes = add_lanes(
        add_lanes(add_lanes(a0, a1), add_lanes(a2, a3)),
        add_lanes(add_lanes(a4, a5), add_lanes(a6, a7)),
    );
    while d + LANES <= k {
        fma_lanes(&mut lanes, &a[d..], &b[d..]);
        d += LANES;
    }
    let mut sum = lanes[0];
    for &lane in &lanes[1..] {
        sum += lane;
    }
    for (&x, &y) in a[d..].iter().zip(&b[d..]) {
        sum = x.mul_add(y, sum);
    }
    sum
}

/// The 16 lanes summed as gemm's AVX-512 reduction does: halves, quarters, then pairs.
#[inline(always)]
fn tree_sum(x: [f32; LANES]) -> f32 {
    let mut y = [0.0f32; 8];
    for i in 0..8 {
        y[i] = x[i] + x[i + 8];
    }
    let z = [y[0] + y[4], y[1] + y[5], y[2] + y[6], y[3] + y[7]];
    (z[0] + z[2]) + (z[1] + z[3])
}

/// Inner-dimension block of [`Route::BlockedDot`].
const DOT_BLOCK: usize = 1024;

/// Outputs computed side by side by [`dot_products`]: their chains are independent, so
/// interleaving them hides the fused multiply-add's latency (each output's own order is
/// unchanged).
const SIDE_BY_SIDE: usize = 4;

/// [`Route::Dot`]'s sums for inner dimensions below 128 (only its 16-lane loop and
/// tail run), for `R` outputs at once: `a[r]·b[r]`.
#[inline(always)]
fn short_gemv_dots<const R: usize>(a: [&[f32]; R], b: [&[f32]; R]) -> [f32; R] {
    let k = a[0].len();
    debug_assert!(k < 8 * LANES);
    let mut lanes = [[0.0f32; LANES]; R];
    let mut d = 0;
    while d + LANES <= k {
        for r in 0..R {
            fma_lanes(&mut lanes[r], &a[r][d..], &b[r][d..]);
        }
        d += LANES;
    }
    // Loops, not closures: a closure is compiled apart, without the caller's vector
    // and FMA features, whenever it is not inlined.
    let mut sums = [0.0f32; R];
    for r in 0..R {
        let mut sum = lanes[r][0];
        for &lane in &lanes[r][1..] {
            sum += lane;
        }
        for (&x, &y) in a[r][d..].iter().zip(&b[r][d..]) {
            sum = x.mul_add(y, sum);
        }
        sums[r] = sum;
    }
    sums
}

/// [`Route::BlockedDot`]'s sums of one block (at most 1,024 long) of `a[r]·b[r]` for
/// `R` outputs at once: 16 lanes, the last 16-block zero-padded, [`tree_sum`].
#[inline(always)]
fn blocked_dots<const R: usize>(a: [&[f32]; R], b: [&[f32]; R]) -> [f32; R] {
    let len = a[0].len();
    let mut lanes = [[0.0f32; LANES]; R];
    let whole = len / LANES * LANES;
    for d in (0..whole).step_by(LANES) {
        for r in 0..R {
            fma_lanes(&mut lanes[r], &a[r][d..], &b[r][d..]);
        }
    }
    if whole < len {
        for r in 0..R {
            let (mut x, mut y) = ([0.0f32; LANES], [0.0f32; LANES]);
            x[..len - whole].copy_from_slice(&a[r][whole..]);
            y[..len - whole].copy_from_slice(&b[r][whole..]);
            fma_lanes(&mut lanes[r], &x, &y);
        }
    }
    let mut sums = [0.0f32; R];
    for r in 0..R {
        sums[r] = tree_sum(lanes[r]);
    }
    sums
}

/// `R` outputs of [`dot_products`]: their lhs rows, rhs columns and destinations.
#[inline(always)]
fn dot_group<const R: usize>(
    a: [&[f32]; R],
    b: [&[f32]; R],
    out: [&mut f32; R],
    accumulate: bool,
    route: Route,
) {
    let k = a[0].len();
    if route == Route::Dot {
        let sums = if k < 8 * LANES {
            short_gemv_dots(a, b)
        } else {
            // Eight partial sums per output already keep the core busy.
            let mut sums = [0.0f32; R];
            for r in 0..R {
                sums[r] = gemv_dot(a[r], b[r]);
            }
            sums
        };
        for (out, sum) in out.into_iter().zip(sums) {
            *out = if accumulate { sum + *out } else { sum };
        }
        return;
    }
    let mut out = out;
    for (c, start) in (0..k).step_by(DOT_BLOCK).enumerate() {
        let end = (start + DOT_BLOCK).min(k);
        let sums = blocked_dots(a.map(|a| &a[start..end]), b.map(|b| &b[start..end]));
        for (out, sum) in out.iter_mut().zip(sums) {
            **out = if c == 0 && !accumulate {
                sum
            } else {
                sum + **out
            };
        }
    }
}

crate::simd_levels! {
    /// [`Route::Dot`] and [`Route::BlockedDot`]: lhs rows and rhs columns contiguous;
    /// outputs in row-major order, [`SIDE_BY_SIDE`] at a time.
    fn dot_products(
        dst: &mut [f32],
        accumulate: bool,
        lhs: MatRef<'_>,
        rhs: MatRef<'_>,
        route: Route,
    ) {
        let (k, n) = (lhs.cols, rhs.cols);
        debug_assert!(lhs.col_stride == 1 && rhs.row_stride == 1);
        let a = |o: usize| &lhs.data[(o / n) * lhs.row_stride..][..k];
        let b = |o: usize| &rhs.data[(o % n) * rhs.col_stride..][..k];
        let mut groups = dst.chunks_exact_mut(SIDE_BY_SIDE);
        let mut first = 0;
        for group in groups.by_ref() {
            let o: [usize; SIDE_BY_SIDE] = std::array::from_fn(|r| first + r);
            let [x, y, z, w] = group else { unreachable!() };
            dot_group(o.map(a), o.map(b), [x, y, z, w], accumulate, route);
            first += SIDE_BY_SIDE;
        }
        for (r, out) in groups.into_remainder().iter_mut().enumerate() {
            let o = first + r;
            dot_group([a(o)], [b(o)], [out], accumulate, route);
        }
    }
}

crate::simd_levels! {
    /// [`reference`] at [`crate::simd::level`].
    fn ordered_reference(
        dst: &mut [f32],
        accumulate: bool,
        lhs: MatRef<'_>,
        rhs: MatRef<'_>,
        route: Route,
        inner: usize,
    ) {
        reference_body(dst, accumulate, lhs, rhs, route, inner)
    }
}

/// The order of operations of each [`Route`], written out one output element at a
/// time (`inner`: [`packed_block`] of the whole product, for [`Route::Packed`]): what
/// [`matmul`] computes, bit for bit, on every CPU.
///
/// # Panics
/// If the shapes do not agree or `dst` has the wrong length.
pub fn reference(
    dst: &mut [f32],
    accumulate: bool,
    lhs: MatRef<'_>,
    rhs: MatRef<'_>,
    route: Route,
    inner: usize,
) {
    assert_eq!(rhs.rows, lhs.cols, "inner dimensions differ");
    assert_eq!(dst.len(), lhs.rows * rhs.cols, "destination shape");
    reference_body(dst, accumulate, lhs, rhs, route, inner)
}

#[inline(always)]
fn reference_body(
    dst: &mut [f32],
    accumulate: bool,
    lhs: MatRef<'_>,
    rhs: MatRef<'_>,
    route: Route,
    inner: usize,
) {
    let (m, k, n) = (lhs.rows, lhs.cols, rhs.cols);
    let a = |i: usize, p: usize| lhs.data[i * lhs.row_stride + p * lhs.col_stride];
    let b = |p: usize, j: usize| rhs.data[p * rhs.row_stride + j * rhs.col_stride];
    for i in 0..m {
        for j in 0..n {
            let out = &mut dst[i * n + j];
            match route {
                Route::Packed => {
                    for start in (0..k).step_by(inner.max(1)) {
                        let mut acc = 0.0f32;
                        for p in start..(start + inner).min(k) {
                            acc = a(i, p).mul_add(b(p, j), acc);
                        }
                        *out = if start == 0 && !accumulate {
                            acc
                        } else {
                            *out + acc
                        };
                    }
                }
                Route::ColumnGemv => {
                    for p in 0..k {
                        *out = if p == 0 && !accumulate {
                            a(i, p) * b(p, j)
                        } else {
                            a(i, p).mul_add(b(p, j), *out)
                        };
                    }
                }
                Route::Tiny => {
                    let mut sum = if accumulate { Some(*out) } else { None };
                    for p in 0..k {
                        let term = a(i, p) * b(p, j);
                        sum = Some(sum.map_or(term, |s| term + s));
                    }
                    *out = sum.unwrap_or(0.0);
                }
                Route::Dot => {
                    // Lane l of partial sum g holds the products p ≡ 16g + l (mod 128).
                    let whole_128 = k / 128 * 128;
                    let mut parts = [0.0f32; 128];
                    for p in 0..whole_128 {
                        parts[p % 128] = a(i, p).mul_add(b(p, j), parts[p % 128]);
                    }
                    let g = |g: usize, l: usize| parts[16 * g + l];
                    let mut lanes: [f32; 16] = std::array::from_fn(|l| {
                        ((g(0, l) + g(1, l)) + (g(2, l) + g(3, l)))
                            + ((g(4, l) + g(5, l)) + (g(6, l) + g(7, l)))
                    });
                    let whole_16 = k / 16 * 16;
                    for p in whole_128..whole_16 {
                        lanes[p % 16] = a(i, p).mul_add(b(p, j), lanes[p % 16]);
                    }
                    let mut sum = lanes.iter().skip(1).fold(lanes[0], |s, &x| s + x);
                    for p in whole_16..k {
                        sum = a(i, p).mul_add(b(p, j), sum);
                    }
                    *out = if accumulate { sum + *out } else { sum };
                }
                Route::BlockedDot => {
                    for start in (0..k).step_by(DOT_BLOCK) {
                        let end = (start + DOT_BLOCK).min(k);
                        let mut lanes = [0.0f32; 16];
                        // The last 16-block's missing products are 0·0.
                        for p in start..start + (end - start).div_ceil(16) * 16 {
                            let (x, y) = if p < end {
                                (a(i, p), b(p, j))
                            } else {
                                (0.0, 0.0)
                            };
                            let l = (p - start) % 16;
                            lanes[l] = x.mul_add(y, lanes[l]);
                        }
                        let half: [f32; 8] = std::array::from_fn(|l| lanes[l] + lanes[l + 8]);
                        let quarter: [f32; 4] = std::array::from_fn(|l| half[l] + half[l + 4]);
                        let sum = (quarter[0] + quarter[2]) + (quarter[1] + quarter[3]);
                        *out = if start == 0 && !accumulate {
                            sum
                        } else {
                            sum + *out
                        };
                    }
                }
            }
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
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

    /// Values with full mantissas over several binades (sums of them round, so a change
    /// of order shows in the bits).
    pub(crate) fn rough_values(len: usize, seed: u64) -> Vec<f32> {
        let mut state = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ 0x2545_f491_4f6c_dd1d;
        (0..len)
            .map(|_| {
                state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
                let mut z = state;
                z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
                z ^= z >> 31;
                let unit = (z >> 40) as f32 / (1u64 << 24) as f32; // [0, 1)
                let scale = [1.0, 0.37, 3.1, 0.011][(z & 3) as usize];
                (2.0 * unit - 1.0) * scale
            })
            .collect()
    }

    /// One product of the route tests: `m × k × n`, how the operands are laid out, and
    /// the route it must take.
    pub(crate) struct Case {
        pub(crate) m: usize,
        pub(crate) k: usize,
        pub(crate) n: usize,
        /// lhs given as the transpose of a `k × m` matrix.
        pub(crate) lhs_t: bool,
        /// rhs given as the transpose of an `n × k` matrix.
        pub(crate) rhs_t: bool,
        pub(crate) route: Route,
    }

    /// Shapes that take every route, with inner dimensions that exercise each order's
    /// blocks, lanes and tails (the agents' shapes among them: a 256→1 output layer
    /// forward and backward, batch-1 action passes, SAC's δ·Wᵀ through a 1-wide layer).
    pub(crate) fn cases() -> Vec<Case> {
        let case = |m, k, n, lhs_t, rhs_t, route| Case {
            m,
            k,
            n,
            lhs_t,
            rhs_t,
            route,
        };
        use Route::*;
        vec![
            case(37, 53, 29, false, false, Packed),
            case(256, 256, 256, false, true, Packed),
            case(300, 700, 80, false, false, Packed),
            case(300, 700, 80, true, false, Packed),
            case(40, 1100, 30, false, false, Packed),
            case(40, 1026, 30, false, false, Packed),
            case(40, 700, 1, true, false, ColumnGemv),
            case(1, 300, 500, false, false, ColumnGemv),
            case(100, 2, 50, false, false, Tiny),
            case(300, 1, 40, false, true, Tiny),
            case(600, 64, 1, false, false, Dot),
            case(700, 300, 1, false, false, Dot),
            case(513, 1000, 1, false, false, Dot),
            // Split over threads, these blocks would take other routes on their own.
            case(320, 4000, 1, false, false, Dot),
            case(128, 8192, 4, false, true, Packed),
            case(1, 333, 500, false, true, Dot),
            case(256, 256, 1, false, false, BlockedDot),
            case(4, 2500, 3, false, true, BlockedDot),
            case(1, 77, 1, false, false, BlockedDot),
            case(16, 5, 16, false, true, BlockedDot),
        ]
    }

    /// The operands of a case.
    pub(crate) fn operands(c: &Case, seed: u64) -> (Vec<f32>, Vec<f32>) {
        (
            rough_values(c.m * c.k, seed),
            rough_values(c.k * c.n, seed + 1),
        )
    }

    pub(crate) fn views<'a>(c: &Case, a: &'a [f32], b: &'a [f32]) -> (MatRef<'a>, MatRef<'a>) {
        let lhs = if c.lhs_t {
            MatRef::row_major(a, c.k, c.m).t()
        } else {
            MatRef::row_major(a, c.m, c.k)
        };
        let rhs = if c.rhs_t {
            MatRef::row_major(b, c.n, c.k).t()
        } else {
            MatRef::row_major(b, c.k, c.n)
        };
        (lhs, rhs)
    }

    #[test]
    fn every_route_gives_its_reference_order_bit_for_bit() {
        for (i, c) in cases().iter().enumerate() {
            let (a, b) = operands(c, 10 + i as u64);
            let (lhs, rhs) = views(c, &a, &b);
            assert_eq!(Route::of(&lhs, &rhs), c.route, "{}×{}×{}", c.m, c.k, c.n);
            for accumulate in [false, true] {
                let start = rough_values(c.m * c.n, 99);
                let mut want = start.clone();
                reference(
                    &mut want,
                    accumulate,
                    lhs,
                    rhs,
                    c.route,
                    packed_block(c.m, c.k, c.n),
                );
                for threads in [1, 2] {
                    let mut got = start.clone();
                    matmul_split(&mut got, accumulate, lhs, rhs, threads);
                    let same = got
                        .iter()
                        .zip(&want)
                        .all(|(g, w)| g.to_bits() == w.to_bits());
                    assert!(
                        same,
                        "{:?} {}×{}×{} (accumulate {accumulate}, {threads} threads) left its order",
                        c.route, c.m, c.k, c.n
                    );
                }
            }
        }
    }

    #[test]
    fn dot_orders_are_gemms_avx512_kernels() {
        // On AVX-512 machines, gemm itself runs the 16-lane order these routes copy.
        if crate::simd::detected() != crate::simd::SimdLevel::Avx512 {
            eprintln!("no AVX-512 here: gemm's 16-lane kernels cannot be compared");
            return;
        }
        for (i, c) in cases().iter().enumerate() {
            if c.route.by_gemm() {
                continue;
            }
            let (a, b) = operands(c, 50 + i as u64);
            let (lhs, rhs) = views(c, &a, &b);
            for accumulate in [false, true] {
                let start = rough_values(c.m * c.n, 7);
                let (mut ours, mut theirs) = (start.clone(), start);
                product(&mut ours, accumulate, lhs, rhs, c.route, 0);
                gemm_call(&mut theirs, accumulate, lhs, rhs);
                assert!(
                    ours.iter()
                        .zip(&theirs)
                        .all(|(x, y)| x.to_bits() == y.to_bits()),
                    "{:?} {}×{}×{} differs from gemm's AVX-512 kernel",
                    c.route,
                    c.m,
                    c.k,
                    c.n
                );
            }
        }
    }

    #[test]
    fn packed_blocks_are_gemms_on_common_cpus() {
        assert_eq!(packed_block(64, 1100, 64), 512);
        assert_eq!(packed_block(65, 1100, 64), 367);
        assert_eq!(packed_block(256, 13_056, 256), 503);
        assert_eq!(packed_block(256, 512, 256), 512);
        assert_eq!(packed_block(256, 100, 256), 100);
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
