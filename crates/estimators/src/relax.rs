//! RELAX's categorical construction (Grathwohl et al. 2018, §3.3 and App. B), shared by
//! every RELAX of probrl — the toy's, the policy gradient of Fig 2.3 and the VAE's —
//! which differ only in their control-variate network c and its inputs.
//!
//! For a row p = softmax(φ) with z = ln p + Gumbel noise and b = argmax z, the
//! conditional relaxed sample z̃ ~ p(z | b) is, with exponentials e_i = −ln v_i,
//!
//! z̃_b = −ln e_b,  z̃_i = −ln(e_i / p_i + e_b)  (i ≠ b),
//!
//! and κ_i = ∂z̃_i/∂ln p_i = e_i / (p_i (e_i / p_i + e_b)) (κ_b = 0). The estimate
//!
//! ĝ = [f(b) − c(z̃)] ∇_φ ln p(b) + ∇_φ c(z) − ∇_φ c(z̃)
//!
//! is unbiased for any c; with ∂z/∂φ_j = e_j − p_j·1 and ∂z̃_i/∂φ_j = κ_i (δ_ij − p_j) it
//! needs only c(z̃) and the input gradients ∇_z c(z), ∇_z̃ c(z̃) ([`RelaxRows::assemble`]). The
//! control variate is trained to minimise ‖ĝ‖²: its parameter gradient is that of
//! −(sᵀĝ)·c(z̃) + ⟨∇c(z), J_z ĝ⟩ − ⟨∇c(z̃), J_z̃ ĝ⟩ with ĝ held fixed, where s is the score
//! ([`RelaxRows::score_dot`]) and J_z ĝ, J_z̃ ĝ are the input directions of
//! [`RelaxRows::directions`] — what a
//! forward-over-reverse pass of the network computes.

/// z̃ and κ for one row: `probs` = p, `b` the hard sample, `exponentials` = e.
pub fn conditional_sample(
    probs: &[f64],
    b: usize,
    exponentials: &[f64],
    z_tilde: &mut [f64],
    kappa: &mut [f64],
) {
    let e_b = exponentials[b];
    for (i, (&p, &e)) in probs.iter().zip(exponentials).enumerate() {
        if i == b {
            z_tilde[i] = -e_b.ln();
            kappa[i] = 0.0;
        } else {
            let a = e / p + e_b;
            z_tilde[i] = -a.ln();
            kappa[i] = e / (p * a);
        }
    }
}

/// The sampled side of a RELAX estimate over `K × C` rows: p, the hard samples b (one
/// per row) and κ from [`conditional_sample`].
#[derive(Clone, Copy, Debug)]
pub struct RelaxRows<'a> {
    /// p = softmax(φ), `K × C`.
    pub probs: &'a [f64],
    /// b, one category per row.
    pub actions: &'a [usize],
    /// κ = ∂z̃/∂ln p, `K × C`.
    pub kappa: &'a [f64],
    /// C.
    pub categories: usize,
}

impl RelaxRows<'_> {
    /// ĝ into `g` (`K × C`): `advantage` = f(b) − c(z̃), `grad_z` = ∇_z c(z),
    /// `grad_z_tilde` = ∇_z̃ c(z̃).
    pub fn assemble(&self, advantage: f64, grad_z: &[f64], grad_z_tilde: &[f64], g: &mut [f64]) {
        let (c, probs, kappa) = (self.categories, self.probs, self.kappa);
        for (k, &b) in self.actions.iter().enumerate() {
            let row = k * c..(k + 1) * c;
            let sum_gz: f64 = grad_z[row.clone()].iter().sum();
            let sum_kgzt: f64 = row.clone().map(|i| kappa[i] * grad_z_tilde[i]).sum();
            for i in row {
                let score = f64::from(i - k * c == b) - probs[i];
                let through_z = grad_z[i] - probs[i] * sum_gz;
                let through_z_tilde = kappa[i] * grad_z_tilde[i] - probs[i] * sum_kgzt;
                g[i] = advantage * score + through_z - through_z_tilde;
            }
        }
    }

    /// sᵀg with the score s_j = δ_{j b} − p_j.
    pub fn score_dot(&self, g: &[f64]) -> f64 {
        let c = self.categories;
        let mut dot = 0.0;
        for (k, &b) in self.actions.iter().enumerate() {
            let row = k * c..(k + 1) * c;
            for (j, (gi, p)) in g[row.clone()].iter().zip(&self.probs[row]).enumerate() {
                dot += gi * (f64::from(j == b) - p);
            }
        }
        dot
    }

    /// The input directions J_z g and J_z̃ g of the variance gradient, per row
    /// g − (pᵀg)·1 and κ ⊙ (g − (pᵀg)·1), as `f32` for the network.
    pub fn directions(&self, g: &[f64], dir_z: &mut [f32], dir_z_tilde: &mut [f32]) {
        let (c, probs, kappa) = (self.categories, self.probs, self.kappa);
        for k in 0..self.actions.len() {
            let row = k * c..(k + 1) * c;
            let pg: f64 = row.clone().map(|i| probs[i] * g[i]).sum();
            for i in row {
                dir_z[i] = (g[i] - pg) as f32;
                dir_z_tilde[i] = (kappa[i] * (g[i] - pg)) as f32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Rng;
    use crate::categorical::softmax;

    /// z̃ ~ p(z | b): its argmax is b, and κ matches a finite difference in ln p.
    #[test]
    fn conditional_sample_keeps_the_argmax_and_kappa_is_its_derivative() {
        let mut rng = Rng::new(5);
        let p = softmax(&[0.3, -1.0, 2.0, 0.1]);
        for b in 0..4 {
            let e: Vec<f64> = (0..4).map(|_| rng.exponential()).collect();
            let (mut zt, mut kappa) = (vec![0.0; 4], vec![0.0; 4]);
            conditional_sample(&p, b, &e, &mut zt, &mut kappa);
            let argmax = (0..4).max_by(|&i, &j| zt[i].total_cmp(&zt[j])).unwrap();
            assert_eq!(argmax, b);
            assert_eq!(kappa[b], 0.0);
            for i in (0..4).filter(|&i| i != b) {
                let h: f64 = 1e-6;
                let mut q = p.clone();
                q[i] *= f64::exp(h); // ln p_i + h
                let (mut up, mut k2) = (vec![0.0; 4], vec![0.0; 4]);
                conditional_sample(&q, b, &e, &mut up, &mut k2);
                let fd = (up[i] - zt[i]) / h;
                assert!(
                    (fd - kappa[i]).abs() < 1e-5,
                    "κ_{i}: fd {fd} vs {}",
                    kappa[i]
                );
            }
        }
    }

    /// With a constant control variate (zero input gradients) ĝ is the score-function
    /// estimate [f(b) − c]·s, and sᵀĝ and the directions follow.
    #[test]
    fn a_constant_control_variate_gives_the_score_function_estimate() {
        let p = [softmax(&[0.0, 1.0, -1.0]), softmax(&[2.0, 0.0, 0.5])].concat();
        let actions = [1, 0];
        let zeros = vec![0.0; 6];
        let kappa = vec![0.5; 6];
        let mut g = vec![0.0; 6];
        let rows = RelaxRows {
            probs: &p,
            actions: &actions,
            kappa: &kappa,
            categories: 3,
        };
        rows.assemble(2.0, &zeros, &zeros, &mut g);
        for (i, gi) in g.iter().enumerate() {
            let score = f64::from(i % 3 == actions[i / 3]) - p[i];
            assert!((gi - 2.0 * score).abs() < 1e-15);
        }
        let want: f64 = g.iter().map(|gi| gi * gi / 2.0).sum();
        assert!((rows.score_dot(&g) - want).abs() < 1e-12);
        let (mut dz, mut dzt) = (vec![0.0f32; 6], vec![0.0f32; 6]);
        rows.directions(&g, &mut dz, &mut dzt);
        for k in 0..2 {
            let sum: f32 = dz[k * 3..k * 3 + 3]
                .iter()
                .zip(&p[k * 3..k * 3 + 3])
                .map(|(d, &q)| d * q as f32)
                .sum();
            // pᵀ(ĝ − pᵀĝ) = pᵀĝ (1 − Σp) = 0.
            assert!(sum.abs() < 1e-6);
            assert!((dzt[k * 3] - 0.5 * dz[k * 3]).abs() < 1e-7);
        }
    }
}
