//! The policy and critic networks, their optimisers, and the categorical-policy
//! arithmetic (softmax, entropy and their gradients with respect to the logits).

use probrl_estimators::Rng;
use probrl_estimators::categorical::log_softmax_into;
use probrl_nn::{
    DenseActivation, DenseMlp, FlatOptimizer, FlatOptimizerKind, Net, NetBackend, NetCache,
};

use crate::checkpoint::{Checkpointable, State, join};
use crate::error::TrainError;

/// A network and its optimiser.
#[derive(Clone, Debug)]
pub struct Learner {
    /// The network.
    pub net: Net,
    optimizer: FlatOptimizer,
    cache: NetCache,
    inputs: Vec<f32>,
}

impl Learner {
    /// A `inputs → spec.hidden → outputs` network and its optimiser.
    pub fn build(
        inputs: usize,
        outputs: usize,
        learning_rate: f64,
        spec: &NetSpec,
        rng: &mut Rng,
    ) -> Self {
        let mut sizes = vec![inputs];
        sizes.extend(&spec.hidden);
        sizes.push(outputs);
        let dense = if spec.authors_init {
            DenseMlp::new_normal(&sizes, spec.activation, 0.3, 0.1, rng)
        } else {
            DenseMlp::new(&sizes, spec.activation, rng)
        };
        let net = Net::on(dense, &spec.backend);
        let clip = (spec.max_grad_norm > 0.0).then_some(spec.max_grad_norm as f32);
        let optimizer = FlatOptimizer::new(
            spec.optimizer,
            learning_rate as f32,
            clip,
            net.params().len(),
        );
        Self {
            net,
            optimizer,
            cache: NetCache::default(),
            inputs: Vec::new(),
        }
    }

    /// The network as a [`DenseMlp`]: the Ch. 2 agents' networks, which
    /// [`crate::episodic::net_spec`] always puts on the dense backend.
    ///
    /// # Panics
    /// If the network was built on another backend.
    pub fn dense(&self) -> &DenseMlp {
        match &self.net {
            Net::Dense(net) => net,
            Net::Burn(_) => panic!("a Ch. 2 agent's network is dense"),
        }
    }

    /// Forward pass over `batch` inputs in `f32` (`batch × inputs`); keeps the
    /// activations for [`Learner::gradient`] and [`Learner::input_gradient`].
    pub fn forward_f32(&mut self, x: &[f32], batch: usize) -> &[f32] {
        self.net.forward(x, batch, &mut self.cache);
        self.cache.output()
    }

    /// The network and the cache of its last forward pass, borrowed apart (to run a
    /// second pass beside the cached one).
    pub fn parts(&mut self) -> (&Net, &mut NetCache) {
        (&self.net, &mut self.cache)
    }

    /// ∂(Σ d_output·y)/∂x of the last forward pass (`batch × inputs`).
    pub fn input_gradient(&mut self, d_output: &[f32]) -> Vec<f32> {
        self.net.input_gradient(&mut self.cache, d_output)
    }

    /// Forward pass over `batch` inputs given in `f64` (`batch × inputs`); returns the
    /// outputs and keeps the activations for [`Learner::gradient`].
    pub fn forward(&mut self, x: &[f64], batch: usize) -> &[f32] {
        self.inputs.clear();
        self.inputs.extend(x.iter().map(|&v| v as f32));
        self.net.forward(&self.inputs, batch, &mut self.cache);
        self.cache.output()
    }

    /// The gradient of a loss whose derivative with respect to the last forward pass's
    /// outputs is `d_output`.
    pub fn gradient(&mut self, d_output: &[f32]) -> Result<Vec<f32>, TrainError> {
        if let Some(i) = first_non_finite(d_output) {
            return Err(TrainError::NonFinite(format!(
                "loss derivative [{i}] = {}",
                d_output[i]
            )));
        }
        let mut grad = vec![0.0; self.net.params().len()];
        self.net.backward(&mut self.cache, d_output, &mut grad);
        if let Some(i) = first_non_finite(&grad) {
            return Err(TrainError::NonFinite(format!(
                "gradient [{i}] = {}",
                grad[i]
            )));
        }
        Ok(grad)
    }

    /// One optimiser step along `grad` (∂loss/∂params).
    pub fn apply(&mut self, mut grad: Vec<f32>) {
        self.optimizer.step(self.net.params_mut(), &mut grad);
    }

    /// Sets the optimiser's learning rate (a schedule's next value).
    pub fn set_learning_rate(&mut self, learning_rate: f64) {
        self.optimizer.set_learning_rate(learning_rate as f32);
    }

    /// Re-creates the optimiser (step count and moments back to zero).
    pub fn reset_optimizer(&mut self) {
        self.optimizer.reset();
    }
}

/// The network's parameters (`key.params`) and its optimiser's state
/// (`key.optimizer.…`).
impl Checkpointable for Learner {
    fn state(&mut self, key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.part(key, &mut self.net)?;
        s.part(&join(key, "optimizer"), &mut self.optimizer)
    }
}

/// Rows per chunk of [`chunked_outputs`] and [`chunked_gradient`]: a fixed number, so
/// that the chunks — and the bits — do not depend on the thread count.
pub const ROW_CHUNK: usize = 2048;

/// Which pass a scratch cache last held: its rows and the network's shape.
type PassKey = (usize, usize, usize, usize);

/// Scratch caches kept per thread, most recently used last.
const PASS_CACHES: usize = 4;

/// A thread's scratch caches with the pass each last held, and its input-row buffer.
type Scratch = (Vec<(PassKey, NetCache)>, Vec<f32>);

thread_local! {
    /// Each thread's forward caches for passes whose activations are not kept, one per
    /// recent (rows, network shape), and a buffer for input rows: a pass of a shape seen
    /// before then allocates and zeroes nothing (a cache switched between batch sizes
    /// would re-zero its activation buffers every time it grows).
    static SCRATCH: std::cell::Cell<Scratch> =
        const { std::cell::Cell::new((Vec::new(), Vec::new())) };
}

/// Runs `pass` with this thread's scratch cache for `rows` rows of `net` and its input
/// buffer. Taken out of the thread-local, not borrowed: a pass that runs chunked passes
/// itself still works.
fn with_scratch<R>(
    net: &Net,
    rows: usize,
    pass: impl FnOnce(&mut NetCache, &mut Vec<f32>) -> R,
) -> R {
    let key = (rows, net.inputs(), net.outputs(), net.params().len());
    let (mut caches, mut buffer) = SCRATCH.take();
    let mut cache = match caches.iter().position(|(k, _)| *k == key) {
        Some(i) => caches.remove(i).1,
        None => {
            if caches.len() == PASS_CACHES {
                caches.remove(0);
            }
            NetCache::default()
        }
    };
    let out = pass(&mut cache, &mut buffer);
    caches.push((key, cache));
    SCRATCH.set((caches, buffer));
    out
}

/// `net`'s outputs over `rows` inputs (`rows × inputs`, f32) in one pass through this
/// thread's scratch cache, for passes whose activations are not needed afterwards.
pub fn scratch_outputs(net: &Net, inputs: &[f32], rows: usize) -> Vec<f32> {
    with_scratch(net, rows, |cache, _| {
        net.forward(inputs, rows, cache);
        cache.output().to_vec()
    })
}

/// `net`'s outputs over `rows` inputs (`rows × inputs`, f32), computed in chunks of
/// [`ROW_CHUNK`] rows on the rayon pool; the same bits for any thread count.
pub fn chunked_outputs(net: &Net, inputs: &[f32], rows: usize) -> Vec<f32> {
    let width = inputs.len() / rows.max(1);
    chunked_outputs_with(net, rows, |range, out| {
        out.extend_from_slice(&inputs[range.start * width..range.end * width]);
    })
}

/// [`chunked_outputs`] over rows that `fill(rows, buffer)` appends to `buffer` (rows
/// `rows.start..rows.end`, `inputs` values each) chunk by chunk, on the thread that
/// runs the chunk: the whole input batch never exists at once, and building it runs
/// in parallel. The chunks, and so the bits, are those of [`chunked_outputs`].
pub fn chunked_outputs_with(
    net: &Net,
    rows: usize,
    fill: impl Fn(std::ops::Range<usize>, &mut Vec<f32>) + Sync,
) -> Vec<f32> {
    use rayon::prelude::*;
    let outs = net.outputs();
    let mut output = vec![0.0; rows * outs];
    output
        .par_chunks_mut(ROW_CHUNK * outs.max(1))
        .enumerate()
        .for_each(|(i, out)| {
            let start = i * ROW_CHUNK;
            let range = start..(start + ROW_CHUNK).min(rows);
            with_scratch(net, range.len(), |cache, inputs| {
                inputs.clear();
                fill(range.clone(), inputs);
                net.forward(inputs, range.len(), cache);
                out.copy_from_slice(cache.output());
            })
        });
    output
}

/// ∂loss/∂params of a loss that sums over rows, over `rows` inputs in chunks of
/// [`ROW_CHUNK`] on the rayon pool: `d_loss(first_row, outputs)` gives a chunk's
/// ∂loss/∂outputs and its part of the loss; the chunks' gradients and losses are
/// added in order, so the bits do not depend on the thread count.
pub fn chunked_gradient(
    net: &Net,
    inputs: &[f32],
    rows: usize,
    d_loss: impl Fn(usize, &[f32]) -> (Vec<f32>, f64) + Sync,
) -> Result<(Vec<f32>, f64), TrainError> {
    use rayon::prelude::*;
    let width = inputs.len() / rows.max(1);
    let parts: Vec<(Vec<f32>, f64)> = inputs
        .par_chunks(ROW_CHUNK * width.max(1))
        .enumerate()
        .map(|(i, chunk)| {
            let rows = chunk.len() / width;
            with_scratch(net, rows, |cache, _| {
                net.forward(chunk, rows, cache);
                let (d_out, loss) = d_loss(i * ROW_CHUNK, cache.output());
                let mut grad = vec![0.0; net.params().len()];
                net.backward(cache, &d_out, &mut grad);
                (grad, loss)
            })
        })
        .collect();
    let mut total = vec![0.0; net.params().len()];
    let mut loss = 0.0;
    for (grad, l) in parts {
        total.iter_mut().zip(&grad).for_each(|(t, g)| *t += g);
        loss += l;
    }
    if let Some(i) = first_non_finite(&total) {
        return Err(TrainError::NonFinite(format!(
            "gradient [{i}] = {}",
            total[i]
        )));
    }
    Ok((total, loss))
}

/// The index of the first NaN or infinity in `values`. A gradient check on every
/// step: the exponent test is OR-ed over blocks, a loop the compiler vectorises (a
/// scan that stops at the first hit does not), and only a block with a hit is searched.
pub fn first_non_finite(values: &[f32]) -> Option<usize> {
    const BLOCK: usize = 256;
    const EXPONENT: u32 = 0x7f80_0000;
    values.chunks(BLOCK).enumerate().find_map(|(b, block)| {
        let hits = block.iter().fold(0u32, |hits, v| {
            hits | u32::from(v.to_bits() & EXPONENT == EXPONENT)
        });
        (hits != 0)
            .then(|| block.iter().position(|v| !v.is_finite()))
            .flatten()
            .map(|i| b * BLOCK + i)
    })
}

/// A hidden-layer activation as a config value: `"relu"` or `"tanh"`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HiddenActivation {
    /// max(0, x).
    Relu,
    /// tanh(x).
    Tanh,
}

impl From<HiddenActivation> for DenseActivation {
    fn from(activation: HiddenActivation) -> Self {
        match activation {
            HiddenActivation::Relu => DenseActivation::Relu,
            HiddenActivation::Tanh => DenseActivation::Tanh,
        }
    }
}

/// How [`Learner::build`] makes a network and its optimiser.
#[derive(Clone, Debug)]
pub struct NetSpec {
    /// Hidden layer widths.
    pub hidden: Vec<usize>,
    /// Hidden activation.
    pub activation: DenseActivation,
    /// Weights N(0, 0.3²) and biases 0.1 (the ARSM authors' code) instead of
    /// PyTorch's uniform ±1/√fan_in.
    pub authors_init: bool,
    /// Adam or RMSProp.
    pub optimizer: FlatOptimizerKind,
    /// Global gradient-norm clipping (0 = none).
    pub max_grad_norm: f64,
    /// Where the network runs.
    pub backend: NetBackend,
}

impl NetSpec {
    /// ReLU layers of `hidden` widths, PyTorch's initialisation, Adam, no clipping, on
    /// `backend` — the networks of SAC, TD3 and IDAC (Table C.1: 2×256).
    pub fn relu_adam(hidden: &[usize], backend: &NetBackend) -> Self {
        Self {
            hidden: hidden.to_vec(),
            activation: DenseActivation::Relu,
            authors_init: false,
            optimizer: FlatOptimizerKind::ADAM,
            max_grad_norm: 0.0,
            backend: backend.clone(),
        }
    }
}

/// A learned temperature α = e^η of the maximum-entropy objective (SAC's eq. 18, IDAC's
/// eq. 4.17): η, its Adam state and the target entropy H̄ = −scale·dim(A).
#[derive(Clone, Debug)]
pub struct Temperature {
    log_alpha: [f32; 1],
    optimizer: FlatOptimizer,
    target_entropy: f32,
    learn: bool,
}

impl Temperature {
    /// α starting at `alpha`, Adam at `learning_rate`, H̄ = −`target_entropy_scale`·`act_dim`;
    /// kept fixed unless `learn`.
    pub fn new(
        alpha: f64,
        learning_rate: f64,
        target_entropy_scale: f64,
        act_dim: usize,
        learn: bool,
    ) -> Self {
        Self {
            log_alpha: [(alpha as f32).ln()],
            optimizer: FlatOptimizer::new(FlatOptimizerKind::ADAM, learning_rate as f32, None, 1),
            target_entropy: -(target_entropy_scale * act_dim as f64) as f32,
            learn,
        }
    }

    /// α = e^η.
    pub fn alpha(&self) -> f32 {
        self.log_alpha[0].exp()
    }

    /// η = log α.
    pub fn log_alpha(&self) -> f32 {
        self.log_alpha[0]
    }

    /// η, mutable (for the finite-difference tests).
    pub fn log_alpha_mut(&mut self) -> &mut [f32] {
        &mut self.log_alpha
    }

    /// The target entropy H̄.
    pub fn target_entropy(&self) -> f32 {
        self.target_entropy
    }

    /// One Adam step along ∂J/∂η (none when α is fixed).
    pub fn step(&mut self, gradient: f32) {
        if self.learn {
            let mut g = [gradient];
            self.optimizer.step(&mut self.log_alpha, &mut g);
        }
    }
}

/// η (`key`) and its optimiser's state (`key.optimizer.…`); SAC and IDAC keep it under
/// `log_alpha`.
impl Checkpointable for Temperature {
    fn state(&mut self, key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.tensor_exact(key, &mut self.log_alpha)?;
        s.part(&join(key, "optimizer"), &mut self.optimizer)
    }
}

/// Soft target update θ′ ← (1 − τ)·θ′ + τ·θ, computed as PyTorch's
/// `target.mul_(1 − τ).add_(θ, alpha=τ)` (Stable-Baselines3's `polyak_update`).
pub fn polyak_update(target: &mut [f32], online: &[f32], tau: f32) {
    assert_eq!(
        target.len(),
        online.len(),
        "target and online networks differ"
    );
    let keep = 1.0 - tau;
    for (t, &p) in target.iter_mut().zip(online) {
        *t = *t * keep + tau * p;
    }
}

/// `[rows of a | rows of b]`, `batch × (da + db)`: the critic input s ⊕ a.
pub fn concat_rows(a: &[f32], da: usize, b: &[f32], db: usize, out: &mut Vec<f32>) {
    out.clear();
    for (ra, rb) in a.chunks_exact(da).zip(b.chunks_exact(db)) {
        out.extend_from_slice(ra);
        out.extend_from_slice(rb);
    }
}

/// Per-thread buffers for evaluating a policy one observation at a time.
#[derive(Clone, Debug, Default)]
pub struct Actor {
    obs: Vec<f32>,
    out: Vec<f32>,
    scratch: [Vec<f32>; 2],
    /// The logits of the last call, in `f64`.
    pub logits: Vec<f64>,
}

impl Actor {
    /// The logits of `net` at `obs` (also kept in `self.logits`); an error if any is
    /// not finite.
    pub fn logits(&mut self, net: &DenseMlp, obs: &[f64]) -> Result<&[f64], TrainError> {
        self.obs.clear();
        self.obs.extend(obs.iter().map(|&v| v as f32));
        self.out.resize(net.outputs(), 0.0);
        net.forward_one(&self.obs, &mut self.out, &mut self.scratch);
        self.logits.clear();
        self.logits.extend(self.out.iter().map(|&v| v as f64));
        if let Some(i) = self.logits.iter().position(|v| !v.is_finite()) {
            return Err(TrainError::NonFinite(format!(
                "policy logit [{i}] = {} at observation {obs:?}",
                self.logits[i]
            )));
        }
        Ok(&self.logits)
    }
}

/// A diagonal Gaussian policy's action at `obs`: μ = `net`(obs), a = μ + σ·ε with
/// σ = e^{log_std} (a = μ when `deterministic`), into `action`.
pub fn gaussian_act(
    actor: &mut Actor,
    net: &DenseMlp,
    log_std: &[f32],
    obs: &[f64],
    deterministic: bool,
    rng: &mut Rng,
    action: &mut [f64],
) -> Result<(), TrainError> {
    let mean = actor.logits(net, obs)?;
    for (k, a) in action.iter_mut().enumerate() {
        *a = if deterministic {
            mean[k]
        } else {
            mean[k] + (log_std[k] as f64).exp() * rng.normal()
        };
    }
    Ok(())
}

/// Entropy H = −Σ p log p and its gradient ∂H/∂φ_c = −p_c (log p_c + H), added
/// `scale`-weighted to `grad`.
pub fn entropy_and_gradient(probs: &[f64], log_probs: &[f64], scale: f64, grad: &mut [f64]) -> f64 {
    let entropy: f64 = -probs.iter().zip(log_probs).map(|(p, l)| p * l).sum::<f64>();
    for ((g, p), l) in grad.iter_mut().zip(probs).zip(log_probs) {
        *g += scale * (-p * (l + entropy));
    }
    entropy
}

/// The score-function policy loss L = −mean_t(log π(a_t|s_t)·A_t) − α·mean_t H(π(·|s_t))
/// over `T × C` logits: returns (∂L/∂φ as `f32`, L, mean entropy).
pub fn policy_gradient_loss(
    logits: &[f64],
    actions: &[usize],
    advantages: &[f64],
    entropy_coef: f64,
    categories: usize,
) -> (Vec<f32>, f64, f64) {
    let n = actions.len();
    let inv_n = 1.0 / n as f64;
    let mut d = vec![0.0f64; n * categories];
    let (mut probs, mut log_probs) = (Vec::new(), Vec::new());
    let (mut loss, mut entropy_sum) = (0.0, 0.0);
    for t in 0..n {
        let row = &logits[t * categories..(t + 1) * categories];
        log_softmax_into(row, &mut probs, &mut log_probs);
        let a = actions[t];
        let adv = advantages[t];
        loss -= inv_n * log_probs[a] * adv;
        let g = &mut d[t * categories..(t + 1) * categories];
        // ∂ log π(a)/∂φ_c = 1[c = a] − p_c.
        for (c, gc) in g.iter_mut().enumerate() {
            *gc -= inv_n * adv * (f64::from(c == a) - probs[c]);
        }
        let h = entropy_and_gradient(&probs, &log_probs, -entropy_coef * inv_n, g);
        entropy_sum += h;
        loss -= entropy_coef * inv_n * h;
    }
    (
        d.iter().map(|&v| v as f32).collect(),
        loss,
        entropy_sum * inv_n,
    )
}

/// The deterministic policy gradient (DDPG, TD3's step 4) from the actor's cached pass
/// μ(s) over `batch.obs`: the gradient of −mean Q(s, tanh μ(s)) for the actor, and the
/// loss. `x` is scratch.
pub fn deterministic_policy_gradient(
    actor: &mut Learner,
    (critic, critic_cache): (&Net, &mut NetCache),
    (d, a): (usize, usize),
    batch: &crate::replay::Minibatch,
    x: &mut Vec<f32>,
) -> Result<(Vec<f32>, f64), TrainError> {
    let b = batch.len;
    let mu: Vec<f32> = actor.parts().1.output().iter().map(|o| o.tanh()).collect();
    concat_rows(&batch.obs, d, &mu, a, x);
    critic.forward(x, b, critic_cache);
    let q = critic_cache.output();
    let loss = -q.iter().map(|&v| f64::from(v)).sum::<f64>() / b as f64;
    let g = critic.input_gradient(critic_cache, &vec![-1.0 / b as f32; b]);
    let width = d + a;
    let d_out: Vec<f32> = (0..b * a)
        .map(|k| {
            let (r, i) = (k / a, k % a);
            g[r * width + d + i] * (1.0 - mu[k] * mu[k])
        })
        .collect();
    Ok((actor.gradient(&d_out)?, loss))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn policy_gradient_loss_matches_finite_differences() {
        let logits = [0.3, -0.2, 1.0, 0.5, 0.1, -1.0];
        let actions = [2, 0];
        let adv = [1.5, -0.7];
        let (d, loss, _) = policy_gradient_loss(&logits, &actions, &adv, 0.05, 3);
        let h = 1e-6;
        for k in 0..logits.len() {
            let mut plus = logits;
            plus[k] += h;
            let fd = (policy_gradient_loss(&plus, &actions, &adv, 0.05, 3).1 - loss) / h;
            assert!((fd - d[k] as f64).abs() < 1e-4, "{k}: {fd} vs {}", d[k]);
        }
    }

    #[test]
    fn first_non_finite_finds_the_first_nan_or_infinity() {
        let mut values: Vec<f32> = (0..1000).map(|i| i as f32 - 500.0).collect();
        values[3] = f32::MAX;
        values[4] = f32::from_bits(1); // subnormal: finite
        assert_eq!(first_non_finite(&values), None);
        assert_eq!(first_non_finite(&[]), None);
        for (at, bad) in [
            (0, f32::NAN),
            (255, f32::INFINITY),
            (256, -f32::INFINITY),
            (999, f32::NAN),
        ] {
            let mut v = values.clone();
            v[at] = bad;
            assert_eq!(first_non_finite(&v), Some(at));
            if at < 999 {
                v[999] = f32::NAN;
                assert_eq!(first_non_finite(&v), Some(at), "the first of two");
            }
        }
    }
}
