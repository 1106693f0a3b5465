//! The algorithm registry: name → how to run it. The CLI's `train`, its help texts and
//! the reproduce targets read this list; adding an algorithm is its own file (with an
//! `ENTRY`) plus one line here. This module is the top of the crate: it imports every
//! algorithm, and no algorithm imports it (the types they share are
//! [`crate::run_types`]).

use probrl_run::names;

use crate::error::TrainError;
pub use crate::run_types::{AlgorithmEntry, RunRequest, Summary, built_in_text};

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
    crate::tqc::ENTRY,
    crate::td3::ENTRY,
    crate::idac::ENTRY,
    crate::idac::ENTRY_SDPG,
    crate::dpq::ENTRY,
    crate::qt_opt::ENTRY,
    crate::ppo::ENTRY,
];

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

/// Runs `request` with the algorithm it names.
pub fn run(request: &RunRequest) -> Result<Summary, TrainError> {
    find(&request.algo)?.run(request)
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
                let preset: Vec<String> = entry.preset.iter().map(|o| o.to_string()).collect();
                (entry.validate)(text, &preset)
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
}
