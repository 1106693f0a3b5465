//! Small dense networks in plain `f32` with hand-written back-propagation, and Adam /
//! RMSProp over flat parameter vectors.
//!
//! The policies and critics of §2.4.4 have two hidden layers of 10 units: a forward
//! pass is ~200 multiply-adds, far less than the per-call overhead of any tensor
//! framework, and ARSM-MC runs hundreds of thousands of them in its pseudo-action
//! rollouts. These networks are exact (checked against finite differences and against
//! Burn's `Mlp`), allocation-free in the hot path, deterministic for any
//! thread count, and their whole training state is a few flat vectors, which makes
//! checkpoints trivial. Layers with many multiply-adds per batch (the VAEs of §2.4.2)
//! switch to blocked SIMD products ([`crate::gemm`]), which keeps the same code exact
//! and fast at both ends.

use probrl_estimators::Rng;

use crate::adam::{self, AdamStep};
use crate::error::NnError;
use crate::gemm::{self, MatRef};

/// Layers with at least this many multiply-adds per batch use blocked SIMD products
/// ([`gemm::matmul`]); smaller ones (the policies' 2×10 networks) a plain loop.
const GEMM_WORK: usize = 1 << 15;

/// Optimiser updates of at least this many parameters run on all threads, in chunks.
const PARALLEL_UPDATE: usize = 1 << 17;
const UPDATE_CHUNK: usize = 1 << 15;

/// Hidden-layer non-linearity of a [`DenseMlp`] (the output layer is linear).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum DenseActivation {
    /// max(0, x).
    #[default]
    Relu,
    /// tanh(x).
    Tanh,
    /// max(αx, x) with slope α ∈ (0, 1) for x < 0 (α = 0.2 in the dissertation's VAEs).
    LeakyRelu(f32),
}

impl DenseActivation {
    #[inline]
    fn apply(self, x: f32) -> f32 {
        match self {
            Self::Relu => x.max(0.0),
            Self::Tanh => crate::fastmath::tanh(x),
            Self::LeakyRelu(alpha) => {
                if x > 0.0 {
                    x
                } else {
                    alpha * x
                }
            }
        }
    }

    /// [`DenseActivation::apply`] on every element (tanh with vector instructions).
    fn apply_slice(self, values: &mut [f32]) {
        match self {
            Self::Tanh => crate::fastmath::tanh_in_place(values),
            _ => values.iter_mut().for_each(|v| *v = self.apply(*v)),
        }
    }

    /// `act(v + b)` for every row `v` of `values` and the bias `b` (one value per
    /// column): the same bits as adding the bias, then [`DenseActivation::apply_slice`],
    /// in one pass over the layer's output instead of two (rows narrower than a vector
    /// take the two passes).
    fn apply_rows_with_bias(self, values: &mut [f32], bias: &[f32]) {
        if bias.len() < 16 {
            add_bias_rows(values, bias);
            return self.apply_slice(values);
        }
        match self {
            Self::Tanh => crate::fastmath::tanh_rows_with_bias(values, bias),
            _ => values.chunks_exact_mut(bias.len()).for_each(|row| {
                row.iter_mut()
                    .zip(bias)
                    .for_each(|(v, &b)| *v = self.apply(*v + b))
            }),
        }
    }

    /// The derivative at pre-activation x.
    #[inline]
    fn slope(self, x: f32) -> f32 {
        match self {
            Self::Relu => f32::from(x > 0.0),
            Self::Tanh => {
                let y = crate::fastmath::tanh(x);
                1.0 - y * y
            }
            Self::LeakyRelu(alpha) => {
                if x > 0.0 {
                    1.0
                } else {
                    alpha
                }
            }
        }
    }

    /// The second derivative at pre-activation x (0 for ReLU almost everywhere).
    #[inline]
    fn curvature(self, x: f32) -> f32 {
        match self {
            Self::Relu | Self::LeakyRelu(_) => 0.0,
            Self::Tanh => {
                let y = crate::fastmath::tanh(x);
                -2.0 * y * (1.0 - y * y)
            }
        }
    }

    /// The derivative expressed through the activation's output y.
    #[inline]
    fn slope_from_output(self, y: f32) -> f32 {
        match self {
            Self::Relu => f32::from(y > 0.0),
            Self::Tanh => 1.0 - y * y,
            // α > 0 keeps the sign, so y > 0 exactly when x > 0.
            Self::LeakyRelu(alpha) => {
                if y > 0.0 {
                    1.0
                } else {
                    alpha
                }
            }
        }
    }
}

impl std::str::FromStr for DenseActivation {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "relu" => Ok(Self::Relu),
            "tanh" => Ok(Self::Tanh),
            "leaky_relu" => Ok(Self::LeakyRelu(0.2)),
            other => Err(format!(
                "unknown activation `{other}`; known: relu, tanh, leaky_relu"
            )),
        }
    }
}

/// A fully connected network: `sizes[0]` inputs, hidden layers `sizes[1..n-1]` with
/// `activation`, linear output `sizes[n-1]`. Parameters are one flat vector, layer by
/// layer: the weight matrix `W[i, o]` (row-major, inputs × outputs), then the bias.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseMlp {
    sizes: Vec<usize>,
    activation: DenseActivation,
    params: Vec<f32>,
}

/// The activations of a batch forward pass, kept for [`DenseMlp::backward`].
#[derive(Clone, Debug, Default)]
pub struct DenseCache {
    batch: usize,
    /// Per layer, its input activations (`batch × sizes[l]`); the last entry is the output.
    layers: Vec<Vec<f32>>,
    /// The backward pass's two δ buffers, kept at their largest size between calls:
    /// a large batch then allocates and zeroes nothing.
    deltas: [Vec<f32>; 2],
}

impl DenseCache {
    /// The network's output of the last forward pass, `batch × outputs`.
    pub fn output(&self) -> &[f32] {
        self.layers.last().map_or(&[], Vec::as_slice)
    }
}

impl DenseMlp {
    /// A network with PyTorch's default `nn.Linear` initialisation (weights and biases
    /// uniform on ±1/√fan_in), drawn from `rng`.
    ///
    /// # Panics
    /// If there are fewer than two sizes or a size is zero.
    pub fn new(sizes: &[usize], activation: DenseActivation, rng: &mut Rng) -> Self {
        assert!(
            sizes.len() >= 2 && sizes.iter().all(|&s| s > 0),
            "a network needs an input and an output size, all positive: {sizes:?}"
        );
        let mut params = Vec::with_capacity(Self::count(sizes));
        for w in sizes.windows(2) {
            let bound = 1.0 / (w[0] as f64).sqrt();
            for _ in 0..w[0] * w[1] + w[1] {
                params.push(((2.0 * rng.uniform() - 1.0) * bound) as f32);
            }
        }
        Self {
            sizes: sizes.to_vec(),
            activation,
            params,
        }
    }

    /// A network with TensorFlow's default dense-layer initialisation (Glorot uniform
    /// weights on ±√(6/(fan_in + fan_out)), zero biases), what the ARSM authors' VAEs
    /// used.
    pub fn new_glorot(sizes: &[usize], activation: DenseActivation, rng: &mut Rng) -> Self {
        let mut net = Self::new(sizes, activation, rng);
        let mut offset = 0;
        for w in sizes.windows(2) {
            let bound = (6.0 / (w[0] + w[1]) as f64).sqrt();
            for p in &mut net.params[offset..offset + w[0] * w[1]] {
                *p = ((2.0 * rng.uniform() - 1.0) * bound) as f32;
            }
            net.params[offset + w[0] * w[1]..offset + w[0] * w[1] + w[1]].fill(0.0);
            offset += w[0] * w[1] + w[1];
        }
        net
    }

    /// A network with orthogonal weights scaled by `gains[l]` per layer and zero
    /// biases — Stable-Baselines3's and CleanRL's PPO initialisation (PyTorch's
    /// `orthogonal_`: a Gaussian matrix orthonormalised by Gram–Schmidt).
    ///
    /// # Panics
    /// As [`DenseMlp::new`], or if `gains` does not have one gain per layer.
    pub fn new_orthogonal(
        sizes: &[usize],
        activation: DenseActivation,
        gains: &[f64],
        rng: &mut Rng,
    ) -> Self {
        assert_eq!(gains.len(), sizes.len() - 1, "one gain per layer");
        let mut net = Self::new(sizes, activation, rng);
        let mut offset = 0;
        for (w, &gain) in sizes.windows(2).zip(gains) {
            let (n_in, n_out) = (w[0], w[1]);
            let (long, short) = (n_in.max(n_out), n_in.min(n_out));
            // `short` orthonormal columns of length `long` (modified Gram–Schmidt).
            let mut q: Vec<Vec<f64>> = Vec::with_capacity(short);
            while q.len() < short {
                let mut v: Vec<f64> = (0..long).map(|_| rng.normal()).collect();
                for u in &q {
                    let dot: f64 = v.iter().zip(u).map(|(a, b)| a * b).sum();
                    v.iter_mut().zip(u).for_each(|(a, b)| *a -= dot * b);
                }
                let norm = v.iter().map(|a| a * a).sum::<f64>().sqrt();
                if norm > 1e-8 {
                    q.push(v.into_iter().map(|a| a / norm).collect());
                }
            }
            let weights = &mut net.params[offset..offset + n_in * n_out];
            for (k, w) in weights.iter_mut().enumerate() {
                let (i, j) = (k / n_out, k % n_out);
                // W (n_in × n_out) is Q when n_in ≥ n_out, else Qᵀ.
                let value = if n_in >= n_out { q[j][i] } else { q[i][j] };
                *w = (gain * value) as f32;
            }
            net.params[offset + n_in * n_out..offset + n_in * n_out + n_out].fill(0.0);
            offset += n_in * n_out + n_out;
        }
        net
    }

    /// A network with weights N(0, `std`²) and constant biases (the ARSM authors'
    /// TensorFlow initialisation uses std 0.3 and bias 0.1).
    ///
    /// # Panics
    /// As [`DenseMlp::new`].
    pub fn new_normal(
        sizes: &[usize],
        activation: DenseActivation,
        std: f64,
        bias: f32,
        rng: &mut Rng,
    ) -> Self {
        let mut net = Self::new(sizes, activation, rng);
        let mut offset = 0;
        for w in sizes.windows(2) {
            for p in &mut net.params[offset..offset + w[0] * w[1]] {
                *p = (rng.normal() * std) as f32;
            }
            net.params[offset + w[0] * w[1]..offset + w[0] * w[1] + w[1]].fill(bias);
            offset += w[0] * w[1] + w[1];
        }
        net
    }

    /// Number of parameters of a network with these sizes.
    pub fn count(sizes: &[usize]) -> usize {
        sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
    }

    /// Layer sizes, input first.
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.sizes[0]
    }

    /// Output width.
    pub fn outputs(&self) -> usize {
        *self.sizes.last().expect("at least two sizes")
    }

    /// The hidden activation.
    pub fn activation(&self) -> DenseActivation {
        self.activation
    }

    /// The flat parameter vector.
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// The flat parameter vector, mutably (what an optimiser updates).
    pub fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    /// Replaces the parameters; `Err` if the length does not match the architecture.
    pub fn set_params(&mut self, params: &[f32]) -> Result<(), NnError> {
        if params.len() != self.params.len() {
            return Err(NnError::Shape(format!(
                "{} parameters for a network of {:?} that has {}",
                params.len(),
                self.sizes,
                self.params.len()
            )));
        }
        self.params.copy_from_slice(params);
        Ok(())
    }

    /// Forward pass of one input into `out` (length `outputs()`), with no allocation
    /// beyond the two scratch buffers the caller keeps.
    pub fn forward_one(&self, x: &[f32], out: &mut [f32], scratch: &mut [Vec<f32>; 2]) {
        debug_assert_eq!(x.len(), self.inputs());
        let last = self.sizes.len() - 2;
        let [a, b] = scratch;
        a.clear();
        a.extend_from_slice(x);
        let mut offset = 0;
        for (l, w) in self.sizes.windows(2).enumerate() {
            let (n_in, n_out) = (w[0], w[1]);
            let weights = &self.params[offset..offset + n_in * n_out];
            let bias = &self.params[offset + n_in * n_out..offset + n_in * n_out + n_out];
            offset += n_in * n_out + n_out;
            b.clear();
            b.extend_from_slice(bias);
            for (i, &xi) in a.iter().enumerate() {
                let row = &weights[i * n_out..(i + 1) * n_out];
                for (y, &wij) in b.iter_mut().zip(row) {
                    *y += xi * wij;
                }
            }
            if l < last {
                self.activation.apply_slice(b);
            }
            std::mem::swap(a, b);
        }
        out.copy_from_slice(a);
    }

    /// Forward pass of a batch (`x` is `batch × inputs`, row-major); the output is
    /// `cache.output()`, and the cache feeds [`DenseMlp::backward`].
    pub fn forward(&self, x: &[f32], batch: usize, cache: &mut DenseCache) {
        assert_eq!(
            x.len(),
            batch * self.inputs(),
            "input is not batch × {}",
            self.inputs()
        );
        let depth = self.sizes.len();
        cache.batch = batch;
        cache.layers.resize_with(depth, Vec::new);
        cache.layers[0].clear();
        cache.layers[0].extend_from_slice(x);
        for l in 0..depth - 1 {
            let (inputs, rest) = cache.layers.split_at_mut(l + 1);
            self.layer_forward(l, &inputs[l], batch, &mut rest[0]);
        }
    }

    /// Offset of layer `l`'s weights in the flat parameters.
    fn layer_offset(&self, l: usize) -> usize {
        self.sizes
            .windows(2)
            .take(l)
            .map(|w| w[0] * w[1] + w[1])
            .sum()
    }

    /// Layer `l` on a batch: `output = act(input · W + b)` (no activation on the last).
    fn layer_forward(&self, l: usize, input: &[f32], batch: usize, output: &mut Vec<f32>) {
        let (n_in, n_out) = (self.sizes[l], self.sizes[l + 1]);
        let offset = self.layer_offset(l);
        let weights = &self.params[offset..offset + n_in * n_out];
        let bias = &self.params[offset + n_in * n_out..offset + n_in * n_out + n_out];
        let hidden = l + 2 < self.sizes.len();
        if batch * n_in * n_out >= GEMM_WORK {
            // gemm overwrites every entry: a buffer of the right size needs no zeroing.
            if output.len() != batch * n_out {
                output.clear();
                output.resize(batch * n_out, 0.0);
            }
            gemm::matmul(
                output,
                false,
                MatRef::row_major(input, batch, n_in),
                MatRef::row_major(weights, n_in, n_out),
            );
            if hidden {
                self.activation.apply_rows_with_bias(output, bias);
            } else {
                add_bias_rows(output, bias);
            }
            return;
        }
        output.clear();
        output.reserve(batch * n_out);
        for r in 0..batch {
            output.extend_from_slice(bias);
            let y = &mut output[r * n_out..(r + 1) * n_out];
            for (i, &xi) in input[r * n_in..(r + 1) * n_in].iter().enumerate() {
                for (yo, &wij) in y.iter_mut().zip(&weights[i * n_out..(i + 1) * n_out]) {
                    *yo += xi * wij;
                }
            }
        }
        if hidden {
            self.activation.apply_slice(output);
        }
    }

    /// Forward pass, keeping no activations, of a batch of binary inputs with exactly
    /// `per_row` ones per row, given by their column indices (`batch × per_row`): the
    /// one-hot codes of K categorical variables. The first layer is then a sum of
    /// `per_row` weight rows instead of a dense product. Returns `batch × outputs`.
    ///
    /// # Panics
    /// If an index is not below `inputs()`.
    pub fn predict_sparse_binary(
        &self,
        active: &[u32],
        per_row: usize,
        scratch: &mut [Vec<f32>; 2],
    ) -> Vec<f32> {
        let batch = active.len() / per_row.max(1);
        let (n_in, n_out) = (self.sizes[0], self.sizes[1]);
        let weights = &self.params[..n_in * n_out];
        let bias = &self.params[n_in * n_out..n_in * n_out + n_out];
        let [a, b] = scratch;
        a.clear();
        a.reserve(batch * n_out);
        let hidden = self.sizes.len() > 2;
        for row in active.chunks_exact(per_row) {
            let start = a.len();
            a.extend_from_slice(bias);
            let y = &mut a[start..];
            for &i in row {
                let i = i as usize;
                assert!(i < n_in, "active input {i} of {n_in}");
                for (yo, &w) in y.iter_mut().zip(&weights[i * n_out..(i + 1) * n_out]) {
                    *yo += w;
                }
            }
        }
        if hidden {
            self.activation.apply_slice(a);
        }
        for l in 1..self.sizes.len() - 1 {
            self.layer_forward(l, a, batch, b);
            std::mem::swap(a, b);
        }
        std::mem::take(a)
    }

    /// Back-propagates `d_output` (∂loss/∂output, `batch × outputs`) through the pass
    /// cached in `cache` and **adds** ∂loss/∂params to `grad`.
    pub fn backward(&self, cache: &mut DenseCache, d_output: &[f32], grad: &mut [f32]) {
        let batch = cache.batch;
        let depth = self.sizes.len();
        assert_eq!(d_output.len(), batch * self.outputs(), "d_output shape");
        assert_eq!(grad.len(), self.params.len(), "gradient length");
        // δ of the current layer is delta[..batch × n_out]; the next goes to scratch.
        let [mut delta, mut scratch] = std::mem::take(&mut cache.deltas);
        grow(&mut delta, d_output.len());
        delta[..d_output.len()].copy_from_slice(d_output);
        let mut offsets = Vec::with_capacity(depth - 1);
        let mut offset = 0;
        for w in self.sizes.windows(2) {
            offsets.push(offset);
            offset += w[0] * w[1] + w[1];
        }
        for l in (0..depth - 1).rev() {
            let (n_in, n_out) = (self.sizes[l], self.sizes[l + 1]);
            let off = offsets[l];
            let input = &cache.layers[l];
            let big = batch * n_in * n_out >= GEMM_WORK;
            let delta_l = &delta[..batch * n_out];
            {
                let (gw, gb) = grad[off..off + n_in * n_out + n_out].split_at_mut(n_in * n_out);
                if big {
                    // ∂W += Xᵀ δ, ∂b += Σ_r δ_r.
                    gemm::matmul(
                        gw,
                        true,
                        MatRef::row_major(input, batch, n_in).t(),
                        MatRef::row_major(delta_l, batch, n_out),
                    );
                    for d in delta_l.chunks_exact(n_out) {
                        for (g, &dv) in gb.iter_mut().zip(d) {
                            *g += dv;
                        }
                    }
                }
                for r in 0..if big { 0 } else { batch } {
                    let d = &delta_l[r * n_out..(r + 1) * n_out];
                    for (g, &dv) in gb.iter_mut().zip(d) {
                        *g += dv;
                    }
                    for (i, &xi) in input[r * n_in..(r + 1) * n_in].iter().enumerate() {
                        if xi != 0.0 {
                            for (g, &dv) in gw[i * n_out..(i + 1) * n_out].iter_mut().zip(d) {
                                *g += xi * dv;
                            }
                        }
                    }
                }
            }
            if l == 0 {
                break;
            }
            // δ_{l−1} = (δ_l Wᵀ) ⊙ act'(input of layer l).
            let weights = &self.params[off..off + n_in * n_out];
            grow(&mut scratch, batch * n_in);
            let next = &mut scratch[..batch * n_in];
            if big {
                // gemm writes every entry.
                gemm::matmul(
                    next,
                    false,
                    MatRef::row_major(delta_l, batch, n_out),
                    MatRef::row_major(weights, n_in, n_out).t(),
                );
                for (s, &y) in next.iter_mut().zip(input) {
                    *s *= self.activation.slope_from_output(y);
                }
            } else {
                // Written only where the slope is non-zero.
                next.fill(0.0);
                for r in 0..batch {
                    let d = &delta_l[r * n_out..(r + 1) * n_out];
                    for i in 0..n_in {
                        let y = input[r * n_in + i];
                        let slope = self.activation.slope_from_output(y);
                        if slope != 0.0 {
                            let row = &weights[i * n_out..(i + 1) * n_out];
                            let s: f32 = row.iter().zip(d).map(|(w, dv)| w * dv).sum();
                            next[r * n_in + i] = s * slope;
                        }
                    }
                }
            }
            std::mem::swap(&mut delta, &mut scratch);
        }
        cache.deltas = [delta, scratch];
    }
}

/// Adds `bias` (one value per column) to every row of `values`.
fn add_bias_rows(values: &mut [f32], bias: &[f32]) {
    for row in values.chunks_exact_mut(bias.len().max(1)) {
        row.iter_mut().zip(bias).for_each(|(v, &b)| *v += b);
    }
}

/// Makes `buffer` at least `len` long (zeroing only what is new).
fn grow(buffer: &mut Vec<f32>, len: usize) {
    if buffer.len() < len {
        buffer.resize(len, 0.0);
    }
}

/// `out += a·w` for `a` `batch × n_in` and `w` `n_in × n_out`, row-major (gemm for
/// large products, as the forward pass).
fn add_product(out: &mut [f32], a: &[f32], w: &[f32], batch: usize, n_in: usize, n_out: usize) {
    if batch * n_in * n_out >= GEMM_WORK {
        gemm::matmul(
            out,
            true,
            MatRef::row_major(a, batch, n_in),
            MatRef::row_major(w, n_in, n_out),
        );
        return;
    }
    for (r, row) in out.chunks_exact_mut(n_out).enumerate() {
        for (i, &ai) in a[r * n_in..(r + 1) * n_in].iter().enumerate() {
            for (o, &wij) in row.iter_mut().zip(&w[i * n_out..(i + 1) * n_out]) {
                *o += ai * wij;
            }
        }
    }
}

impl DenseMlp {
    /// The directional derivative of the last forward pass's outputs along a
    /// parameter direction `v` (`params().len()`): J·v with J = ∂y/∂θ, `batch ×
    /// outputs` — forward-mode, exact (TRPO's Fisher-vector products Jᵀ M J v need it).
    pub fn param_jvp(&self, cache: &DenseCache, v: &[f32]) -> Vec<f32> {
        assert_eq!(v.len(), self.params.len(), "direction length");
        let batch = cache.batch;
        let depth = self.sizes.len();
        // Tangent of layer l's input (zero for the network's input).
        let mut tangent = vec![0.0f32; batch * self.sizes[0]];
        let mut offset = 0;
        for l in 0..depth - 1 {
            let (n_in, n_out) = (self.sizes[l], self.sizes[l + 1]);
            let weights = &self.params[offset..offset + n_in * n_out];
            let d_weights = &v[offset..offset + n_in * n_out];
            let d_bias = &v[offset + n_in * n_out..offset + n_in * n_out + n_out];
            offset += n_in * n_out + n_out;
            let input = &cache.layers[l];
            // ż = ȧ·W + a·Ẇ + ḃ.
            let mut next = vec![0.0f32; batch * n_out];
            for row in next.chunks_exact_mut(n_out) {
                row.copy_from_slice(d_bias);
            }
            if l > 0 {
                add_product(&mut next, &tangent, weights, batch, n_in, n_out);
            }
            add_product(&mut next, input, d_weights, batch, n_in, n_out);
            if l + 2 < depth {
                // ȧ′ = act′(z) ż, the slope from the layer's output.
                for (t, &y) in next.iter_mut().zip(&cache.layers[l + 1]) {
                    *t *= self.activation.slope_from_output(y);
                }
            }
            tangent = next;
        }
        tangent
    }
}

impl DenseMlp {
    /// ∂(Σ_o d_output\[r, o\]·y\[r, o\])/∂x\[r\] for every row r of the last forward pass:
    /// the gradient with respect to the inputs (`batch × inputs`).
    pub fn input_gradient(&self, cache: &DenseCache, d_output: &[f32]) -> Vec<f32> {
        let batch = cache.batch;
        let depth = self.sizes.len();
        assert_eq!(d_output.len(), batch * self.outputs(), "d_output shape");
        let mut offsets = Vec::with_capacity(depth - 1);
        let mut offset = 0;
        for w in self.sizes.windows(2) {
            offsets.push(offset);
            offset += w[0] * w[1] + w[1];
        }
        let mut delta = d_output.to_vec();
        for l in (0..depth - 1).rev() {
            let (n_in, n_out) = (self.sizes[l], self.sizes[l + 1]);
            let weights = &self.params[offsets[l]..offsets[l] + n_in * n_out];
            let input = &cache.layers[l];
            let mut next = vec![0.0f32; batch * n_in];
            if batch * n_in * n_out >= GEMM_WORK {
                gemm::matmul(
                    &mut next,
                    false,
                    MatRef::row_major(&delta, batch, n_out),
                    MatRef::row_major(weights, n_in, n_out).t(),
                );
                if l > 0 {
                    for (s, &y) in next.iter_mut().zip(input) {
                        *s *= self.activation.slope_from_output(y);
                    }
                }
                delta = next;
                continue;
            }
            for r in 0..batch {
                let d = &delta[r * n_out..(r + 1) * n_out];
                for i in 0..n_in {
                    let row = &weights[i * n_out..(i + 1) * n_out];
                    let s: f32 = row.iter().zip(d).map(|(w, dv)| w * dv).sum();
                    // Hidden inputs pass back through their activation; raw inputs do not.
                    let slope = if l > 0 {
                        self.activation.slope_from_output(input[r * n_in + i])
                    } else {
                        1.0
                    };
                    next[r * n_in + i] = s * slope;
                }
            }
            delta = next;
        }
        delta
    }

    /// Forward pass with a tangent: for inputs `x` and input directions `dx` (both
    /// `batch × inputs`) returns y and ẏ = (∂y/∂x)·dx (`batch × outputs` each), and adds
    /// to `grad` the parameter gradient of Σ (alpha ⊙ y + beta ⊙ ẏ) — what training a
    /// control variate on its own input derivatives needs (forward over reverse; exact
    /// for ReLU and tanh).
    #[allow(clippy::too_many_arguments)]
    pub fn tangent_gradient(
        &self,
        x: &[f32],
        dx: &[f32],
        batch: usize,
        alpha: &[f32],
        beta: &[f32],
        grad: &mut [f32],
    ) -> (Vec<f32>, Vec<f32>) {
        let depth = self.sizes.len();
        assert_eq!(x.len(), batch * self.inputs(), "x shape");
        assert_eq!(dx.len(), x.len(), "dx shape");
        assert_eq!(grad.len(), self.params.len(), "gradient length");
        let mut offsets = Vec::with_capacity(depth - 1);
        let mut offset = 0;
        for w in self.sizes.windows(2) {
            offsets.push(offset);
            offset += w[0] * w[1] + w[1];
        }
        // Forward: per layer its inputs (h, ḣ) and pre-activations (p, ṗ).
        let (mut hs, mut dhs) = (vec![x.to_vec()], vec![dx.to_vec()]);
        let (mut pres, mut dpres) = (Vec::new(), Vec::new());
        for l in 0..depth - 1 {
            let (n_in, n_out) = (self.sizes[l], self.sizes[l + 1]);
            let weights = &self.params[offsets[l]..offsets[l] + n_in * n_out];
            let bias = &self.params[offsets[l] + n_in * n_out..offsets[l] + n_in * n_out + n_out];
            let (h, dh) = (&hs[l], &dhs[l]);
            let mut pre = vec![0.0f32; batch * n_out];
            let mut dpre = vec![0.0f32; batch * n_out];
            for r in 0..batch {
                let y = &mut pre[r * n_out..(r + 1) * n_out];
                let dy = &mut dpre[r * n_out..(r + 1) * n_out];
                y.copy_from_slice(bias);
                for i in 0..n_in {
                    let (xi, dxi) = (h[r * n_in + i], dh[r * n_in + i]);
                    for ((yo, dyo), &w) in y
                        .iter_mut()
                        .zip(dy.iter_mut())
                        .zip(&weights[i * n_out..(i + 1) * n_out])
                    {
                        *yo += xi * w;
                        *dyo += dxi * w;
                    }
                }
            }
            if l + 1 < depth - 1 {
                let act = self.activation;
                hs.push(pre.iter().map(|&p| act.apply(p)).collect());
                dhs.push(
                    pre.iter()
                        .zip(&dpre)
                        .map(|(&p, &dp)| act.slope(p) * dp)
                        .collect(),
                );
            }
            pres.push(pre);
            dpres.push(dpre);
        }
        let y = pres.last().expect("one layer").clone();
        let dy = dpres.last().expect("one layer").clone();
        // Reverse: adjoints of the pre-activation (a) and of its tangent (t).
        let mut a = alpha.to_vec();
        let mut t = beta.to_vec();
        for l in (0..depth - 1).rev() {
            let (n_in, n_out) = (self.sizes[l], self.sizes[l + 1]);
            let off = offsets[l];
            let (h, dh) = (&hs[l], &dhs[l]);
            {
                let (gw, gb) = grad[off..off + n_in * n_out + n_out].split_at_mut(n_in * n_out);
                for r in 0..batch {
                    let (ar, tr) = (
                        &a[r * n_out..(r + 1) * n_out],
                        &t[r * n_out..(r + 1) * n_out],
                    );
                    for (g, &av) in gb.iter_mut().zip(ar) {
                        *g += av;
                    }
                    for i in 0..n_in {
                        let (xi, dxi) = (h[r * n_in + i], dh[r * n_in + i]);
                        for ((g, &av), &tv) in
                            gw[i * n_out..(i + 1) * n_out].iter_mut().zip(ar).zip(tr)
                        {
                            *g += av * xi + tv * dxi;
                        }
                    }
                }
            }
            if l == 0 {
                break;
            }
            let weights = &self.params[off..off + n_in * n_out];
            let (pre, dpre) = (&pres[l - 1], &dpres[l - 1]);
            let mut na = vec![0.0f32; batch * n_in];
            let mut nt = vec![0.0f32; batch * n_in];
            for r in 0..batch {
                let (ar, tr) = (
                    &a[r * n_out..(r + 1) * n_out],
                    &t[r * n_out..(r + 1) * n_out],
                );
                for i in 0..n_in {
                    let row = &weights[i * n_out..(i + 1) * n_out];
                    let h_bar: f32 = row.iter().zip(ar).map(|(w, v)| w * v).sum();
                    let dh_bar: f32 = row.iter().zip(tr).map(|(w, v)| w * v).sum();
                    let (p, dp) = (pre[r * n_in + i], dpre[r * n_in + i]);
                    let act = self.activation;
                    na[r * n_in + i] = h_bar * act.slope(p) + dh_bar * act.curvature(p) * dp;
                    nt[r * n_in + i] = dh_bar * act.slope(p);
                }
            }
            a = na;
            t = nt;
        }
        (y, dy)
    }
}

/// Which flat optimiser, with its hyperparameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FlatOptimizerKind {
    /// Adam with PyTorch's semantics (bias-corrected moments, ε outside the root).
    Adam {
        /// First-moment decay.
        beta1: f32,
        /// Second-moment decay.
        beta2: f32,
        /// Denominator guard.
        eps: f32,
    },
    /// RMSProp with PyTorch's semantics: v ← αv + (1−α)g², θ ← θ − lr·g/(√v + ε).
    RmsProp {
        /// Squared-gradient decay.
        alpha: f32,
        /// Denominator guard.
        eps: f32,
    },
}

impl FlatOptimizerKind {
    /// Adam with β = (0.9, 0.999), ε = 1e-8.
    pub const ADAM: Self = Self::Adam {
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
    };
    /// RMSProp with α = 0.99, ε = 1e-8 (PyTorch's defaults).
    pub const RMSPROP: Self = Self::RmsProp {
        alpha: 0.99,
        eps: 1e-8,
    };

    /// `adam` or `rmsprop` with the defaults above.
    pub fn from_name(name: &str) -> Result<Self, String> {
        match name.to_ascii_lowercase().as_str() {
            "adam" => Ok(Self::ADAM),
            "rmsprop" => Ok(Self::RMSPROP),
            other => Err(format!("unknown optimizer `{other}`; known: adam, rmsprop")),
        }
    }
}

/// A gradient-descent optimiser over one flat parameter vector; its whole state is
/// the step count and one or two moment vectors.
#[derive(Clone, Debug, PartialEq)]
pub struct FlatOptimizer {
    kind: FlatOptimizerKind,
    learning_rate: f32,
    /// Global-norm gradient clipping threshold, if any.
    max_grad_norm: Option<f32>,
    step: u64,
    first: Vec<f32>,
    second: Vec<f32>,
}

impl FlatOptimizer {
    /// An optimiser for `len` parameters.
    pub fn new(
        kind: FlatOptimizerKind,
        learning_rate: f32,
        max_grad_norm: Option<f32>,
        len: usize,
    ) -> Self {
        Self {
            kind,
            learning_rate,
            max_grad_norm,
            step: 0,
            first: vec![0.0; len],
            second: vec![0.0; len],
        }
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// The learning rate.
    pub fn learning_rate(&self) -> f32 {
        self.learning_rate
    }

    /// Sets the learning rate (a schedule's next value).
    pub fn set_learning_rate(&mut self, learning_rate: f32) {
        self.learning_rate = learning_rate;
    }

    /// Forgets the step count and the moments, as a freshly created optimiser.
    pub fn reset(&mut self) {
        self.step = 0;
        self.first.fill(0.0);
        self.second.fill(0.0);
    }

    /// One descent step on `params` along `grad` (∂loss/∂params). `grad` is clipped in
    /// place when a maximum norm is set (its norm is computed only then).
    pub fn step(&mut self, params: &mut [f32], grad: &mut [f32]) {
        assert_eq!(params.len(), self.first.len(), "parameter count");
        assert_eq!(grad.len(), params.len(), "gradient length");
        if let Some(max) = self.max_grad_norm {
            let norm = grad.iter().map(|g| g * g).sum::<f32>().sqrt();
            if norm > max {
                let scale = max / (norm + 1e-6);
                grad.iter_mut().for_each(|g| *g *= scale);
            }
        }
        self.step += 1;
        let lr = self.learning_rate;
        match self.kind {
            FlatOptimizerKind::Adam { beta1, beta2, eps } => {
                let t = self.step as i32;
                let correction1 = 1.0 - beta1.powi(t);
                let correction2 = 1.0 - beta2.powi(t);
                let step_size = lr / correction1;
                let root2 = correction2.sqrt();
                let adam = AdamStep {
                    beta1,
                    beta2,
                    eps,
                    step_size,
                    root2,
                };
                let update = |p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]| {
                    adam::update(&adam, p, g, m, v)
                };
                // Element-wise, so splitting across threads changes no result.
                if params.len() >= PARALLEL_UPDATE {
                    use rayon::prelude::*;
                    params
                        .par_chunks_mut(UPDATE_CHUNK)
                        .zip(grad.par_chunks(UPDATE_CHUNK))
                        .zip(self.first.par_chunks_mut(UPDATE_CHUNK))
                        .zip(self.second.par_chunks_mut(UPDATE_CHUNK))
                        .for_each(|(((p, g), m), v)| update(p, g, m, v));
                } else {
                    update(params, grad, &mut self.first, &mut self.second);
                }
            }
            FlatOptimizerKind::RmsProp { alpha, eps } => {
                for ((p, &g), v) in params.iter_mut().zip(grad.iter()).zip(&mut self.second) {
                    *v = alpha * *v + (1.0 - alpha) * g * g;
                    *p -= lr * g / (v.sqrt() + eps);
                }
            }
        }
    }

    /// The state to checkpoint: (step count, first moments, second moments).
    pub fn state(&self) -> (u64, &[f32], &[f32]) {
        (self.step, &self.first, &self.second)
    }

    /// Restores a state saved with [`FlatOptimizer::state`].
    pub fn set_state(&mut self, step: u64, first: &[f32], second: &[f32]) -> Result<(), NnError> {
        if first.len() != self.first.len() || second.len() != self.second.len() {
            return Err(NnError::Shape(format!(
                "optimizer state for {} parameters, expected {}",
                first.len(),
                self.first.len()
            )));
        }
        self.step = step;
        self.first.copy_from_slice(first);
        self.second.copy_from_slice(second);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn loss(net: &DenseMlp, x: &[f32], batch: usize, weights: &[f32]) -> f64 {
        let mut cache = DenseCache::default();
        net.forward(x, batch, &mut cache);
        cache
            .output()
            .iter()
            .zip(weights)
            .map(|(&y, &w)| (y as f64).powi(2) * w as f64 + y as f64)
            .sum()
    }

    #[test]
    fn param_jvp_matches_central_differences() {
        // Small batches (plain loops) and a large one (gemm), tanh and ReLU.
        for (batch, activation) in [
            (3, DenseActivation::Tanh),
            (600, DenseActivation::Tanh),
            (5, DenseActivation::Relu),
        ] {
            let mut rng = Rng::new(5);
            let net = DenseMlp::new(&[6, 16, 12, 4], activation, &mut rng);
            let x: Vec<f32> = (0..batch * 6).map(|_| rng.normal() as f32).collect();
            let v: Vec<f32> = (0..net.params().len())
                .map(|_| rng.normal() as f32)
                .collect();
            let mut cache = DenseCache::default();
            net.forward(&x, batch, &mut cache);
            let jv = net.param_jvp(&cache, &v);
            let h = 1e-3f32;
            let at = |sign: f32| {
                let mut moved = net.clone();
                for (p, d) in moved.params_mut().iter_mut().zip(&v) {
                    *p += sign * h * d;
                }
                let mut c = DenseCache::default();
                moved.forward(&x, batch, &mut c);
                c.output().to_vec()
            };
            let (plus, minus) = (at(1.0), at(-1.0));
            let scale = jv.iter().map(|v| v.abs()).fold(0.0f32, f32::max);
            for i in 0..jv.len() {
                let fd = (plus[i] - minus[i]) / (2.0 * h);
                assert!(
                    (fd - jv[i]).abs() < 2e-2 * scale.max(1.0),
                    "batch {batch} [{i}]: {fd} vs {}",
                    jv[i]
                );
            }
        }
    }

    #[test]
    fn blocked_products_agree_with_the_plain_loop() {
        // Batched, these layers exceed GEMM_WORK; one row at a time they do not.
        let mut rng = Rng::new(11);
        let net = DenseMlp::new(&[64, 48, 40, 8], DenseActivation::LeakyRelu(0.2), &mut rng);
        let batch = 32;
        assert!(batch * 64 * 48 >= GEMM_WORK && 64 * 48 < GEMM_WORK);
        let x: Vec<f32> = (0..batch * 64).map(|_| rng.normal() as f32).collect();
        let d_out: Vec<f32> = (0..batch * 8).map(|_| rng.normal() as f32).collect();
        let mut cache = DenseCache::default();
        net.forward(&x, batch, &mut cache);
        let output = cache.output().to_vec();
        let input_grad = net.input_gradient(&cache, &d_out);
        let mut grad = vec![0.0; net.params().len()];
        net.backward(&mut cache, &d_out, &mut grad);
        let mut row_grad = vec![0.0; net.params().len()];
        for r in 0..batch {
            let mut one = DenseCache::default();
            net.forward(&x[r * 64..(r + 1) * 64], 1, &mut one);
            for (a, b) in one.output().iter().zip(&output[r * 8..(r + 1) * 8]) {
                assert!((a - b).abs() < 1e-5, "output {a} vs {b}");
            }
            let d = &d_out[r * 8..(r + 1) * 8];
            for (a, b) in net
                .input_gradient(&one, d)
                .iter()
                .zip(&input_grad[r * 64..(r + 1) * 64])
            {
                assert!((a - b).abs() < 1e-5, "input gradient {a} vs {b}");
            }
            net.backward(&mut one, d, &mut row_grad);
        }
        for (a, b) in row_grad.iter().zip(&grad) {
            assert!(
                (a - b).abs() < 1e-4 * (1.0 + a.abs()),
                "gradient {a} vs {b}"
            );
        }
    }

    #[test]
    fn sparse_binary_prediction_equals_the_dense_forward_pass() {
        let mut rng = Rng::new(5);
        let net = DenseMlp::new(&[12, 7, 5, 3], DenseActivation::LeakyRelu(0.2), &mut rng);
        // Three rows of 4 one-hot variables with 3 categories each.
        let active: Vec<u32> = (0..3)
            .flat_map(|r| (0..4).map(move |k| (k * 3 + (r + k) % 3) as u32))
            .collect();
        let mut dense = vec![0.0f32; 3 * 12];
        for (r, row) in active.chunks(4).enumerate() {
            row.iter().for_each(|&i| dense[r * 12 + i as usize] = 1.0);
        }
        let mut cache = DenseCache::default();
        net.forward(&dense, 3, &mut cache);
        let sparse = net.predict_sparse_binary(&active, 4, &mut Default::default());
        for (a, b) in sparse.iter().zip(cache.output()) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
    }

    #[test]
    fn backward_matches_finite_differences() {
        for activation in [
            DenseActivation::Relu,
            DenseActivation::Tanh,
            DenseActivation::LeakyRelu(0.2),
        ] {
            let mut rng = Rng::new(3);
            let net = DenseMlp::new(&[3, 5, 4, 2], activation, &mut rng);
            let batch = 4;
            let x: Vec<f32> = (0..batch * 3).map(|_| rng.normal() as f32).collect();
            let w: Vec<f32> = (0..batch * 2).map(|_| rng.normal() as f32).collect();
            let mut cache = DenseCache::default();
            net.forward(&x, batch, &mut cache);
            let d_out: Vec<f32> = cache
                .output()
                .iter()
                .zip(&w)
                .map(|(&y, &wi)| 2.0 * y * wi + 1.0)
                .collect();
            let mut grad = vec![0.0; net.params().len()];
            net.backward(&mut cache, &d_out, &mut grad);
            let h = 1e-2f32;
            for (k, &g) in grad.iter().enumerate() {
                let mut plus = net.clone();
                plus.params_mut()[k] += h;
                let mut minus = net.clone();
                minus.params_mut()[k] -= h;
                let fd =
                    (loss(&plus, &x, batch, &w) - loss(&minus, &x, batch, &w)) / (2.0 * h as f64);
                let g = g as f64;
                assert!(
                    (fd - g).abs() <= 2e-2 * (1.0 + g.abs()),
                    "{activation:?} param {k}: backward {g}, finite difference {fd}"
                );
            }
        }
    }

    #[test]
    fn input_and_tangent_gradients_match_finite_differences() {
        for activation in [DenseActivation::Relu, DenseActivation::Tanh] {
            let mut rng = Rng::new(9);
            let net = DenseMlp::new(&[3, 6, 5, 1], activation, &mut rng);
            let batch = 2;
            let x: Vec<f32> = (0..batch * 3).map(|_| rng.normal() as f32).collect();
            let dx: Vec<f32> = (0..batch * 3).map(|_| rng.normal() as f32).collect();
            let (alpha, beta) = ([0.7f32, -1.2], [1.5f32, 0.4]);
            let out = |net: &DenseMlp, x: &[f32]| -> Vec<f64> {
                let mut cache = DenseCache::default();
                net.forward(x, batch, &mut cache);
                cache.output().iter().map(|&v| v as f64).collect()
            };
            // ∂y/∂x against central differences in x.
            let mut cache = DenseCache::default();
            net.forward(&x, batch, &mut cache);
            let gx = net.input_gradient(&cache, &[1.0, 1.0]);
            let h = 1e-2f32;
            for k in 0..x.len() {
                let (mut xp, mut xm) = (x.clone(), x.clone());
                xp[k] += h;
                xm[k] -= h;
                let fd = (out(&net, &xp)[k / 3] - out(&net, &xm)[k / 3]) / (2.0 * h as f64);
                assert!(
                    (fd - gx[k] as f64).abs() < 2e-2 * (1.0 + fd.abs()),
                    "{activation:?} dy/dx[{k}]"
                );
            }
            // The objective Σ α y + β ẏ and its parameter gradient.
            let objective = |net: &DenseMlp| -> f64 {
                let mut g = vec![0.0; net.params().len()];
                let (y, dy) = net.tangent_gradient(&x, &dx, batch, &alpha, &beta, &mut g);
                (0..batch)
                    .map(|r| alpha[r] as f64 * y[r] as f64 + beta[r] as f64 * dy[r] as f64)
                    .sum()
            };
            let mut grad = vec![0.0; net.params().len()];
            let (_, dy) = net.tangent_gradient(&x, &dx, batch, &alpha, &beta, &mut grad);
            // ẏ is the input gradient dotted with dx.
            for r in 0..batch {
                let jd: f32 = (0..3).map(|i| gx[r * 3 + i] * dx[r * 3 + i]).sum();
                assert!(
                    (jd - dy[r]).abs() < 1e-4,
                    "{activation:?} ẏ[{r}] {} vs {jd}",
                    dy[r]
                );
            }
            for (k, &g) in grad.iter().enumerate() {
                let (mut plus, mut minus) = (net.clone(), net.clone());
                plus.params_mut()[k] += h;
                minus.params_mut()[k] -= h;
                let fd = (objective(&plus) - objective(&minus)) / (2.0 * h as f64);
                assert!(
                    (fd - g as f64).abs() < 3e-2 * (1.0 + fd.abs()),
                    "{activation:?} param {k}: {g} vs finite difference {fd}"
                );
            }
        }
    }

    #[test]
    fn single_and_batch_forward_agree() {
        let mut rng = Rng::new(5);
        let net = DenseMlp::new(&[4, 10, 10, 2], DenseActivation::Relu, &mut rng);
        let x: Vec<f32> = (0..3 * 4).map(|_| rng.normal() as f32).collect();
        let mut cache = DenseCache::default();
        net.forward(&x, 3, &mut cache);
        let mut scratch = [Vec::new(), Vec::new()];
        let mut out = [0.0; 2];
        for r in 0..3 {
            net.forward_one(&x[r * 4..(r + 1) * 4], &mut out, &mut scratch);
            assert_eq!(&out, &cache.output()[r * 2..(r + 1) * 2]);
        }
    }

    #[test]
    fn adam_minimises_a_quadratic_and_restores_exactly() {
        let target = [1.0f32, -2.0, 0.5];
        let mut params = vec![0.0f32; 3];
        let mut opt = FlatOptimizer::new(FlatOptimizerKind::ADAM, 0.05, None, 3);
        for step in 0..2000 {
            let mut grad: Vec<f32> = params
                .iter()
                .zip(&target)
                .map(|(p, t)| 2.0 * (p - t))
                .collect();
            if step == 1000 {
                // A copy restored from the saved state takes the identical next steps.
                let (s, m, v) = opt.state();
                let mut restored = FlatOptimizer::new(FlatOptimizerKind::ADAM, 0.05, None, 3);
                restored.set_state(s, m, v).unwrap();
                let (mut p1, mut p2) = (params.clone(), params.clone());
                opt.clone().step(&mut p1, &mut grad.clone());
                restored.step(&mut p2, &mut grad.clone());
                assert_eq!(p1, p2);
            }
            opt.step(&mut params, &mut grad);
        }
        for (p, t) in params.iter().zip(&target) {
            assert!((p - t).abs() < 1e-3, "{p} vs {t}");
        }
    }
}
