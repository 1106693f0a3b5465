//! Reinforcement-learning agents and the training core they share.
//!
//! * The [`registry`]: every algorithm by name (`probrl train ALGO`), each its own
//!   file with one `ENTRY`.
//! * Episode-based agents of Ch. 2 on the episodic loop ([`trainer`], [`agent`]):
//!   [`arsm_mc`] (ARSM-MC and ARS-MC, Algorithm 4), [`a2c`] (App. B.2.2) and
//!   [`a2c_gaussian`] for Box actions, [`reinforce`], [`relax_pg`] (RELAX), configured
//!   by the shared [`config::Config`].
//! * Off-policy agents on the step-based loop ([`offpolicy`]): [`sac`] and [`td3`],
//!   each with its own config struct ([`algo_config!`]).
//! * Shared parts, each once: [`replay`] (the replay buffer), [`env_slots`]
//!   (persistent environments restored by action replay), [`distributions`] (the
//!   squashed Gaussian), [`networks`] (learners, twin critics, `polyak_update`),
//!   [`episode`] (seeded episodes, snapshot rollouts), [`metrics`] (the episodic
//!   loop's trackers). Run directories, checkpoints, metrics files and progress
//!   output are [`probrl_run`]'s.

pub mod a2c;
pub mod a2c_gaussian;
pub mod agent;
pub mod algo_config;
pub mod arsm_mc;
pub mod collect;
pub mod config;
pub mod distributional;
pub mod distributions;
pub mod env_slots;
pub mod episode;
pub mod error;
pub mod metrics;
pub mod networks;
pub mod normalize;
pub mod offpolicy;
pub mod onpolicy;
pub mod ppo;
pub mod registry;
pub mod reinforce;
pub mod relax_pg;
pub mod replay;
pub mod sac;
pub mod step_run;
pub mod td3;
pub mod trainer;

pub use agent::Agent;
pub use config::Config;
pub use error::TrainError;
pub use probrl_run::progress::Progress;
pub use registry::{ALGORITHMS, RunRequest, Summary};
pub use trainer::{TrainOptions, train};
