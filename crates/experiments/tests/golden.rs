//! Golden runs of every experiment: the toy problem with every estimator, the
//! categorical VAEs with every estimator (one and two layers) and the stochastic
//! categorical network with every estimator, on the shared MNIST files — a few
//! iterations or one epoch each, compared bit for bit with the committed
//! `tests/golden/` files (see `probrl_run::golden` for how to regenerate them).
//! The agents' golden runs (which Fig 2.3 is made of) are in probrl-agents.

use std::path::{Path, PathBuf};

use probrl_estimators::EstimatorKind;
use probrl_experiments::scn::{ScnConfig, ScnEstimator, ScnOptions, train_scn};
use probrl_experiments::toy::{self, ToyConfig};
use probrl_experiments::vae::{VaeConfig, VaeEstimator, VaeOptions, train_vae};
use probrl_run::golden::Golden;

/// `PROBRL_DATA_DIR`, else the workplace's `shared/data/mnist` beside the project.
fn mnist_dir() -> PathBuf {
    std::env::var_os("PROBRL_DATA_DIR").map_or_else(
        || PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/mnist"),
        PathBuf::from,
    )
}

fn metrics(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("metrics.csv")).unwrap()
}

fn toy_case(tmp: &Path) -> (String, String) {
    let config = ToyConfig {
        estimators: EstimatorKind::ALL.to_vec(),
        categories: 10,
        r: 10.0,
        iters: 60,
        seed: 5,
        variance_every: 20,
        variance_samples: 20,
        ..ToyConfig::default()
    };
    let runs = toy::run(&config).unwrap();
    let out = toy::write_outputs(&config, &runs, &tmp.join("toy")).unwrap();
    let mut text = std::fs::read_to_string(out.trace_csv).unwrap();
    text.push_str(&std::fs::read_to_string(out.variance_csv).unwrap());
    ("toy.csv".into(), text)
}

fn vae_case(estimator: VaeEstimator, layers: usize, tmp: &Path) -> (String, String) {
    let mut config = VaeConfig::paper(estimator, layers);
    config.hidden = vec![32, 16];
    config.batch_size = 100;
    config.epochs = 1;
    config.seed = 11;
    let out = tmp.join(format!("vae-{}-{layers}", estimator.name()));
    train_vae(&VaeOptions {
        config,
        data_dir: Some(mnist_dir()),
        out: out.clone(),
        resume: false,
        quiet: true,
        subset: Some(300),
    })
    .unwrap();
    (
        format!("vae-{}-{layers}layer.csv", estimator.name()),
        metrics(&out),
    )
}

fn scn_case(estimator: ScnEstimator, tmp: &Path) -> (String, String) {
    let mut config = ScnConfig::paper(estimator);
    config.epochs = 1;
    config.seed = 11;
    config.eval_samples = 20;
    config.curve_samples = 10;
    let out = tmp.join(format!("scn-{}", estimator.name()));
    train_scn(&ScnOptions {
        config,
        data_dir: Some(mnist_dir()),
        out: out.clone(),
        resume: false,
        quiet: true,
        subset: Some(200),
    })
    .unwrap();
    (format!("scn-{}.csv", estimator.name()), metrics(&out))
}

#[test]
fn golden_runs_of_every_experiment() {
    let golden = Golden::new(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden"));
    let tmp = tempfile::tempdir().unwrap();
    let mut cases = vec![toy_case(tmp.path())];
    for estimator in VaeEstimator::ALL {
        cases.push(vae_case(estimator, 1, tmp.path()));
        if estimator.supports_two_layers() {
            cases.push(vae_case(estimator, 2, tmp.path()));
        }
    }
    for estimator in ScnEstimator::ALL {
        cases.push(scn_case(estimator, tmp.path()));
    }
    golden.assert_all(&cases);
}
