//! The contract of the episode-based agents of Ch. 2 (ARSM-MC, ARS-MC, A2C, REINFORCE,
//! RELAX) with their loop, [`crate::trainer`]: each update runs fresh episodes and
//! updates the networks once; the loop evaluates, logs and checkpoints.

use probrl_estimators::Rng;
use probrl_nn::DenseMlp;
use probrl_run::Checkpoint;

use crate::config::Config;
use crate::episode::{EnvMaker, evaluate};
use crate::error::TrainError;

/// What an agent needs to know for one update.
pub struct UpdateContext<'a> {
    /// Makes copies of the environment.
    pub envs: &'a EnvMaker,
    /// The run's seed.
    pub seed: u64,
    /// Index of this update (0-based).
    pub update: u64,
    /// Training episodes run before this update (the index of its first episode).
    pub episodes_so_far: u64,
}

/// What one update did.
pub struct UpdateReport {
    /// Training episodes it ran.
    pub episodes: u64,
    /// Environment steps it took (true trajectories and rollouts).
    pub env_steps: u64,
    /// Mean undiscounted return of its training episodes.
    pub train_return: f64,
    /// The policy-gradient estimate it applied (∂loss/∂θ), for the variance tracker.
    pub policy_gradient: Vec<f32>,
    /// Mean policy entropy over its training states.
    pub entropy: f64,
    /// The agent's own scalars, in the order of [`Agent::scalar_names`].
    pub scalars: Vec<f64>,
}

/// A learning algorithm, driven by [`train`].
pub trait Agent: Send {
    /// Runs fresh episodes and updates the networks once.
    fn update(&mut self, ctx: &UpdateContext<'_>) -> Result<UpdateReport, TrainError>;
    /// The current policy network (for evaluation).
    fn policy(&self) -> &DenseMlp;
    /// The undiscounted return of one evaluation episode of the current policy on a
    /// fresh environment reset with `reset_seed` (categorical by default).
    fn evaluate(&self, envs: &EnvMaker, reset_seed: u64, rng: &mut Rng) -> Result<f64, TrainError> {
        evaluate(envs, self.policy(), reset_seed, rng)
    }
    /// Names of the agent's scalars (metrics columns and TensorBoard tags).
    fn scalar_names(&self) -> &'static [&'static str];
    /// Adds the agent's networks and optimiser states to a checkpoint.
    fn save(&self, ckpt: &mut Checkpoint);
    /// Restores them.
    fn load(&mut self, ckpt: &Checkpoint) -> Result<(), TrainError>;
}

/// Builds an episodic agent for the environment `envs` makes from a config and a seed.
pub type MakeAgent = fn(&EnvMaker, &Config, u64) -> Result<Box<dyn Agent>, TrainError>;
