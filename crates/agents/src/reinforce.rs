//! REINFORCE (Williams 1992) with or without a learned state-value baseline:
//! ∇J ≈ mean_t ∇ log π(a_t|s_t)·(G_t − b(s_t)), G_t the discounted return-to-go of
//! whole episodes.

use probrl_estimators::Rng;

use crate::advantages::critic_step;
use crate::algo_config;
use crate::checkpoint::{Checkpointable, State};
use crate::episode::{Stream, discrete_actions, rng_for};
use crate::episodic::{self, EnvShape, Init, Optimizer};
use crate::error::TrainError;
use crate::grid_policy::{ActionGrid, GridPolicy};
use crate::metrics::Scalars;
use crate::networks::{HiddenActivation, Learner, policy_gradient_loss};
use crate::onpolicy::{OnPolicyAgent, Rollout, UpdateContext, UpdateReport};
use crate::run_types::AlgorithmEntry;
use crate::step_run::Trainable;

crate::episodic_config! {
    /// REINFORCE's hyperparameters: those of the dissertation's A2C baseline \[D\]
    /// (§2.4.4) where they apply, probrl's \[P\] otherwise.
    pub struct ReinforceConfig {
        /// Discount factor γ. \[D\] 0.99
        pub gamma: f64 = 0.99,
        /// Hidden layer widths of the policy and of the baseline. \[D\] 2×10
        pub hidden: Vec<usize> = vec![10, 10],
        /// Hidden activation: "relu" or "tanh". \[D\] relu
        pub activation: HiddenActivation = HiddenActivation::Relu,
        /// Initialisation: "pytorch" (uniform ±1/√fan_in) or "authors" (N(0, 0.3²), biases 0.1). \[P\] pytorch
        pub init: Init = Init::Pytorch,
        /// Optimiser: "adam" or "rmsprop". \[D\] grid {Adam, RMSProp}
        pub optimizer: Optimizer = Optimizer::Adam,
        /// Policy learning rate. \[D\] grid {1, 3, 10, 30}e-3
        pub learning_rate: f64 = 0.01,
        /// Baseline learning rate. \[P\] 0.01
        pub critic_learning_rate: f64 = 0.01,
        /// Entropy bonus coefficient α (0 disables). \[P\] 0; Fig 2.3's files: \[D\] 0.01
        pub entropy_coef: f64 = 0.0,
        /// Learn a state-value baseline b(s). \[P\] true
        pub baseline: bool = true,
        /// Minimum steps per batch of whole episodes (0: one episode per update). \[P\] 0
        pub batch_steps: usize = 0,
        /// Global gradient-norm clipping (0 = none). \[P\] 0
        pub max_grad_norm: f64 = 0.0,
    }

    modes {
        critic_learning_rate: baseline in ["true"],
    }

    batch(batch_steps: self.batch_steps, n_steps: 0)

    check(self) {
        episodic::check_common(
            self.gamma,
            &self.hidden,
            &[("learning_rate", self.learning_rate), ("critic_learning_rate", self.critic_learning_rate)],
            &[("entropy_coef", self.entropy_coef), ("max_grad_norm", self.max_grad_norm)],
        )?;
        Ok(())
    }
}

/// Per-environment config files, `configs/reinforce/<env>.toml`.
const BUILT_IN: &[(&str, &str)] = crate::built_in_configs!("reinforce":
    "CartPole-v1", "CartPole-v0", "Acrobot-v1", "LunarLander-v3");

/// The registry's entry for `probrl train reinforce`.
pub const ENTRY: AlgorithmEntry = AlgorithmEntry {
    name: "reinforce",
    about: "REINFORCE with an optional learned baseline (Discrete actions)",
    describe: algo_config::describe::<ReinforceConfig>,
    preset: &[],
    built_in: BUILT_IN,
    validate: algo_config::validate::<ReinforceConfig>,
    run: |request| episodic::run_request(request, make),
    load: |request| episodic::load_request(request, make),
};

/// The agent of a run, for training and for loading alike.
fn make(
    config: &ReinforceConfig,
    env: &EnvShape,
    seed: u64,
) -> Result<Box<dyn OnPolicyAgent>, TrainError> {
    let actions = discrete_actions(&env.action_space, "reinforce")?;
    Ok(Box::new(Reinforce::new(config, env.obs_dim, actions, seed)))
}

/// The REINFORCE agent.
pub struct Reinforce {
    policy: Learner,
    baseline: Option<Learner>,
    config: ReinforceConfig,
    acting: GridPolicy,
    scalars: Scalars,
}

impl Reinforce {
    /// The agent for `inputs`-dimensional observations and `actions` categories;
    /// `config.baseline` adds the critic.
    pub fn new(config: &ReinforceConfig, inputs: usize, actions: usize, seed: u64) -> Self {
        let mut rng = rng_for(seed, Stream::Init, 0, 0, 0);
        let spec = episodic::net_spec(
            &config.hidden,
            config.activation,
            config.init,
            config.optimizer,
            config.max_grad_norm,
        );
        let policy = Learner::build(inputs, actions, config.learning_rate, &spec, &mut rng);
        let baseline = config
            .baseline
            .then(|| Learner::build(inputs, 1, config.critic_learning_rate, &spec, &mut rng));
        Self {
            policy,
            baseline,
            config: config.clone(),
            acting: GridPolicy::new(ActionGrid::discrete(actions)),
            scalars: Scalars::new(SCALARS),
        }
    }
}

const SCALARS: &[&str] = &["losses/policy_loss", "losses/value_loss"];

impl OnPolicyAgent for Reinforce {
    fn record_width(&self) -> usize {
        self.acting.record_width()
    }

    fn act(
        &mut self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut Rng,
        action: &mut [f64],
        record: &mut [f64],
    ) -> Result<(), TrainError> {
        self.acting
            .act(self.policy.dense(), obs, deterministic, rng, action, record)
    }

    fn train(
        &mut self,
        batch: &Rollout,
        _ctx: &UpdateContext<'_>,
    ) -> Result<UpdateReport, TrainError> {
        let (n, c) = (batch.len, self.acting.grid.categories);
        let returns = batch.returns_to_go(self.config.gamma);
        let (advantages, value_loss) = match &mut self.baseline {
            None => (returns.clone(), f64::NAN),
            Some(critic) => {
                let v: Vec<f64> = critic
                    .forward(&batch.obs, n)
                    .iter()
                    .map(|&x| x as f64)
                    .collect();
                let mse = critic_step(critic, &batch.obs, &returns, 1.0)?;
                (returns.iter().zip(&v).map(|(g, v)| g - v).collect(), mse)
            }
        };
        let (logits, _, actions) = self.acting.split(batch);
        let (d_logits, loss, entropy) =
            policy_gradient_loss(&logits, &actions, &advantages, self.config.entropy_coef, c);
        self.policy.forward(&batch.obs, n);
        let gradient = self.policy.gradient(&d_logits)?;
        self.policy.apply(gradient.clone());
        self.scalars.add(&[
            ("losses/policy_loss", loss),
            ("losses/value_loss", value_loss),
        ]);
        Ok(UpdateReport {
            extra_env_steps: 0,
            policy_gradient: gradient,
            entropy,
        })
    }
}

impl Trainable for Reinforce {
    fn scalar_names(&self) -> &'static [&'static str] {
        SCALARS
    }

    fn take_scalars(&mut self) -> Vec<f64> {
        self.scalars.take()
    }
}

/// The agent's state in a checkpoint (keys as every earlier version wrote them).
impl Checkpointable for Reinforce {
    fn state(&mut self, _key: &str, s: &mut State<'_>) -> Result<(), TrainError> {
        s.part("policy", &mut self.policy)?;
        s.part("baseline", &mut self.baseline)?;
        s.part("reinforce.scalars", &mut self.scalars)
    }
}
