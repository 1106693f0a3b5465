//! Advantages and value targets shared by the actor-critic agents: GAE(γ, λ) over a
//! time-major rollout of several copies ([`gae`], PPO) and over a single copy's
//! episodes ([`episode_gae`], A2C, TRPO), normalisation, and the critic's regression
//! step.

use crate::error::TrainError;
use crate::networks::Learner;
use crate::onpolicy::Rollout;

/// GAE(γ, λ) over a time-major rollout of `n_envs` copies: `dones[k]` marks a step
/// after which its copy's episode ended; `last_values` bootstrap each copy's last
/// step. Returns (advantages, returns).
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    dones: &[bool],
    last_values: &[f32],
    n_envs: usize,
    gamma: f32,
    lambda: f32,
) -> (Vec<f32>, Vec<f32>) {
    let len = rewards.len();
    let steps = len / n_envs;
    let mut advantages = vec![0.0f32; len];
    let mut running = vec![0.0f32; n_envs];
    for t in (0..steps).rev() {
        for e in 0..n_envs {
            let k = t * n_envs + e;
            let next_value = if t + 1 == steps {
                last_values[e]
            } else {
                values[k + n_envs]
            };
            let live = if dones[k] { 0.0 } else { 1.0 };
            let delta = rewards[k] + gamma * next_value * live - values[k];
            running[e] = delta + gamma * lambda * live * running[e];
            advantages[k] = running[e];
        }
    }
    let returns = advantages.iter().zip(values).map(|(a, v)| a + v).collect();
    (advantages, returns)
}

/// GAE(γ, λ) advantages and the value targets A_t + V(s_t) of a single-copy rollout,
/// from the critic's values (`values[t]`) and one bootstrap value per episode
/// ([`Rollout::segments`]; unused for one that terminated).
pub fn episode_gae(
    rollout: &Rollout,
    values: &[f64],
    bootstrap: &[f64],
    gamma: f64,
    lambda: f64,
) -> (Vec<f64>, Vec<f64>) {
    let mut advantages = vec![0.0; rollout.len];
    for (segment, &last) in rollout.segments().iter().zip(bootstrap) {
        let mut next_value = if segment.terminated { 0.0 } else { last };
        let mut running = 0.0;
        for i in (segment.start..segment.start + segment.len).rev() {
            let delta = rollout.rewards[i] + gamma * next_value - values[i];
            running = delta + gamma * lambda * running;
            advantages[i] = running;
            next_value = values[i];
        }
    }
    let targets = advantages.iter().zip(values).map(|(a, v)| a + v).collect();
    (advantages, targets)
}

/// Normalised GAE advantages and the value targets of a single-copy rollout, from the
/// critic's current values, bootstrapping each unfinished or truncated episode from
/// the observation after it.
pub fn normalised_gae(
    critic: &mut Learner,
    rollout: &Rollout,
    gamma: f64,
    lambda: f64,
) -> (Vec<f64>, Vec<f64>) {
    let n = rollout.len;
    let values: Vec<f64> = critic
        .forward(&rollout.obs, n)
        .iter()
        .map(|&v| v as f64)
        .collect();
    let segments = rollout.segments();
    let finals: Vec<f64> = segments
        .iter()
        .flat_map(|s| s.final_obs.iter().copied())
        .collect();
    let bootstrap: Vec<f64> = critic
        .forward(&finals, segments.len())
        .iter()
        .map(|&v| v as f64)
        .collect();
    let (mut advantages, targets) = episode_gae(rollout, &values, &bootstrap, gamma, lambda);
    normalise(&mut advantages);
    (advantages, targets)
}

/// Scales `values` to mean 0 and standard deviation 1 (unchanged if constant).
pub fn normalise(values: &mut [f64]) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    let sd = var.sqrt();
    for v in values.iter_mut() {
        *v = (*v - mean) / (sd + 1e-8);
    }
}

/// One critic step on c·mean((V(s) − target)²); returns the mean squared error.
pub fn critic_step(
    critic: &mut Learner,
    obs: &[f64],
    targets: &[f64],
    coef: f64,
) -> Result<f64, TrainError> {
    let n = targets.len();
    let v = critic.forward(obs, n);
    let d_values: Vec<f32> = v
        .iter()
        .zip(targets)
        .map(|(&v, &r)| (coef * 2.0 * (v as f64 - r) / n as f64) as f32)
        .collect();
    let mse = v
        .iter()
        .zip(targets)
        .map(|(&v, &r)| (v as f64 - r).powi(2))
        .sum::<f64>()
        / n as f64;
    let gradient = critic.gradient(&d_values)?;
    critic.apply(gradient);
    Ok(mse)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gae_matches_the_recursion_with_episode_ends() {
        // Two copies, three steps; copy 0's episode ends after step 1.
        let rewards = [1.0, 0.5, 2.0, -1.0, 0.0, 1.0];
        let values = [0.2, 0.1, 0.4, 0.3, -0.1, 0.5];
        let dones = [false, false, true, false, false, false];
        let last = [0.7, -0.2];
        let (g, l) = (0.9f32, 0.8f32);
        let (adv, ret) = gae(&rewards, &values, &dones, &last, 2, g, l);
        // Copy 0: steps k = 0, 2, 4.
        let a4 = 0.0 + g * 0.7 - (-0.1);
        let a2 = 2.0 - 0.4; // ended: no bootstrap, no carry
        let a0 = 1.0 + g * 0.4 - 0.2 + g * l * a2;
        // Copy 1: steps k = 1, 3, 5.
        let a5 = 1.0 + g * -0.2 - 0.5;
        let a3 = -1.0 + g * 0.5 - 0.3 + g * l * a5;
        let a1 = 0.5 + g * 0.3 - 0.1 + g * l * a3;
        for (k, want) in [a0, a1, a2, a3, a4, a5].iter().enumerate() {
            assert!((adv[k] - want).abs() < 1e-6, "{k}: {} vs {want}", adv[k]);
            assert!((ret[k] - (want + values[k])).abs() < 1e-6);
        }
    }
}
