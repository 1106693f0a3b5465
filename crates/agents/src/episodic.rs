//! What the Ch. 2 agents (ARSM-MC, ARS-MC, A2C, REINFORCE, RELAX) share on the
//! on-policy loop: the typed choices of their small networks, the dissertation's
//! protocol as [`OnPolicySettings`], and the run function of their registry entries.

use probrl_nn::{DenseActivation, FlatOptimizerKind, NetBackend};

use crate::algo_config::{self, AlgoConfig};
use crate::episode::registry_maker;
use crate::error::TrainError;
use crate::networks::{HiddenActivation, NetSpec};
use crate::onpolicy::{Collection, Evaluation, OnPolicyAgent, OnPolicySettings, train_on_policy};
use crate::run_types::{Acting, RunRequest, Summary};

/// A network initialisation as a config value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Init {
    /// PyTorch's uniform ±1/√fan_in.
    Pytorch,
    /// Weights N(0, 0.3²), biases 0.1, as the ARSM authors' TensorFlow code.
    Authors,
}

/// An optimiser as a config value.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Optimizer {
    /// Adam (β = 0.9, 0.999).
    Adam,
    /// RMSProp.
    Rmsprop,
}

impl From<Optimizer> for FlatOptimizerKind {
    fn from(o: Optimizer) -> Self {
        let name = match o {
            Optimizer::Adam => "adam",
            Optimizer::Rmsprop => "rmsprop",
        };
        FlatOptimizerKind::from_name(name).expect("a known optimiser")
    }
}

/// The small dense networks of a Ch. 2 agent: hidden widths, activation,
/// initialisation, optimiser and gradient clipping.
pub fn net_spec(
    hidden: &[usize],
    activation: HiddenActivation,
    init: Init,
    optimizer: Optimizer,
    max_grad_norm: f64,
) -> NetSpec {
    NetSpec {
        hidden: hidden.to_vec(),
        activation: DenseActivation::from(activation),
        authors_init: init == Init::Authors,
        optimizer: optimizer.into(),
        max_grad_norm,
        backend: NetBackend::Dense,
    }
}

/// The protocol part of a Ch. 2 config.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Protocol {
    /// Training episodes of the run (0: no limit).
    pub episodes: u64,
    /// Environment steps of the run (0: no limit); the run ends at the first limit.
    pub total_steps: u64,
    /// Minimum steps per update (0: one episode).
    pub batch_steps: usize,
    /// Steps per rollout from a persistent environment instead of whole episodes (0:
    /// whole episodes).
    pub n_steps: usize,
    /// Evaluate every this many steps with deterministic episodes (0: one sampled
    /// episode after every update, the Fig 2.3 protocol).
    pub eval_every: u64,
    /// Deterministic episodes per evaluation when `eval_every > 0`.
    pub eval_episodes: u64,
    /// Checkpoint every this many updates (steps when `eval_every > 0`).
    pub checkpoint_every: u64,
    /// Stop once solved.
    pub stop_when_solved: bool,
}

impl Protocol {
    /// The loop settings of this protocol.
    pub fn settings(&self) -> OnPolicySettings {
        OnPolicySettings {
            total_steps: if self.total_steps == 0 {
                u64::MAX
            } else {
                self.total_steps
            },
            max_episodes: if self.episodes == 0 {
                u64::MAX
            } else {
                self.episodes
            },
            collection: if self.n_steps > 0 {
                Collection::Steps {
                    n_envs: 1,
                    n_steps: self.n_steps,
                }
            } else {
                Collection::Episodes {
                    min_steps: self.batch_steps,
                }
            },
            gamma: 0.99,
            normalize_obs: false,
            normalize_reward: false,
            evaluation: if self.eval_every > 0 {
                Evaluation::Periodic {
                    every: self.eval_every,
                    episodes: self.eval_episodes,
                }
            } else {
                Evaluation::EveryUpdate
            },
            checkpoint_every: self.checkpoint_every,
            stop_when_solved: self.stop_when_solved,
        }
    }

    /// Rejects counts of zero where one is needed.
    pub fn check(&self) -> Result<(), TrainError> {
        algo_config::at_least_one(&[
            ("checkpoint_every", self.checkpoint_every),
            ("eval_episodes", self.eval_episodes),
        ])
    }
}

/// A Ch. 2 algorithm's config: its protocol.
pub trait EpisodicConfig: AlgoConfig {
    /// The protocol part.
    fn protocol(&self) -> Protocol;
}

/// Declares a Ch. 2 algorithm's config with [`algo_config!`](macro@crate::algo_config): its
/// own fields, then the protocol fields every Ch. 2 algorithm shares (`episodes`,
/// `total_steps`, `eval_every`, `eval_episodes`, `checkpoint_every`, `stop_when_solved`), and its
/// [`EpisodicConfig`] with the given batch expressions (`0` or a field of `self`);
/// `check` runs after the protocol's own checks.
#[macro_export]
macro_rules! episodic_config {
    (
        $(#[$meta:meta])*
        pub struct $name:ident { $($fields:tt)* }
        $(modes { $($modes:tt)* })?
        batch(batch_steps: $batch:expr, n_steps: $steps:expr)
        check($self_:ident) $check:block
    ) => {
        $crate::algo_config! {
            $(#[$meta])*
            pub struct $name {
                $($fields)*
                /// Training episodes of the run (0: no limit). \[P\] 1500
                pub episodes: u64 = 1500,
                /// Environment steps of the run (0: no limit; the run ends at the first limit reached). \[P\] 0
                pub total_steps: u64 = 0,
                /// Evaluate every this many steps with deterministic episodes (0: one sampled episode after every update, Fig 2.3). \[D\] 0
                pub eval_every: u64 = 0,
                /// Deterministic episodes per evaluation when eval_every > 0. \[P\] 10
                pub eval_episodes: u64 = 10,
                /// Checkpoint every this many updates (steps when eval_every > 0). \[P\] 100
                pub checkpoint_every: u64 = 100,
                /// Stop once the environment's solved criterion is met. \[P\] false
                pub stop_when_solved: bool = false,
            }
            modes { $($($modes)*)? }

            check($self_) {
                $crate::episodic::EpisodicConfig::protocol($self_).check()?;
                $check
            }
        }

        impl $crate::episodic::EpisodicConfig for $name {
            fn protocol(&$self_) -> $crate::episodic::Protocol {
                $crate::episodic::Protocol {
                    episodes: $self_.episodes,
                    total_steps: $self_.total_steps,
                    batch_steps: $batch,
                    n_steps: $steps,
                    eval_every: $self_.eval_every,
                    eval_episodes: $self_.eval_episodes,
                    checkpoint_every: $self_.checkpoint_every,
                    stop_when_solved: $self_.stop_when_solved,
                }
            }
        }
    };
}

/// The checks every Ch. 2 config shares: γ, hidden widths, the learning rate(s) and
/// the non-negative coefficients.
pub fn check_common(
    gamma: f64,
    hidden: &[usize],
    learning_rates: &[(&str, f64)],
    coefficients: &[(&str, f64)],
) -> Result<(), TrainError> {
    algo_config::in_unit_interval("gamma", gamma)?;
    algo_config::hidden_widths(hidden)?;
    for (name, lr) in learning_rates {
        algo_config::positive(name, *lr)?;
    }
    for (name, c) in coefficients {
        algo_config::non_negative(name, *c)?;
    }
    Ok(())
}

/// The environment's observation dimension and action space for a Ch. 2 agent.
pub struct EnvShape {
    /// Flat observation dimension.
    pub obs_dim: usize,
    /// The action space.
    pub action_space: probrl_envs::Space,
}

/// Rebuilds the agent of the run in `request.out` (its config from `config_text`) with
/// `make`, as [`run_request`] builds it, and loads its checkpoint, for acting.
pub fn load_request<C: EpisodicConfig>(
    request: &RunRequest,
    make: impl Fn(&C, &EnvShape, u64) -> Result<Box<dyn OnPolicyAgent>, TrainError>,
) -> Result<Box<dyn Acting>, TrainError> {
    let (config, agent) = build(request, make)?;
    let settings = config.protocol().settings();
    crate::onpolicy::load_agent(&request.out, &request.env_id, &settings, agent)
}

/// The config `request` resolves and the agent `make` builds for its environment.
fn build<C: EpisodicConfig>(
    request: &RunRequest,
    make: impl Fn(&C, &EnvShape, u64) -> Result<Box<dyn OnPolicyAgent>, TrainError>,
) -> Result<(C, Box<dyn OnPolicyAgent>), TrainError> {
    let config: C = request.resolve_config()?;
    let env = registry_maker(&request.env_id)?()?;
    let shape = EnvShape {
        obs_dim: env.observation_space().flat_dim(),
        action_space: env.action_space().clone(),
    };
    let agent = make(&config, &shape, request.seed)?;
    Ok((config, agent))
}

/// Resolves a Ch. 2 algorithm's config for `request` (its `--config`, else its
/// built-in file, else its defaults), builds the agent with `make` and trains it.
pub fn run_request<C: EpisodicConfig>(
    request: &RunRequest,
    make: impl Fn(&C, &EnvShape, u64) -> Result<Box<dyn OnPolicyAgent>, TrainError>,
) -> Result<Summary, TrainError> {
    if request.device != "cpu" {
        return Err(TrainError::Config(format!(
            "{} runs its small networks on the CPU only (--device cpu), not `{}`",
            request.algo, request.device
        )));
    }
    let (config, agent) = build(request, make)?;
    let mut settings = config.protocol().settings();
    settings.stop_when_solved |= request.stop_when_solved;
    let unbounded = settings.max_episodes == u64::MAX && settings.total_steps == u64::MAX;
    if unbounded && request.episodes.is_none() && request.total_steps.is_none() {
        return Err(TrainError::Config(
            "episodes = 0 and total_steps = 0: the run would never end; set either (or pass \
             --episodes / --total-steps)"
                .into(),
        ));
    }
    let run = request.step_run(algo_config::to_toml(&config));
    train_on_policy(&run, &settings, agent)
}
