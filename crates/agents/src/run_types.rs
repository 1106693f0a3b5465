//! The types every algorithm and every front end share: a registry entry
//! ([`AlgorithmEntry`]), the request to train ([`RunRequest`]) and its outcome
//! ([`Summary`]), a step-based run as the loops see it ([`StepRun`]), and a trained
//! agent's policy outside training ([`Acting`]). They sit
//! below every algorithm; the list of algorithms ([`crate::registry`]) sits above them
//! all.

use std::path::PathBuf;

use probrl_nn::NetBackend;
use probrl_run::progress::Progress;

use crate::algo_config::{self, AlgoConfig};
use crate::error::TrainError;

/// One algorithm: its name, its config and how it runs.
#[derive(Clone, Copy)]
pub struct AlgorithmEntry {
    /// The command-line name.
    pub name: &'static str,
    /// One line for `--help`.
    pub about: &'static str,
    /// Every config key with its default (after `preset`) and documentation.
    pub describe: fn(&[&str]) -> Vec<crate::algo_config::Parameter>,
    /// `key=value` overrides this entry applies before the user's: an entry that runs
    /// another's config in one mode (`carsm-trpo` is TRPO with `gradient = "carsm"`).
    pub preset: &'static [&'static str],
    /// Its per-environment config files (environment or task name, TOML text).
    pub built_in: &'static [(&'static str, &'static str)],
    /// Parses and checks a config text with `key=value` overrides.
    pub validate: fn(&str, &[String]) -> Result<(), TrainError>,
    /// Resolves the config and runs.
    pub run: fn(&RunRequest) -> Result<Summary, TrainError>,
    /// Rebuilds the agent of the run in `request.out` from its checkpoint, for acting
    /// (`config_text` is the run's `config.toml`): what [`crate::policy::Policy::load`]
    /// and `probrl eval` call.
    pub load: fn(&RunRequest) -> Result<Box<dyn Acting>, TrainError>,
}

/// A trained agent's policy outside training: the same action the training loop's
/// evaluation takes, from the raw observation (the agent's own normalisation inside).
pub trait Acting: Send {
    /// The action at `obs` as the environment takes it — within its bounds, a discrete
    /// action as its index — the policy's mode when `deterministic`, else a sample
    /// drawn with `rng`.
    fn act(
        &mut self,
        obs: &[f64],
        deterministic: bool,
        rng: &mut probrl_estimators::Rng,
        action: &mut Vec<f64>,
    ) -> Result<(), TrainError>;

    /// The evaluation rows of `metrics.csv` that the loaded checkpoint covers.
    fn checkpoint_rows(&self) -> u64;
}

impl AlgorithmEntry {
    /// Every config key with its default and documentation.
    pub fn describe_config(&self) -> String {
        crate::algo_config::describe_text(&self.parameters())
    }

    /// Every config key with its default, source and documentation, structured (the
    /// book's parameter tables, [`crate::algo_config::parameter_table`]).
    pub fn parameters(&self) -> Vec<crate::algo_config::Parameter> {
        (self.describe)(self.preset)
    }

    /// Checks the config a run on `env_id` with `overrides` would resolve — its built-in
    /// file, the preset, the overrides — without building anything (a plan's jobs are
    /// checked so before a campaign starts).
    pub fn check(&self, env_id: &str, overrides: &[String]) -> Result<(), TrainError> {
        let text = built_in_text(self.built_in, env_id).unwrap_or("");
        let mut all: Vec<String> = self.preset.iter().map(|o| o.to_string()).collect();
        all.extend(overrides.iter().cloned());
        (self.validate)(text, &all)
    }

    /// Runs `request` (whose `algo` is this entry's name). Without a `--config` text
    /// the request gets this entry's built-in file for its environment, if it has one
    /// ([`built_in_text`]), and the `preset` goes before its overrides; call this
    /// rather than the `run` field.
    pub fn run(&self, request: &RunRequest) -> Result<Summary, TrainError> {
        let mut request = request.clone();
        if request.config_text.is_none() {
            request.config_text = built_in_text(self.built_in, &request.env_id).map(str::to_string);
        }
        let preset = self.preset.iter().map(|o| o.to_string());
        request.overrides.splice(0..0, preset);
        (self.run)(&request)
    }
}

/// A request to train: everything `probrl train` was told.
#[derive(Clone, Debug)]
pub struct RunRequest {
    /// Algorithm name.
    pub algo: String,
    /// Environment ID.
    pub env_id: String,
    /// The contents of a `--config` TOML file (else the defaults;
    /// [`AlgorithmEntry::run`] puts the algorithm's built-in file for the environment
    /// here when there is one).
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
    /// Film the first episode of the periodic evaluation at every this many environment
    /// steps into `videos/step-N.gif` (CleanRL's `--capture-video`; environments that
    /// render). Changes no result: a resumed run may set it differently.
    pub video_every: Option<u64>,
}

impl RunRequest {
    /// A run of `algo` on `env_id` into `out` as `probrl train ALGO --env ENV --out OUT`
    /// with nothing else given: seed 0, the built-in config file, the config's own
    /// budget, no output while training, the CPU networks. Set the fields to change
    /// any of it.
    pub fn new(algo: &str, env_id: &str, out: impl Into<PathBuf>) -> Self {
        Self {
            algo: algo.into(),
            env_id: env_id.into(),
            config_text: None,
            overrides: Vec::new(),
            seed: 0,
            out: out.into(),
            max_wall_secs: None,
            total_steps: None,
            episodes: None,
            stop_when_solved: false,
            resume: false,
            progress: Progress::Quiet,
            device: "cpu".into(),
            video_every: None,
        }
    }

    /// The network backend `device` names.
    pub fn backend(&self) -> Result<NetBackend, TrainError> {
        NetBackend::from_name(&self.device).map_err(|e| TrainError::Config(e.to_string()))
    }

    /// The config of the requested algorithm: `config_text` (`--config` or the built-in
    /// file [`AlgorithmEntry::run`] found), else its defaults — then the overrides.
    ///
    /// A config whose networks, batches, buffers or rollouts would not fit in the memory
    /// this run may use ([`algo_config::check_memory`]) is an error here, before
    /// anything is allocated.
    pub fn resolve_config<C: AlgoConfig>(&self) -> Result<C, TrainError> {
        let config: C = match &self.config_text {
            Some(text) => algo_config::parse(text, &self.overrides),
            None => algo_config::with_overrides(&C::default(), &self.overrides),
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
        let config_toml = with_budget(&config_toml, "total_steps", self.total_steps);
        let config_toml = with_budget(&config_toml, "episodes", self.episodes);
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
            video_every: self.video_every,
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

/// A step-based run: which algorithm on which environment, where, for how long.
#[derive(Clone, Debug)]
pub struct StepRun {
    /// Algorithm name.
    pub algo: String,
    /// Environment ID.
    pub env_id: String,
    /// The seed of everything random in the run.
    pub seed: u64,
    /// Run directory.
    pub out: std::path::PathBuf,
    /// The resolved config as TOML (kept in the run directory; a resumed run must
    /// match it).
    pub config_toml: String,
    /// Stop after this much wall time (all sessions).
    pub max_wall_secs: Option<f64>,
    /// Environment steps (instead of the config's).
    pub total_steps: Option<u64>,
    /// Continue the run in `out`.
    pub resume: bool,
    /// Output while training.
    pub progress: Progress,
    /// Where the networks run (see [`crate::run_types::RunRequest::device`]).
    pub device: String,
    /// Training episodes (instead of the config's; episode-counting algorithms).
    pub episodes: Option<u64>,
    /// Film an evaluation episode every this many steps ([`RunRequest::video_every`]).
    pub video_every: Option<u64>,
}

impl StepRun {
    /// `run.json` of the run directory (the device only when it is not the default
    /// `cpu`: results differ across backends by summation order, so a resumed run
    /// must keep its device).
    pub fn run_json(&self) -> String {
        let mut run =
            serde_json::json!({ "algo": self.algo, "env": self.env_id, "seed": self.seed });
        if self.device != "cpu" {
            run["device"] = self.device.clone().into();
        }
        run.to_string()
    }
}

/// The budget keys of a config that `--total-steps` and `--episodes` set.
const BUDGET_KEYS: [&str; 2] = ["total_steps", "episodes"];

/// `config_toml` with its top-level line `key = …` set to `value` (unchanged without
/// a value or without such a line).
pub(crate) fn with_budget(config_toml: &str, key: &str, value: Option<u64>) -> String {
    let Some(value) = value else {
        return config_toml.to_string();
    };
    let prefix = format!("{key} = ");
    let mut out = String::with_capacity(config_toml.len());
    for line in config_toml.split_inclusive('\n') {
        if line.starts_with(&prefix) {
            out.push_str(&format!("{prefix}{value}"));
            out.push_str(if line.ends_with('\n') { "\n" } else { "" });
        } else {
            out.push_str(line);
        }
    }
    out
}

/// `config_toml` without its budget lines (what a resumed run must keep), each key
/// under its name (a run directory from before a rename, [`crate::algo_config::ALIASES`],
/// saved the same config under an alias).
pub(crate) fn without_budget(config_toml: &str) -> String {
    config_toml
        .lines()
        .filter(|l| {
            !BUDGET_KEYS
                .iter()
                .any(|k| l.starts_with(&format!("{k} = ")))
        })
        .map(|l| {
            crate::algo_config::ALIASES
                .iter()
                .find_map(|(alias, name)| {
                    l.strip_prefix(&format!("{alias} = "))
                        .map(|rest| format!("{name} = {rest}"))
                })
                .unwrap_or_else(|| l.to_string())
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_versioned_file_wins_over_the_task_file() {
        let table = [("Hopper", "task"), ("Hopper-v4", "v4")];
        assert_eq!(built_in_text(&table, "Hopper-v4"), Some("v4"));
        assert_eq!(built_in_text(&table, "Hopper-v5"), Some("task"));
        assert_eq!(built_in_text(&table, "Walker2d-v5"), None);
    }

    #[test]
    fn the_budget_given_on_the_command_line_is_recorded() {
        let config = "buffer_size = 1000\ntotal_steps = 1000000\nhidden = [256, 256]\n";
        let run = with_budget(config, "total_steps", Some(200_000));
        assert_eq!(
            run,
            "buffer_size = 1000\ntotal_steps = 200000\nhidden = [256, 256]\n"
        );
        assert_eq!(with_budget(config, "total_steps", None), config);
        assert_eq!(with_budget(config, "episodes", Some(5)), config);
        assert_eq!(without_budget(&run), without_budget(config));
        assert_ne!(
            without_budget(config),
            without_budget(&config.replace("1000\n", "999\n"))
        );
    }

    #[test]
    fn a_config_saved_under_an_alias_resumes() {
        let saved = "n_steps = 2048\nent_coef = 0.01\ntotal_steps = 100\n";
        let now = "n_steps = 2048\nentropy_coef = 0.01\ntotal_steps = 200\n";
        assert_eq!(without_budget(saved), without_budget(now));
        assert_ne!(
            without_budget(saved),
            without_budget(&now.replace("0.01", "0.02"))
        );
    }
}
