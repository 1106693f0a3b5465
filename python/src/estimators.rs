//! The estimators over batches: logits of shape (B, K, C), one draw per row, in the
//! two phases of the Rust API (draw the actions to evaluate, then assemble the
//! gradient from the caller's rewards). Rows draw from one [`Generator`] in order, so
//! a batch of B rows gives exactly what B single-row draws in a row give — and what
//! `probrl grad` draws for the same seed.

use numpy::ndarray::{Array2, Array3};
use numpy::{
    PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use probrl_estimators::gumbel::{RelaxedSample, relaxed_backward, relaxed_sample};
use probrl_estimators::reinforce::{reinforce_gradient, rloo_gradient, sample_actions};
use probrl_estimators::{
    ArSample, ArsSample, ArsmSample, EstimatorError, EstimatorKind, EstimatorOptions, Rng,
};

/// An estimator error as a Python `ValueError` carrying its message.
pub fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// A seeded xoshiro256++ stream: the generator every probrl estimator draws from.
#[pyclass(module = "probrl._native")]
pub struct Generator {
    rng: Rng,
}

#[pymethods]
impl Generator {
    /// A generator determined by `seed` (a non-negative integer below 2**64).
    #[new]
    fn new(seed: u64) -> Self {
        Self {
            rng: Rng::new(seed),
        }
    }

    /// The internal state (four 64-bit words), for checkpoints.
    #[getter]
    fn state(&self) -> [u64; 4] {
        self.rng.state()
    }

    /// Sets the internal state from [`Generator::state`]'s four words.
    #[setter]
    fn set_state(&mut self, state: [u64; 4]) -> PyResult<()> {
        if state == [0; 4] {
            return Err(value_error(
                "the all-zero state is not a valid xoshiro state",
            ));
        }
        self.rng = Rng::from_state(state);
        Ok(())
    }
}

/// The shape (B, K, C) of a logit batch, checked.
fn batch_shape(logits: &PyReadonlyArray3<'_, f64>) -> PyResult<(usize, usize, usize)> {
    let s = logits.shape();
    let (b, k, c) = (s[0], s[1], s[2]);
    if b == 0 || k == 0 {
        return Err(value_error(format!(
            "logits of shape ({b}, {k}, {c}): need at least one row and one dimension"
        )));
    }
    if c < 2 {
        return Err(value_error(EstimatorError::TooFewCategories(c)));
    }
    Ok((b, k, c))
}

/// The rows of a (B, K, C) batch as contiguous slices of K·C logits.
fn rows<'a>(logits: &'a PyReadonlyArray3<'_, f64>) -> PyResult<std::slice::ChunksExact<'a, f64>> {
    let (_, k, c) = batch_shape(logits)?;
    let flat = logits
        .as_slice()
        .map_err(|_| value_error("logits must be C-contiguous"))?;
    Ok(flat.chunks_exact(k * c))
}

fn vector_of(what: &str, v: &PyReadonlyArray1<'_, f64>, len: usize) -> PyResult<Vec<f64>> {
    let s = v
        .as_slice()
        .map_err(|_| value_error(format!("{what} must be contiguous")))?;
    if s.len() != len {
        return Err(value_error(format!(
            "{what} has {} values, expected {len}",
            s.len()
        )));
    }
    Ok(s.to_vec())
}

fn usize_matrix<'py>(
    py: Python<'py>,
    rows: usize,
    cols: usize,
    values: Vec<usize>,
) -> Bound<'py, PyArray2<i64>> {
    let values: Vec<i64> = values.into_iter().map(|v| v as i64).collect();
    PyArray2::from_owned_array(
        py,
        Array2::from_shape_vec((rows, cols), values).expect("rows × cols values"),
    )
}

fn gradient_array<'py>(
    py: Python<'py>,
    shape: (usize, usize, usize),
    values: Vec<f64>,
) -> Bound<'py, PyArray3<f64>> {
    PyArray3::from_owned_array(
        py,
        Array3::from_shape_vec(shape, values).expect("B × K × C gradient"),
    )
}

/// A batch of swap-estimator draws (ARSM or ARS): per row the true action and the
/// unique pseudo actions, all rows' pseudo actions concatenated in row order.
struct SwapBatch {
    shape: (usize, usize, usize),
    true_actions: Vec<usize>,
    pseudo_actions: Vec<usize>,
    /// Row b's pseudo actions are `offsets[b]..offsets[b + 1]`.
    offsets: Vec<usize>,
}

impl SwapBatch {
    fn new(shape: (usize, usize, usize)) -> Self {
        Self {
            shape,
            true_actions: Vec::with_capacity(shape.0 * shape.1),
            pseudo_actions: Vec::new(),
            offsets: vec![0],
        }
    }

    fn push(&mut self, actions: &probrl_estimators::ActionSet) {
        self.true_actions.extend_from_slice(actions.true_action());
        self.pseudo_actions
            .extend_from_slice(actions.pseudo_actions_flat());
        self.offsets
            .push(self.offsets.last().unwrap() + actions.len());
    }

    fn pseudo_count(&self) -> usize {
        *self.offsets.last().unwrap()
    }

    /// Assembles row b's gradient with `assemble(b, f(z), f(pseudo of b))`.
    fn gradient<'py>(
        &self,
        py: Python<'py>,
        true_rewards: PyReadonlyArray1<'_, f64>,
        pseudo_rewards: PyReadonlyArray1<'_, f64>,
        assemble: impl Fn(usize, f64, &[f64]) -> Result<Vec<f64>, EstimatorError>,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let (b, k, c) = self.shape;
        let f_true = vector_of("true_rewards", &true_rewards, b)?;
        let f_pseudo = vector_of("pseudo_rewards", &pseudo_rewards, self.pseudo_count())?;
        let mut grad = Vec::with_capacity(b * k * c);
        for (row, &fz) in f_true.iter().enumerate() {
            let f = &f_pseudo[self.offsets[row]..self.offsets[row + 1]];
            let g = assemble(row, fz, f).map_err(|e| value_error(format!("row {row}: {e}")))?;
            grad.extend(g);
        }
        Ok(gradient_array(py, self.shape, grad))
    }

    fn true_actions<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i64>> {
        usize_matrix(py, self.shape.0, self.shape.1, self.true_actions.clone())
    }

    fn pseudo_actions<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i64>> {
        usize_matrix(
            py,
            self.pseudo_count(),
            self.shape.1,
            self.pseudo_actions.clone(),
        )
    }

    fn offsets<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        PyArray1::from_vec(py, self.offsets.iter().map(|&o| o as i64).collect())
    }
}

/// The samples of a swap-estimator batch, one per row.
enum SwapSamples {
    /// ARSM (eq. 2.9 / A.13).
    Arsm(Vec<ArsmSample>),
    /// ARS (eq. 2.8 / A.12).
    Ars(Vec<ArsSample>),
}

/// ARSM or ARS draws for a (B, K, C) batch: the true actions, the unique pseudo actions
/// to evaluate, and the gradient from their rewards.
#[pyclass(module = "probrl._native")]
pub struct SwapDraw {
    batch: SwapBatch,
    samples: SwapSamples,
}

#[pymethods]
impl SwapDraw {
    /// ARSM draws: Dirichlet noise per row and dimension from `rng` (rows in order,
    /// the draws of `ArsmSample::draw`).
    #[staticmethod]
    fn arsm(logits: PyReadonlyArray3<'_, f64>, rng: &mut Generator) -> PyResult<Self> {
        let (b, k, c) = batch_shape(&logits)?;
        let exponentials: Vec<f64> = (0..b * k * c).map(|_| rng.rng.exponential()).collect();
        let flat = logits
            .as_slice()
            .map_err(|_| value_error("logits must be C-contiguous"))?;
        Self::build_arsm((b, k, c), flat, &exponentials)
    }

    /// ARSM draws for given noise: Exp(1) values e (B, K, C), π = e / Σe per dimension
    /// (what [`SwapDraw::arsm`] draws), e.g. the noise that chose an RL action.
    #[staticmethod]
    fn arsm_from_exponentials(
        logits: PyReadonlyArray3<'_, f64>,
        exponentials: PyReadonlyArray3<'_, f64>,
    ) -> PyResult<Self> {
        let (b, k, c) = batch_shape(&logits)?;
        if exponentials.shape() != [b, k, c] {
            return Err(value_error(format!(
                "exponentials of shape {:?}, expected ({b}, {k}, {c}) like the logits",
                exponentials.shape()
            )));
        }
        let e = exponentials
            .as_slice()
            .map_err(|_| value_error("exponentials must be C-contiguous"))?;
        if let Some(i) = e.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(value_error(format!(
                "exponentials must be positive and finite, got {} at flat index {i}",
                e[i]
            )));
        }
        let flat = logits
            .as_slice()
            .map_err(|_| value_error("logits must be C-contiguous"))?;
        Self::build_arsm((b, k, c), flat, e)
    }

    /// ARS draws: Dirichlet noise and reference categories per row from `rng`.
    #[staticmethod]
    fn ars(logits: PyReadonlyArray3<'_, f64>, rng: &mut Generator) -> PyResult<Self> {
        let mut batch = SwapBatch::new(batch_shape(&logits)?);
        let c = batch.shape.2;
        let mut samples = Vec::with_capacity(batch.shape.0);
        for (row, l) in rows(&logits)?.enumerate() {
            let s = ArsSample::draw(l, c, &mut rng.rng)
                .map_err(|e| value_error(format!("row {row}: {e}")))?;
            batch.push(s.actions());
            samples.push(s);
        }
        Ok(Self {
            batch,
            samples: SwapSamples::Ars(samples),
        })
    }

    /// The sampled actions z, (B, K).
    #[getter]
    fn true_actions<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i64>> {
        self.batch.true_actions(py)
    }

    /// Every row's unique pseudo actions that differ from z, concatenated, (N, K).
    #[getter]
    fn pseudo_actions<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i64>> {
        self.batch.pseudo_actions(py)
    }

    /// Row b's pseudo actions are `pseudo_actions[offsets[b]:offsets[b + 1]]`, (B + 1,).
    #[getter]
    fn offsets<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.batch.offsets(py)
    }

    /// ARSM: Fig A.4's pseudo-action proportion of each row, (B,).
    #[getter]
    fn pseudo_action_proportion<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let samples = self.arsm_samples("pseudo_action_proportion")?;
        Ok(PyArray1::from_vec(
            py,
            samples
                .iter()
                .map(|s| s.pseudo_action_proportion())
                .collect(),
        ))
    }

    /// ARSM: which dimensions no swap changes (Theorem 5 sets their gradient to 0),
    /// (B, K).
    #[getter]
    fn shut_down<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<bool>>> {
        let (b, k, _) = self.batch.shape;
        let flags: Vec<bool> = self
            .arsm_samples("shut_down")?
            .iter()
            .flat_map(|s| (0..k).map(|d| s.is_shut_down(d)))
            .collect();
        Ok(PyArray2::from_owned_array(
            py,
            Array2::from_shape_vec((b, k), flags).expect("B × K"),
        ))
    }

    /// ARS: the reference categories j, (B, K).
    #[getter]
    fn reference<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let SwapSamples::Ars(samples) = &self.samples else {
            return Err(value_error(
                "ARSM draws have no reference categories (ARS has)",
            ));
        };
        let (b, k, _) = self.batch.shape;
        let r: Vec<usize> = samples
            .iter()
            .flat_map(|s| s.reference().iter().copied())
            .collect();
        Ok(usize_matrix(py, b, k, r))
    }

    /// The gradient w.r.t. the logits, (B, K, C), from f(z) per row (B,) and f of every
    /// pseudo action (N,); `sparse` (ARSM only) zeroes shut-down dimensions (Theorem 5).
    #[pyo3(signature = (true_rewards, pseudo_rewards, sparse = false))]
    fn gradient<'py>(
        &self,
        py: Python<'py>,
        true_rewards: PyReadonlyArray1<'_, f64>,
        pseudo_rewards: PyReadonlyArray1<'_, f64>,
        sparse: bool,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        match &self.samples {
            SwapSamples::Arsm(samples) => {
                self.batch
                    .gradient(py, true_rewards, pseudo_rewards, |row, fz, f| {
                        if sparse {
                            samples[row].sparse_gradient(fz, f)
                        } else {
                            samples[row].gradient(fz, f)
                        }
                    })
            }
            SwapSamples::Ars(_) if sparse => Err(value_error(
                "the sparse gradient is ARSM's (Theorem 5), not ARS's",
            )),
            SwapSamples::Ars(samples) => {
                self.batch
                    .gradient(py, true_rewards, pseudo_rewards, |row, fz, f| {
                        samples[row].gradient(fz, f)
                    })
            }
        }
    }
}

impl SwapDraw {
    /// ARSM samples of every row from its logits and Exp(1) noise (both B × K × C,
    /// flat). Rows are built one after another: building them on several threads was
    /// slower for Table 2.1-sized batches (allocation-bound).
    fn build_arsm(
        shape: (usize, usize, usize),
        logits: &[f64],
        exponentials: &[f64],
    ) -> PyResult<Self> {
        let (_, k, c) = shape;
        let mut batch = SwapBatch::new(shape);
        let mut samples = Vec::with_capacity(shape.0);
        for (row, (l, e)) in logits
            .chunks_exact(k * c)
            .zip(exponentials.chunks_exact(k * c))
            .enumerate()
        {
            let noise = probrl_estimators::DirichletNoise::from_exponentials(e, c);
            let s = ArsmSample::from_noise(l, c, &noise)
                .map_err(|e| value_error(format!("row {row}: {e}")))?;
            batch.push(s.actions());
            samples.push(s);
        }
        Ok(Self {
            batch,
            samples: SwapSamples::Arsm(samples),
        })
    }

    fn arsm_samples(&self, what: &str) -> PyResult<&[ArsmSample]> {
        match &self.samples {
            SwapSamples::Arsm(samples) => Ok(samples),
            SwapSamples::Ars(_) => Err(value_error(format!("ARS draws have no {what} (ARSM has)"))),
        }
    }
}

/// AR draws (eq. 2.5 / A.11) for a (B, K, C) batch.
#[pyclass(module = "probrl._native")]
pub struct ArDraw {
    shape: (usize, usize, usize),
    samples: Vec<ArSample>,
}

#[pymethods]
impl ArDraw {
    /// Draws Dirichlet noise per row from `rng`.
    #[new]
    fn new(logits: PyReadonlyArray3<'_, f64>, rng: &mut Generator) -> PyResult<Self> {
        let shape = batch_shape(&logits)?;
        let samples = rows(&logits)?
            .enumerate()
            .map(|(row, l)| {
                ArSample::draw(l, shape.2, &mut rng.rng)
                    .map_err(|e| value_error(format!("row {row}: {e}")))
            })
            .collect::<PyResult<_>>()?;
        Ok(Self { shape, samples })
    }

    /// The sampled actions z, (B, K).
    #[getter]
    fn true_actions<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i64>> {
        let a = self
            .samples
            .iter()
            .flat_map(|s| s.true_action().iter().copied())
            .collect();
        usize_matrix(py, self.shape.0, self.shape.1, a)
    }

    /// The AR gradient, (B, K, C), from f(z) per row (B,).
    fn gradient<'py>(
        &self,
        py: Python<'py>,
        rewards: PyReadonlyArray1<'_, f64>,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let f = vector_of("rewards", &rewards, self.shape.0)?;
        let mut g = Vec::with_capacity(self.shape.0 * self.shape.1 * self.shape.2);
        for (row, (s, &r)) in self.samples.iter().zip(&f).enumerate() {
            g.extend(
                s.gradient(r)
                    .map_err(|e| value_error(format!("row {row}: {e}")))?,
            );
        }
        Ok(gradient_array(py, self.shape, g))
    }
}

/// n ≥ 1 samples z ~ Cat(σ(φ)) per row for REINFORCE (n = 1) and RLOO (n ≥ 2).
#[pyclass(module = "probrl._native")]
pub struct ScoreDraw {
    shape: (usize, usize, usize),
    samples: usize,
    logits: Vec<f64>,
    /// (B, n, K), row-major.
    actions: Vec<usize>,
}

#[pymethods]
impl ScoreDraw {
    /// Draws `samples` action vectors per row by the Gumbel-max trick from `rng`.
    #[new]
    fn new(
        logits: PyReadonlyArray3<'_, f64>,
        samples: usize,
        rng: &mut Generator,
    ) -> PyResult<Self> {
        let shape = batch_shape(&logits)?;
        if samples == 0 {
            return Err(value_error("samples must be at least 1"));
        }
        let mut flat = Vec::with_capacity(shape.0 * shape.1 * shape.2);
        let mut actions = Vec::with_capacity(shape.0 * samples * shape.1);
        for (row, l) in rows(&logits)?.enumerate() {
            probrl_estimators::error::check_logits(l, shape.2)
                .map_err(|e| value_error(format!("row {row}: {e}")))?;
            flat.extend_from_slice(l);
            for _ in 0..samples {
                actions.extend(sample_actions(l, shape.2, &mut rng.rng));
            }
        }
        Ok(Self {
            shape,
            samples,
            logits: flat,
            actions,
        })
    }

    /// The sampled action vectors, (B, n, K).
    #[getter]
    fn actions<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<i64>> {
        let a: Vec<i64> = self.actions.iter().map(|&v| v as i64).collect();
        PyArray3::from_owned_array(
            py,
            Array3::from_shape_vec((self.shape.0, self.samples, self.shape.1), a)
                .expect("B × n × K"),
        )
    }

    /// REINFORCE (n = 1: f(z)·∇ln q(z)) or RLOO (n ≥ 2) from the rewards, (B, n).
    fn gradient<'py>(
        &self,
        py: Python<'py>,
        rewards: PyReadonlyArray2<'_, f64>,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let (b, k, c) = self.shape;
        let n = self.samples;
        if rewards.shape() != [b, n] {
            return Err(value_error(format!(
                "rewards of shape {:?}, expected ({b}, {n})",
                rewards.shape()
            )));
        }
        let f = rewards
            .as_slice()
            .map_err(|_| value_error("rewards must be C-contiguous"))?;
        let mut g = Vec::with_capacity(b * k * c);
        for row in 0..b {
            let logits = &self.logits[row * k * c..(row + 1) * k * c];
            let actions = &self.actions[row * n * k..(row + 1) * n * k];
            let rewards = &f[row * n..(row + 1) * n];
            let grad = if n == 1 {
                reinforce_gradient(logits, c, actions, rewards[0])
            } else {
                rloo_gradient(logits, c, actions, rewards)
            };
            g.extend(grad.map_err(|e| value_error(format!("row {row}: {e}")))?);
        }
        Ok(gradient_array(py, self.shape, g))
    }
}

/// Gumbel-Softmax draws y = softmax((φ + G)/τ) for a (B, K, C) batch.
#[pyclass(module = "probrl._native")]
pub struct RelaxedDraw {
    shape: (usize, usize, usize),
    samples: Vec<RelaxedSample>,
}

#[pymethods]
impl RelaxedDraw {
    /// Draws Gumbel noise per row from `rng` at temperature τ > 0.
    #[new]
    fn new(
        logits: PyReadonlyArray3<'_, f64>,
        temperature: f64,
        rng: &mut Generator,
    ) -> PyResult<Self> {
        let shape = batch_shape(&logits)?;
        let samples = rows(&logits)?
            .enumerate()
            .map(|(row, l)| {
                relaxed_sample(l, shape.2, temperature, &mut rng.rng)
                    .map_err(|e| value_error(format!("row {row}: {e}")))
            })
            .collect::<PyResult<_>>()?;
        Ok(Self { shape, samples })
    }

    /// The relaxed samples y, (B, K, C).
    #[getter]
    fn soft<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        let y = self
            .samples
            .iter()
            .flat_map(|s| s.soft.iter().copied())
            .collect();
        gradient_array(py, self.shape, y)
    }

    /// argmax_c y_kc, distributed as Cat(σ(φ_k)), (B, K).
    #[getter]
    fn hard<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<i64>> {
        let h = self
            .samples
            .iter()
            .flat_map(|s| s.hard.iter().copied())
            .collect();
        usize_matrix(py, self.shape.0, self.shape.1, h)
    }

    /// Chains ∂f̃/∂y, (B, K, C), to the logits (Gumbel-Softmax; straight-through
    /// evaluates f at `hard` and uses the same backward pass).
    fn backward<'py>(
        &self,
        py: Python<'py>,
        grad_soft: PyReadonlyArray3<'_, f64>,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let (b, k, c) = self.shape;
        if grad_soft.shape() != [b, k, c] {
            return Err(value_error(format!(
                "grad_soft of shape {:?}, expected ({b}, {k}, {c})",
                grad_soft.shape()
            )));
        }
        let dy = grad_soft
            .as_slice()
            .map_err(|_| value_error("grad_soft must be C-contiguous"))?;
        let mut g = Vec::with_capacity(b * k * c);
        for (row, (s, dy)) in self.samples.iter().zip(dy.chunks_exact(k * c)).enumerate() {
            g.extend(
                relaxed_backward(s, c, dy).map_err(|e| value_error(format!("row {row}: {e}")))?,
            );
        }
        Ok(gradient_array(py, self.shape, g))
    }
}

/// The exact gradient of E[f(z)], z ~ Π_k Cat(σ(φ_k)), by enumerating the C^K action
/// vectors of each row; `rewards` holds f of every vector in odometer order (the first
/// dimension fastest), (B, C^K).
#[pyfunction]
pub fn true_gradient<'py>(
    py: Python<'py>,
    logits: PyReadonlyArray3<'_, f64>,
    rewards: PyReadonlyArray2<'_, f64>,
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let (b, k, c) = batch_shape(&logits)?;
    let total = (c as f64).powi(k as i32);
    if total > probrl_estimators::categorical::MAX_ENUMERATION as f64 {
        return Err(value_error(format!(
            "enumerating {c}^{k} configurations is too many"
        )));
    }
    let total = total as usize;
    if rewards.shape() != [b, total] {
        return Err(value_error(format!(
            "rewards of shape {:?}, expected ({b}, {total}) = (B, C**K)",
            rewards.shape()
        )));
    }
    let f = rewards
        .as_slice()
        .map_err(|_| value_error("rewards must be C-contiguous"))?;
    let mut g = Vec::with_capacity(b * k * c);
    for (row, l) in rows(&logits)?.enumerate() {
        let table = &f[row * total..(row + 1) * total];
        let grad = probrl_estimators::true_gradient_multivariate(l, c, |z| {
            let index = z.iter().rev().fold(0, |acc, &zk| acc * c + zk);
            table[index]
        })
        .map_err(|e| value_error(format!("row {row}: {e}")))?;
        g.extend(grad);
    }
    Ok(gradient_array(py, (b, k, c), g))
}

/// `probrl grad`'s Monte Carlo study, returned as its JSON line (the same numbers for
/// the same arguments and seed).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
#[pyo3(signature = (estimator, logits, rewards, samples, seed, temperature = 0.2, rloo_samples = 2))]
pub fn monte_carlo(
    py: Python<'_>,
    estimator: &str,
    logits: Vec<f64>,
    rewards: Vec<f64>,
    samples: usize,
    seed: u64,
    temperature: f64,
    rloo_samples: usize,
) -> PyResult<String> {
    let kind: EstimatorKind = estimator.parse().map_err(value_error)?;
    if logits.len() != rewards.len() {
        return Err(value_error(format!(
            "{} logits but {} rewards",
            logits.len(),
            rewards.len()
        )));
    }
    if !(temperature.is_finite() && temperature > 0.0) {
        return Err(value_error(format!(
            "temperature must be positive, got {temperature}"
        )));
    }
    if rloo_samples < 2 {
        return Err(value_error("rloo_samples must be at least 2"));
    }
    let options = EstimatorOptions {
        temperature,
        rloo_samples,
    };
    let report = py
        .detach(|| {
            probrl_experiments::grad::monte_carlo(kind, &logits, &rewards, samples, seed, options)
        })
        .map_err(value_error)?;
    serde_json::to_string(&report).map_err(value_error)
}

/// Registers the estimator classes and functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Generator>()?;
    m.add_class::<SwapDraw>()?;
    m.add_class::<ArDraw>()?;
    m.add_class::<ScoreDraw>()?;
    m.add_class::<RelaxedDraw>()?;
    m.add_function(wrap_pyfunction!(true_gradient, m)?)?;
    m.add_function(wrap_pyfunction!(monte_carlo, m)?)?;
    Ok(())
}
