//! Reinforcement-learning agents for discrete actions and the training infrastructure
//! every agent shares.
//!
//! * Agents, one file each, reading like their pseudo-code: [`arsm_mc`] (ARSM-MC and
//!   ARS-MC, Algorithm 4), [`a2c`] (App. B.2.2) and [`a2c_gaussian`] for Box actions, [`reinforce`], [`relax_pg`] (RELAX).
//! * Shared: [`config`] (TOML + `--set` overrides), [`episode`] (seeded episodes,
//!   snapshot rollouts, evaluation), [`networks`] (policy/critic learners),
//!   [`metrics`] (the trainer's trackers), [`trainer`] (the loop, resume, stopping
//!   rules). Run directories, checkpoints, metrics files and progress output are
//!   [`probrl_run`]'s.

pub mod a2c;
pub mod a2c_gaussian;
pub mod agent;
pub mod algo_config;
pub mod arsm_mc;
pub mod collect;
pub mod config;
pub mod distributions;
pub mod env_slots;
pub mod episode;
pub mod error;
pub mod metrics;
pub mod networks;
pub mod offpolicy;
pub mod registry;
pub mod reinforce;
pub mod relax_pg;
pub mod replay;
pub mod sac;
pub mod td3;
pub mod trainer;

pub use agent::Agent;
pub use config::Config;
pub use error::TrainError;
pub use probrl_run::progress::Progress;
pub use registry::{ALGORITHMS, RunRequest, Summary};
pub use trainer::{TrainOptions, train};
