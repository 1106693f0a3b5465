//! # probrl-run
//!
//! The run infrastructure that every training loop of probrl shares — the agents'
//! and the dissertation experiments' alike:
//!
//! * [`run_dir`]: a run directory (resolved config, deterministic `metrics.csv`,
//!   `timing.csv`, TensorBoard event files, the latest checkpoint) that a resumed run
//!   reopens at its checkpoint;
//! * [`checkpoint`]: named `f32`/`f64` vectors and counters in one safetensors file,
//!   written with [`atomic::write_atomic`];
//! * [`metrics`]: moving averages and the gradient-variance tracker of Fig 2.3 / A.3;
//! * [`progress`]: a progress bar on a terminal, periodic plain lines elsewhere;
//! * [`names`]: "did you mean …?" for mistyped names;
//! * [`golden`]: golden runs — short seeded runs whose metrics are committed and
//!   compared exactly, so that any change of a result is seen and deliberate.
//!
//! ```
//! use probrl_run::checkpoint::Checkpoint;
//!
//! let dir = tempfile::tempdir()?;
//! let path = dir.path().join("checkpoint.safetensors");
//! let mut state = Checkpoint::default();
//! state.put_tensor("actor", &[0.5, -0.25]);
//! state.put_u64("updates", 42);
//! state.save_atomic(&path)?; // the previous file stays until the new one is whole
//! let (back, _) = Checkpoint::load_latest(&path)?;
//! assert_eq!(back.tensor("actor")?, &[0.5, -0.25]);
//! assert_eq!(back.u64("updates")?, 42);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod atomic;
pub mod checkpoint;
pub mod error;
pub mod golden;
pub mod memory;
pub mod metrics;
pub mod names;
pub mod progress;
pub mod run_dir;
pub mod stop;
pub mod tensorboard;
pub mod video;

pub use checkpoint::Checkpoint;
pub use error::{CheckpointError, RunError};
pub use run_dir::RunDir;
