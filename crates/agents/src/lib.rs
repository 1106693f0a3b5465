//! Reinforcement-learning agents and the training core they share, in three layers
//! (`tests/import_graph.rs` checks them: no import circle, nothing imports the
//! registry, no algorithm imports another):
//!
//! * **Top — the [`registry`]**: every algorithm by name (`probrl train ALGO`), each
//!   its own file with one `ENTRY`; above it, as a front end, [`policy`] (a trained
//!   agent loaded from its run directory, for acting and evaluating).
//! * **Algorithms**, one file each: on the on-policy loop ([`onpolicy`]) [`ppo`] and
//!   the Ch. 2 agents — [`arsm_mc`] (ARSM-MC and ARS-MC, Algorithm 4), [`a2c`] (App.
//!   B.2.2; categorical, or Gaussian for Box actions), [`reinforce`], [`relax_pg`]
//!   (RELAX) — with the dissertation's protocol ([`episodic`]: whole episodes, an
//!   evaluation after every update); [`carsm`] (CARSM, Ch. 3) on the on-policy loop's
//!   T-step rollouts and [`trpo`] (TRPO with exact Fisher-vector products, and
//!   CARSM-TRPO); on the off-policy loop ([`offpolicy`]) [`sac`], [`td3`] and [`idac`]
//!   (IDAC and SDPG, Ch. 4).
//! * **Shared parts**, each once, below every algorithm: [`run_types`] (the registry
//!   entry, the run request, the summary), [`algo_config`](mod@algo_config) (config structs with
//!   sourced defaults), the loops ([`onpolicy`], [`offpolicy`], [`step_run`]),
//!   [`grid_policy`] (categorical policies over action grids), [`carsm_critic`]
//!   (CARSM's critic and ARSM gradient, shared with CARSM-TRPO), [`advantages`]
//!   (GAE, the critic's regression step), [`actions`] (how actions reach an
//!   environment), [`replay`], [`env_slots`] (persistent environments restored by
//!   action replay), [`distributions`] (the squashed Gaussian), [`distributional`]
//!   (the quantile Huber loss), [`networks`] (learners, `polyak_update`),
//!   [`ensemble`] (N-critic ensembles: min / mean with their backward passes),
//!   [`episode`] (seeded streams, episodes, snapshot rollouts), [`metrics`] (named
//!   scalars, the per-update trackers). Run directories, checkpoints, metrics files
//!   and progress output are [`probrl_run`]'s.
//!
//! Train an agent, then load it back and act with it (`probrl train` and `probrl eval`
//! do the same):
//!
//! ```
//! use probrl_agents::policy::Policy;
//! use probrl_agents::registry::{RunRequest, run};
//! use probrl_estimators::Rng;
//!
//! let dir = tempfile::tempdir()?;
//! let mut request = RunRequest::new("td3", "Pendulum-v1", dir.path().join("td3"));
//! request.total_steps = Some(300);
//! request.overrides = ["hidden=[16, 16]", "learning_starts=100", "batch_size=16",
//!     "eval_every=300", "eval_episodes=1"].map(String::from).to_vec();
//! let summary = run(&request)?;
//! assert_eq!(summary.env_steps, 300);
//!
//! let mut policy = Policy::load(&request.out)?;
//! let action = policy.act(&[1.0, 0.0, 0.0], true, &mut Rng::new(0))?;
//! assert!(action[0].abs() <= 2.0); // Pendulum's torque bound
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod a2c;
pub mod actions;
pub mod advantages;
pub mod algo_config;
pub mod arsm_mc;
pub mod candidates;
pub mod carsm;
pub mod carsm_critic;
pub mod checkpoint;
pub mod distributional;
pub mod distributions;
pub mod dpq;
pub mod ensemble;
pub mod env_slots;
pub mod episode;
pub mod episodic;
pub mod error;
pub mod grid_policy;
pub mod idac;
pub mod metrics;
pub mod networks;
pub mod normalize;
pub mod offpolicy;
pub mod onpolicy;
pub mod policy;
pub mod ppo;
pub mod qt_opt;
pub mod registry;
pub mod reinforce;
pub mod relax_pg;
pub mod replay;
pub mod run_types;
pub mod sac;
pub mod step_run;
pub mod td3;
pub mod tqc;
pub mod trpo;

pub use error::TrainError;
pub use probrl_run::progress::Progress;
pub use registry::ALGORITHMS;
pub use run_types::{RunRequest, Summary};
