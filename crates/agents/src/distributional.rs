//! The distributional critic's loss (Ch. 4, §4.3): the quantile-regression Huber loss
//! between a generator's K return samples and K′ target samples (eqs. 4.5–4.6), and the
//! element-wise minimum of two sorted target sets that the twin generators use against
//! overestimation (eq. 4.10). Shared by IDAC and SDPG; the loss with explicit quantile
//! levels ([`quantile_huber_loss_at`]) serves heads whose outputs are fixed quantiles.

/// The Huber function L_κ(u) of eq. 4.6 and its derivative.
fn huber(u: f32, kappa: f32) -> (f32, f32) {
    if u.abs() <= kappa {
        (0.5 * u * u, u)
    } else {
        (kappa * (u.abs() - 0.5 * kappa), kappa * u.signum())
    }
}

/// L_QR(x, y) = (1/(K·K′)) Σ_k Σ_k′ ρ^κ_{τ_k}(y_k′ − x_(k)) of eq. 4.5 for one (s, a):
/// the generator's samples `samples` = x_{1:K} (in any order) are sorted and the k-th
/// smallest is mapped to the quantile τ_k = (k − 0.5)/K; ρ^κ_τ(u) = |τ − 1\[u < 0\]|·L_κ(u)/κ
/// (eq. 4.6). Writes ∂L/∂x into `d_samples` (at each sample's own position; the sort
/// is locally constant) and returns L. The dissertation has K′ = K and κ = 1. This is
/// [`quantile_huber_loss_at`] with each sample's τ given by its rank — right for
/// IDAC's generators, whose samples are exchangeable; a head whose outputs are fixed
/// quantiles (QR-DQN, TQC) takes its τ by position instead.
///
/// # Panics
/// If `samples` or `targets` is empty, `d_samples` has another length, or κ ≤ 0.
pub fn quantile_huber_loss(
    samples: &[f32],
    targets: &[f32],
    kappa: f32,
    d_samples: &mut [f32],
) -> f64 {
    let k = samples.len();
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|&i, &j| samples[i].total_cmp(&samples[j]));
    let ranked = order
        .iter()
        .enumerate()
        .map(|(rank, &i)| (i, midpoint_tau(rank, k)));
    loss_over(samples, ranked, targets, kappa, d_samples)
}

/// L_QR of eq. 4.5 with sample i's quantile level given as `taus[i]` (no sorting):
/// (1/(K·K′)) Σ_i Σ_k′ ρ^κ_{τ_i}(y_k′ − x_i). Writes ∂L/∂x into `d_samples` and returns L.
///
/// # Panics
/// If `samples` or `targets` is empty, `taus` or `d_samples` has another length than
/// `samples`, or κ ≤ 0.
pub fn quantile_huber_loss_at(
    samples: &[f32],
    taus: &[f32],
    targets: &[f32],
    kappa: f32,
    d_samples: &mut [f32],
) -> f64 {
    assert_eq!(taus.len(), samples.len(), "one τ per sample");
    let by_position = taus.iter().enumerate().map(|(i, &tau)| (i, tau));
    loss_over(samples, by_position, targets, kappa, d_samples)
}

/// τ_k = (k + 0.5)/K for the 0-based rank k of K: the midpoints of K equal quantile
/// bins (QR-DQN's and eq. 4.5's levels).
pub fn midpoint_tau(rank: usize, k: usize) -> f32 {
    (rank as f32 + 0.5) / k as f32
}

/// The loss of eq. 4.5 over (sample index, τ) pairs, summed in the order given.
fn loss_over(
    samples: &[f32],
    levels: impl Iterator<Item = (usize, f32)>,
    targets: &[f32],
    kappa: f32,
    d_samples: &mut [f32],
) -> f64 {
    let (k, k_targets) = (samples.len(), targets.len());
    assert!(k > 0 && k_targets > 0, "quantile loss of empty sample sets");
    assert_eq!(d_samples.len(), k, "d_samples length");
    assert!(kappa > 0.0, "κ = {kappa} must be positive");
    let norm = 1.0 / (k as f64 * k_targets as f64);
    let mut loss = 0.0f64;
    for (i, tau) in levels {
        let x = samples[i];
        let mut grad = 0.0f64;
        for &y in targets {
            let u = y - x;
            let weight = (tau - f32::from(u < 0.0)).abs() / kappa;
            let (value, slope) = huber(u, kappa);
            loss += f64::from(weight * value);
            // ∂/∂x of ρ(y − x) = −weight·L′_κ(u).
            grad -= f64::from(weight * slope);
        }
        d_samples[i] = (grad * norm) as f32;
    }
    loss * norm
}

/// The element-wise minimum of the two target sets after sorting each (eq. 4.10):
/// the k-th smallest of `first` against the k-th smallest of `second`, so that the
/// minimum is taken quantile by quantile ([`sorted_min`] of two).
///
/// # Panics
/// If the lengths differ.
pub fn sorted_twin_min(first: &[f32], second: &[f32]) -> Vec<f32> {
    sorted_min(&[first, second])
}

/// The element-wise minimum of N sample sets after sorting each: quantile by quantile,
/// the smallest of the critics' k-th smallest samples (eq. 4.10 for an ensemble of N
/// generators).
///
/// # Panics
/// If `sets` is empty or the sets differ in size.
pub fn sorted_min(sets: &[&[f32]]) -> Vec<f32> {
    let (first, rest) = sets.split_first().expect("at least one sample set");
    assert!(
        rest.iter().all(|s| s.len() == first.len()),
        "target sets differ in size"
    );
    let sorted = |v: &[f32]| {
        let mut v = v.to_vec();
        v.sort_by(f32::total_cmp);
        v
    };
    let mut out = sorted(first);
    for set in rest {
        for (o, y) in out.iter_mut().zip(sorted(set)) {
            *o = o.min(y);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use probrl_estimators::Rng;
    use probrl_nn::gradcheck::{assert_agrees, central_difference};

    #[test]
    fn gradient_matches_finite_differences() {
        let mut rng = Rng::new(3);
        for kappa in [1.0f32, 0.3] {
            let x: Vec<f32> = (0..7).map(|_| rng.normal() as f32).collect();
            let y: Vec<f32> = (0..9).map(|_| (1.5 * rng.normal()) as f32).collect();
            let mut d = vec![0.0; 7];
            quantile_huber_loss(&x, &y, kappa, &mut d);
            for i in 0..7 {
                let at = |delta: f64| {
                    let mut shifted = x.clone();
                    shifted[i] += delta as f32;
                    quantile_huber_loss(&shifted, &y, kappa, &mut [0.0; 7])
                };
                let fd = central_difference(at, 1e-3);
                assert_agrees(
                    &format!("κ {kappa}, x[{i}]"),
                    fd,
                    f64::from(d[i]),
                    0.0,
                    1e-3,
                );
            }
        }
    }

    #[test]
    fn the_loss_matches_eq_4_5_on_a_hand_computed_case() {
        // K = 2 samples {1, 0} → sorted (0, 1) with τ = (0.25, 0.75); one target 0.5, κ = 1:
        // ρ_0.25(0.5) = 0.25·0.125, ρ_0.75(−0.5) = |0.75 − 1|·0.125; mean over K·K′ = 2.
        let mut d = [0.0; 2];
        let loss = quantile_huber_loss(&[1.0, 0.0], &[0.5], 1.0, &mut d);
        assert!((loss - (0.25 * 0.125 + 0.25 * 0.125) / 2.0).abs() < 1e-12);
        // ∂/∂x for x = 1 (τ 0.75, u = −0.5): −0.25·(−0.5)/2; for x = 0 (τ 0.25, u = 0.5): −0.25·0.5/2.
        assert_eq!(d, [0.0625, -0.0625]);
    }

    /// With a small κ the loss is quantile regression: descending it moves the k-th
    /// smallest sample to the τ_k-quantile of the targets.
    #[test]
    fn descent_finds_the_target_quantiles() {
        let targets: Vec<f32> = (0..1000).map(|i| i as f32 / 999.0).collect();
        let mut x = vec![0.5f32; 5];
        x.iter_mut()
            .enumerate()
            .for_each(|(i, v)| *v += 1e-3 * i as f32);
        let mut d = vec![0.0; 5];
        for _ in 0..4000 {
            quantile_huber_loss(&x, &targets, 0.01, &mut d);
            for (v, g) in x.iter_mut().zip(&d) {
                *v -= 0.5 * g;
            }
        }
        let mut sorted = x.clone();
        sorted.sort_by(f32::total_cmp);
        for (k, v) in sorted.iter().enumerate() {
            let tau = (k as f32 + 0.5) / 5.0;
            assert!((v - tau).abs() < 0.02, "sample {k}: {v} vs quantile {tau}");
        }
    }

    #[test]
    fn twin_minimum_is_taken_quantile_by_quantile() {
        assert_eq!(
            sorted_twin_min(&[3.0, 1.0, 2.0], &[0.5, 4.0, 2.5]),
            vec![0.5, 2.0, 3.0]
        );
    }

    #[test]
    fn explicit_levels_are_taken_by_position_and_sorted_levels_by_rank() {
        let mut rng = Rng::new(11);
        let x: Vec<f32> = (0..6).map(|_| rng.normal() as f32).collect();
        let y: Vec<f32> = (0..8).map(|_| rng.normal() as f32).collect();
        // τ by rank, written out: the explicit loss on the same levels equals the sorted one.
        let mut order: Vec<usize> = (0..6).collect();
        order.sort_by(|&i, &j| x[i].total_cmp(&x[j]));
        let mut taus = vec![0.0; 6];
        for (rank, &i) in order.iter().enumerate() {
            taus[i] = midpoint_tau(rank, 6);
        }
        let (mut d_sorted, mut d_at) = (vec![0.0; 6], vec![0.0; 6]);
        let sorted = quantile_huber_loss(&x, &y, 1.0, &mut d_sorted);
        let at = quantile_huber_loss_at(&x, &taus, &y, 1.0, &mut d_at);
        assert!((sorted - at).abs() < 1e-12);
        assert_eq!(d_sorted, d_at);
        // Levels by position (a fixed-quantile head): an unsorted head is not re-sorted, so
        // its loss differs from the rank-based one — the case sorting would get wrong.
        let by_position: Vec<f32> = (0..6).map(|i| midpoint_tau(i, 6)).collect();
        if order != (0..6).collect::<Vec<_>>() {
            let mut d = vec![0.0; 6];
            let fixed = quantile_huber_loss_at(&x, &by_position, &y, 1.0, &mut d);
            assert!((fixed - sorted).abs() > 1e-6, "{fixed} vs {sorted}");
        }
    }

    #[test]
    fn the_explicit_gradient_matches_finite_differences() {
        let mut rng = Rng::new(5);
        let x: Vec<f32> = (0..5).map(|_| rng.normal() as f32).collect();
        let y: Vec<f32> = (0..7).map(|_| rng.normal() as f32).collect();
        let taus = [0.9, 0.1, 0.5, 0.3, 0.7];
        let mut d = vec![0.0; 5];
        quantile_huber_loss_at(&x, &taus, &y, 0.5, &mut d);
        for i in 0..5 {
            let at = |delta: f64| {
                let mut shifted = x.clone();
                shifted[i] += delta as f32;
                quantile_huber_loss_at(&shifted, &taus, &y, 0.5, &mut [0.0; 5])
            };
            let fd = central_difference(at, 1e-3);
            assert_agrees(&format!("x[{i}]"), fd, f64::from(d[i]), 0.0, 1e-3);
        }
    }

    #[test]
    fn the_sorted_minimum_of_n_sets() {
        let sets: [&[f32]; 3] = [&[3.0, 1.0, 2.0], &[0.5, 4.0, 2.5], &[1.5, 1.5, 0.0]];
        assert_eq!(sorted_min(&sets), vec![0.0, 1.5, 1.5]);
        assert_eq!(sorted_min(&sets[..1]), vec![1.0, 2.0, 3.0]);
    }
}
