//! Reinforcement-learning agents and the training core they share.
//!
//! * The [`registry`]: every algorithm by name (`probrl train ALGO`), each its own
//!   file with one `ENTRY`.
//! * On-policy agents on the on-policy loop ([`onpolicy`]): [`ppo`], and the Ch. 2
//!   agents — [`arsm_mc`] (ARSM-MC and ARS-MC, Algorithm 4), [`a2c`] (App. B.2.2)
//!   with [`a2c_gaussian`] for Box actions, [`reinforce`], [`relax_pg`] (RELAX) —
//!   with the dissertation's protocol ([`episodic`]: whole episodes, an evaluation
//!   after every update).
//! * [`carsm`] (CARSM, Ch. 3: critic-scored sparse multidimensional ARSM with a
//!   replay buffer and target networks) on the on-policy loop's T-step rollouts, and
//!   [`trpo`] (TRPO with exact Fisher-vector products, and CARSM-TRPO).
//! * Off-policy agents on the off-policy loop ([`offpolicy`]): [`sac`] and [`td3`].
//! * Every algorithm has its own config struct ([`algo_config!`]).
//! * Shared parts, each once: [`replay`] (the replay buffer), [`env_slots`]
//!   (persistent environments restored by action replay), [`distributions`] (the
//!   squashed Gaussian), [`networks`] (learners, twin critics, `polyak_update`),
//!   [`episode`] (seeded streams, snapshot rollouts), [`metrics`] (the per-update
//!   trackers). Run directories, checkpoints, metrics files and progress
//!   output are [`probrl_run`]'s.

pub mod a2c;
pub mod a2c_gaussian;
pub mod algo_config;
pub mod arsm_mc;
pub mod carsm;
pub mod distributional;
pub mod distributions;
pub mod env_slots;
pub mod episode;
pub mod episodic;
pub mod error;
pub mod idac;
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
pub mod trpo;

pub use error::TrainError;
pub use probrl_run::progress::Progress;
pub use registry::{ALGORITHMS, RunRequest, Summary};
