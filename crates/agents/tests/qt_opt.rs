//! QT-Opt (CEM and uniform maximisers): identical metrics on 1 and 2 threads, and a
//! resumed run equal to an uninterrupted one; the critic targets take the best
//! candidate (a target no candidate beats, checked against the critics by hand).

use std::path::Path;

use probrl_agents::qt_opt::{Maximizer, QtOpt, QtOptConfig, maximize};
use probrl_agents::registry::{RunRequest, run};
use probrl_estimators::Rng;
use probrl_nn::NetBackend;

mod common;
use common::{in_pool, metrics, random_batch, step_request};

/// The short run the determinism and resume tests share.
const OVERRIDES: &[&str] = &[
    "hidden=[32, 32]",
    "learning_starts=100",
    "batch_size=32",
    "samples=8",
    "eval_every=150",
    "eval_episodes=1",
    "checkpoint_every=150",
];

fn request(out: &Path, total_steps: u64, resume: bool, maximizer: &str) -> RunRequest {
    let mut r = step_request(
        "qt-opt",
        "Pendulum-v1",
        OVERRIDES,
        5,
        out,
        total_steps,
        resume,
    );
    r.overrides.push(format!("maximizer=\"{maximizer}\""));
    if maximizer == "cem" {
        r.overrides.push("elites=3".into());
    }
    r
}

#[test]
fn same_metrics_on_one_and_two_threads_and_resume_equals_uninterrupted() {
    for maximizer in ["cem", "uniform"] {
        let tmp = tempfile::tempdir().unwrap();
        let (one, two, parts) = (
            tmp.path().join("one"),
            tmp.path().join("two"),
            tmp.path().join("parts"),
        );
        let a = in_pool(1, || run(&request(&one, 450, false, maximizer)).unwrap());
        in_pool(2, || run(&request(&two, 450, false, maximizer)).unwrap());
        assert_eq!(metrics(&one), metrics(&two), "{maximizer}");
        run(&request(&parts, 300, false, maximizer)).unwrap();
        let resumed = run(&request(&parts, 450, true, maximizer)).unwrap();
        assert_eq!(metrics(&parts), metrics(&one), "{maximizer}");
        assert_eq!(
            resumed.final_eval_return, a.final_eval_return,
            "{maximizer}"
        );
        assert!(a.final_eval_return.is_finite(), "{maximizer}");
    }
}

#[test]
fn targets_are_the_best_candidate_of_the_clipped_double_q() {
    for maximizer in [Maximizer::Cem, Maximizer::Uniform] {
        let config = QtOptConfig {
            hidden: vec![16, 16],
            maximizer,
            samples: 16,
            elites: 4,
            gamma: 0.9,
            ..QtOptConfig::default()
        };
        let (d, k, b) = (3, 2, 5);
        let agent = QtOpt::new(&config, d, k, 4, &NetBackend::Dense);
        let mut rng = Rng::new(9);
        let batch = random_batch(&mut rng, b, d, k);
        let (y, spread) = agent.targets_y(&batch, &mut Rng::new(1));
        assert!(spread > 0.0);
        // The same draws by hand: min of the two targets at each state's best action.
        let min_q = |x: &[f32], rows: usize| agent.target_min(x, rows);
        let mut score = min_q;
        let best = maximize(
            &config,
            (&batch.next_obs, d, k),
            &mut Rng::new(1),
            &mut score,
        );
        for (r, &v) in best.values.iter().enumerate() {
            let want = batch.rewards[r] + 0.9 * (1.0 - batch.terminated[r]) * v;
            assert_eq!(y[r], want, "{maximizer:?} state {r}");
            // The value is the clipped double Q at the chosen action, and no candidate
            // of the last round beats it.
            let mut x = batch.next_obs[r * d..(r + 1) * d].to_vec();
            x.extend_from_slice(&best.actions[r * k..(r + 1) * k]);
            assert_eq!(min_q(&x, 1)[0], v, "{maximizer:?} state {r}");
        }
        let n = config.samples;
        let mut x = Vec::new();
        probrl_agents::candidates::state_candidate_rows(
            &batch.next_obs,
            d,
            &best.last_round,
            k,
            n,
            &mut x,
        );
        let last = min_q(&x, b * n);
        for r in 0..b {
            assert!(
                last[r * n..(r + 1) * n]
                    .iter()
                    .all(|&q| q <= best.values[r])
            );
        }
    }
}
