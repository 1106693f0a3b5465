//! Per-algorithm configuration: one struct per algorithm, declared with
//! [`algo_config!`] so that every field's doc comment is also its `--help` and TOML
//! documentation; TOML files and `--set key=value` overrides over the defaults;
//! unknown keys rejected with the closest known one; validation by the algorithm.

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::TrainError;

/// A configuration struct declared with [`algo_config!`].
pub trait AlgoConfig:
    Serialize + DeserializeOwned + Default + PartialEq + Clone + Send + Sync
{
    /// Each field's name, its default in TOML syntax is taken from `Default`, and its
    /// doc comment.
    const FIELDS: &'static [(&'static str, &'static str)];

    /// Rejects values the algorithm cannot train with.
    fn check(&self) -> Result<(), TrainError>;
}

/// Declares a configuration struct: every field with a doc comment and a default,
/// `#[serde(deny_unknown_fields, default)]`, and the [`AlgoConfig::FIELDS`] table.
/// The `check` method is written separately (`impl AlgoConfig` needs it).
#[macro_export]
macro_rules! algo_config {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            $(
                $(#[doc = $doc:literal])+
                pub $field:ident : $ty:ty = $default:expr,
            )*
        }
        check($self_:ident) $check:block
    ) => {
        $(#[$meta])*
        #[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct $name {
            $(
                $(#[doc = $doc])+
                pub $field: $ty,
            )*
        }

        impl Default for $name {
            fn default() -> Self {
                Self { $($field: $default,)* }
            }
        }

        impl $crate::algo_config::AlgoConfig for $name {
            const FIELDS: &'static [(&'static str, &'static str)] = &[
                $((stringify!($field), concat!($($doc),+)),)*
            ];

            fn check(&$self_) -> Result<(), $crate::error::TrainError> $check
        }
    };
}

/// The built-in config files of one algorithm, `configs/<algo>/<name>.toml`, embedded
/// in the binary: `built_in_configs!("sac": "Pendulum-v1", "Hopper")` is the table of
/// (name, TOML text) that [`crate::run_types::built_in_text`] searches.
/// `built_in_configs!("sac": continuous_control)` names the Box-action tasks every
/// continuous-control algorithm ships a file for: Pendulum-v1,
/// LunarLanderContinuous-v3, BipedalWalker-v3 and the MuJoCo tasks (by task name).
#[macro_export]
macro_rules! built_in_configs {
    ($algo:literal: continuous_control) => {
        $crate::built_in_configs!($algo:
            "Pendulum-v1",
            "LunarLanderContinuous-v3",
            "BipedalWalker-v3",
            "HalfCheetah",
            "Hopper",
            "Walker2d",
            "Ant",
            "Humanoid",
            "Swimmer"
        )
    };
    ($algo:literal: $($env:literal),+ $(,)?) => {
        &[$(($env, include_str!(concat!("../../../configs/", $algo, "/", $env, ".toml")))),+]
    };
}

/// `name = value` must lie in (0, 1] (γ, τ).
pub fn in_unit_interval(name: &str, value: f64) -> Result<(), TrainError> {
    if value > 0.0 && value <= 1.0 {
        Ok(())
    } else {
        Err(TrainError::Config(format!(
            "{name} = {value} is not in (0, 1]"
        )))
    }
}

/// `name = value` must be finite and positive (learning rates, α).
pub fn positive(name: &str, value: f64) -> Result<(), TrainError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(TrainError::Config(format!(
            "{name} = {value} must be positive"
        )))
    }
}

/// `name = value` must be finite and ≥ 0 (noise scales, coefficients).
pub fn non_negative(name: &str, value: f64) -> Result<(), TrainError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(TrainError::Config(format!("{name} = {value} must be ≥ 0")))
    }
}

/// Hidden layer widths: at least one layer, all positive.
pub fn hidden_widths(hidden: &[usize]) -> Result<(), TrainError> {
    if hidden.is_empty() || hidden.contains(&0) {
        Err(TrainError::Config(format!(
            "hidden = {hidden:?}: need at least one layer, all widths positive"
        )))
    } else {
        Ok(())
    }
}

/// Each named count must be at least 1.
pub fn at_least_one(counts: &[(&str, u64)]) -> Result<(), TrainError> {
    match counts.iter().find(|(_, v)| *v == 0) {
        Some((name, _)) => Err(TrainError::Config(format!("{name} must be at least 1"))),
        None => Ok(()),
    }
}

/// `categories`, the bins per dimension of a discretised Box action space, must be
/// at least 2.
pub fn bins(categories: usize) -> Result<(), TrainError> {
    if categories < 2 {
        return Err(TrainError::Config(format!(
            "categories = {categories} (need at least 2 bins)"
        )));
    }
    Ok(())
}

/// Parses a TOML document over the defaults of `C` and applies `key=value` overrides
/// (values in TOML syntax; bare words are strings), then validates.
pub fn parse<C: AlgoConfig>(text: &str, overrides: &[String]) -> Result<C, TrainError> {
    let mut table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| TrainError::Config(e.to_string()))?;
    merge(&mut table, overrides)?;
    from_table(table)
}

/// Parses and checks `text` as a `C` (the registry's `validate`).
pub fn validate<C: AlgoConfig>(text: &str) -> Result<(), TrainError> {
    parse::<C>(text, &[]).map(|_| ())
}

/// `config` with `key=value` overrides applied, validated.
pub fn with_overrides<C: AlgoConfig>(config: &C, overrides: &[String]) -> Result<C, TrainError> {
    let mut table = to_table(config);
    merge(&mut table, overrides)?;
    from_table(table)
}

/// The resolved config as TOML (what the run directory keeps).
pub fn to_toml<C: AlgoConfig>(config: &C) -> String {
    toml::to_string(config).expect("a config serialises")
}

/// Every key of `C` with its default and its documentation, one TOML line each (the
/// text `probrl train ALGO --show-config` prints); the defaults are those after the
/// registry entry's `preset` overrides (`key=value`; `sdpg` is IDAC's config with
/// `variant = "sdpg"`).
pub fn describe<C: AlgoConfig>(preset: &[&str]) -> String {
    let overrides: Vec<String> = preset.iter().map(|o| o.to_string()).collect();
    let defaults = match with_overrides(&C::default(), &overrides) {
        Ok(config) => to_table(&config),
        Err(e) => panic!("a registry entry's preset {overrides:?} is invalid: {e}"),
    };
    let mut out = String::new();
    for (key, doc) in C::FIELDS {
        let value = defaults
            .get(*key)
            .map_or_else(|| "(none)".to_string(), |v| v.to_string());
        out.push_str(&format!("{key} = {value}\n    {}\n", doc.trim()));
    }
    out
}

/// The large allocations a resolved config asks for on an environment with `obs`
/// observation and `act` action dimensions, from the keys every family shares:
/// `hidden` (parameters, gradients and two optimiser moments of two networks that size,
/// `obs + act` inputs), `batch_size` (the activations and δs of one pass, times
/// `critic_samples` / `policy_actions` rows per state where the config has them),
/// `buffer_size` (the replay buffer's `f32` transitions) and `n_steps` × `n_envs` (an
/// on-policy rollout). A lower estimate: what it flags cannot run here.
pub fn memory_needs(config: &toml::Table, obs: usize, act: usize) -> Vec<probrl_run::memory::Need> {
    use probrl_run::memory::Need;
    let count = |key: &str| -> Option<u128> {
        config
            .get(key)
            .and_then(|v| v.as_integer())
            .map(|v| v.max(0) as u128)
    };
    let hidden: Vec<u128> = config
        .get("hidden")
        .and_then(|v| v.as_array())
        .map(|a| {
            a.iter()
                .filter_map(|v| v.as_integer())
                .map(|v| v.max(0) as u128)
                .collect()
        })
        .unwrap_or_default();
    let (obs, act) = (obs as u128, act.max(1) as u128);
    let mut needs = Vec::new();
    if !hidden.is_empty() {
        let mut widths = vec![obs + act];
        widths.extend(&hidden);
        widths.push(act);
        let params: u128 = widths.windows(2).map(|w| w[0] * w[1] + w[1]).sum();
        needs.push(Need {
            key: "hidden".into(),
            what: "network parameters, gradients and optimiser moments",
            bytes: params * 4 * 4 * 2,
        });
        if let Some(batch) = count("batch_size") {
            let per_state = ["critic_samples", "policy_actions"]
                .iter()
                .filter_map(|k| count(k))
                .max()
                .unwrap_or(1)
                .max(1);
            let width: u128 = hidden.iter().sum::<u128>() + obs + act;
            needs.push(Need {
                key: "batch_size".into(),
                what: "a batch's activations",
                bytes: batch * per_state * width * 4 * 2,
            });
        }
    }
    if let Some(capacity) = count("buffer_size") {
        needs.push(Need {
            key: "buffer_size".into(),
            what: "the replay buffer",
            bytes: capacity * (2 * obs + act + 2) * 4,
        });
    }
    if let Some(steps) = count("n_steps") {
        let envs = count("n_envs").unwrap_or(1).max(1);
        needs.push(Need {
            key: "n_steps × n_envs".into(),
            what: "a rollout",
            bytes: steps * envs * (obs + act + 4) * 8,
        });
    }
    needs
}

/// [`memory_needs`] of `config` checked against the memory this run may use
/// ([`probrl_run::memory::check`]).
pub fn check_memory<C: AlgoConfig>(config: &C, obs: usize, act: usize) -> Result<(), TrainError> {
    probrl_run::memory::check(&memory_needs(&to_table(config), obs, act))
        .map_err(TrainError::Config)
}

fn merge(table: &mut toml::Table, overrides: &[String]) -> Result<(), TrainError> {
    for item in overrides {
        let (key, value) = item
            .split_once('=')
            .ok_or_else(|| TrainError::Config(format!("`--set {item}`: expected key=value")))?;
        let key = key.trim();
        let value = value.trim();
        let parsed = format!("v = {value}")
            .parse::<toml::Table>()
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(value.to_string()));
        table.insert(key.to_string(), parsed);
    }
    Ok(())
}

fn to_table<C: AlgoConfig>(config: &C) -> toml::Table {
    toml::Table::try_from(config).expect("a config serialises to a table")
}

fn from_table<C: AlgoConfig>(table: toml::Table) -> Result<C, TrainError> {
    let known: Vec<&str> = C::FIELDS.iter().map(|(k, _)| *k).collect();
    for key in table.keys() {
        if !known.contains(&key.as_str()) {
            let hint = match probrl_run::names::closest(key, known.iter().copied(), 0.8) {
                Some(k) => format!("; did you mean `{k}`?"),
                None => format!("; known keys: {}", known.join(", ")),
            };
            return Err(TrainError::Config(format!(
                "unknown config key `{key}`{hint}"
            )));
        }
    }
    let mut merged = to_table(&C::default());
    merged.extend(table);
    let config: C = toml::Value::Table(merged)
        .try_into()
        .map_err(|e: toml::de::Error| TrainError::Config(e.to_string()))?;
    config.check()?;
    Ok(config)
}
