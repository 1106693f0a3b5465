//! Candidate sets of actions for Q-learning over continuous actions: the states
//! repeated beside their candidates for one batched critic pass, the best candidate of
//! each state, and how spread a candidate set is. DPQ (§5.2.1) draws its candidates
//! from a proposal policy, QT-Opt from the cross-entropy method or uniformly; the
//! maximisation over them is shared here.

use crate::networks::concat_rows;

/// `x` = each of the `obs.len() / d` states repeated `n` times (state-major) beside
/// its `n` candidate `actions` (`b·n × k`): the input rows of one critic pass.
pub fn state_candidate_rows(
    obs: &[f32],
    d: usize,
    actions: &[f32],
    k: usize,
    n: usize,
    x: &mut Vec<f32>,
) {
    let b = obs.len() / d;
    let repeated: Vec<f32> = (0..b)
        .flat_map(|r| {
            std::iter::repeat_n(&obs[r * d..(r + 1) * d], n)
                .flatten()
                .copied()
        })
        .collect();
    concat_rows(&repeated, d, actions, k, x);
}

/// Per state, the index of its best candidate and that candidate's value, from
/// `values` (`b·n`, state-major). Ties go to the lowest index, so candidate 0 wins a
/// tie (DPQ's f_θ(s)).
pub fn best_of_each(values: &[f32], n: usize) -> Vec<(usize, f32)> {
    values
        .chunks_exact(n)
        .map(|row| {
            row.iter().enumerate().fold(
                (0, f32::NEG_INFINITY),
                |m, (j, &v)| if v > m.1 { (j, v) } else { m },
            )
        })
        .collect()
}

/// The mean over states of the mean Euclidean distance between two of a state's `n`
/// candidates (`candidates`: `b·n × k`, state-major): how diverse the sets are
/// (0 when every candidate of a state is the same action).
pub fn mean_pairwise_distance(candidates: &[f32], n: usize, k: usize) -> f64 {
    let sets = candidates.chunks_exact(n * k);
    let b = sets.len();
    if b == 0 || n < 2 {
        return 0.0;
    }
    let pairs = (n * (n - 1) / 2) as f64;
    let total: f64 = sets
        .map(|c| {
            let mut sum = 0.0f64;
            for i in 0..n {
                for j in i + 1..n {
                    let dist: f32 = (0..k)
                        .map(|t| (c[i * k + t] - c[j * k + t]).powi(2))
                        .sum::<f32>()
                        .sqrt();
                    sum += f64::from(dist);
                }
            }
            sum / pairs
        })
        .sum();
    total / b as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_repeat_each_state_beside_its_candidates() {
        let mut x = Vec::new();
        // Two states of one dimension, two candidates of one dimension each.
        state_candidate_rows(&[1.0, 2.0], 1, &[0.1, 0.2, 0.3, 0.4], 1, 2, &mut x);
        assert_eq!(x, vec![1.0, 0.1, 1.0, 0.2, 2.0, 0.3, 2.0, 0.4]);
    }

    #[test]
    fn the_best_candidate_is_the_first_maximum_of_its_state() {
        let best = best_of_each(&[1.0, 3.0, 3.0, -1.0, -2.0, -5.0], 3);
        assert_eq!(best, vec![(1, 3.0), (0, -1.0)]);
    }

    #[test]
    fn spread_is_the_mean_distance_of_pairs() {
        // One state, three 2-D candidates: distances 5, 5, 0 → mean 10/3.
        let c = [0.0, 0.0, 3.0, 4.0, 3.0, 4.0];
        assert!((mean_pairwise_distance(&c, 3, 2) - 10.0 / 3.0).abs() < 1e-12);
        assert_eq!(mean_pairwise_distance(&[1.0, 1.0], 2, 1), 0.0);
    }
}
