//! The swap step of ARS/ARSM (§2.2.2, App. A.2): pseudo actions z^{m⇌j}.
//!
//! With Dirichlet noise π and logits φ the true action is z = argmin_i (ln π_i − φ_i)
//! (Property I). Swapping π_m and π_j gives the pseudo action
//! z^{m⇌j} = argmin_i (ln π^{m⇌j}_i − φ_i). Only positions m and j change score, so
//! z^{m⇌j} ∈ {z, m, j} when z ∉ {m, j}, and one of {z, m, j, r} otherwise, where r is the
//! best category other than z and the swapped one.
//!
//! [`for_each_changing_swap`] goes beyond App. A.2: a swap {m, j} with z ∉ {m, j} can
//! only change the action if ln π_j − φ_m ≤ o_min or ln π_m − φ_j ≤ o_min, so after
//! sorting the (few) categories with small noise it visits exactly the swaps that change
//! the action, in O(C + A log A) for A changing swaps instead of the O(C²) of all pairs.
//!
//! Ties are broken towards the lowest index everywhere (ties have probability zero).

use crate::rng::Rng;

/// Dirichlet(1_C) noise for `dims` categorical variables, kept as ln e_i and π_i where
/// π = e / Σe and e_i = −ln U_i ~ Exp(1) (so π ~ Dir(1_C)).
#[derive(Clone, Debug, PartialEq)]
pub struct DirichletNoise {
    categories: usize,
    /// ln e_{kc}: equal to ln π_{kc} up to a per-row constant, which no argmin sees.
    log_gamma: Vec<f64>,
    /// π_{kc}, rows sum to one.
    probs: Vec<f64>,
}

impl DirichletNoise {
    /// Draws `dims` independent Dir(1_C) vectors.
    pub fn draw(dims: usize, categories: usize, rng: &mut Rng) -> Self {
        let exponentials: Vec<f64> = (0..dims * categories).map(|_| rng.exponential()).collect();
        Self::from_exponentials(&exponentials, categories)
    }

    /// The noise of Exp(1) draws e (rows of `categories`): π = e / Σe, as
    /// [`DirichletNoise::draw`] makes it — to keep a draw as `C` numbers and rebuild it
    /// bit for bit.
    pub fn from_exponentials(exponentials: &[f64], categories: usize) -> Self {
        let mut log_gamma = Vec::with_capacity(exponentials.len());
        let mut probs = Vec::with_capacity(exponentials.len());
        for row in exponentials.chunks_exact(categories) {
            let start = probs.len();
            let mut sum = 0.0;
            for &e in row {
                sum += e;
                probs.push(e);
                log_gamma.push(e.ln());
            }
            let inv = 1.0 / sum;
            probs[start..].iter_mut().for_each(|p| *p *= inv);
        }
        Self {
            categories,
            log_gamma,
            probs,
        }
    }

    /// Builds noise from given Dirichlet probability vectors (rows of `probs`, each
    /// positive and summing to one), e.g. to replay a recorded draw.
    pub fn from_probs(probs: Vec<f64>, categories: usize) -> Self {
        let log_gamma = probs.iter().map(|p| p.ln()).collect();
        Self {
            categories,
            log_gamma,
            probs,
        }
    }

    /// Number of categories C.
    pub fn categories(&self) -> usize {
        self.categories
    }

    /// Number of categorical variables K.
    pub fn dims(&self) -> usize {
        self.probs.len() / self.categories
    }

    /// π_k, the probability vector of dimension k.
    pub fn probs(&self, k: usize) -> &[f64] {
        &self.probs[k * self.categories..(k + 1) * self.categories]
    }

    /// ln π_k up to an additive constant.
    pub fn log_noise(&self, k: usize) -> &[f64] {
        &self.log_gamma[k * self.categories..(k + 1) * self.categories]
    }

    /// The true actions z_k = argmin_i (ln π_ki − φ_ki) for a `dims × C` logit matrix.
    pub fn actions(&self, logits: &[f64]) -> Vec<usize> {
        (0..self.dims())
            .map(|k| {
                let row = &logits[k * self.categories..(k + 1) * self.categories];
                SwapContext::new(self.log_noise(k), row).true_action()
            })
            .collect()
    }
}

/// Precomputed quantities for O(1) pseudo actions of one categorical variable.
#[derive(Clone, Debug)]
pub struct SwapContext<'a> {
    log_noise: &'a [f64],
    logits: &'a [f64],
    z: usize,
    o_min: f64,
    /// Best and second-best categories other than z (by score, then index).
    others: [Option<usize>; 2],
}

/// Lexicographic (score, index) "less than".
#[inline]
fn before(a: (f64, usize), b: (f64, usize)) -> bool {
    a.0 < b.0 || (a.0 == b.0 && a.1 < b.1)
}

#[inline]
fn best_of(cands: &[(f64, usize)]) -> usize {
    let mut best = cands[0];
    for &c in &cands[1..] {
        if before(c, best) {
            best = c;
        }
    }
    best.1
}

impl<'a> SwapContext<'a> {
    /// Prepares the swap rule for noise `log_noise` (ln π up to a constant) and `logits`.
    pub fn new(log_noise: &'a [f64], logits: &'a [f64]) -> Self {
        debug_assert_eq!(log_noise.len(), logits.len());
        let score = |i: usize| log_noise[i] - logits[i];
        let mut z = 0;
        let mut o_min = score(0);
        for i in 1..logits.len() {
            let s = score(i);
            if s < o_min {
                z = i;
                o_min = s;
            }
        }
        let mut others: [Option<(f64, usize)>; 2] = [None, None];
        for i in (0..logits.len()).filter(|&i| i != z) {
            let cand = (score(i), i);
            match others {
                [None, _] => others[0] = Some(cand),
                [Some(first), second] => {
                    if before(cand, first) {
                        others = [Some(cand), Some(first)];
                    } else if second.is_none_or(|s| before(cand, s)) {
                        others[1] = Some(cand);
                    }
                }
            }
        }
        Self {
            log_noise,
            logits,
            z,
            o_min,
            others: [others[0].map(|o| o.1), others[1].map(|o| o.1)],
        }
    }

    /// The true action z.
    #[inline]
    pub fn true_action(&self) -> usize {
        self.z
    }

    /// The smallest score o_min = ln π_z − φ_z.
    #[inline]
    pub fn min_score(&self) -> f64 {
        self.o_min
    }

    #[inline]
    fn cross(&self, noise_of: usize, logit_of: usize) -> f64 {
        self.log_noise[noise_of] - self.logits[logit_of]
    }

    /// The pseudo action z^{m⇌j} in O(1).
    #[inline]
    pub fn pseudo_action(&self, m: usize, j: usize) -> usize {
        let z = self.z;
        if m == j {
            return z;
        }
        if m != z && j != z {
            return best_of(&[
                (self.cross(j, m), m),
                (self.cross(m, j), j),
                (self.o_min, z),
            ]);
        }
        let other = if m == z { j } else { m };
        let rest = match self.others {
            [Some(r), _] if r != other => Some(r),
            [_, r] => r,
        };
        let swapped = [(self.cross(other, z), z), (self.cross(z, other), other)];
        match rest {
            Some(r) => best_of(&[
                swapped[0],
                swapped[1],
                (self.log_noise[r] - self.logits[r], r),
            ]),
            None => best_of(&swapped),
        }
    }
}

/// Reusable buffers for [`for_each_changing_swap`].
#[derive(Default, Debug, Clone)]
pub struct SwapScratch {
    small_noise: Vec<(f64, u32)>,
}

/// Calls `visit(m, j, pseudo)` once for every unordered swap {m, j}, m ≠ j, whose pseudo
/// action `pseudo = z^{m⇌j}` differs from the true action; no other swap is visited.
/// Each swap is reported with `m < j`; swaps containing z come first.
pub fn for_each_changing_swap(
    ctx: &SwapContext<'_>,
    scratch: &mut SwapScratch,
    mut visit: impl FnMut(usize, usize, usize),
) {
    let categories = ctx.logits.len();
    let z = ctx.z;
    let o_min = ctx.o_min;
    // Swaps with the true action: C − 1 of them, O(1) each.
    for j in (0..categories).filter(|&j| j != z) {
        let p = ctx.pseudo_action(z, j);
        if p != z {
            visit(z.min(j), z.max(j), p);
        }
    }
    // Swaps {m, j} with z ∉ {m, j}: m can win only if ln π_j − φ_m ≤ o_min, which needs
    // a small ln π_j. Collect those j (sorted by noise) once, with a safety margin for
    // rounding; the exact test is redone for each pair.
    let max_logit = ctx.logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let margin = |t: f64| t + 1e-9 * (1.0 + t.abs());
    let limit = margin(o_min + max_logit);
    let small = &mut scratch.small_noise;
    small.clear();
    small.extend(
        (0..categories)
            .filter(|&j| j != z && ctx.log_noise[j] <= limit)
            .map(|j| (ctx.log_noise[j], j as u32)),
    );
    if small.is_empty() {
        return;
    }
    small.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    for m in (0..categories).filter(|&m| m != z) {
        let threshold = margin(o_min + ctx.logits[m]);
        for &(noise_j, j) in small.iter() {
            if noise_j > threshold {
                break;
            }
            let j = j as usize;
            if j == m {
                continue;
            }
            let at_m = ctx.cross(j, m);
            if at_m > o_min {
                continue; // not a candidate from m's side after all
            }
            let at_j = ctx.cross(m, j);
            // Seen from both sides: keep the visit from the smaller index.
            if at_j <= o_min && j < m {
                continue;
            }
            let p = best_of(&[(at_m, m), (at_j, j), (o_min, z)]);
            if p != z {
                visit(m.min(j), m.max(j), p);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::categorical::argmin;

    /// The literal definition: swap, then a full argmin.
    fn brute_force(log_noise: &[f64], logits: &[f64], m: usize, j: usize) -> usize {
        let mut noise = log_noise.to_vec();
        noise.swap(m, j);
        let scores: Vec<f64> = noise.iter().zip(logits).map(|(a, b)| a - b).collect();
        argmin(&scores)
    }

    #[test]
    fn o1_rule_matches_brute_force_and_fast_visits_exactly_the_changing_swaps() {
        let mut rng = Rng::new(1);
        for trial in 0..300 {
            let c = 2 + trial % 13;
            let noise = DirichletNoise::draw(1, c, &mut rng);
            let scale = [0.1, 1.0, 3.0, 10.0][trial % 4];
            let logits: Vec<f64> = (0..c).map(|_| scale * rng.normal()).collect();
            let ctx = SwapContext::new(noise.log_noise(0), &logits);
            let mut expected = Vec::new();
            for m in 0..c {
                for j in 0..c {
                    let b = brute_force(noise.log_noise(0), &logits, m, j);
                    assert_eq!(ctx.pseudo_action(m, j), b, "trial {trial} m={m} j={j}");
                    if m < j && b != ctx.true_action() {
                        expected.push((m, j, b));
                    }
                }
            }
            let mut got = Vec::new();
            for_each_changing_swap(&ctx, &mut SwapScratch::default(), |m, j, p| {
                got.push((m, j, p))
            });
            got.sort();
            assert_eq!(got, expected, "trial {trial}");
        }
    }
}
