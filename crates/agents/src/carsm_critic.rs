//! CARSM's critic side (Ch. 3, §3.3, Algorithm 6), shared by CARSM ([`crate::carsm`])
//! and CARSM-TRPO ([`crate::trpo`]): the critic Q_ω(s, a), its target and the target
//! policy, the replay buffer, the on- and off-policy targets, the sparse ARSM logit
//! gradient g from the critic's values of the pseudo actions, and the policy loss built
//! on g.

use probrl_estimators::Rng;
use probrl_estimators::arsm::ArsmSample;
use probrl_estimators::categorical::{cumulative_into, log_softmax_into, sample_from_cumulative};
use probrl_estimators::swap::DirichletNoise;
use probrl_nn::{Net, NetCache};
use rayon::prelude::*;

use crate::checkpoint::{Checkpointable, State, join};
use crate::error::TrainError;
use crate::grid_policy::ActionGrid;
use crate::networks::{
    Learner, NetSpec, chunked_gradient, chunked_outputs, chunked_outputs_with,
    entropy_and_gradient, polyak_update,
};
use crate::onpolicy::Rollout;
use crate::replay::{Minibatch, ReplayBuffer};

/// Which convention the soft target update follows (once per update, after the
/// policy step). With τ = 0.01 the text's targets are an average over the last ~100
/// updates (about 2·10⁵ environment steps at T = 2,048): most of a short run, so the
/// off-policy targets and the bootstrap values come from a critic and policy far behind
/// the online ones. The authors' code keeps 99% of the online weights — in effect no
/// target lag — and `reproduce carsm-ablation` measured that as the setting that
/// decides CARSM's learning on Fig 3.2's tasks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetUpdate {
    /// ω′ ← τω + (1 − τ)ω′ (§3.3, Lillicrap et al.).
    Dissertation,
    /// ω′ ← (1 − τ)ω + τω′, as the authors' code updates them (with τ = 0.01 the
    /// targets are almost the online networks).
    Authors,
}

/// The value F of the swaps that leave the true action unchanged.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrueActionValue {
    /// The on-policy target y_t (Alg. 6 initialises F^t with y_t).
    Return,
    /// The critic's Q_ω(s_t, a_t), like every pseudo action.
    Critic,
}

/// How [`CriticArsm`] trains its critic and targets (from CARSM's or CARSM-TRPO's
/// config).
#[derive(Clone, Debug)]
pub struct CriticSettings {
    /// Discount γ.
    pub gamma: f64,
    /// The critic's network settings.
    pub spec: NetSpec,
    /// Critic learning rate.
    pub learning_rate: f64,
    /// Critic steps per update.
    pub steps: usize,
    /// Soft target-update coefficient τ.
    pub tau: f64,
    /// Target-update convention.
    pub target_update: TargetUpdate,
    /// Off-policy rows L per update (0: L = T).
    pub off_policy_samples: usize,
    /// Replay buffer capacity.
    pub replay_size: usize,
    /// Draws of ã ~ π′ for V′ (exact enumeration when C^K is not larger).
    pub target_samples: usize,
}

/// The critic, its target, the target policy and the replay buffer: everything that
/// turns a rollout into CARSM's logit gradient g (T × K × C). CARSM-TRPO uses it
/// with TRPO's step instead of Adam's.
pub struct CriticArsm {
    /// Q_ω(s, a) on s ⊕ a.
    pub critic: Learner,
    target_critic: Net,
    target_policy: Net,
    replay: ReplayBuffer,
    grid: ActionGrid,
    obs_dim: usize,
    cache: NetCache,
    minibatch: Minibatch,
}

/// What [`CriticArsm::estimate`] gives an update.
#[derive(Clone, Debug)]
pub struct Estimate {
    /// g_tkc, `T × K × C`.
    pub g: Vec<f64>,
    /// Pseudo-action counts and shut-down share.
    pub stats: GradientStats,
    /// The critic loss before its first step of the update.
    pub critic_loss_before: f64,
    /// The critic loss after its last step.
    pub critic_loss: f64,
    /// How the critic and its target stood on the rollout before the critic's steps.
    pub diagnostics: CriticDiagnostics,
}

/// The critic against the rollout's returns, and the target against the critic, on the
/// T fresh (s_t, a_t) rows before the update's critic steps: what the ablation of
/// the target-update convention reads (a lagging target shows as a large gap).
#[derive(Clone, Debug, Default)]
pub struct CriticDiagnostics {
    /// √mean (Q_ω(s_t, a_t) − y_t)², y_t the rollout's discounted returns (bootstrapped
    /// with V′ where the rollout cuts an episode).
    pub q_rmse_returns: f64,
    /// mean (Q_ω(s_t, a_t) − y_t): the critic's bias against those returns.
    pub q_bias_returns: f64,
    /// √mean (Q_ω′(s_t, a_t) − Q_ω(s_t, a_t))²: the target critic's distance.
    pub target_gap: f64,
}

/// What [`CriticArsm::logit_gradient`] measured.
#[derive(Clone, Debug, Default)]
pub struct GradientStats {
    /// Mean unique pseudo actions per state that differ from the true one.
    pub unique_pseudo_actions: f64,
    /// Share of (state, dimension) pairs shut down (g_tk· = 0, Theorem 5).
    pub shut_down_share: f64,
}

impl CriticArsm {
    /// The critic and targets for `obs_dim` observations and `grid` actions; the
    /// critic from `rng`, the target policy a copy of `policy`.
    pub fn new(
        settings: &CriticSettings,
        obs_dim: usize,
        grid: ActionGrid,
        policy: &Net,
        rng: &mut Rng,
    ) -> Self {
        let critic = Learner::build(
            obs_dim + grid.critic_width(),
            1,
            settings.learning_rate,
            &settings.spec,
            rng,
        );
        Self {
            target_critic: critic.net.clone(),
            critic,
            target_policy: policy.clone(),
            replay: ReplayBuffer::new(settings.replay_size, obs_dim, grid.critic_width(), &[]),
            grid,
            obs_dim,
            cache: NetCache::default(),
            minibatch: Minibatch::default(),
        }
    }

    /// The action grid.
    pub fn grid(&self) -> &ActionGrid {
        &self.grid
    }

    /// V′(s) = E_{ã~π′(·|s)} Q′(s, ã) at `n` observations (f32 rows): by enumeration
    /// when C^K ≤ `samples`, else the mean over `samples` draws of ã ~ π′ from `rng`.
    ///
    /// The draws are taken from `rng` first, in the order state, draw, dimension; the
    /// critic's input rows are then built inside its parallel chunks.
    pub fn target_values(
        &mut self,
        obs: &[f32],
        n: usize,
        samples: usize,
        rng: &mut Rng,
    ) -> Vec<f64> {
        let (k_dims, c, d) = (self.grid.dims, self.grid.categories, self.obs_dim);
        let joint = self.grid.joint_actions();
        let exact = joint <= samples;
        let per_state = if exact { joint } else { samples };
        let (policy, cache) = (&self.target_policy, &mut self.cache);
        // The draws need the generator alone: one thread takes them while the others
        // compute π′.
        let (probs, uniforms) = rayon::join(
            || {
                policy.forward(obs, n, cache);
                let logits = cache.output();
                // π′(·|s) per state and dimension, `n × K × C`: the probabilities to
                // weight the enumerated actions, the cumulative sums to draw from.
                let mut probs = vec![0.0; n * k_dims * c];
                probs
                    .par_chunks_mut(c.max(1))
                    .zip(logits.par_chunks(c.max(1)))
                    .for_each_init(
                        || (Vec::new(), Vec::new(), Vec::new()),
                        |(row, p, log_p), (out, logit_row)| {
                            row.clear();
                            row.extend(logit_row.iter().map(|&v| v as f64));
                            log_softmax_into(row, p, log_p);
                            if exact {
                                out.copy_from_slice(p);
                            } else {
                                cumulative_into(p, out);
                            }
                        },
                    );
                probs
            },
            || {
                let mut u = Vec::new();
                if !exact {
                    u.resize(n * samples * k_dims, 0.0);
                    rng.fill_uniform(&mut u);
                }
                u
            },
        );
        let grid = &self.grid;
        // Row r scores joint action r mod per_state (enumerated in base C, dimension 0
        // first) or draw r mod per_state of state r / per_state.
        let bins_of = |r: usize, bins: &mut [usize]| {
            let p = &probs[(r / per_state) * k_dims * c..];
            let mut rest = r % per_state;
            for (k, b) in bins.iter_mut().enumerate() {
                *b = if exact {
                    let b = rest % c;
                    rest /= c;
                    b
                } else {
                    sample_from_cumulative(&p[k * c..(k + 1) * c], uniforms[r * k_dims + k])
                };
            }
        };
        let q = chunked_outputs_with(&self.target_critic, n * per_state, |rows, out| {
            let mut bins = vec![0usize; k_dims];
            for r in rows {
                let i = r / per_state;
                out.extend_from_slice(&obs[i * d..(i + 1) * d]);
                bins_of(r, &mut bins);
                grid.encode(&bins, out);
            }
        });
        let mut bins = vec![0usize; k_dims];
        q.chunks(per_state)
            .enumerate()
            .map(|(i, q)| {
                q.iter()
                    .enumerate()
                    .map(|(m, &q)| {
                        let weight = if exact {
                            bins_of(i * per_state + m, &mut bins);
                            let p = &probs[i * k_dims * c..];
                            bins.iter()
                                .enumerate()
                                .fold(1.0, |w, (k, &b)| w * p[k * c + b])
                        } else {
                            1.0 / samples as f64
                        };
                        q as f64 * weight
                    })
                    .sum()
            })
            .collect()
    }

    /// Stores the rollout's transitions (Alg. 5) and returns the on-policy targets
    /// y_t: discounted returns within each episode, bootstrapped with V′ where the
    /// rollout or a time limit cut one.
    pub fn store_and_targets(
        &mut self,
        rollout: &Rollout,
        bins: &[usize],
        settings: &CriticSettings,
        rng: &mut Rng,
    ) -> Vec<f64> {
        let (k_dims, d) = (self.grid.dims, self.obs_dim);
        let segments = rollout.segments();
        let mut action = Vec::with_capacity(self.grid.critic_width());
        for s in &segments {
            for t in s.start..s.start + s.len {
                let next = if t + 1 < s.start + s.len {
                    &rollout.obs[(t + 1) * d..(t + 2) * d]
                } else {
                    s.final_obs
                };
                action.clear();
                self.grid
                    .encode(&bins[t * k_dims..(t + 1) * k_dims], &mut action);
                let terminal = t + 1 == s.start + s.len && s.terminated;
                self.replay.push(
                    &rollout.obs[t * d..(t + 1) * d],
                    &action,
                    rollout.rewards[t],
                    next,
                    terminal,
                    &[],
                );
            }
        }
        let cut: Vec<f32> = segments
            .iter()
            .flat_map(|s| s.final_obs.iter().map(|&v| v as f32))
            .collect();
        let bootstrap = self.target_values(&cut, segments.len(), settings.target_samples, rng);
        rollout.discounted_returns(settings.gamma, &bootstrap)
    }

    /// `steps` full-batch critic steps on Σ_ℓ (y_ℓ^off − Q(s_ℓ, a_ℓ))² + Σ_t
    /// (y_t^on − Q(s_t, a_t))² (as a mean), with L off-policy rows from the replay
    /// buffer; returns the loss before the first step and after the last, and the
    /// critic's diagnostics before its steps.
    pub fn train_critic(
        &mut self,
        rollout: &Rollout,
        bins: &[usize],
        on_targets: &[f64],
        settings: &CriticSettings,
        rng: &mut Rng,
    ) -> Result<(f64, f64, CriticDiagnostics), TrainError> {
        let (k_dims, d) = (self.grid.dims, self.obs_dim);
        let mut mb = std::mem::take(&mut self.minibatch);
        let off_samples = if settings.off_policy_samples == 0 {
            rollout.len
        } else {
            settings.off_policy_samples
        };
        self.replay.sample_into(off_samples, rng, &mut mb);
        let next_values = self.target_values(&mb.next_obs, mb.len, settings.target_samples, rng);
        let width = d + self.grid.critic_width();
        let rows = mb.len + rollout.len;
        let mut inputs = Vec::with_capacity(rows * width);
        let mut targets = Vec::with_capacity(rows);
        let a = self.grid.critic_width();
        for (i, next_value) in next_values.iter().enumerate() {
            inputs.extend_from_slice(&mb.obs[i * d..(i + 1) * d]);
            inputs.extend_from_slice(&mb.actions[i * a..(i + 1) * a]);
            let done = f64::from(mb.terminated[i]);
            targets.push(mb.rewards[i] as f64 + settings.gamma * (1.0 - done) * next_value);
        }
        let off_rows = mb.len;
        self.minibatch = mb;
        for t in 0..rollout.len {
            inputs.extend(rollout.obs[t * d..(t + 1) * d].iter().map(|&v| v as f32));
            self.grid
                .encode(&bins[t * k_dims..(t + 1) * k_dims], &mut inputs);
            targets.push(on_targets[t]);
        }
        let diagnostics = self.diagnose(&inputs[off_rows * width..], on_targets);
        let (mut first, mut last) = (f64::NAN, f64::NAN);
        let scale = 2.0 / rows as f64;
        for step in 0..settings.steps {
            let (gradient, loss) =
                chunked_gradient(&self.critic.net, &inputs, rows, |start, q: &[f32]| {
                    let mut loss = 0.0;
                    let d_q = q
                        .iter()
                        .zip(&targets[start..])
                        .map(|(&q, &y)| {
                            let e = q as f64 - y;
                            loss += e * e;
                            (scale * e) as f32
                        })
                        .collect();
                    (d_q, loss)
                })?;
            let loss = loss / rows as f64;
            if step == 0 {
                first = loss;
            }
            last = loss;
            self.critic.apply(gradient);
        }
        Ok((first, last, diagnostics))
    }

    /// [`CriticDiagnostics`] on the critic input rows `inputs` of the fresh steps and
    /// their returns `returns`.
    fn diagnose(&self, inputs: &[f32], returns: &[f64]) -> CriticDiagnostics {
        let n = returns.len();
        if n == 0 {
            return CriticDiagnostics::default();
        }
        let online = chunked_outputs(&self.critic.net, inputs, n);
        let target = chunked_outputs(&self.target_critic, inputs, n);
        let (mut squared, mut bias, mut gap) = (0.0, 0.0, 0.0);
        for ((&q, &q_target), &y) in online.iter().zip(&target).zip(returns) {
            let e = f64::from(q) - y;
            squared += e * e;
            bias += e;
            gap += (f64::from(q_target) - f64::from(q)).powi(2);
        }
        let n = n as f64;
        CriticDiagnostics {
            q_rmse_returns: (squared / n).sqrt(),
            q_bias_returns: bias / n,
            target_gap: (gap / n).sqrt(),
        }
    }

    /// One update's critic work and CARSM's logit gradient, as CARSM and CARSM-TRPO
    /// run it: store the rollout and its on-policy targets, train the critic on them
    /// and on L replayed rows, then [`CriticArsm::logit_gradient`] on the rollout's
    /// recorded logits and noise, F of the unchanged swaps per `true_action_value`.
    #[allow(clippy::too_many_arguments)]
    pub fn estimate(
        &mut self,
        rollout: &Rollout,
        logits: &[f64],
        exponentials: &[f64],
        bins: &[usize],
        settings: &CriticSettings,
        true_action_value: TrueActionValue,
        rng: &mut Rng,
    ) -> Result<Estimate, TrainError> {
        let on_targets = self.store_and_targets(rollout, bins, settings, rng);
        let (critic_loss_before, critic_loss, diagnostics) =
            self.train_critic(rollout, bins, &on_targets, settings, rng)?;
        let true_values = match true_action_value {
            TrueActionValue::Return => Some(on_targets.as_slice()),
            TrueActionValue::Critic => None,
        };
        let (g, stats) = self.logit_gradient(&rollout.obs, logits, exponentials, true_values)?;
        Ok(Estimate {
            g,
            stats,
            critic_loss_before,
            critic_loss,
            diagnostics,
        })
    }

    /// CARSM's gradient of E\[Q\] with respect to the `T × K × C` logits φ (Alg. 6):
    /// per state the sparse ARSM draw from the recorded noise, the critic's values of
    /// its unique pseudo actions (one batch over all states), and g_tkc (zero for a
    /// shut-down dimension); F of the unchanged swaps is `true_values[t]`, or the
    /// critic's Q(s_t, a_t) when `true_values` is `None`.
    pub fn logit_gradient(
        &mut self,
        obs: &[f64],
        logits: &[f64],
        exponentials: &[f64],
        true_values: Option<&[f64]>,
    ) -> Result<(Vec<f64>, GradientStats), TrainError> {
        let (k_dims, c, d) = (self.grid.dims, self.grid.categories, self.obs_dim);
        let kc = k_dims * c;
        let n = logits.len() / kc;
        let samples: Vec<ArsmSample> = (0..n)
            .into_par_iter()
            .map(|t| {
                let noise =
                    DirichletNoise::from_exponentials(&exponentials[t * kc..(t + 1) * kc], c);
                ArsmSample::from_noise(&logits[t * kc..(t + 1) * kc], c, &noise)
            })
            .collect::<Result<_, _>>()?;
        let with_true = usize::from(true_values.is_none());
        // One critic batch; state t's rows start at starts[t]: its true action (when
        // the critic scores it), then its unique pseudo actions.
        let mut starts = Vec::with_capacity(n + 1);
        starts.push(0);
        for s in &samples {
            starts.push(starts[starts.len() - 1] + with_true + s.actions().len());
        }
        let rows = starts[n];
        let grid = &self.grid;
        let q: Vec<f64> = chunked_outputs_with(&self.critic.net, rows, |range, out| {
            let mut t = starts.partition_point(|&s| s <= range.start) - 1;
            for r in range {
                while starts[t + 1] <= r {
                    t += 1;
                }
                let actions = samples[t].actions();
                let i = r - starts[t];
                let action = if i < with_true {
                    actions.true_action()
                } else {
                    actions.pseudo_action(i - with_true)
                };
                out.extend(obs[t * d..(t + 1) * d].iter().map(|&v| v as f32));
                grid.encode(action, out);
            }
        })
        .into_iter()
        .map(f64::from)
        .collect();
        let mut gradient = Vec::with_capacity(n * kc);
        let (mut offset, mut pseudo_total, mut shut) = (0, 0usize, 0usize);
        for (t, s) in samples.iter().enumerate() {
            let m = s.actions().len();
            let true_value = match true_values {
                Some(v) => v[t],
                None => {
                    offset += 1;
                    q[offset - 1]
                }
            };
            gradient.extend(s.sparse_gradient(true_value, &q[offset..offset + m])?);
            offset += m;
            pseudo_total += m;
            shut += (0..k_dims).filter(|&k| s.is_shut_down(k)).count();
        }
        let stats = GradientStats {
            unique_pseudo_actions: pseudo_total as f64 / n.max(1) as f64,
            shut_down_share: shut as f64 / (n * k_dims).max(1) as f64,
        };
        Ok((gradient, stats))
    }

    /// The soft target updates of the critic and the target policy.
    pub fn update_targets(&mut self, policy: &Net, settings: &CriticSettings) {
        let tau = match settings.target_update {
            TargetUpdate::Dissertation => settings.tau,
            TargetUpdate::Authors => 1.0 - settings.tau,
        } as f32;
        polyak_update(
            self.target_critic.params_mut(),
            self.critic.net.params(),
            tau,
        );
        polyak_update(self.target_policy.params_mut(), policy.params(), tau);
    }
}

/// The critic (`key.critic.…`), its target and the target policy
/// (`key.target_critic.params`, `key.target_policy.params`) and the replay of
/// transitions (`key.replay.…`); CARSM and CARSM-TRPO keep it under the empty key.
impl Checkpointable for CriticArsm {
    fn state(&mut self, key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.part(&join(key, "critic"), &mut self.critic)?;
        s.part(&join(key, "target_critic"), &mut self.target_critic)?;
        s.part(&join(key, "target_policy"), &mut self.target_policy)?;
        s.part(&join(key, "replay"), &mut self.replay)
    }
}

/// The policy's loss derivative with respect to its `T × K × C` logits, given g:
/// ∂/∂φ of −(1/TKC) Σ g φ − λ (1/TK) Σ H(π_tk). Returns (derivative, loss, mean
/// entropy per dimension).
pub fn policy_loss(
    logits: &[f64],
    g: &[f64],
    dims: usize,
    categories: usize,
    entropy_coef: f64,
) -> (Vec<f32>, f64, f64) {
    let rows = logits.len() / categories;
    let n = rows / dims;
    let inv_tkc = 1.0 / (n * dims * categories) as f64;
    let inv_tk = 1.0 / rows as f64;
    let (mut probs, mut log_probs) = (Vec::new(), Vec::new());
    let mut d = vec![0.0f64; logits.len()];
    let (mut loss, mut entropy) = (0.0, 0.0);
    for r in 0..rows {
        let range = r * categories..(r + 1) * categories;
        let (phi, g, d) = (&logits[range.clone()], &g[range.clone()], &mut d[range]);
        for ((d, &g), &phi) in d.iter_mut().zip(g).zip(phi) {
            *d = -g * inv_tkc;
            loss -= g * phi * inv_tkc;
        }
        log_softmax_into(phi, &mut probs, &mut log_probs);
        let h = entropy_and_gradient(&probs, &log_probs, -entropy_coef * inv_tk, d);
        loss -= entropy_coef * inv_tk * h;
        entropy += h;
    }
    (
        d.iter().map(|&v| v as f32).collect(),
        loss,
        entropy * inv_tk,
    )
}
