//! Per-algorithm configuration: one struct per algorithm, declared with
//! [`algo_config!`](macro@crate::algo_config) so that every field's doc comment is also its `--help` and TOML
//! documentation; TOML files and `--set key=value` overrides over the defaults;
//! unknown keys rejected with the closest known one; validation by the algorithm.
//!
//! # Naming policy
//! - One name per quantity across algorithms, spelled out in American spelling as
//!   Stable-Baselines3 and Gymnasium spell theirs: `entropy_coef` is an entropy
//!   bonus's weight in a loss, `value_coef` a value loss's weight,
//!   `normalize_advantage`, `normalize_obs`; `alpha` is a maximum-entropy temperature
//!   (SAC, IDAC: another quantity, named as in their papers and CleanRL).
//! - Where Stable-Baselines3 has the hyperparameter, its name (`learning_rate`,
//!   `n_steps`, `batch_size`, `gae_lambda`, `buffer_size`, `learning_starts`, `tau`,
//!   `train_freq`, `gradient_steps`, `policy_delay`, `target_policy_noise`,
//!   `clip_range`, `n_epochs`, `max_grad_norm`, `ortho_init`); its abbreviations that
//!   differ from the spelled-out names, and earlier spellings, are accepted as
//!   [`ALIASES`] (`ent_coef`, `vf_coef`, `normalise_advantage`), so a config written
//!   for either reads the same.
//! - 0 in a limit or an interval means *none*: `episodes = 0` or `total_steps = 0` is
//!   no limit of that kind (the Ch. 2 protocol; the run ends at the other one), and the
//!   Ch. 2 protocol's `eval_every = 0` is no periodic evaluation (one sampled episode
//!   after each update instead). Where a family cannot run without one (a step-based
//!   run needs its step budget and its evaluation interval), 0 is refused with the
//!   key's name, never read as something else.
//! - A key that only one mode reads is declared so (`modes { categories: policy in
//!   ["discrete"] }`, [`AlgoConfig::MODE_KEYS`]): `--show-config` says when it is read,
//!   and a `--set` of it while its mode is off is refused.
//! - A source tag ends every key's documentation: \[D\]issertation, \[C\] the authors'
//!   code, \[P\]robrl (with the library it follows, `[P: SB3]`).

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::TrainError;

/// A configuration struct declared with [`algo_config!`](macro@crate::algo_config).
pub trait AlgoConfig:
    Serialize + DeserializeOwned + Default + PartialEq + Clone + Send + Sync
{
    /// Each field's name, its default in TOML syntax is taken from `Default`, and its
    /// doc comment.
    const FIELDS: &'static [(&'static str, &'static str)];

    /// The keys that only one mode of the algorithm reads: each with the mode key and
    /// the values under which it applies (TRPO's `critic_steps` only with
    /// `gradient = "carsm"`). A `--set` of one while its mode is off is refused, and
    /// `--show-config` says when each applies.
    const MODE_KEYS: &'static [ModeKey] = &[];

    /// Rejects values the algorithm cannot train with.
    fn check(&self) -> Result<(), TrainError>;
}

/// A key that only some modes read: `key` applies when `mode` is one of `values`
/// (written as TOML writes them: strings bare, `true`, numbers).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ModeKey {
    /// The key.
    pub key: &'static str,
    /// The key that selects the mode.
    pub mode: &'static str,
    /// The mode's values under which `key` is read.
    pub values: &'static [&'static str],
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
        $(modes { $($mkey:ident : $mode:ident in [$($mval:literal),+ $(,)?]),* $(,)? })?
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

            const MODE_KEYS: &'static [$crate::algo_config::ModeKey] = &[
                $($($crate::algo_config::ModeKey {
                    key: stringify!($mkey),
                    mode: stringify!($mode),
                    values: &[$($mval),+],
                },)*)?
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

/// Other names accepted for a key (alias, name): Stable-Baselines3's abbreviations and
/// earlier probrl spellings. A config (a file, `--set`, a run directory's saved
/// `config.toml`) may use either; the resolved config is written with the name.
pub const ALIASES: &[(&str, &str)] = &[
    ("ent_coef", "entropy_coef"),
    ("vf_coef", "value_coef"),
    ("normalise_advantage", "normalize_advantage"),
];

/// The name `key` stands for when it is an alias of one of `known`.
fn canonical(key: &str, known: &[&str]) -> String {
    ALIASES
        .iter()
        .find(|(alias, name)| *alias == key && known.contains(name) && !known.contains(&key))
        .map_or_else(|| key.to_string(), |(_, name)| name.to_string())
}

/// The keys of `C`.
fn known_keys<C: AlgoConfig>() -> Vec<&'static str> {
    C::FIELDS.iter().map(|(k, _)| *k).collect()
}

/// `table` with every alias of one of `known` replaced by its name; a key given under
/// two names is an error.
fn with_names(table: toml::Table, known: &[&str]) -> Result<toml::Table, TrainError> {
    let mut out = toml::Table::new();
    let mut given_as: Vec<(String, String)> = Vec::new();
    for (key, value) in table {
        let name = canonical(&key, known);
        if let Some((_, first)) = given_as.iter().find(|(n, _)| *n == name) {
            return Err(TrainError::Config(format!(
                "`{name}` is given twice, as `{first}` and as `{key}` (one is another name \
                 for the other); give it once"
            )));
        }
        given_as.push((name.clone(), key));
        out.insert(name, value);
    }
    Ok(out)
}

/// Parses a TOML document over the defaults of `C` and applies `key=value` overrides
/// (values in TOML syntax; bare words are strings), then validates.
pub fn parse<C: AlgoConfig>(text: &str, overrides: &[String]) -> Result<C, TrainError> {
    let table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| TrainError::Config(e.to_string()))?;
    let known = known_keys::<C>();
    let mut table = with_names(table, &known)?;
    let mut given = toml::Table::new();
    merge(&mut given, overrides, &known)?;
    let keys: Vec<String> = given.keys().cloned().collect();
    table.extend(given);
    from_table(table, &keys)
}

/// Parses and checks `text` with `overrides` as a `C` (the registry's `validate`).
pub fn validate<C: AlgoConfig>(text: &str, overrides: &[String]) -> Result<(), TrainError> {
    parse::<C>(text, overrides).map(|_| ())
}

/// `config` with `key=value` overrides applied, validated.
pub fn with_overrides<C: AlgoConfig>(config: &C, overrides: &[String]) -> Result<C, TrainError> {
    let known = known_keys::<C>();
    let mut given = toml::Table::new();
    merge(&mut given, overrides, &known)?;
    let keys: Vec<String> = given.keys().cloned().collect();
    let mut table = to_table(config);
    table.extend(given);
    from_table(table, &keys)
}

/// The resolved config as TOML (what the run directory keeps).
pub fn to_toml<C: AlgoConfig>(config: &C) -> String {
    toml::to_string(config).expect("a config serialises")
}

/// One config key as `probrl train ALGO --show-config` and the book's parameter tables
/// show it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Parameter {
    /// The key.
    pub key: &'static str,
    /// Its default as TOML (after the registry entry's preset), `(none)` where unset.
    pub default: String,
    /// Its documentation, ending with the source tag.
    pub doc: String,
    /// Other names the key is read under.
    pub aliases: Vec<String>,
    /// The mode under which alone it is read (`gradient = "carsm"`), if any.
    pub read_only_with: Option<String>,
}

impl Parameter {
    /// The documentation split at its source tag — (`"Discount factor γ."`,
    /// `"[P: TD3] 0.99"`); the tag is empty where the documentation has none.
    pub fn description_and_source(&self) -> (&str, &str) {
        let doc = self.doc.trim();
        let at = ["[D]", "[C]", "[P]", "[D:", "[C:", "[P:"]
            .iter()
            .filter_map(|tag| doc.find(tag))
            .min();
        match at {
            Some(i) => (doc[..i].trim_end(), &doc[i..]),
            None => (doc, ""),
        }
    }
}

/// Every key of `C` with its default and documentation; the defaults are those after
/// the registry entry's `preset` overrides (`key=value`; `sdpg` is IDAC's config with
/// `variant = "sdpg"`).
pub fn describe<C: AlgoConfig>(preset: &[&str]) -> Vec<Parameter> {
    let overrides: Vec<String> = preset.iter().map(|o| o.to_string()).collect();
    let defaults = match with_overrides(&C::default(), &overrides) {
        Ok(config) => to_table(&config),
        Err(e) => panic!("a registry entry's preset {overrides:?} is invalid: {e}"),
    };
    C::FIELDS
        .iter()
        .map(|(key, doc)| Parameter {
            key,
            default: defaults
                .get(*key)
                .map_or_else(|| "(none)".to_string(), |v| v.to_string()),
            doc: unescape(doc.trim()),
            aliases: ALIASES
                .iter()
                .filter(|(_, name)| name == key)
                .map(|(alias, _)| alias.to_string())
                .collect(),
            read_only_with: C::MODE_KEYS
                .iter()
                .find(|m| m.key == *key)
                .map(mode_condition),
        })
        .collect()
}

/// A doc comment as text: its Markdown escapes of the source tags (`\[D\]`, written so
/// that rustdoc does not read `[D]` as a link) undone.
fn unescape(doc: &str) -> String {
    doc.replace("\\[", "[").replace("\\]", "]")
}

/// The parameters as `--show-config` prints them: one TOML line each, its
/// documentation indented below.
pub fn describe_text(parameters: &[Parameter]) -> String {
    let mut out = String::new();
    for p in parameters {
        out.push_str(&format!("{} = {}\n    {}\n", p.key, p.default, p.doc));
        if !p.aliases.is_empty() {
            let aliases: Vec<String> = p.aliases.iter().map(|a| format!("`{a}`")).collect();
            out.push_str(&format!("    Also read as {}.\n", aliases.join(", ")));
        }
        if let Some(mode) = &p.read_only_with {
            out.push_str(&format!("    Read only with {mode}.\n"));
        }
    }
    out
}

/// The parameters as a Markdown table (key, default, source, description), the book's
/// parameter tables.
pub fn parameter_table(parameters: &[Parameter]) -> String {
    let escape = |s: &str| s.replace('|', "\\|");
    let mut out = String::from("| key | default | source | description |\n|---|---|---|---|\n");
    for p in parameters {
        let (description, source) = p.description_and_source();
        let mut text = escape(description);
        if !p.aliases.is_empty() {
            let aliases: Vec<String> = p.aliases.iter().map(|a| format!("`{a}`")).collect();
            text.push_str(&format!(" Also read as {}.", aliases.join(", ")));
        }
        if let Some(mode) = &p.read_only_with {
            text.push_str(&format!(" Read only with `{}`.", escape(mode)));
        }
        out.push_str(&format!(
            "| `{}` | `{}` | {} | {} |\n",
            p.key,
            escape(&p.default),
            escape(source),
            text
        ));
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

fn merge(table: &mut toml::Table, overrides: &[String], known: &[&str]) -> Result<(), TrainError> {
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
        table.insert(canonical(key, known), parsed);
    }
    Ok(())
}

fn to_table<C: AlgoConfig>(config: &C) -> toml::Table {
    toml::Table::try_from(config).expect("a config serialises to a table")
}

/// `table` over the defaults of `C`, checked; `given` are the keys set by `--set`
/// overrides, the ones a mode may refuse (a file may carry the keys of every mode it
/// serves: TRPO's files keep `categories` for Fig 3.4's discrete arm).
fn from_table<C: AlgoConfig>(table: toml::Table, given: &[String]) -> Result<C, TrainError> {
    let known = known_keys::<C>();
    let table = with_names(table, &known)?;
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
    check_modes(&config, given)?;
    Ok(config)
}

/// A TOML value as a mode's values are written: strings bare.
fn mode_text(value: &toml::Value) -> String {
    value
        .as_str()
        .map_or_else(|| value.to_string(), str::to_string)
}

/// Refuses a key in `given` that the resolved config's mode does not read.
fn check_modes<C: AlgoConfig>(config: &C, given: &[String]) -> Result<(), TrainError> {
    if C::MODE_KEYS.is_empty() {
        return Ok(());
    }
    let resolved = to_table(config);
    for m in C::MODE_KEYS
        .iter()
        .filter(|m| given.iter().any(|k| k == m.key))
    {
        let mode = resolved.get(m.mode).map(mode_text).unwrap_or_default();
        if !m.values.contains(&mode.as_str()) {
            return Err(TrainError::Config(format!(
                "`{}` is read only with {} (this config has {} = {mode:?}): set {} or leave \
                 `{}` out",
                m.key,
                mode_condition(m),
                m.mode,
                mode_condition(m),
                m.key
            )));
        }
    }
    Ok(())
}

/// `mode = "a"` or `mode = "a" or "b"`.
fn mode_condition(m: &ModeKey) -> String {
    let values: Vec<String> = m.values.iter().map(|v| format!("{v:?}")).collect();
    format!("{} = {}", m.mode, values.join(" or "))
}

#[cfg(test)]
mod tests {
    use super::*;

    crate::algo_config! {
        /// A config with one aliased key.
        pub struct Toy {
            /// Entropy bonus. \[P\] 0
            pub entropy_coef: f64 = 0.0,
            /// Steps. \[P\] 10
            pub n_steps: u64 = 10,
            /// Policy family. \[P\] gaussian
            pub policy: String = "gaussian".into(),
            /// Bins (policy = "discrete"). \[P\] 11
            pub categories: usize = 11,
        }
        modes {
            categories: policy in ["discrete"],
        }
        check(self) { Ok(()) }
    }

    #[test]
    fn a_key_of_another_mode_is_refused_and_described() {
        let toy: Toy = parse("policy = \"discrete\"", &["categories=5".into()]).unwrap();
        assert_eq!(toy.categories, 5);
        // A file may keep the keys of another mode it serves; `--set` may not.
        assert!(parse::<Toy>("categories = 5", &[]).is_ok());
        let e = parse::<Toy>("", &["categories=5".into()]).unwrap_err();
        assert!(
            e.to_string()
                .contains("read only with policy = \"discrete\""),
            "{e}"
        );
        let e = with_overrides(&Toy::default(), &["categories=5".into()]).unwrap_err();
        assert!(e.to_string().contains("leave `categories` out"), "{e}");
        // The mode's own default does not count as given.
        assert!(with_overrides(&Toy::default(), &["n_steps=3".into()]).is_ok());
        assert!(
            describe_text(&describe::<Toy>(&[])).contains("Read only with policy = \"discrete\".")
        );
    }

    #[test]
    fn the_parameter_table_splits_each_doc_at_its_source_tag() {
        let table = parameter_table(&describe::<Toy>(&[]));
        let mut lines = table.lines();
        assert_eq!(
            lines.next(),
            Some("| key | default | source | description |")
        );
        let rows: Vec<&str> = lines.skip(1).collect();
        assert_eq!(rows.len(), Toy::FIELDS.len());
        let entropy = rows
            .iter()
            .find(|r| r.starts_with("| `entropy_coef`"))
            .unwrap();
        assert_eq!(
            *entropy,
            "| `entropy_coef` | `0.0` | [P] 0 | Entropy bonus. Also read as `ent_coef`. |"
        );
        let categories = rows
            .iter()
            .find(|r| r.starts_with("| `categories`"))
            .unwrap();
        assert!(
            categories.ends_with("Read only with `policy = \"discrete\"`. |"),
            "{categories}"
        );
        let p = Parameter {
            key: "k",
            default: "1".into(),
            doc: "A | B, no tag".into(),
            aliases: vec![],
            read_only_with: None,
        };
        assert_eq!(p.description_and_source(), ("A | B, no tag", ""));
        assert!(parameter_table(&[p]).contains("| `k` | `1` |  | A \\| B, no tag |"));
    }

    #[test]
    fn an_alias_reads_as_its_name_and_the_name_is_written() {
        let toy: Toy = parse("ent_coef = 0.5", &[]).unwrap();
        assert_eq!(toy.entropy_coef, 0.5);
        assert!(to_toml(&toy).contains("entropy_coef = 0.5"));
        let toy: Toy = parse("entropy_coef = 0.5", &["ent_coef=0.25".into()]).unwrap();
        assert_eq!(toy.entropy_coef, 0.25, "an override under the alias wins");
        assert!(describe_text(&describe::<Toy>(&[])).contains("Also read as `ent_coef`"));
    }

    #[test]
    fn a_key_given_under_both_names_is_refused() {
        let e = parse::<Toy>("ent_coef = 0.5\nentropy_coef = 0.1", &[]).unwrap_err();
        assert!(e.to_string().contains("given twice"), "{e}");
        // An alias of a key this config does not have is an unknown key.
        let e = parse::<Toy>("vf_coef = 0.5", &[]).unwrap_err();
        assert!(
            e.to_string().contains("unknown config key `vf_coef`"),
            "{e}"
        );
    }
}
