//! The algorithm registry: name → how to run it. The CLI's `train`, its help texts and
//! the reproduce targets read this list; adding an algorithm is its own file (with an
//! `ENTRY`) plus one line here.

use std::path::PathBuf;

use probrl_run::names;
use probrl_run::progress::Progress;

use probrl_nn::NetBackend;

use crate::algo_config::{self, AlgoConfig};
use crate::error::TrainError;
use crate::step_run::StepRun;

/// Every implemented algorithm, in the order `probrl train --help` lists them.
pub const ALGORITHMS: &[AlgorithmEntry] = &[
    crate::arsm_mc::ENTRY_ARSM,
    crate::arsm_mc::ENTRY_ARS,
    crate::a2c::ENTRY,
    crate::reinforce::ENTRY,
    crate::relax_pg::ENTRY,
    crate::carsm::ENTRY,
    crate::trpo::ENTRY,
    crate::trpo::ENTRY_CARSM,
    crate::sac::ENTRY,
    crate::td3::ENTRY,
    crate::idac::ENTRY,
    crate::idac::ENTRY_SDPG,
    crate::ppo::ENTRY,
];

/// One algorithm: its name, its config and how it runs.
#[derive(Clone, Copy)]
pub struct AlgorithmEntry {
    /// The command-line name.
    pub name: &'static str,
    /// One line for `--help`.
    pub about: &'static str,
    /// Every config key with its default and documentation.
    pub describe: fn() -> String,
    /// Its per-environment config files (environment or task name, TOML text).
    pub built_in: &'static [(&'static str, &'static str)],
    /// Parses and checks a config text (for the built-in files' test).
    pub validate: fn(&str) -> Result<(), TrainError>,
    /// Resolves the config and runs.
    pub run: fn(&RunRequest) -> Result<Summary, TrainError>,
}

impl AlgorithmEntry {
    /// Every config key with its default and documentation.
    pub fn describe_config(&self) -> String {
        (self.describe)()
    }

    /// Runs `request` (whose `algo` is this entry's name).
    pub fn run(&self, request: &RunRequest) -> Result<Summary, TrainError> {
        (self.run)(request)
    }
}

/// The names of [`ALGORITHMS`].
pub fn names() -> Vec<&'static str> {
    ALGORITHMS.iter().map(|a| a.name).collect()
}

/// The entry called `name`, or an error suggesting the closest one.
pub fn find(name: &str) -> Result<&'static AlgorithmEntry, TrainError> {
    ALGORITHMS
        .iter()
        .find(|a| a.name == name)
        .ok_or_else(|| TrainError::UnknownAlgorithm {
            name: name.to_string(),
            hint: names::did_you_mean(name, names(), 0.75),
            known: names().join(", "),
        })
}

/// A request to train: everything `probrl train` was told.
#[derive(Clone, Debug)]
pub struct RunRequest {
    /// Algorithm name.
    pub algo: String,
    /// Environment ID.
    pub env_id: String,
    /// The contents of a `--config` TOML file (else the built-in file for the
    /// algorithm and environment, else the defaults).
    pub config_text: Option<String>,
    /// `key=value` overrides.
    pub overrides: Vec<String>,
    /// The seed of everything random in the run.
    pub seed: u64,
    /// Run directory.
    pub out: PathBuf,
    /// Stop after this much wall time.
    pub max_wall_secs: Option<f64>,
    /// Stop after this many environment steps.
    pub total_steps: Option<u64>,
    /// Stop after this many training episodes (episodic algorithms).
    pub episodes: Option<u64>,
    /// Stop when the environment's solved criterion is met (episodic algorithms).
    pub stop_when_solved: bool,
    /// Continue the run in `out`.
    pub resume: bool,
    /// Output while training.
    pub progress: Progress,
    /// Where the networks run: `cpu` (nn::dense), `burn-cpu`, `cuda` or `wgpu`
    /// ([`probrl_nn::NetBackend`]).
    pub device: String,
}

impl RunRequest {
    /// The network backend `device` names.
    pub fn backend(&self) -> Result<NetBackend, TrainError> {
        NetBackend::from_name(&self.device).map_err(|e| TrainError::Config(e.to_string()))
    }

    /// The config of the requested algorithm: `--config`, else its built-in file for the
    /// environment (its registry entry's), else its defaults — then the overrides.
    ///
    /// A config whose networks, batches, buffers or rollouts would not fit in the memory
    /// this run may use ([`algo_config::check_memory`]) is an error here, before
    /// anything is allocated.
    pub fn resolve_config<C: AlgoConfig>(&self) -> Result<C, TrainError> {
        let config: C = match &self.config_text {
            Some(text) => algo_config::parse(text, &self.overrides),
            None => match built_in_text(find(&self.algo)?.built_in, &self.env_id) {
                Some(text) => algo_config::parse(text, &self.overrides),
                None => algo_config::with_overrides(&C::default(), &self.overrides),
            },
        }?;
        let env = probrl_envs::registry::make(&self.env_id)?;
        let act = match env.action_space() {
            probrl_envs::Space::Discrete { n } => *n,
            space => space.flat_dim(),
        };
        algo_config::check_memory(&config, env.observation_space().flat_dim(), act)?;
        Ok(config)
    }

    /// The [`StepRun`] for a resolved config; `--total-steps` and `--episodes` replace
    /// the config's `total_steps` and `episodes`, so that the run directory's
    /// `config.toml` records the budget the run ran with.
    pub fn step_run(&self, config_toml: String) -> StepRun {
        let config_toml =
            crate::step_run::with_budget(&config_toml, "total_steps", self.total_steps);
        let config_toml = crate::step_run::with_budget(&config_toml, "episodes", self.episodes);
        StepRun {
            algo: self.algo.clone(),
            env_id: self.env_id.clone(),
            seed: self.seed,
            out: self.out.clone(),
            config_toml,
            max_wall_secs: self.max_wall_secs,
            total_steps: self.total_steps,
            resume: self.resume,
            progress: self.progress,
            device: self.device.clone(),
            episodes: self.episodes,
        }
    }
}

/// The built-in config text for `env_id`: the file named after the id
/// (`BipedalWalker-v3`), else the one named after its task without the version
/// (`HalfCheetah` serves HalfCheetah-v4 and -v5).
pub fn built_in_text<'a>(built_in: &[(&str, &'a str)], env_id: &str) -> Option<&'a str> {
    let task = env_id.rsplit_once("-v").map_or(env_id, |(task, _)| task);
    built_in
        .iter()
        .find(|(env, _)| *env == env_id)
        .or_else(|| built_in.iter().find(|(env, _)| *env == task))
        .map(|(_, text)| *text)
}

/// Runs `request` with the algorithm it names.
pub fn run(request: &RunRequest) -> Result<Summary, TrainError> {
    find(&request.algo)?.run(request)
}

/// The outcome of a run (also the last line `probrl train` prints, as JSON).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Summary {
    /// Algorithm.
    pub algo: String,
    /// Environment ID.
    pub env: String,
    /// Seed.
    pub seed: u64,
    /// Training episodes.
    pub episodes: u64,
    /// Updates.
    pub updates: u64,
    /// Environment steps (true trajectories and rollouts).
    pub env_steps: u64,
    /// Wall time over all sessions of the run.
    pub wall_secs: f64,
    /// Whether the environment's criterion was met (mean of the last 100 evaluation
    /// returns ≥ Gymnasium's reward threshold).
    pub solved: bool,
    /// Wall time when it was first met.
    pub solved_wall_secs: Option<f64>,
    /// Updates when it was first met.
    pub solved_updates: Option<u64>,
    /// Mean of the last 100 evaluation returns.
    pub final_mean_return_100: f64,
    /// The run directory.
    pub out: String,
    /// Mean return of the last evaluation.
    pub final_eval_return: f64,
    /// Best mean return of any evaluation.
    pub best_eval_return: f64,
    /// Environment steps per second of wall time, over the whole run.
    pub steps_per_second: f64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use probrl_envs::registry::spec;

    #[test]
    fn built_in_configs_parse_check_and_name_registered_environments() {
        // A task file must serve a registered id (MuJoCo ids count without the feature).
        let registered =
            |id: &str| matches!(spec(id), Ok(_) | Err(probrl_envs::EnvError::Unavailable(_)));
        let mut files = 0;
        for entry in ALGORITHMS {
            for (env, text) in entry.built_in {
                (entry.validate)(text)
                    .unwrap_or_else(|e| panic!("configs/{}/{env}.toml: {e}", entry.name));
                let known = registered(env) || registered(&format!("{env}-v4"));
                assert!(
                    known,
                    "configs/{}/{env}.toml names no registered environment",
                    entry.name
                );
                files += 1;
            }
        }
        assert!(files >= 27 + 5 * 4, "{files} built-in files");
    }

    #[test]
    fn a_versioned_file_wins_over_the_task_file() {
        let table = [("Hopper", "task"), ("Hopper-v4", "v4")];
        assert_eq!(built_in_text(&table, "Hopper-v4"), Some("v4"));
        assert_eq!(built_in_text(&table, "Hopper-v5"), Some("task"));
        assert_eq!(built_in_text(&table, "Walker2d-v5"), None);
    }
}
